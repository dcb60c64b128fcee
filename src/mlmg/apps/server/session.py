"""One viewer connection: its own pose source, playback state, recording, and message handling.

Everything here is synchronous and free of I/O, so it can be tested without a server; the
websocket loop in ``app.py`` only moves bytes. A source is either a ``GraphPlayer`` (the run-time
controller on a graph, driven through the Motion Script runner: ``mlmg serve``) or a
``ClipPlayer`` looping one BVH file (``mlmg view``): the page treats both alike, a BVH file
being a one-layer source with one clip.
"""

from __future__ import annotations

import json
import math
import secrets
from collections import deque
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from mlmg.apps.recording import Recorder
from mlmg.apps.server import steer
from mlmg.errors import MlmgError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.motion.clip import Clip
from mlmg.motion.skeleton import Skeleton
from mlmg.runtime.controller import Answer, Controller, Event, EventLog, LayerStatus, Mode, RequestOutcome
from mlmg.runtime.steering.goal import PathGoal, PointGoal
from mlmg.script.ast import Command
from mlmg.script.parser import parse_command
from mlmg.script.resolver import Resolution, Resolver
from mlmg.script.runner import ScriptRunner

MAX_MESSAGE_BYTES = 16_384  # a Motion Script line is at most 10,000 characters
MAX_JSON_DEPTH = 8  # the protocol's messages nest 2 deep; deeper JSON is refused before it is parsed
RECORD_SECONDS = 300.0  # "download what played" keeps the last five minutes
EVENT_LIMIT = 2_000  # a session's event log keeps about this many of its newest events
STATUS_EVERY = 3  # status lines go out every few frames (10 Hz at 30 fps), and after commands
MIN_SPEED, MAX_SPEED = 0.1, 4.0
MAX_STEP_FRAMES = 300  # frames one step message may ask for, and frames a session may have waiting to step
HEADER_FLOATS = 4  # frame count, motion time, paused flag, when the play loop made the frame (STAMP_WRAP)
STAMP_WRAP = 1024.0  # the loop time (s) in the header is modulo this, so float32 keeps it to ~0.1 ms
MAX_NAME_CHARS = 200
MAX_CLIPS_PER_REQUEST = 1000
MAX_COORDINATE = 1e7  # a goal's ground coordinates, in the graph's units, are at most this in size
MAX_PATH_POINTS = 256  # points a path goal may have
CLIP_LAYER = "Clip"  # the one layer of a BVH file shown on its own


class PoseSource(Protocol):
    """What a session plays: the Controller's interface, as far as the viewer uses it."""

    events: EventLog

    @property
    def time(self) -> float: ...

    def step(self) -> tuple[np.ndarray, np.ndarray]: ...

    def status(self) -> dict[str, LayerStatus]: ...

    def request(self, layer: str, clips: str | Sequence[str]) -> RequestOutcome: ...

    def release(self, layer: str) -> RequestOutcome: ...


ScriptHandler = Callable[["str | Command"], str]  # a command (text, or as checked) in, what it asked of whom out
ScriptCheck = Callable[[str], "Command"]  # a command's text in, parsed and resolved; raises MlmgError
_QUOTE, _BACKSLASH = ord('"'), ord("\\")
_OPEN, _CLOSE = (ord("["), ord("{")), (ord("]"), ord("}"))


