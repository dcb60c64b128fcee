"""The interactive Motion Script prompt (``mlmg repl GRAPH``): type a command, watch it resolve.

A live controller plays on between commands: before each input is handled it is advanced by the
wall-clock time spent at the prompt (capped, so a long pause does not record minutes of motion),
or explicitly with ``:play SECONDS``. Everything the user can get wrong prints one message and
the prompt comes back; what has played (its last ``RECORD_SECONDS``, 10 minutes) can be written
out with ``:save out.bvh``, with ``out.events.json`` beside it as ``mlmg run`` writes. The
recording and the event log are bounded, so a session left open for a day uses no more memory
than one left open for ten minutes.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

import numpy as np

from mlmg.apps.recording import Recorder
from mlmg.apps.synthesis import events_path_of, played, write_run
from mlmg.errors import MlmgError, ScriptError
from mlmg.fileio import check_writable
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.names import did_you_mean
from mlmg.runtime.controller import Controller, Settings
from mlmg.script.parser import LENGTH_UNITS, completion_context, parse_command
from mlmg.script.resolver import Resolution, Resolver
from mlmg.script.runner import ScriptRunner

PROMPT = "Motion Script>>> "
DEFAULT_HISTORY = "~/.mlmg_history"
HISTORY_LENGTH = 1000
MAX_CATCH_UP_S = 10.0  # motion played for time spent at the prompt, at most
MAX_PLAY_S = 600.0  # one :play, at most (about 18,000 frames: a few seconds of work)
SHOWN_CLIPS = 4  # a resolved term lists this many candidate clips, then "+N more"
RECORD_SECONDS = 600.0  # :save writes at most the last ten minutes (about 22 MB of poses at 30 fps)
EVENT_LIMIT = 2_000  # the controller's run log keeps its newest events only

META = {
    ":help": "this text",
    ":status": "each layer's mode, clip and frame, and the command playing",
    ":explain CMD": "which graph and clips each term of CMD would go to, and why (plays nothing)",
    ":play SECONDS": "play on for that long",
    ":save FILE.bvh": f"write what has played (at most its last {RECORD_SECONDS / 60:g} minutes) as BVH (or .glb), "
    "and FILE.events.json",
    ":quit": "leave (so does Ctrl-D)",
}
_META_NAMES = tuple(key.split()[0] for key in META) + (":exit",)
_KEYWORDS = {
    "and": ("and",),
    "with": ("with",),
    "for": ("for",),
    "unit": ("sec", "min"),
    "to": ("to",),
    "along": ("along",),
    "turn": ("TURN",),
    "face": ("FACE",),
    "direction": ("left", "right"),
    "length": LENGTH_UNITS,
}


class Completer:
    """Tab completion from the graph's vocabulary, offering only what the grammar takes there."""

    def __init__(self, graph: MultiLayerGraph):
        self.graph = graph
        self.resolver = Resolver(graph)  # where a sibling after ',' may go
        self.graphs = [lg.name for lg in graph.layers] + ["Sub"]
        self.by_graph: dict[str, list[str]] = {}
        for lg in graph.layers:
            words = {graph.clip_names[c] for c in lg.graph.clips_present()}
            for c in lg.graph.clips_present():
                words.update(lg.tags[c])
            self.by_graph[lg.name.casefold()] = sorted(words)
        self.motions = sorted({w for words in self.by_graph.values() for w in words})
        self._matches: list[str] = []

    def candidates(self, before: str) -> tuple[str, list[str]]:
        """For the input before the cursor: the partial word and the words that may replace it."""
        stripped = before.lstrip()
        if stripped.startswith(":"):
            head, sep, rest = stripped.partition(" ")
            if not sep:
                return head, self._starting(head, list(_META_NAMES))
            if head.casefold() != ":explain":
                return "", []
            before = rest
        partial, kinds = completion_context(before)
        words: list[str] = []
        head = before[: len(before) - len(partial)].rstrip()
        if "graph" in kinds and head.endswith(","):  # a sibling: the parts still free beside the others
            return partial, self._starting(partial, self._siblings(head[:-1]))
        if "graph" in kinds:
            words += self.graphs + self.motions
        elif "motion" in kinds:
            # Right after a word: a motion if that word is a graph name (then nothing else makes
            # sense), otherwise the word was a motion and only keywords can follow.
            previous = before[: len(before) - len(partial)].split()[-1].casefold()
            if previous == "sub":
                return partial, self._starting(partial, self.motions)
            if previous in self.by_graph:
                return partial, self._starting(partial, self.by_graph[previous])
        for kind, keywords in _KEYWORDS.items():
            if kind in kinds:
                words += keywords
        return partial, self._starting(partial, words)

    def _siblings(self, command: str) -> list[str]:
        """The graphs a sibling after ``command`` may name (a bare motion there is searched from
        the top of the level, where it would land on a layer holding the others: not offered)."""
        try:
            layers = self.resolver.sibling_layers(parse_command(command))
        except ScriptError:
            return []
        return [self.graph.layers[li].name for li in layers]

    @staticmethod
    def _starting(partial: str, words: list[str]) -> list[str]:
        """The words that start with ``partial``, any case, sorted and once each."""
        folded = partial.casefold()
        return sorted({w for w in words if w.casefold().startswith(folded)}, key=str.casefold)

    def complete(self, text: str, state: int) -> str | None:
        """The readline hook: the ``state``-th match for the word ``text`` under the cursor."""
        import readline

        if state == 0:
            before = readline.get_line_buffer()[: readline.get_endidx()]
            partial, words = self.candidates(before)
            keep = text[: len(text) - len(partial)] if text.endswith(partial) else text
            # Python's readline appends nothing to a completed word: add the blank that ends it.
            self._matches = [keep + w + " " for w in words]
        return self._matches[state] if state < len(self._matches) else None


