"""Steering: where the root goes (a point, a path, a heading, a stick), next to what is played."""
