"""Runs Motion Script on a live controller: stages each command's layer requests parent first
(a child takes over only once its parent has arrived, rule 1), holds ``for`` durations once
every part has arrived, keeps every refusal (at once, or of a queued request later) and records
every frame that played.

A command's goal goes to the controller as the command starts (``Controller.set_goal``; a TURN
or FACE made absolute from where the root is then). A goal command without ``for`` is done once
the controller says the goal is reached; a command that asks the body for a motion without a
goal ends the goal the runner set before, one for parts alone leaves it."""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mlmg.errors import ScriptError
from mlmg.runtime.controller import Answer, Controller, RequestOutcome
from mlmg.script.ast import Command, Script
from mlmg.script.goals import goal_at_start
from mlmg.script.parser import MAX_LISTED_LINES, parse_command
from mlmg.script.resolver import Assignment, Resolution, Resolver, term_error

# Layers playing their own motion -> (the clips they may show, what chose them), None if unknown.
_Showing = dict[int, tuple[tuple[int, ...], str] | None]


@dataclass(frozen=True)
class Refusal:
    """A request of a command that the controller refused, and why."""

    command: str
    layer: str
    reason: str

    def __str__(self) -> str:
        return f"{self.command}: {self.layer}: {self.reason}"


@dataclass
class _Active:
    resolution: Resolution
    outcomes: dict[int, RequestOutcome] = field(default_factory=dict)  # by layer, once issued
    arrived_at: float | None = None