class Session:
    """One REPL session: a controller, its script runner and the clock that drives them."""

    def __init__(
        self,
        graph: MultiLayerGraph,
        *,
        seed: int = 0,
        start: str | None = None,
        out: TextIO = sys.stdout,
        clock: Callable[[], float] = time.monotonic,
        record_seconds: float = RECORD_SECONDS,
        event_limit: int = EVENT_LIMIT,
        settings: Settings | None = None,
        inputs: tuple[Path, ...] = (),
    ):
        self.graph = graph
        self.inputs = inputs  # files :save may not write over (the graph file)
        self.controller = Controller(graph, start=start, seed=seed, event_limit=event_limit, settings=settings)
        # the session keeps a bounded recording; path files (WALK along p.json) are the current folder's
        self.runner = ScriptRunner(self.controller, record=False, folder=Path("."))
        capacity = max(1, int(round(record_seconds * graph.fps)))
        self.recorder = Recorder(graph.skeleton.n_joints, capacity, dtype=np.float64)
        self.out = out
        self.clock = clock
        self.last = clock()
        self.owed = 0.0  # frames owed to the wall clock, below one
        self.seen_refusals = 0
        self.order = self._tree_order(graph.root_layer)
        self.width = max(len(lg.name) for lg in graph.layers)

    def _tree_order(self, li: int) -> list[int]:
        """Layers parent first, each followed by its subtree: the order :status shows them in."""
        return [li] + [c for child in self.graph.tree.children[li] for c in self._tree_order(child)]

    def say(self, text: str = "") -> None:
        """Print one reply, flushed: the prompt must never overtake it."""
        print(text, file=self.out, flush=True)

    def banner(self, source: str) -> None:
        names = ", ".join(self.graph.layers[li].name for li in self.order)
        start = self.controller.status()[self.graph.layers[self.graph.root_layer].name].clip
        self.say(f"mlmg Motion Script on {source}: graphs {names}; {len(self.graph.clips)} clips; starting in {start}.")
        self.say("Type a command (e.g. WALK with Upper-Body TALK), :help, or :quit (Ctrl-D) to leave.")

    # --- one input line ------------------------------------------------------------------------

    def handle(self, line: str) -> bool:
        """Play on for the time since the last input, then act on ``line``; False means leave."""
        try:
            self.catch_up()
            text = line.strip()
            if text.startswith(":"):
                return self._meta(text)
            if text.split("#", 1)[0].strip():
                self._command(text)
        except ScriptError as exc:
            self.say(f"error: {exc.message}{_meta_hint(line)}")
        except MlmgError as exc:
            self.say(f"error: {exc}")
        finally:
            self._report()
            self.last = self.clock()
        return True

    def catch_up(self) -> None:
        """Advance the controller by the wall-clock time since the last input, capped."""
        elapsed = min(max(self.clock() - self.last, 0.0), MAX_CATCH_UP_S)
        self.owed += elapsed * self.controller.fps
        frames = int(self.owed)
        self.owed -= frames
        self.play(frames)

    def play(self, frames: int) -> None:
        """Step the runner (which stages pending requests) and record each frame for :save."""
        for _ in range(frames):
            self.recorder.add(*self.runner.step())

    def _report(self) -> None:
        """Refusals since the last report: immediate ones and those met while playing."""
        refusals = self.runner.refusals
        for refusal in refusals[self.seen_refusals :]:
            self.say(f"refused: {refusal.layer}: {refusal.reason}")
        self.seen_refusals = len(refusals)

    def _command(self, text: str) -> None:
        was_active = [self.controller.active(li) for li in range(len(self.graph.layers))]
        resolution = self.runner.submit(parse_command(text))
        for row in self.describe(resolution, was_active):
            self.say(row)

    def describe(self, resolution: Resolution, was_active: list[bool]) -> list[str]:
        """One short line per layer the command asks something of or hands back, then notes."""
        layers, names = self.graph.layers, self.graph.clip_names
        rows = [f"  goal: {resolution.goal_said[0]}"] if resolution.goal_said else []
        for a in resolution.assignments:
            clips = [names[c] for c in a.clips]
            shown = ", ".join(clips[:SHOWN_CLIPS])
            if len(clips) > SHOWN_CLIPS:
                shown += f" +{len(clips) - SHOWN_CLIPS} more"
            words = " and ".join(t.word for t in a.terms)
            rows.append(f"  {layers[a.layer].name:<{self.width}}  {words}: {shown}")
        for group in resolution.siblings:
            together = " and ".join(layers[li].name for li in group)
            rows.append(f"  siblings {together}: asked in one frame, their clips chosen together")
        for li in resolution.releases:
            if was_active[li]:
                rows.append(f"  {layers[li].name:<{self.width}}  handed back to {layers[layers[li].parent].name}")
        rows += [f"  note: {n}" for n in resolution.notes]
        return rows

    # --- meta-commands -------------------------------------------------------------------------

    def _meta(self, text: str) -> bool:
        head, _, rest = text.partition(" ")
        name, rest = head.casefold(), rest.strip()
        if name in (":quit", ":exit", ":q"):
            return False
        if name == ":help":
            self.help()
        elif name == ":status":
            self.status()
        elif name == ":explain":
            if not rest:
                raise MlmgError("usage: :explain CMD, e.g. :explain WALK and HAPPY")
            self.say(self.runner.resolver.resolve(parse_command(rest)).explain(self.graph))
        elif name == ":play":
            self._play_seconds(rest)
        elif name == ":save":
            self.save(rest)
        else:
            hint = did_you_mean(name, _META_NAMES, cutoff=0.5) or "; type :help for the list"
            raise MlmgError(f"unknown meta-command {head!r}{hint}")
        return True

    def help(self) -> None:
        self.say("Motion Script, one command per line (keywords, names and tags in any case):")
        self.say("  MOTION                  a clip name or tag; the root graph first, else sent down")
        self.say("  GRAPH MOTION            only that graph, e.g. Upper-Body TALK")
        self.say("  A with B                B on a graph below A's ('Sub MOTION': the next layer down)")
        self.say("  A and B                 one motion with both tags, else A and B on nested graphs")
        self.say("  A with B, C             B and C side by side below A (Left-Arm WAVE, Right-Arm CALL)")
        self.say("  ... for N sec|min       hold once reached (the REPL plays on afterwards)")
        self.say("  WALK to (6 m, 2 m)      go there (x, z; bare numbers in the files' unit), then stand")
        self.say("  WALK along (0,0) (4,1)  follow the points (or a .json/.csv path file), then stand")
        self.say("  TURN left|right DEG     turn the body by that many degrees (parts after 'with')")
        self.say("  FACE (x, z)             turn the body to face the point (parts after 'with')")
        for key, what in META.items():
            self.say(f"  {key:<22}  {what}")
        self.say("Tab completes graph names, clip names, tags and keywords.")

    def status(self) -> None:
        st = self.controller.status()
        self.say(f"t = {self.controller.time:.2f} s, {self.recorder.count} frames played")
        active = self.runner.current
        if active is not None:
            layers = [a.layer for a in active.resolution.assignments]
            arrived = all(self.controller.arrived(li) for li in layers)
            state = "arrived" if arrived else "on its way"
            if active.resolution.goal is not None:
                state += ", goal reached" if self.controller.goal_reached() else ", heading for its goal"
            self.say(f"playing: {active.resolution.command.source_text} ({state})")
        for li in self.order:
            lg = self.graph.layers[li]
            s = st[lg.name]
            extra = " (blending)" if s.blending else ""
            if s.pending:
                extra += f" (heading for {', '.join(s.pending)})"
            name = "  " * int(self.graph.tree.depth[li]) + lg.name
            self.say(f"  {name:<{self.width + 4}}  {s.mode.value:<7} {s.clip:<16} frame {s.frame}{extra}")

    def _play_seconds(self, rest: str) -> None:
        try:
            seconds = float(rest)
        except ValueError:
            raise MlmgError(f"usage: :play SECONDS, e.g. :play 2.5 (got {rest!r})") from None
        if not (math.isfinite(seconds) and 0 < seconds <= MAX_PLAY_S):
            raise MlmgError(f":play takes a number of seconds above 0 and at most {MAX_PLAY_S:g}")
        self.play(int(round(seconds * self.controller.fps)))
        self.say(f"played {seconds:g} s; t = {self.controller.time:.2f} s")

    def save(self, rest: str) -> None:
        """Write what has played (its recorded end) as BVH or glTF and its events file beside it, as
        ``mlmg run`` does: both checked before either is written, then written as a pair."""
        if not rest:
            raise MlmgError("usage: :save FILE.bvh")
        if not self.recorder.count:
            raise MlmgError("nothing has played yet; :play SECONDS first")
        path = check_writable(Path(rest).expanduser(), inputs=self.inputs)  # an OutputError names the file
        check_writable(events_path_of(path), inputs=self.inputs)
        rotations, translations = self.recorder.poses()
        frames = rotations.shape[0]
        result = played(self.graph, self.runner, rotations, translations, [], first_frame=self.recorder.count - frames)
        events = write_run(result, path)
        fps = self.graph.fps
        note = f", the last of {self.recorder.count / fps:.1f} s played" if frames < self.recorder.count else ""
        self.say(f"wrote {path}: {frames} frames ({frames / fps:.1f} s{note}) and {events}")