class ClipPlayer:
    """A single BVH clip as a one-layer pose source that loops: ``mlmg view`` plays through it."""

    def __init__(self, clip: Clip, layer: str = CLIP_LAYER):
        self.clip = clip
        self.layer = layer
        self.frame = -1  # the frame last shown; the first step shows frame 0
        self.n_steps = 0
        self.events = EventLog(EVENT_LIMIT)
        self._log("start")

    @property
    def time(self) -> float:
        return self.n_steps / self.clip.fps

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        self.frame = (self.frame + 1) % self.clip.n_frames
        if self.frame == 0 and self.n_steps:
            self._log("loop")
        self.n_steps += 1
        return self.clip.rotations[self.frame], self.clip.translations[self.frame]

    def status(self) -> dict[str, LayerStatus]:
        return {self.layer: LayerStatus(Mode.PLAY, self.clip.name, max(self.frame, 0))}

    def request(self, layer: str, clips: str | Sequence[str]) -> RequestOutcome:
        """Picking the one clip again restarts it; anything else is refused with the reason."""
        names = [clips] if isinstance(clips, str) else list(clips)
        if layer.lower() != self.layer.lower():
            return RequestOutcome.refuse(f"no layer {layer!r}: a BVH file has one layer, {self.layer!r}")
        if not any(n.lower() == self.clip.name.lower() for n in names):
            return RequestOutcome.refuse(f"this file has one clip, {self.clip.name!r}")
        self.frame = -1
        self._log("restart")
        return RequestOutcome(Answer.ACCEPTED)

    def release(self, layer: str) -> RequestOutcome:
        return RequestOutcome.refuse("a BVH file has only the root layer, which cannot be released")

    def _log(self, event: str) -> None:
        self.events.append(Event(round(self.time, 4), self.layer, self.clip.name, max(self.frame, 0), event))


