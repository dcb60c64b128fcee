"""The search that follows: trajectory matching at the Full-Body transitions a character can take
within a short horizon. Each candidate (play on, or take a transition whose window starts within
``HORIZON_SECONDS``) is predicted from the precomputed trajectories: where the root lands (the
destination frame after the blend, moved by the transition's alignment and the track's own) and
where it is 1/3, 2/3 and 1 s later. The cost is how far those stray from the desired trajectory
toward the goal (from the landing, and the landing itself from where the goal wanted the root by
then), plus how far the facings turn from it, plus the transition's own cost. The cheapest is the
plan until the next decision (``Steerer`` decides again every few frames)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from weakref import WeakKeyDictionary

import numpy as np
from numba import njit

from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion.alignment import Alignment
from mlmg.runtime.steering.trajectory import FUTURE_SECONDS, RootTrajectory, rotate, wrap

HORIZON_SECONDS = 1.0  # transitions whose window starts this soon are candidates
FACING_WEIGHT = 0.25  # a radian of facing off the desired weighs like this share of a second's walk, squared
COST_WEIGHT = 6.0  # a transition's cost t in [0, 1) weighs like this (in the same squared units)
STAY_BONUS = 0.02  # playing on wins near-ties: fewer transitions, fewer blends
STANDING_SHARE = 0.2  # untagged, a clip stands whose root is slower than this share of the pelvis' height a second
SECOND_STOP_SECONDS = 1.0  # a stop may take one more transition first, and then one this soon after it
APPROACH_WEIGHT = 1.0  # near a stop, each second (squared) until a stop can be taken from a landing weighs this
APPROACH_CAP_SECONDS = 3.0  # up to this many seconds
SEEN_SECONDS = HORIZON_SECONDS + SECOND_STOP_SECONDS  # how far ahead ``stops`` finds a way to stand
STOP_HOPS = 8  # the stop times follow at most this many transitions (through the asked clips) into a standing clip

Aim = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


class SteerGraph:
    """The Full-Body facts the planner reads, per graph: the root trajectory, the transitions
    sorted by (source clip, source frame), the standing clips."""

    _cache: WeakKeyDictionary[MultiLayerGraph, SteerGraph] = WeakKeyDictionary()

    def __init__(self, graph: MultiLayerGraph):
        self.traj = RootTrajectory(graph)
        self.root = graph.root_layer
        lg = graph.layers[self.root]
        self.table = t = lg.graph.transitions
        self.window = int(graph.window)
        self.fps = float(graph.fps)
        self.order = np.lexsort((t.src_frame, t.src_clip))
        self.key = t.src_clip[self.order].astype(np.int64) * (1 << 32) + t.src_frame[self.order]
        self.dst_row = self.traj.row(t.dst_clip, t.dst_frame.astype(np.int64) + self.window)  # each landing's row
        self.present = np.zeros(len(graph.clips), dtype=bool)
        self.present[lg.graph.clips_present()] = True
        self.standing = standing_clips(graph, self.traj, self.present)
        self.is_standing = np.zeros(len(graph.clips), dtype=bool)
        self.is_standing[self.standing] = True
        into = np.flatnonzero(self.is_standing[t.dst_clip])  # the transitions into a standing clip, by source
        key = t.src_clip[into].astype(np.int64) * (1 << 32) + t.src_frame[into]
        self.stop_order, self.stop_key = into[np.argsort(key, kind="stable")], np.sort(key)
        self.src_row = self.traj.row(t.src_clip, t.src_frame.astype(np.int64))
        self._stop_times: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def stop_time(self, allowed: np.ndarray) -> np.ndarray:
        """Per frame row: the fewest seconds until a stop's transition can be taken from there, playing
        on and taking transitions into ``allowed`` clips (a mask) and at last into a standing one
        (inf: none within ``STOP_HOPS``). A walk whose clip never stops may reach a stop through
        two or three others (Bandai's walk_musical takes 3-4 s): ``stops`` sees two hops, ``SEEN_SECONDS``
        ahead, so the approach begins earlier and leaves such a clip for one it can stop from.
        Made once per mask (a character's asked clips) and kept."""
        return self._stop_table(allowed)[0]

    def stop_via(self, allowed: np.ndarray) -> np.ndarray:
        """Per frame row: the transition the soonest stop (``stop_time``) takes next (-1: none)."""
        return self._stop_table(allowed)[1]

    def _stop_table(self, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = allowed.tobytes()
        if key not in self._stop_times:
            self._stop_times[key] = self._stop_time(allowed)
        return self._stop_times[key]

    def _stop_time(self, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t, traj = self.table, self.traj
        stands = self.is_standing[traj.clip_of]
        usable = allowed[t.src_clip] & (allowed[t.dst_clip] | self.is_standing[t.dst_clip])
        edges, land = np.flatnonzero(usable), self.dst_row[usable]
        # when a hop lands (the next clip plays on from there), or the stop's transition is taken
        # (as far as stops() weighs by the horizon), from the source clip's frame 0
        at = (t.src_frame[edges] + np.where(self.is_standing[t.dst_clip[edges]], 0, self.window)) / self.fps
        frame_seconds = traj.frame_of / self.fps
        return _soonest(at, self.src_row[edges], land, edges, stands, traj.clip_start, frame_seconds, STOP_HOPS)

    @classmethod
    def of(cls, graph: MultiLayerGraph) -> SteerGraph:
        """The planner's tables of ``graph``, made on first use and kept while the graph lives."""
        return cls._cache.get(graph) or cls._cache.setdefault(graph, cls(graph))

    def leaving(self, clip: int, after: float, until: float) -> np.ndarray:
        """Transitions out of ``clip`` whose source frame lies in (after, until]."""
        base = np.int64(clip) * (1 << 32)
        lo = np.searchsorted(self.key, base + int(np.floor(after)) + 1)
        hi = np.searchsorted(self.key, base + int(np.floor(until)), side="right")
        return self.order[lo:hi]


@njit(cache=True)
def _soonest(  # pragma: no cover - numba
    at: np.ndarray,
    src_row: np.ndarray,
    land: np.ndarray,
    edges: np.ndarray,
    stands: np.ndarray,
    starts: np.ndarray,
    frame_seconds: np.ndarray,
    hops: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``SteerGraph.stop_time`` and ``stop_via`` by repeated relaxation: per transition ``edges[i]``
    (from ``src_row``, landing on ``land``, ``at`` seconds from its source clip's frame 0) the
    soonest stop through it, per row the least over its clip's transitions at or after it (one
    backward pass per clip), until nothing changes or after ``hops`` rounds. One fused loop: the
    numpy version's sorts and 2,900 clips' slices took seconds on a 385k-frame graph."""
    rows = stands.size
    time = np.where(stands, 0.0, np.inf)
    via = np.full(rows, -1, dtype=np.int64)
    best, edge = np.empty(rows), np.empty(rows, dtype=np.int64)
    for _ in range(hops):
        best[:] = np.inf
        edge[:] = -1
        for i in range(at.size):  # per source row, the soonest stop through a transition there
            v = at[i] + time[land[i]]
            if v < best[src_row[i]]:
                best[src_row[i]], edge[src_row[i]] = v, edges[i]
        changed = False
        for k in range(starts.size - 1):  # then from each row on, to its clip's end
            least, take = np.inf, -1
            for r in range(starts[k + 1] - 1, starts[k] - 1, -1):
                if best[r] <= least:
                    least, take = best[r], edge[r]
                new = 0.0 if stands[r] else least - frame_seconds[r]
                if new != time[r]:
                    changed = True
                time[r] = new
                via[r] = -1 if stands[r] or not np.isfinite(new) else take
        if not changed:
            break
    return time, via


def standing_clips(graph: MultiLayerGraph, traj: RootTrajectory, present: np.ndarray) -> np.ndarray:
    """Where a stopped character goes: the Full-Body clips tagged IDLE or STAND, else those whose
    root moves on average slower than ``STANDING_SHARE`` of the pelvis' height a second (the
    gestures and bows of a library of walks, runs and gestures: on Bandai's they move 2-14 cm/s,
    the slowest walks 30 and more), else the slowest; only clips in the graph."""
    tags = graph.layers[graph.root_layer].tags
    tagged = np.array([bool({"IDLE", "STAND"} & {x.upper() for x in tags[c]}) for c in range(len(graph.clips))])
    tagged &= present
    if tagged.any():
        return np.flatnonzero(tagged)
    speed = np.where(present, traj.clip_speed, np.inf)
    slow = np.flatnonzero(speed < STANDING_SHARE * traj.pelvis_height)
    return slow if slow.size else np.array([int(np.argmin(speed))])


@dataclass(frozen=True)
class Choice:
    """The planner's pick: a transition (-1 to play on), the cost, and the predicted landing."""

    edge: int
    cost: float
    landing: tuple[float, float]
    seconds: float  # until the landing


def _landings(sg: SteerGraph, edges: np.ndarray, frame: float | np.ndarray, align: tuple) -> tuple[np.ndarray, ...]:
    """Per candidate transition: seconds to its landing from ``frame`` of its source, the
    landing's world (x, z, facing) and its row; ``frame`` and ``align`` (the track's alignment)
    may be one per transition."""
    t, traj = sg.table, sg.traj
    theta, x0, z0 = align
    seconds = (t.src_frame[edges] + sg.window - frame) / sg.fps
    row = sg.dst_row[edges]
    # the destination's clip coordinates -> its source clip's (the edge's alignment) -> the world
    lx, lz = rotate(t.theta[edges], traj.pos[row, 0], traj.pos[row, 1])
    wx, wz = rotate(theta, lx + t.x0[edges], lz + t.z0[edges])
    facing = traj.facing[row] + t.theta[edges] + theta
    return seconds, wx + x0, wz + z0, facing, row


def choose(
    sg: SteerGraph,
    clip: int,
    frame: float,
    align: Alignment,
    now: tuple[float, float, float],
    allowed: np.ndarray,
    aim: Aim,
    scale: float,
    can_stay: bool,
    stop_time: np.ndarray | None = None,
    cost_weight: float = COST_WEIGHT,
) -> Choice | None:
    """The cheapest way on from (clip, frame) among playing on (when ``can_stay``) and the
    transitions within the horizon into a clip ``allowed`` (a mask over clips); None if none.
    ``now`` is the root's world (x, z, facing), ``aim(x, z, tau)`` the desired trajectory,
    ``scale`` the distance (a second's walk) that a squared position error is measured against;
    with ``stop_time`` (a stop is near: ``SteerGraph.stop_time`` of the asked clips) a landing
    from which no stop lands soon costs more; ``cost_weight`` weighs the transitions' costs."""
    traj = sg.traj
    edges = sg.leaving(clip, frame + 1, frame + HORIZON_SECONDS * sg.fps)
    edges = edges[allowed[sg.table.dst_clip[edges]]]
    seconds, lx, lz, lf, row = _landings(sg, edges, frame, align)
    here = traj.row_at(clip, int(frame))
    if can_stay:
        seconds = np.append(seconds, 0.0)
        lx, lz, lf = np.append(lx, now[0]), np.append(lz, now[1]), np.append(lf, now[2])
        row = np.append(row, here)
    if row.size == 0:
        return None
    tau = np.asarray(FUTURE_SECONDS)
    fx, fz = rotate(lf[:, None], traj.future[row, :, 0], traj.future[row, :, 1])
    px, pz, pf = lx[:, None] + fx, lz[:, None] + fz, lf[:, None] + traj.future_facing[row]
    ax, az, af = aim(lx, lz, tau)
    cost = ((px - ax) ** 2 + (pz - az) ** 2).sum(axis=1) / scale**2
    cost += FACING_WEIGHT * (wrap(pf - af) ** 2).sum(axis=1)
    # the landing itself against where the goal wanted the root by then, from here
    bx, bz, _ = aim(np.full(1, now[0]), np.full(1, now[1]), seconds[None, :])
    cost += ((lx - bx[0]) ** 2 + (lz - bz[0]) ** 2) / scale**2
    if stop_time is not None:  # how soon a stop can be taken from the landing, through any clips asked
        cost += APPROACH_WEIGHT * np.minimum(stop_time[row], APPROACH_CAP_SECONDS) ** 2
    n_edges = edges.size
    cost[:n_edges] += cost_weight * sg.table.cost[edges]
    if can_stay:
        cost[n_edges] -= STAY_BONUS
    best = int(np.argmin(cost))
    edge = int(edges[best]) if best < n_edges else -1
    return Choice(edge, float(cost[best]), (float(lx[best]), float(lz[best])), float(seconds[best]))


def stops(
    sg: SteerGraph, clip: int, frame: float, align: Alignment, target: tuple[float, float], allowed: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The ways into a standing clip: a transition into one within the horizon, or one into an
    ``allowed`` clip within the horizon and from its landing, within ``SECOND_STOP_SECONDS``, one
    into a standing clip. (first transitions, second ones (-1: none), how far from ``target``
    each comes to rest (the root 1 s after the standing clip's landing), seconds to that landing,
    the sum of the way's transition costs.)"""
    t = sg.table
    first = sg.leaving(clip, frame + 1, frame + HORIZON_SECONDS * sg.fps)
    standing = sg.is_standing[t.dst_clip[first]]
    seconds, lx, lz, lf, row = _landings(sg, first, frame, align)
    via = allowed[t.dst_clip[first]] & ~standing
    # second hops: the stop transitions out of each landing clip soon after the landing
    e1, land = first[via], t.dst_frame[first[via]].astype(np.int64) + sg.window
    base = t.dst_clip[e1].astype(np.int64) * (1 << 32) + land
    lo = np.searchsorted(sg.stop_key, base + 1)
    hi = np.searchsorted(sg.stop_key, base + round(SECOND_STOP_SECONDS * sg.fps), side="right")
    counts = hi - lo
    pick = np.repeat(np.arange(e1.size), counts)
    e2 = sg.stop_order[np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + lo[pick]]
    th, ox, oz = _through(sg, align, e1)  # the world alignment after each first transition
    inner = (th[pick], ox[pick], oz[pick])
    s2, lx2, lz2, lf2, row2 = _landings(sg, e2, land[pick].astype(np.float64), inner)
    firsts = np.concatenate([first[standing], e1[pick]])
    seconds = np.concatenate([seconds[standing], seconds[via][pick] + s2])
    lx, lz = np.concatenate([lx[standing], lx2]), np.concatenate([lz[standing], lz2])
    lf, row = np.concatenate([lf[standing], lf2]), np.concatenate([row[standing], row2])
    at = _rest(sg, lx, lz, lf, row)
    rest = np.hypot(at[:, 0] - target[0], at[:, 1] - target[1])
    costs = t.cost[firsts] + np.concatenate([np.zeros(int(standing.sum())), t.cost[e2]])
    return firsts, np.concatenate([np.full(int(standing.sum()), -1), e2]), rest, seconds, costs


def soonest_stops(
    sg: SteerGraph, clip: int, frame: float, align: Alignment, allowed: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Ways to stand past what ``stops`` sees: playing on, or each transition into an ``allowed``
    clip within the horizon, then the soonest stop from there (``SteerGraph.stop_via``, up to
    ``STOP_HOPS`` transitions). (plans (n, ``STOP_HOPS`` + 1): each way's transitions, -1 past
    its end; rest x, rest z (the root 1 s after the standing clip's landing, as ``stops``),
    seconds to that landing, the plans' transition costs); only those that stand."""
    t, traj, via = sg.table, sg.traj, sg.stop_via(allowed)
    first = sg.leaving(clip, frame + 1, frame + HORIZON_SECONDS * sg.fps)
    first = first[allowed[t.dst_clip[first]] & ~sg.is_standing[t.dst_clip[first]]]
    seconds, _, _, _, row = _landings(sg, first, frame, align)
    th, ox, oz = _through(sg, align, first)
    row = np.append(row, traj.row_at(clip, int(frame)))  # the last: playing on
    seconds = np.append(seconds, 0.0)
    th, ox, oz = np.append(th, align[0]), np.append(ox, align[1]), np.append(oz, align[2])
    plans = np.full((row.size, STOP_HOPS + 1), -1, dtype=np.int64)  # each way's transitions, -1 past its end
    plans[:-1, 0] = first
    hop = np.append(np.ones(first.size, dtype=np.int64), 0)  # where each way's next transition goes
    cost = np.append(t.cost[first], 0.0)
    rest = np.full((row.size, 2), np.nan)
    live = np.arange(row.size)
    for _ in range(STOP_HOPS):
        e = via[row[live]]
        live, e = live[e >= 0], e[e >= 0]
        if live.size == 0:
            break
        at = traj.frame_of[row[live]].astype(np.float64)
        s, lx, lz, lf, land = _landings(sg, e, at, (th[live], ox[live], oz[live]))
        seconds[live] += s
        cost[live] += t.cost[e]
        plans[live, hop[live]] = e
        hop[live] += 1
        done = sg.is_standing[t.dst_clip[e]]
        rest[live[done]] = _rest(sg, lx[done], lz[done], lf[done], land[done])
        th[live], ox[live], oz[live] = _through(sg, (th[live], ox[live], oz[live]), e)
        row[live] = land
        live = live[~done]
    ok = np.flatnonzero(np.isfinite(rest[:, 0]))
    return plans[ok], rest[ok, 0], rest[ok, 1], seconds[ok], cost[ok]


def plan_rest(sg: SteerGraph, clip: int, frame: float, align: Alignment, plan: tuple[int, ...]) -> tuple[float, float]:
    """Where the root comes to rest (as ``stops`` measures it) along ``plan``, a way from (clip,
    frame) with ``align`` that ends in a standing clip."""
    at, th, ox, oz = float(frame), *(np.array([a], dtype=np.float64) for a in align)
    for e in plan:
        edge = np.array([e])
        _, lx, lz, lf, land = _landings(sg, edge, at, (th, ox, oz))
        th, ox, oz = _through(sg, (th, ox, oz), edge)
        at = float(sg.traj.frame_of[land[0]])
    x, z = _rest(sg, lx, lz, lf, land)[0]
    return float(x), float(z)


def _rest(sg: SteerGraph, x: np.ndarray, z: np.ndarray, facing: np.ndarray, row: np.ndarray) -> np.ndarray:
    """(n, 2): where roots landed at (x, z, facing) on ``row`` are 1 s later (the rest point)."""
    fx, fz = rotate(facing, sg.traj.future[row, -1, 0], sg.traj.future[row, -1, 1])
    return np.stack([x + fx, z + fz], axis=1)


def _through(sg: SteerGraph, align: tuple, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The alignments (theta, x0, z0) past each of ``edges`` (``root.through``, vectorized)."""
    t, (theta, x0, z0) = sg.table, align
    tx, tz = rotate(theta, t.x0[edges], t.z0[edges])
    return theta + t.theta[edges], tx + x0, tz + z0