def _meta_hint(line: str) -> str:
    """A word the user may have meant as a meta-command gets a pointer to the ``:`` form."""
    if line.strip().casefold() in {"help", "quit", "exit", "status"}:
        return "\n(meta-commands start with ':', e.g. :help or :quit)"
    return ""


def run_repl(
    graph_path: str | Path,
    *,
    seed: int = 0,
    start: str | None = None,
    history_file: str | Path | None = None,
    settings: Settings | None = None,
) -> None:
    """Run the prompt on a graph file until :quit or end of input, the character playing with
    ``settings``.

    Raises MlmgError only for a graph that cannot be opened or a start clip it does not have;
    from then on every error is printed and the prompt returns.
    """
    from mlmg.graph.store import load_graph

    graph = load_graph(graph_path)
    session = Session(graph, seed=seed, start=start, settings=settings, inputs=(Path(graph_path),))
    interactive = sys.stdin.isatty()
    history = Path(history_file if history_file is not None else DEFAULT_HISTORY).expanduser()
    restore = _setup_readline(Completer(graph), history) if interactive else None
    session.banner(Path(graph_path).name)
    session.last = session.clock()
    try:
        while True:
            try:
                line = input(PROMPT)
            except EOFError:
                session.say()
                break
            except KeyboardInterrupt:
                session.say("\n(interrupted: :quit or Ctrl-D to leave)")
                continue
            try:
                if not session.handle(line):
                    break
            except KeyboardInterrupt:
                session.say("\n(interrupted)")
            except Exception as exc:  # a bug must not lose the session and what it has played
                session.say(f"internal error (a bug in mlmg, please report it): {type(exc).__name__}: {exc}")
    finally:
        if restore is not None:
            restore()


def _setup_readline(completer: Completer, history: Path) -> Callable[[], None] | None:
    """History and tab completion through the stdlib readline; returns how to undo it."""
    try:
        import readline
    except ImportError:  # e.g. Windows without pyreadline: plain input() still works
        return None
    with contextlib.suppress(OSError):  # no history yet, or unreadable: start a fresh one
        readline.read_history_file(history)
    readline.set_history_length(HISTORY_LENGTH)
    old_completer, old_delims = readline.get_completer(), readline.get_completer_delims()
    readline.set_completer(completer.complete)
    readline.set_completer_delims(" \t\n")  # names hold '-', '.' and '_'
    libedit = "libedit" in (readline.__doc__ or "")
    readline.parse_and_bind("bind ^I rl_complete" if libedit else "tab: complete")

    def restore() -> None:
        try:
            readline.write_history_file(history)
        except OSError as exc:
            print(f"warning: cannot save the history to {history}: {exc.strerror or exc}", file=sys.stderr)
        readline.set_completer(old_completer)
        readline.set_completer_delims(old_delims)

    return restore