class Session:
    """A browser connection's state; ``handle`` turns one client message into replies."""

    def __init__(
        self,
        source: PoseSource,
        skeleton: Skeleton,
        fps: float,
        *,
        run_script: ScriptHandler | None = None,
        check_script: ScriptCheck | None = None,
        name: str = "played",
    ):
        self.id = secrets.token_urlsafe(16)
        self.source = source
        self.skeleton = skeleton
        self.fps = fps
        self.run_script = run_script
        self.check_script = check_script
        self._checked: tuple[str, Command | MlmgError] | None = None  # (text, its command or the error) from check()
        self._steps: deque[list] = deque()  # [frames left, frames asked, message id] per step message
        self.name = name
        self.paused = False
        self.speed = 1.0
        self.frames_sent = 0
        self.events_sent = 0
        self.recorder = Recorder(skeleton.n_joints, max(1, int(round(RECORD_SECONDS * fps))))

    # --- playback --------------------------------------------------------------------------

    def show(self, rotations: np.ndarray, translations: np.ndarray, made: float = 0.0) -> list[bytes | dict]:
        """What to send for a frame the source has just played (at loop time ``made``): the
        binary pose, and the status and new events when they are due."""
        out = self._frame(rotations, translations, made)
        if self.frames_sent % STATUS_EVERY == 0:
            out.insert(1, self.status_message())
        return out

    @property
    def steps_queued(self) -> int:
        """Frames asked for by step messages and not yet played."""
        return sum(job[0] for job in self._steps)

    def stepped(self, rotations: np.ndarray, translations: np.ndarray, made: float = 0.0) -> list[bytes | dict]:
        """What to send for a frame played for a step message; the reply goes with its last frame."""
        out = self._frame(rotations, translations, made)
        job = self._steps[0]
        job[0] -= 1
        if job[0] == 0:
            self._steps.popleft()
            _, frames, msg_id = job
            out += self._answer("step", msg_id, True, f"stepped {frames} frame{'s' * (frames > 1)}")
        return out

    def _frame(self, rotations: np.ndarray, translations: np.ndarray, made: float) -> list[bytes | dict]:
        self.recorder.add(rotations, translations)
        self.frames_sent += 1
        out: list[bytes | dict] = [self.pose_bytes(rotations, translations, made)]
        events = self.new_events()
        return out + ([events] if events is not None else [])

    def pose_bytes(self, rotations: np.ndarray, translations: np.ndarray, made: float = 0.0) -> bytes:
        """Little-endian float32: header, then J x 4 quaternions (x, y, z, w), then J x 3 translations."""
        header = np.array([self.frames_sent, self.source.time, float(self.paused), made % STAMP_WRAP])
        parts = (header, np.ravel(rotations), np.ravel(translations))
        return np.concatenate(parts).astype("<f4").tobytes()

    def status_message(self) -> dict:
        """Each layer's status; the root layer's says how it is steered, when it is."""
        layers = {name: status.as_dict() for name, status in self.source.status().items()}
        if isinstance(self.source, GraphPlayer):
            layers[self.source.root_layer]["steering"] = steer.status(self.source.controller)
        return {
            "type": "status",
            "time": round(self.source.time, 4),
            "paused": self.paused,
            "speed": self.speed,
            "layers": layers,
        }

    def new_events(self) -> dict | None:
        events = self.source.events
        if events.end == self.events_sent:
            return None
        fresh = events.since(self.events_sent)
        self.events_sent = events.end
        return {"type": "events", "events": [e.as_dict() for e in fresh]}

    # --- messages --------------------------------------------------------------------------

    def check(self, message: dict) -> None:
        """The part of answering ``message`` that reads only the graph, which never changes, so it
        may run on a worker thread before :meth:`handle` (which must not): parsing and resolving a
        script, which takes ~0.1 s for the longest. Its outcome, command or error, is kept for
        :meth:`handle` to use."""
        if not self.checks(message):
            return
        assert self.check_script is not None
        text = message["text"]
        try:
            self._checked = (text, self.check_script(text))
        except MlmgError as exc:
            self._checked = (text, exc)

    def checks(self, message: dict) -> bool:
        """Whether :meth:`check` has work to do for ``message`` (a script, on a graph)."""
        script = message.get("type") == "script" and isinstance(message.get("text"), str)
        return script and self.check_script is not None

    def handle(self, message: dict) -> list[bytes | dict]:
        kind = message.get("type")
        msg_id = message.get("id")
        if not isinstance(msg_id, int | str | None) or isinstance(msg_id, bool):
            msg_id = None
        handler = _HANDLERS.get(kind) if isinstance(kind, str) else None
        if handler is None:
            known = ", ".join(sorted(_HANDLERS))
            return [
                _error(
                    kind if isinstance(kind, str) else None,
                    msg_id,
                    f"unknown message type {str(kind)[:40]!r}; expected one of: {known}",
                )
            ]
        try:
            return handler(self, message, msg_id)
        except _BadMessage as exc:
            return [_error(kind, msg_id, str(exc))]
        except MlmgError as exc:
            layer = message.get("layer")
            extra = {"layer": layer} if isinstance(layer, str) else {}
            return [_reply(kind, msg_id, False, str(exc), **extra), self.status_message()]

    def _on_request(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        layer = _name(message, "layer")
        clips = message.get("clips")
        if isinstance(clips, str):
            clips = [clips]
        if (
            not isinstance(clips, list)
            or not 1 <= len(clips) <= MAX_CLIPS_PER_REQUEST
            or not all(isinstance(c, str) and 0 < len(c) <= MAX_NAME_CHARS for c in clips)
        ):
            raise _BadMessage("'clips' must be a clip name or a non-empty list of clip names")
        result = self.source.request(layer, clips)
        text = f"{layer}: {', '.join(clips)} requested" if result.accepted else f"{layer}: {result.reason}"
        return self._answer("request", msg_id, result.accepted, text, layer=layer)

    def _on_release(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        layer = _name(message, "layer")
        result = self.source.release(layer)
        text = f"{layer}: returning to its parent" if result.accepted else f"{layer}: {result.reason}"
        return self._answer("release", msg_id, result.accepted, text, layer=layer)

    def _on_script(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        text = message.get("text")
        if not isinstance(text, str):
            raise _BadMessage("'text' must be the Motion Script command as a string")
        if self.run_script is None:
            raise MlmgError("Motion Script needs a motion graph: this viewer plays one BVH file (mlmg view)")
        checked, self._checked = self._checked, None
        command = checked[1] if checked is not None and checked[0] == text else text
        if isinstance(command, MlmgError):
            raise command
        return self._answer("script", msg_id, True, self.run_script(command))

    def _on_pause(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        paused = message.get("paused")
        if not isinstance(paused, bool):
            raise _BadMessage("'paused' must be true or false")
        self.paused = paused
        return self._answer("pause", msg_id, True, "paused" if paused else "playing")

    def _on_step(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        """Pause, and have the play loop play ``frames`` frames (default 1) at its step rate (see
        ``stepper``); the reply follows the last. At most MAX_STEP_FRAMES wait at a time."""
        frames = message.get("frames", 1)
        if not isinstance(frames, int) or isinstance(frames, bool) or not 1 <= frames <= MAX_STEP_FRAMES:
            raise _BadMessage(f"'frames' must be a whole number from 1 to {MAX_STEP_FRAMES}")
        waiting = self.steps_queued
        if waiting + frames > MAX_STEP_FRAMES:
            raise _BadMessage(
                f"busy: {waiting} frames of earlier steps are still to play (at most {MAX_STEP_FRAMES} wait); "
                "step again after their reply"
            )
        self.paused = True
        self._steps.append([frames, frames, msg_id])
        return []

    def _on_speed(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        value = message.get("value")
        if not _is_number(value) or not MIN_SPEED <= value <= MAX_SPEED:
            raise _BadMessage(f"'value' must be a number from {MIN_SPEED} to {MAX_SPEED}")
        self.speed = float(value)
        return self._answer("speed", msg_id, True, f"speed x{self.speed:g}")

    def _on_goal(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        """Send the root to a ground point (``x``, ``z``) or along ``points`` ([[x, z], ...])."""
        player = self._steered()
        points = message.get("points")
        if points is None:
            target = (_coordinate(message, "x"), _coordinate(message, "z"))
            text = player.go_to(target)
        else:
            if not isinstance(points, list) or not 1 <= len(points) <= MAX_PATH_POINTS:
                raise _BadMessage(f"'points' must be a list of 1 to {MAX_PATH_POINTS} ground points [x, z]")
            path = [_point(p) for p in points]
            text = player.go_along(path)
        return self._answer("goal", msg_id, True, text)

    def _on_stick(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        """A live stick: a ground direction (``x``, ``z``, any length) and ``speed``, the share of
        a walk from 0 (stand) to 1."""
        player = self._steered()
        direction = (_coordinate(message, "x"), _coordinate(message, "z"))
        speed = message.get("speed")
        if not _is_number(speed) or not 0.0 <= speed <= 1.0:
            raise _BadMessage("'speed' must be a number from 0 (stand) to 1 (walk)")
        if speed > 0 and math.hypot(*direction) == 0.0:
            raise _BadMessage("'x' and 'z' must give a direction (not both 0) when 'speed' is above 0")
        return self._answer("stick", msg_id, True, player.stick(direction, float(speed)))

    def _on_stop(self, message: dict, msg_id: int | str | None) -> list[bytes | dict]:
        """Stop steering: what plays plays on."""
        return self._answer("stop", msg_id, True, self._steered().stop())

    def _steered(self) -> GraphPlayer:
        if not isinstance(self.source, GraphPlayer):
            raise MlmgError("steering needs a motion graph: this viewer plays one BVH file (mlmg view)")
        return self.source

    def _answer(self, kind: str, msg_id: int | str | None, ok: bool, text: str, **extra: str) -> list:
        out: list[bytes | dict] = [_reply(kind, msg_id, ok, text, **extra), self.status_message()]
        events = self.new_events()
        return out + ([events] if events is not None else [])


class _BadMessage(Exception):
    """A message that is not what the protocol says (as opposed to a request that is refused)."""


_HANDLERS: dict[str, Callable[[Session, dict, int | str | None], list]] = {
    "request": Session._on_request,
    "release": Session._on_release,
    "script": Session._on_script,
    "pause": Session._on_pause,
    "step": Session._on_step,
    "speed": Session._on_speed,
    "goal": Session._on_goal,
    "stick": Session._on_stick,
    "stop": Session._on_stop,
}


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _coordinate(message: dict, key: str) -> float:
    value = message.get(key)
    if not _is_number(value) or abs(value) > MAX_COORDINATE:
        raise _BadMessage(f"'{key}' must be a finite number of at most {MAX_COORDINATE:g} in size")
    return float(value)


def _point(value: object) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2 or not all(_is_number(v) and abs(v) <= MAX_COORDINATE
                                                                   for v in value):  # fmt: skip
        raise _BadMessage(f"a point of 'points' must be [x, z]: two finite numbers of at most {MAX_COORDINATE:g}")
    return float(value[0]), float(value[1])


def _name(message: dict, key: str) -> str:
    value = message.get(key)
    if not isinstance(value, str) or not 0 < len(value) <= MAX_NAME_CHARS:
        raise _BadMessage(f"'{key}' must be a name (a string of 1 to {MAX_NAME_CHARS} characters)")
    return value


def decode(text: str) -> dict | list[dict]:
    """A text message as its JSON object, or the error reply saying why it is not one; too large
    or too deeply nested input is refused before the parser sees it."""
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_MESSAGE_BYTES:
        return [_error(None, None, f"message too large: {size:,} bytes (at most {MAX_MESSAGE_BYTES:,})")]
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        return [_error(None, None, f"JSON nested too deeply: {depth:,} levels (at most {MAX_JSON_DEPTH})")]
    try:
        message = json.loads(text)
    except ValueError as exc:
        return [_error(None, None, f"not JSON: {exc}")]
    if not isinstance(message, dict):
        return [_error(None, None, "a message is a JSON object with a 'type'")]
    return message


def json_depth(text: str) -> int:
    """How deeply the arrays and objects of JSON ``text`` nest, brackets inside strings not
    counted, in time linear in its length (vectorized: a regex for the strings took 2 s on a
    16 KB frame of escaped quotes). A backslash escapes the character after it wherever it is:
    outside a string that is invalid JSON, where the parser stops, so the depth it could reach
    is never understated; an unterminated string's brackets are not counted, nor parsed."""
    codes = np.frombuffer(text.encode("utf-8", "surrogatepass"), dtype=np.uint8)
    if codes.size == 0:
        return 0
    index = np.arange(codes.size)
    other = np.maximum.accumulate(np.where(codes == _BACKSLASH, -1, index))  # the last non-backslash up to i
    escaped = np.zeros(codes.size, dtype=bool)
    escaped[1:] = (index[:-1] - other[:-1]) % 2 == 1  # an odd run of backslashes just before it
    quotes = (codes == _QUOTE) & ~escaped
    counted = ~escaped & (np.cumsum(quotes) % 2 == 0)  # outside every string
    steps = np.isin(codes, _OPEN).astype(np.int64) - np.isin(codes, _CLOSE)
    return int(np.cumsum(steps * counted).max(initial=0))


def _reply(kind: str | None, msg_id: int | str | None, ok: bool, text: str, **extra: str) -> dict:
    return {"type": "reply", "re": kind, "id": msg_id, "ok": ok, "message": text, **extra}


def _error(kind: str | None, msg_id: int | str | None, text: str) -> dict:
    return {"type": "error", "re": kind, "id": msg_id, "message": text}


# --- Motion Script -----------------------------------------------------------------------------


class GraphPlayer:
    """A graph's controller played through the Motion Script runner, so that a command's layer
    requests are staged as the runner stages them (a child's once its parent has arrived)."""

    def __init__(self, controller: Controller):
        self.controller = controller
        self.runner = ScriptRunner(controller, record=False)  # the session keeps its own, bounded recording
        self.runner.resolver = self.resolver = CheckedResolver(controller.graph, controller.settings.units or None)
        self.root_layer = controller.graph.layers[controller.root].name
        self._walk: tuple[list[str], float] | None = None  # the clips a click or a key walks, their speed

    # --- steering (a click on the ground, the keys and a gamepad) ---------------------------

    def go_to(self, target: tuple[float, float]) -> str:
        walk_speed = self._walk_first()
        self.controller.set_goal(PointGoal(target, radius=steer.goal_radius(walk_speed)))
        return f"{self.root_layer}: to ({target[0]:.1f}, {target[1]:.1f})"

    def go_along(self, points: list[tuple[float, float]]) -> str:
        """Along a path from where the root is now through ``points``."""
        walk_speed = self._walk_first()
        path = np.array([self.controller.root_position(), *points], dtype=np.float64)
        if not np.any(np.hypot(*np.diff(path, axis=0).T) > 0):
            raise MlmgError(f"{self.root_layer}: a path needs a point away from where the root is")
        self.controller.set_goal(PathGoal(path, radius=steer.goal_radius(walk_speed)))
        return f"{self.root_layer}: along {len(points)} point{'s' * (len(points) > 1)}"

    def stick(self, direction: tuple[float, float], share: float) -> str:
        """Along ``direction`` at ``share`` of the walk's speed; 0 stands (stops in a standing clip)."""
        walk_speed = self._walk_first() if share > 0 else self._locomotion()[1]
        self.controller.steer(direction, share * walk_speed)
        return f"{self.root_layer}: stick" if share > 0 else f"{self.root_layer}: stand"

    def stop(self) -> str:
        self.controller.set_goal(None)
        return f"{self.root_layer}: not steered"

    def _locomotion(self) -> tuple[list[str], float]:
        if self._walk is None:
            self._walk = steer.locomotion(self.controller)
        return self._walk

    def _walk_first(self) -> float:
        """The walk's speed; a root asked to play a clip that stands is asked to walk first
        (steering chooses among the clips asked)."""
        clips, speed = self._locomotion()
        if steer.stands(self.controller, speed) and not self.controller.goal_reached():
            self.controller.request(self.root_layer, clips)
        return speed

    @property
    def events(self) -> EventLog:
        return self.controller.events

    @property
    def time(self) -> float:
        return self.controller.time

    def step(self) -> tuple[np.ndarray, np.ndarray]:
        return self.runner.step()

    def played(self, rotations: np.ndarray, translations: np.ndarray) -> None:
        """Follow up a frame the controller played in its crowd's batched step."""
        self.runner.played(rotations, translations)

    def status(self) -> dict[str, LayerStatus]:
        return self.controller.status()

    def request(self, layer: str, clips: str | Sequence[str]) -> RequestOutcome:
        return self.controller.request(layer, clips)

    def release(self, layer: str) -> RequestOutcome:
        return self.controller.release(layer)

    def check_script(self, text: str) -> Command:
        """Parse and resolve a command (raising ScriptError as :meth:`run_script` would) without
        touching the controller: safe on a worker thread while the play loop steps it."""
        command = parse_command(text)
        self.resolver.check(command)
        return command

    def run_script(self, command: str | Command) -> str:
        return run_script_command(self.runner, command)


def run_script_command(runner: ScriptRunner, command: str | Command) -> str:
    """Start one Motion Script command now; the planner's account of what goes to which layer.

    Syntax and name errors raise ScriptError (with the caret); requests the controller refuses
    later show up as "refused" events.
    """
    return runner.submit(command).explain(runner.graph)


class CheckedResolver(Resolver):
    """A session's resolver, which keeps the resolution of the command last checked on the
    worker thread (:meth:`check`), so that the runner, given that command on the play loop's
    thread, does not resolve it again: ~13 ms of the loop for a 7 KB command, and a client
    sending such commands made other tabs' frames 100 ms late (p99). A resolution depends
    only on the graph and the command, never on the controller's state."""

    def __init__(self, graph: MultiLayerGraph, units: str | None = None):
        super().__init__(graph, units=units)  # no folder: a browser's `along FILE` is refused
        self._checked: tuple[Command, Resolution] | None = None

    def check(self, command: Command) -> None:
        """Resolve ``command`` (raising ScriptError) and keep its resolution for :meth:`resolve`."""
        self._checked = (command, super().resolve(command))

    def resolve(self, command: Command, *, folder: None = None) -> Resolution:
        checked = self._checked
        if checked is not None and checked[0] is command:
            return checked[1]
        return super().resolve(command)
