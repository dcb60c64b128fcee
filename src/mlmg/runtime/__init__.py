"""Run time: blending, search and the layered controller."""