class ScriptRunner:
    """Applies commands to a controller and steps it; with ``record`` (the default),
    ``rotations``/``translations`` keep every frame that played (a live server keeps its own,
    bounded recording and passes ``record=False``). ``folder``: where a command's path files
    are read from (None: refused; a script's own are read from its folder)."""

    def __init__(self, controller: Controller, *, record: bool = True, folder: Path | None = None):
        self.controller = controller
        self.record = record
        self.graph = controller.graph
        self.resolver = Resolver(self.graph, units=controller.settings.units or None, folder=folder)
        self.current: _Active | None = None
        self.queue: deque[Resolution] = deque()
        self.rotations: list[np.ndarray] = []
        self.translations: list[np.ndarray] = []
        self.refusals: list[Refusal] = []
        self._queued: list[tuple[str, int, RequestOutcome]] = []  # issued, not yet settled
        self.cut_short: str | None = None  # what a run's time limit left unplayed
        self._steering = False  # the controller's goal is one a command of this runner gave

    @property
    def problems(self) -> list[str]:
        """Every refusal so far, and what a run's time limit left unplayed, as one line each."""
        return [str(r) for r in self.refusals] + ([self.cut_short] if self.cut_short else [])

    def resolve_script(self, script: Script) -> list[Resolution]:
        """Resolve every line first, so a script with bad lines plays nothing and lists them (the
        first ``MAX_LISTED_LINES``, then how many more); a command written again is resolved once.

        Path files are read from the script's folder (the current one for a script without a
        file). Rule 1 is checked across lines too: a line that names only a child layer takes over from
        whatever the lines before leave its parent showing, and that is known before playing.
        """
        out: list[Resolution] = []
        errors: list[str] = []
        failed = 0
        showing = self._showing_now()
        resolved: dict[tuple[str, int], Resolution | str] = {}  # a command written again means the same
        folder = Path(script.source).parent if script.source else Path(".")
        for command in script.commands:
            key = (command.source_text, command.column)
            try:
                known = resolved.get(key)
                if isinstance(known, str):
                    raise ScriptError(known)
                if known is None:
                    try:
                        known = resolved[key] = self.resolver.resolve(command, folder=folder)
                    except ScriptError as exc:
                        resolved[key] = exc.message
                        raise
                resolution = dataclasses.replace(known, command=command)
                showing = self._showing_after(resolution, showing)
                out.append(resolution)
            except ScriptError as exc:
                failed += 1
                if len(errors) < MAX_LISTED_LINES:
                    errors.append(f"line {command.line}: {exc.message}")
                showing = dict.fromkeys(range(len(self.graph.layers)))  # unknown after a bad line
        if errors:
            more = f"\nand {failed - len(errors):,} more" if failed > len(errors) else ""
            raise ScriptError(f"{failed:,} line(s) cannot be played:\n" + "\n".join(errors) + more,
                              path=script.source)  # fmt: skip
        return out

    def _showing_now(self) -> _Showing:
        """The layers playing their own motion now and the clip each shows, where settled."""
        n = len(self.graph.layers)
        if self.queue:
            return dict.fromkeys(range(n))
        return {
            li: ((self.controller.effective(li)[0],), "playing now") if self.controller.arrived(li) else None
            for li in range(n)
            if self.controller.active(li)
        }

    def _showing_after(self, resolution: Resolution, showing: _Showing) -> _Showing:
        """What each layer shows once ``resolution`` has played; a ScriptError if a child is sure
        to be refused by rule 1 (every clip its parent may show is outside the child's graph)."""
        showing = dict(showing)
        for li in resolution.releases:
            showing.pop(li, None)
        for a in resolution.assignments:  # parents first
            parent = self.graph.layers[a.layer].parent
            shown = self._shown(showing, parent) if parent >= 0 else None
            if shown is not None and not set(shown[0]) & self.resolver.present[a.layer]:
                clips, where = shown
                child, above = self.graph.layers[a.layer].name, self.graph.layers[parent].name
                listed = ", ".join(self.graph.clip_names[c] for c in clips)
                message = (
                    f"rule 1: {child} takes over from {above}, which will be showing {listed} ({where}), "
                    f"and the {child} graph does not have {'it' if len(clips) == 1 else 'any of them'}"
                )
                raise term_error(resolution.command, a.terms[0], message)
            showing[a.layer] = (a.clips, f"set by line {resolution.command.line}")
        return showing

    def _shown(self, showing: _Showing, li: int) -> tuple[tuple[int, ...], str] | None:
        """The clips layer ``li`` may show and the line that chose them; None if not known."""
        while li not in showing:
            li = int(self.graph.tree.parents[li])
        return showing[li]

    def submit(self, command: Command | str) -> Resolution:
        """Start a command now (replacing the one running); returns how it was resolved."""
        if isinstance(command, str):
            command = parse_command(command)
        resolution = self.resolver.resolve(command)
        self.queue.clear()
        self._start(resolution)
        return resolution

    def enqueue(self, resolutions: list[Resolution]) -> None:
        """Play these after the current command (and each other), in order."""
        self.queue.extend(resolutions)
        if self.current is None and self.queue:
            self._start(self.queue.popleft())

    def _start(self, resolution: Resolution) -> None:
        self.current = _Active(resolution)
        self.controller.state.log(self.graph.root_layer, "command", resolution.command.source_text)  # a timeline flag
        self._set_goal(resolution)
        for li in resolution.releases:
            if self.controller.active(li):
                self.controller.release(li)
        self._issue()
        self._note_refusals()

    def _set_goal(self, resolution: Resolution) -> None:
        """Give the controller the command's goal as it starts, before its requests (a body
        stopped by an earlier goal walks again), or end the runner's goal if the command asks the
        body for a motion without one."""
        c = self.controller
        if resolution.goal is not None:
            c.set_goal(goal_at_start(resolution.goal, c.root_position(), c.root_heading()))
            self._steering = True
        elif self._steering and any(a.layer == self.graph.root_layer for a in resolution.assignments):
            c.set_goal(None)
            self._steering = False

    def _issue(self) -> None:
        """Send each request whose nearest named ancestor has arrived (or, with the setting
        ``early_children``, has its path and shows a clip the child's graph has: rule 1 holds
        now, and the child's candidate is chosen for the clip the parent is heading for).
        Siblings go together, in the frame where every one of them may go."""
        active = self.current
        if active is None:
            return
        named = {a.layer: a for a in active.resolution.assignments}
        together = {li: group for group in active.resolution.siblings for li in group}
        text = active.resolution.command.source_text
        for a in active.resolution.assignments:
            group = together.get(a.layer, (a.layer,))
            if a.layer in active.outcomes or not all(self._may_go(named[li], named, active) for li in group):
                continue
            if len(group) == 1:
                outcomes = {a.layer: self.controller.request(a.layer, list(a.clips))}
            else:
                outcomes = self.controller.request_together({li: list(named[li].clips) for li in group})
            for li, outcome in outcomes.items():
                active.outcomes[li] = outcome
                self._queued.append((text, li, outcome))

    def _may_go(self, a: Assignment, named: dict[int, Assignment], active: _Active) -> bool:
        """Whether ``a``'s request may be sent: its nearest named ancestor is ready for it."""
        parents = self.graph.tree.parents
        p = int(parents[a.layer])
        while p >= 0 and p not in named:
            p = int(parents[p])
        return p < 0 or (p in active.outcomes and self._parent_ready(p, a, active.outcomes[p]))

    def _parent_ready(self, parent: int, child: Assignment, outcome: RequestOutcome) -> bool:
        if self.controller.arrived(parent):
            return True
        li = child.layer
        return (
            self.controller.settings.early_children
            and outcome.answer is Answer.ACCEPTED
            and self.controller.effective(int(self.graph.tree.parents[li]))[0] in self.resolver.present[li]
            and self.controller.early_fits(li, list(child.clips))
        )

    def _note_refusals(self) -> None:
        """Keep the refusals of the requests settled since the last look (a queued request may
        be refused later, e.g. when no path comes in time), and stop watching settled ones."""
        waiting = []
        for text, li, outcome in self._queued:
            if outcome.refused:
                self.refusals.append(Refusal(text, self.graph.layers[li].name, outcome.reason))
            elif not outcome.settled:
                waiting.append((text, li, outcome))
        self._queued = waiting

    def done_with_current(self) -> bool:
        """Every part of the current command arrived, every layer it hands back is back with its
        parent (a parent already playing the motion arrives at once, while a child may still be
        returning), and its ``for`` time has passed."""
        active = self.current
        if active is None:
            return True
        layers = [a.layer for a in active.resolution.assignments]
        if len(active.outcomes) < len(layers):
            return False
        root = self.graph.root_layer
        steered = self._goal_waits(active)  # the root's arrival is the goal's, not its clips'
        if not all(
            self.controller.arrived(li) or active.outcomes[li].refused for li in layers if not (steered and li == root)
        ):
            return False
        if any(self.controller.active(li) for li in active.resolution.releases):
            return False
        if steered:
            return self.controller.goal_reached() or (root in active.outcomes and active.outcomes[root].refused)
        if active.arrived_at is None:
            active.arrived_at = self.controller.time
        hold = active.resolution.command.duration_s or 0.0
        return self.controller.time - active.arrived_at >= hold

    @staticmethod
    def _goal_waits(active: _Active) -> bool:
        """A goal without ``for``: the command lasts until the goal is reached."""
        return active.resolution.goal is not None and active.resolution.command.duration_s is None

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        """Advance one frame, starting the next queued command when this one is done."""
        rot, trans = self.controller.step()
        self.played(rot, trans)
        return rot, trans

    def played(self, rot: np.ndarray, trans: np.ndarray) -> None:
        """Follow up a frame the controller has played, here or in its crowd's batched step
        (recorded as given: pass copies of a crowd's buffers)."""
        if self.record:
            self.rotations.append(rot)
            self.translations.append(trans)
        self._issue()
        self._note_refusals()
        if self.current is not None and self.queue and self.done_with_current():
            self._start(self.queue.popleft())

    def run(self, resolutions: list[Resolution], tail_seconds: float = 2.0, limit_seconds: float = 600.0) -> None:
        """Play a whole script: each line in turn, then ``tail_seconds`` more."""
        self.enqueue(resolutions)
        fps = self.controller.fps
        start = self.controller.time
        while (self.queue or not self.done_with_current()) and self.controller.time - start < limit_seconds:
            self.step()
        if self.queue or not self.done_with_current():
            self.cut_short = self._unplayed(limit_seconds)
        for _ in range(int(round(tail_seconds * fps))):
            self.step()

    def _unplayed(self, limit_seconds: float) -> str:
        """What a run stopped at its time limit did not play: the command it was in, and how many after it."""
        n = len(self.queue)
        rest = f"; the {n:,} command{'s' * (n != 1)} after it did not play" if n else ""
        active = self.current
        how = "did not reach its goal" if active is not None and self._goal_waits(active) else "did not finish"
        where = "" if active is None else (
            f": line {active.resolution.command.line} ({active.resolution.command.source_text}) {how}")  # fmt: skip
        return f"stopped at the run's {limit_seconds:g} s limit{where}{rest}"
