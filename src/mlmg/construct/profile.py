"""The build's profile: the wall seconds and the peak resident memory of each phase of each layer,
so a user sees where a build's time and memory go (`mlmg build` prints it, the graph file keeps it
beside the graph, `mlmg info` shows it).

The peak is the process's resident high-water mark over the phase: Linux resets it when "5" is
written to /proc/self/clear_refs, so each phase's peak is its own, not the build's so far. Where
that file cannot be written (another system) the peak is the process's since it started
(``resource.getrusage``), still an upper bound. Distance tiles run on Dask workers are other
processes, not counted.
"""

from __future__ import annotations

import re
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

_STATUS = Path("/proc/self/status")
_CLEAR_REFS = Path("/proc/self/clear_refs")
_HWM = re.compile(rb"VmHWM:\s+(\d+) kB")


def _high_water() -> int:
    """The process's peak resident bytes since the last reset (or its start)."""
    try:
        found = _HWM.search(_STATUS.read_bytes())
    except OSError:
        found = None
    if found:
        return int(found.group(1)) * 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024  # bytes on macOS, kB elsewhere


def _reset_high_water() -> bool:
    """Start a new high-water mark at the current resident size; False where the system cannot."""
    try:
        _CLEAR_REFS.write_bytes(b"5")
    except OSError:
        return False
    return True


@dataclass
class Phase:
    """One phase of one layer (``layer`` None: the build's own, such as the forward kinematics)."""

    phase: str
    layer: str | None
    seconds: float
    peak_bytes: int


@dataclass
class Profile:
    """Phases in the order they ran; :meth:`lap` ends one and starts the next."""

    phases: list[Phase] = field(default_factory=list)
    per_phase_peak: bool = True  # False: each peak is the process's since it started
    _last: float = field(default_factory=time.perf_counter, repr=False)

    @classmethod
    def started(cls) -> Profile:
        """A profile whose first phase starts now (and its high-water mark with it)."""
        return cls(per_phase_peak=_reset_high_water())

    def lap(self, phase: str, layer: str | None = None) -> None:
        now = time.perf_counter()
        self.phases.append(Phase(phase, layer, now - self._last, _high_water()))
        _reset_high_water()
        self._last = time.perf_counter()

    @property
    def seconds(self) -> float:
        return sum(p.seconds for p in self.phases)

    @property
    def peak_bytes(self) -> int:
        return max((p.peak_bytes for p in self.phases), default=0)

    def totals(self) -> dict[str, tuple[float, int]]:
        """Per phase name, in first-run order: its seconds summed over the layers and its largest peak."""
        out: dict[str, tuple[float, int]] = {}
        for p in self.phases:
            s, m = out.get(p.phase, (0.0, 0))
            out[p.phase] = (s + p.seconds, max(m, p.peak_bytes))
        return out

    def to_json(self) -> dict:
        return {
            "per_phase_peak": self.per_phase_peak,
            "phases": [{"phase": p.phase, "layer": p.layer, "seconds": round(p.seconds, 3),
                        "peak_bytes": p.peak_bytes} for p in self.phases],
        }  # fmt: skip

    @classmethod
    def from_json(cls, data: object) -> Profile | None:
        """The profile a file keeps; None for anything else (it only informs, so a damaged one is skipped)."""
        try:
            phases = [Phase(str(p["phase"]), None if p["layer"] is None else str(p["layer"]), float(p["seconds"]),
                            int(p["peak_bytes"])) for p in data["phases"]]  # type: ignore[index]  # fmt: skip
            return cls(phases, per_phase_peak=bool(data["per_phase_peak"]))  # type: ignore[index]
        except (KeyError, TypeError, ValueError):
            return None
