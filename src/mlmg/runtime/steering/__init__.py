"""Steering: where the root goes (a point, a path, a heading, a stick), next to what is played.

``goal`` (what is asked), ``trajectory`` (where each clip frame leads), ``root`` (where the root
is now), ``aim`` (the desired trajectory), ``planner`` (trajectory matching at the transitions
ahead), ``steerer`` (one character's decisions, heading warp and arrival). The controller holds a
``Steerer`` and its modules read the controller's, so the controller package is loaded first."""

import mlmg.runtime.controller  # noqa: F401  (the controller imports this package's modules)
