"""The feet plot (`mlmg plot feet`): toe height and speed over time, contacts shaded, so one sees
how planted the feet of a clip are (the contacts themselves: :mod:`mlmg.motion.feet`)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from mlmg.apps.report import length
from mlmg.apps.viz.plots import PlotError, save_figure
from mlmg.motion.clip import Clip
from mlmg.motion.feet import detect_contacts, find_legs


def plot_feet(clip: Clip, out: str | os.PathLike[str] = "feet.png") -> Path:
    """One row per leg: its toe's height above its ground and its horizontal speed, with the
    frames the contact detector calls planted shaded; speed while planted is foot skating."""
    legs = find_legs(clip.skeleton)
    if not legs:
        raise PlotError(f"{clip.name}: no legs found in the skeleton (a pelvis with two or more branches)")
    positions = clip.positions()
    contacts = detect_contacts(positions, clip.skeleton, legs, clip.fps)
    t = np.arange(clip.n_frames) / clip.fps
    fig = Figure(figsize=(11, 2.4 * len(legs) + 0.6), layout="constrained")
    axes = fig.subplots(len(legs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, leg, planted in zip(axes, legs, contacts.T, strict=True):
        toe = positions[:, leg.toe]
        height = toe[:, 1] - np.percentile(toe[:, 1], 2)
        speed = np.linalg.norm(np.gradient(toe[:, [0, 2]], axis=0), axis=-1) * clip.fps
        ax.fill_between(t, 0, 1, where=planted, transform=ax.get_xaxis_transform(), color="#9ad0a3", alpha=0.5,
                        step="mid", label="planted")
        ax.plot(t, height, color="#1f4e9c", lw=1.2, label="height above its ground")
        ax.set_ylabel("height", color="#1f4e9c")
        speed_ax = ax.twinx()
        speed_ax.plot(t, speed, color="#c2410c", lw=1.0, label="horizontal speed")
        speed_ax.set_ylabel("speed / s", color="#c2410c")
        slide = speed[planted].mean() if planted.any() else 0.0
        ax.set_title(
            f"{clip.skeleton.names[leg.toe]}: planted {planted.mean():.0%} of the time, "
            f"mean speed while planted {length(slide, 1)} units/s",
            fontsize=10,
        )
        ax.legend(loc="upper left", fontsize=8)
        speed_ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("seconds")
    fig.suptitle(f"{clip.name}: feet ({clip.n_frames} frames at {clip.fps:g} fps)", fontsize=11)
    return save_figure(fig, out)
