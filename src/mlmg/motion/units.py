"""The length unit of a library's files, so Motion Script can take ``WALK to (6 m, 2 m)``.

Motion files do not say their unit, but a person's size does: the figure's height (from the
lowest to the highest joint of its body, which stops short of the top of the head: Bandai's
people measure 135 cm) is 1 to 2.5 m in exactly one of m, in, cm and mm, as those ranges do
not overlap (in m 1-2.5, in inches 39-98, in cm 100-250, in mm 1000-2500). Feet are not
guessed (no tool writes them); outside every range the unit is unknown and the user names it
(``mlmg run --set units=cm``).
"""

from __future__ import annotations

METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "ft": 0.3048}  # metres per unit
GUESSED = ("m", "in", "cm", "mm")
PERSON_METRES = (1.0, 2.5)  # a figure's height, from a child's to above any adult's


def guess_unit(height: float) -> str | None:
    """The unit in which a figure ``height`` units tall is a person (1-2.5 m), or None."""
    low, high = PERSON_METRES
    for unit in GUESSED:
        if low <= height * METRES[unit] <= high:
            return unit
    return None
