"""The build's profile: the wall seconds and the peak resident memory of each phase of each layer,
so a user sees where a build's time and memory go (`mlmg build` prints it, the graph file keeps it
beside the graph, `mlmg info` shows it).

A phase's peak is the process's resident high-water mark (VmHWM) where the phase raised it (the
build's largest so far happened in it: exact), else the largest resident size a sampler thread
saw during the phase, every SAMPLE_SECONDS. The mark itself is never reset, so `/usr/bin/time`
and ``getrusage`` still report the build's peak. Without /proc (another system) the peaks are
the process's since it started (``resource.getrusage``), an upper bound. Distance tiles run on
Dask workers are other processes, not counted.
"""

from __future__ import annotations

import re
import resource
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

SAMPLE_SECONDS = 0.02
_STATUS = Path("/proc/self/status")
_STATM = Path("/proc/self/statm")
_HWM = re.compile(rb"VmHWM:\s+(\d+) kB")
_PAGE = resource.getpagesize()


def _high_water() -> int:
    """The process's peak resident bytes since it started."""
    try:
        found = _HWM.search(_STATUS.read_bytes())
    except OSError:
        found = None
    if found:
        return int(found.group(1)) * 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024  # bytes on macOS, kB elsewhere


def _resident() -> int | None:
    """The process's resident bytes now; None without /proc."""
    try:
        return int(_STATM.read_bytes().split()[1]) * _PAGE
    except (OSError, IndexError, ValueError):
        return None


class _Sampler:
    """The largest resident size seen since the last :meth:`take`, sampled on a daemon thread."""

    def __init__(self) -> None:
        self.peak = _resident() or 0
        self.works = _resident() is not None
        self._stop = threading.Event()
        if self.works:
            threading.Thread(target=self._run, name="mlmg-profile", daemon=True).start()

    def _run(self) -> None:
        while not self._stop.wait(SAMPLE_SECONDS):
            self.peak = max(self.peak, _resident() or 0)

    def take(self) -> int:
        """The peak since the last take (and now), and a new one from now."""
        now = _resident() or 0
        peak, self.peak = max(self.peak, now), now
        return peak

    def stop(self) -> None:
        self._stop.set()


@dataclass
class Phase:
    """One phase of one layer (``layer`` None: the build's own, such as the forward kinematics)."""

    phase: str
    layer: str | None
    seconds: float
    peak_bytes: int


@dataclass
class Profile:
    """Phases in the order they ran; :meth:`lap` ends one and starts the next, :meth:`close` ends
    the sampling (a lap after it takes the resident size at the lap)."""

    phases: list[Phase] = field(default_factory=list)
    per_phase_peak: bool = True  # False: each peak is the process's since it started
    _last: float = field(default_factory=time.perf_counter, repr=False)
    _mark: int = field(default_factory=_high_water, repr=False)
    _sampler: _Sampler | None = field(default=None, repr=False)

    @classmethod
    def started(cls) -> Profile:
        """A profile whose first phase starts now."""
        sampler = _Sampler()
        return cls(per_phase_peak=sampler.works, _sampler=sampler)

    def lap(self, phase: str, layer: str | None = None) -> None:
        now, mark = time.perf_counter(), _high_water()
        sampled = self._sampler.take() if self._sampler and self.per_phase_peak else mark
        self.phases.append(Phase(phase, layer, now - self._last, mark if mark > self._mark else sampled))
        self._mark, self._last = mark, now

    def close(self) -> None:
        if self._sampler is not None:
            self._sampler.stop()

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
