"""Legs and foot contacts, read off any skeleton and any clip (the graph keeps them:
:mod:`mlmg.graph.feet`; `mlmg plot feet` draws them: :mod:`mlmg.apps.viz.feet`).

A leg is found from the topology: every branch of the pelvis but the upper body ends in a foot.
Along it, the thigh and the shin are the two longest consecutive bones (a short hip bone before
the thigh, as in CMU files, or toe bones after the ankle do not fool it): their joints are the
hip, the knee and the ankle, and the branch's last joint is the toe.

A foot is in contact when its toe is low and slow. Thresholds scale with the leg's length (hip to
toe along the bones, the same in every pose, where a figure's span shrinks in a crouch or a lean)
and speeds are per second, so the same rule holds for centimetres or metres and for 30 or 120 fps.
Hysteresis (a stricter rule to plant than to stay planted) keeps a contact from flickering, and
contacts shorter than ``MIN_CONTACT_SECONDS`` are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mlmg.motion.skeleton import Skeleton

# Fractions of the leg's length (about 85 cm on a 170 cm figure), and lengths per second.
PLANT_HEIGHT = 0.04  # the toe within this of its lowest height (its ground, 3.4 cm) plants ...
PLANT_SPEED = 0.5  # ... if it moves slower than this (42 cm/s: a rolling toe in stance)
LIFT_HEIGHT = 0.06  # a planted toe stays planted until it rises above this (5 cm) ...
LIFT_SPEED = 0.8  # ... or moves faster than this (68 cm/s)
MIN_CONTACT_SECONDS = 0.1


@dataclass(frozen=True)
class Leg:
    """Joint indices of one leg: the IK chain hip -> knee -> ankle and the toe that touches down."""

    hip: int
    knee: int
    ankle: int
    toe: int


def find_legs(skeleton: Skeleton) -> list[Leg]:
    """The legs of a skeleton (empty for one without a pelvis with two or more branches)."""
    pelvis = skeleton.pelvis()
    branches = skeleton.children(pelvis)
    if len(branches) < 2:
        return []
    leaves = set(skeleton.leaves())
    branch_ends: dict[int, list[int]] = {b: [] for b in branches}
    for leaf in leaves:
        chain = skeleton.ancestors(leaf)
        if pelvis in chain[:-1]:
            branch_ends[chain[chain.index(pelvis) + 1]].append(leaf)
    # the upper body holds the most end joints (head and hands); a leg ends in its toe, the end
    # joint farthest along its bones (a game rig's twist joints end half way along the thigh)
    upper = max(branches, key=lambda b: len(branch_ends[b]))
    reach = skeleton.reach
    legs = []
    for b in branches:
        if b == upper or not branch_ends[b]:
            continue
        chain = skeleton.ancestors(max(branch_ends[b], key=lambda j: reach[j]))
        chain = chain[chain.index(b) :]
        if len(chain) < 3:
            continue
        bone = np.linalg.norm(skeleton.offsets[chain[1:]], axis=1)  # bone i ends at chain[i + 1]
        i = int(np.argmax(bone[:-1] + bone[1:]))
        legs.append(Leg(hip=chain[i], knee=chain[i + 1], ankle=chain[i + 2], toe=chain[-1]))
    return legs


def leg_length(skeleton: Skeleton, leg: Leg) -> float:
    """Hip to toe along the bones."""
    chain = skeleton.ancestors(leg.toe)
    return float(np.linalg.norm(skeleton.offsets[chain[chain.index(leg.hip) + 1 :]], axis=1).sum()) or 1.0


def detect_contacts(positions: np.ndarray, skeleton: Skeleton, legs: list[Leg], fps: float) -> np.ndarray:
    """(frames, legs) booleans: the leg's toe is planted.

    ``positions`` are world joint positions (F, J, 3). Each toe's ground is its own low height
    over the clip, so a file whose floor is not at y = 0 works too."""
    n = positions.shape[0]
    out = np.zeros((n, len(legs)), dtype=bool)
    if n == 0 or not legs:
        return out
    h = float(np.mean([leg_length(skeleton, leg) for leg in legs]))
    toes = positions[:, [leg.toe for leg in legs]]  # (F, L, 3)
    rise = toes[..., 1] - np.percentile(toes[..., 1], 2, axis=0)
    horizontal = toes[..., [0, 2]]
    speed = np.zeros((n, len(legs)))
    if n > 1:
        speed = np.linalg.norm(np.gradient(horizontal, axis=0), axis=-1) * fps
    plant = (rise < PLANT_HEIGHT * h) & (speed < PLANT_SPEED * h)
    hold = (rise < LIFT_HEIGHT * h) & (speed < LIFT_SPEED * h)
    shortest = max(1, int(round(MIN_CONTACT_SECONDS * fps)))
    for leg in range(len(legs)):
        out[:, leg] = _hysteresis(plant[:, leg], hold[:, leg])
        out[:, leg] = _drop_short_runs(out[:, leg], shortest)
    return out


def _hysteresis(plant: np.ndarray, hold: np.ndarray) -> np.ndarray:
    """On where ``plant``, staying on while ``hold``: runs of ``hold`` that contain a plant frame,
    from that first plant frame on."""
    held = np.concatenate([[False], hold, [False]])
    starts = np.flatnonzero(~held[:-1] & held[1:])
    ends = np.flatnonzero(held[:-1] & ~held[1:])
    out = np.zeros(plant.size, dtype=bool)
    first_plant = np.flatnonzero(plant)
    for s, e in zip(starts, ends, strict=True):
        k = np.searchsorted(first_plant, s)
        if k < first_plant.size and first_plant[k] < e:
            out[first_plant[k] : e] = True
    return out


def _drop_short_runs(on: np.ndarray, shortest: int) -> np.ndarray:
    padded = np.concatenate([[False], on, [False]])
    starts = np.flatnonzero(~padded[:-1] & padded[1:])
    ends = np.flatnonzero(padded[:-1] & ~padded[1:])
    out = on.copy()
    for s, e in zip(starts, ends, strict=True):
        if e - s < shortest:
            out[s:e] = False
    return out


def knee_angles(positions: np.ndarray, legs: list[Leg]) -> np.ndarray:
    """(frames, legs) interior knee angles in radians (pi is a straight leg)."""
    out = np.empty((positions.shape[0], len(legs)))
    for i, leg in enumerate(legs):
        thigh = positions[:, leg.hip] - positions[:, leg.knee]
        shin = positions[:, leg.ankle] - positions[:, leg.knee]
        cos = np.einsum("fd,fd->f", thigh, shin) / np.maximum(
            np.linalg.norm(thigh, axis=1) * np.linalg.norm(shin, axis=1), 1e-12
        )
        out[:, i] = np.arccos(np.clip(cos, -1.0, 1.0))
    return out
