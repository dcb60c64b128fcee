"""Motion Script meaning: which graph and which clips each term of a command goes to, and why.

Semantics (thesis ch. 5; docs/architecture.md, "Motion Script meaning"):
- a bare term is looked up in the root graph first and sent down the hierarchy only if no
  motion there has it (the parent keeps its motion); a named graph never sends down;
- ``A with B``: B goes on a graph below A's (``Sub`` names the next layer down);
- ``A and B``: one motion that has both if a graph has one, else A and B split over two
  nested graphs that can run at once;
- ``A with B, C``: B and C side by side below A, on parts neither of which holds the other,
  asked in one frame with their clips chosen together (``Resolution.siblings``);
- a command on layer L hands back every active layer below L that it does not name;
- a goal (``to``, ``along``, ``TURN``, ``FACE``) steers the root (``goals.py``); ``TURN`` and
  ``FACE`` name no motion, so the terms after their ``with`` go below the root.
Errors point at the word with a caret and list close matches.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from pathlib import Path

from mlmg.errors import ScriptError
from mlmg.graph.multilayer import MultiLayerGraph
from mlmg.names import did_you_mean, plain
from mlmg.script.ast import Command, Term
from mlmg.script.goals import GoalProblem, Lengths, ScriptGoal, resolve_goal
from mlmg.script.parser import SyntaxProblem


@dataclass(frozen=True)
class Assignment:
    """A term placed on a layer with the clips that may answer it."""

    layer: int
    clips: tuple[int, ...]
    terms: tuple[Term, ...]
    why: str


@dataclass(frozen=True)
class Resolution:
    """What a command asks of each layer, parents before children, and what it hands back."""

    command: Command
    assignments: tuple[Assignment, ...]
    releases: tuple[int, ...]
    notes: tuple[str, ...]
    goal: ScriptGoal | None = None  # in the files' units; TURN and FACE made absolute at the start
    goal_said: tuple[str, ...] = ()  # what explain says of the goal
    siblings: tuple[tuple[int, ...], ...] = ()  # layers asked together, one group per ',' list

    def explain(self, graph: MultiLayerGraph) -> str:
        """The command, then each layer's clips and why, what it hands back and how long it holds;
        characters a terminal would act on in names are escaped."""
        lines = [f"{self.command.source_text}"]
        if self.goal_said:
            lines.append(f"  goal: {self.goal_said[0]}")
            lines += [f"  {said}" for said in self.goal_said[1:]]
        for a in self.assignments:
            names = ", ".join(graph.clip_names[c] for c in a.clips)
            words = " and ".join(str(t) for t in a.terms)
            lines.append(f"  {words!s} -> {graph.layers[a.layer].name}: {names}")
            lines.append(f"      why: {a.why}")
        for group in self.siblings:
            names = _listed([graph.layers[li].name for li in group])
            lines.append(
                f"  siblings {names}: asked in the same frame, one clip each, chosen together: "
                "the clips that fit their parent's and each other's best (OMS)"
            )
        for li in self.releases:
            lines.append(f"  {graph.layers[li].name}: handed back to its parent (not named by the command)")
        lines += [f"  note: {n}" for n in self.notes]
        if self.command.duration_s is not None:
            lines.append(f"  holds for {self.command.duration_s:g} s once every part has arrived")
        return "\n".join(plain(line) for line in lines)  # names from the graph file, printed as they are


class _Problem(Exception):
    """Why a term cannot be placed; ``at_word`` puts the caret under its motion word, not its graph."""

    def __init__(self, term: Term | None, message: str, *, at_word: bool = False):
        super().__init__(message)
        self.term = term
        self.message = message
        self.column = term.word_column if term is not None and at_word else None


class Resolver:
    """Resolves commands against one graph; built once, used for every command.

    ``units`` is the files' length unit for goals (None: guessed from the figure's height);
    ``folder`` is where ``along FILE`` reads path files from (None: they are refused, as for the
    commands a browser sends)."""

    def __init__(self, graph: MultiLayerGraph, *, units: str | None = None, folder: Path | None = None):
        self.graph = graph
        self.lengths = Lengths.of(graph, units)
        self.folder = folder
        self.order = [int(i) for i in graph.tree.order]
        self.present = [set(lg.graph.clips_present().tolist()) for lg in graph.layers]
        # what a motion word may be on each layer (the names and layer tags of its graph's clips),
        # and each layer's clips by that word lower-cased: a look-up a term, whatever the library's size
        self.motion_words: list[set[str]] = []
        self._by_word: list[dict[str, list[int]]] = []
        for lg, present in zip(graph.layers, self.present, strict=True):
            words: set[str] = set()
            index: dict[str, list[int]] = {}
            for c in sorted(present):
                spelled = [graph.clip_names[c], *lg.tags[c]]
                words.update(spelled)
                for w in dict.fromkeys(w.lower() for w in spelled):
                    index.setdefault(w, []).append(c)
            self.motion_words.append(words)
            self._by_word.append(index)

    # --- words -----------------------------------------------------------------------------

    def matching(self, layer: int, word: str) -> list[int]:
        """Clips of ``layer``'s graph whose name or tag on that layer is ``word``."""
        return list(self._by_word[layer].get(word.lower(), ()))

    def _named_layer(self, term: Term, allowed: list[int], above: int | None) -> list[int]:
        """The layers a term may use: its named graph (checked), Sub's children, or ``allowed``."""
        if term.sub:
            if above is None:
                raise _Problem(term, "'Sub' means the layer below the previous term, but nothing comes before it")
            kids = self.graph.tree.children[above]
            if not kids:
                raise _Problem(term, f"'Sub': {self.graph.layers[above].name} has no layer below it")
            return kids
        if term.graph is None:
            return allowed
        li = self.graph.layer_names.get(term.graph)
        if li is None:
            names = self.graph.layer_names.names
            hint = did_you_mean(term.graph, names, cutoff=0.5) or f"; graphs: {', '.join(names)}"
            raise _Problem(term, f"no graph named {term.graph!r}{hint}")
        if li not in allowed:
            where = "below " + self.graph.layers[above].name if above is not None else "here"
            raise _Problem(term, f"graph {self.graph.layers[li].name} cannot be used {where}")
        return [li]

    def _unknown(self, term: Term, layers: list[int]) -> _Problem:
        elsewhere = [self.graph.layers[li].name for li in self.order if self.matching(li, term.word)]
        names = ", ".join(self.graph.layers[li].name for li in layers)
        if elsewhere:
            message = f"{term.word!r} is not a motion of {names} (it is one of {', '.join(elsewhere)})"
            return _Problem(term, message, at_word=True)
        vocabulary = sorted(set().union(*(self.motion_words[li] for li in layers)))  # close matches that would work
        hint = did_you_mean(term.word, vocabulary)
        return _Problem(term, f"unknown motion {term.word!r}: no clip name or tag in {names}{hint}", at_word=True)

    def _place(self, term: Term, allowed: list[int], above: int | None) -> Assignment:
        layers = self._named_layer(term, allowed, above)
        if not layers and above is not None:  # an ``and`` split ran past the deepest graph
            raise _Problem(term, f"there is no graph below {self.graph.layers[above].name} for it")
        for li in layers:
            clips = self.matching(li, term.word)
            if clips:
                first = layers[0]
                if term.graph is not None or term.sub:
                    why = f"named graph {self.graph.layers[li].name}"
                elif li == first:
                    why = f"found on {self.graph.layers[li].name}, the first graph searched"
                else:
                    why = (
                        f"no motion of {', '.join(self.graph.layers[x].name for x in layers[: layers.index(li)])} "
                        f"has it, so it was sent down to {self.graph.layers[li].name}"
                    )
                return Assignment(li, tuple(clips), (term,), why)
        raise self._unknown(term, layers)

    def _joint(self, terms: list[Term], allowed: list[int], above: int | None) -> Assignment | None:
        """One layer and clips that answer every term of an ``and`` group."""
        candidates = allowed
        for term in terms:
            if term.graph is not None or term.sub:
                named = self._named_layer(term, allowed, above)
                candidates = [li for li in candidates if li in named]
        for li in candidates:
            sets = [set(self.matching(li, t.word)) for t in terms]
            both = sorted(set.intersection(*sets))
            if both:
                words = " and ".join(t.word for t in terms)
                why = f"one motion of {self.graph.layers[li].name} has {words}"
                return Assignment(li, tuple(both), tuple(terms), why)
        return None

    def _group(self, terms: list[Term], allowed: list[int], above: int | None) -> list[Assignment]:
        """An ``and`` group: jointly if possible, else split over a chain of nested layers."""
        if len(terms) == 1:
            return [self._place(terms[0], allowed, above)]
        joint = self._joint(terms, allowed, above)
        if joint is not None:
            return [joint]
        # A split puts each term one graph deeper, so it needs as many nested graphs as terms;
        # checking first keeps the search over orders (n!) to chains that can exist.
        depths = [int(self.graph.tree.depth[li]) for li in allowed]
        nested = max(depths) - min(depths) + 1
        if len(terms) > nested:
            n = len(terms)
            raise _Problem(
                terms[0],
                f"no single motion has all {n} terms, and {n} motions at once need {n} nested graphs "
                f"(there are {nested} here)",
            )
        first_problem: _Problem | None = None
        for order in itertools.permutations(terms):
            try:
                chain: list[Assignment] = []
                scope, parent = allowed, above
                for term in order:
                    a = self._place(term, scope, parent)
                    chain.append(a)
                    scope, parent = list(self.graph.tree.descendants[a.layer]), a.layer
                words = " and ".join(t.word for t in terms)
                split = f"no single motion has {words}; split: this part runs below"
                return [chain[0]] + [
                    Assignment(a.layer, a.clips, a.terms, f"{split} {self.graph.layers[up.layer].name} ({a.why})")
                    for up, a in itertools.pairwise(chain)
                ]
            except _Problem as problem:
                first_problem = first_problem or problem
        assert first_problem is not None
        raise first_problem

    # --- commands --------------------------------------------------------------------------

    def resolve(self, command: Command, *, folder: Path | None = None) -> Resolution:
        """Place every term of a command and resolve its goal (path files read from ``folder``,
        else the resolver's), or raise a ScriptError pointing at the first bad term."""
        try:
            resolution = self._resolve(command)
        except _Problem as problem:
            raise term_error(command, problem.term, problem.message, problem.column) from None
        if command.goal is None:
            return resolution
        try:
            goal, said = resolve_goal(command.goal, command, self.lengths, folder or self.folder)
        except GoalProblem as problem:
            raise term_error(command, None, problem.message, problem.column) from None
        return replace(resolution, goal=goal, goal_said=tuple(said))

    def sibling_layers(self, command: Command) -> list[int]:
        """The layers a sibling written after ``command`` (``command, ...``) could go on: those
        its last level may use that are not given a motion and neither hold nor lie inside one of
        that level's parts (what completion offers after a ','); empty if ``command`` does not
        resolve."""
        try:
            placed = self._levels(command)
        except _Problem:
            return []
        taken = {a.layer for a in placed.assignments}
        parts = [t.layer for t in placed.tops]
        return [li for li in placed.scope if li not in taken and not any(self._overlap(li, t) for t in parts)]

    def _resolve(self, command: Command) -> Resolution:
        placed = self._levels(command)
        assignments = sorted(placed.assignments, key=lambda a: int(self.graph.tree.depth[a.layer]))
        notes: list[str] = []
        assignments = self._rule_one(assignments, notes)
        named = {a.layer for a in assignments}
        releases = tuple(
            li
            for li in self.order
            if li not in named and any(self.graph.tree.is_below(li, a.layer) for a in assignments)
        )
        return Resolution(command, tuple(assignments), releases, tuple(notes), siblings=placed.siblings)

    def _levels(self, command: Command) -> _Placed:
        """Place a command's terms level by level (a level is what one ``with`` hangs below the
        one before; its ``,`` items are siblings, each an ``and`` group) and check the siblings."""
        levels: list[list[list[Term]]] = []
        for i, term in enumerate(command.hybrid.terms):
            op = command.hybrid.links[i - 1].op if i else "with"
            if op == "with":
                levels.append([[term]])
            elif op == ",":
                levels[-1].append([term])
            else:
                levels[-1][-1].append(term)
        assignments: list[Assignment] = []
        siblings: list[tuple[int, ...]] = []
        tops: list[Assignment] = []
        scope, above = list(self.order), None
        if command.goal is not None and command.goal.kind in ("turn", "face"):  # the root's, without a motion
            root = self.graph.root_layer
            scope, above = list(self.graph.tree.descendants[root]), root
        for n, level in enumerate(levels):
            if n:
                deepest = max(assignments, key=lambda a: int(self.graph.tree.depth[a.layer]))
                scope, above = list(self.graph.tree.descendants[deepest.layer]), deepest.layer
            if not scope:
                raise _Problem(level[0][0], f"there is no graph below {self.graph.layers[above].name} for it")
            tops = []
            taken = {a.layer for a in assignments}
            for group in level:
                placed = self._group(group, scope, above)
                for a in placed:
                    if a.layer in taken:
                        raise _Problem(a.terms[0], self._taken(a, len(level) > 1))
                    taken.add(a.layer)
                top = min(placed, key=lambda a: int(self.graph.tree.depth[a.layer]))
                for other in tops:
                    self._check_apart(top, other)
                tops.append(top)
                assignments += placed
            if len(tops) > 1:
                siblings.append(tuple(a.layer for a in tops))
        return _Placed(assignments, tuple(siblings), scope, tops)

    def _taken(self, a: Assignment, side_by_side: bool) -> str:
        message = f"{self.graph.layers[a.layer].name} is already given a motion"
        if side_by_side and a.terms[0].graph is None:
            message += " (name each sibling's graph: 'Left-Arm WAVE, Right-Arm CALL')"
        return message

    def _overlap(self, one: int, other: int) -> bool:
        """Whether two layers hold a joint in common (one holds the other, or a file's layers that
        do not nest share joints)."""
        tree = self.graph.tree
        if one == other or tree.is_below(one, other) or tree.is_below(other, one):
            return True
        return bool(self.graph.shared_joints(one, other).size)

    def _check_apart(self, a: Assignment, sibling: Assignment) -> None:
        """Siblings are parts side by side: neither holds the other, and they share no joint."""
        tree, layers = self.graph.tree, self.graph.layers
        name, other = layers[a.layer].name, layers[sibling.layer].name
        why = "siblings after ',' are parts side by side"
        if tree.is_below(a.layer, sibling.layer):
            raise _Problem(a.terms[0], f"{name} is inside {other}, its sibling: {why}, neither inside the other")
        if tree.is_below(sibling.layer, a.layer):
            raise _Problem(a.terms[0], f"{name} holds {other}, its sibling: {why}, neither inside the other")
        shared = self.graph.shared_joints(a.layer, sibling.layer)
        if shared.size:
            joints = _listed([self.graph.skeleton.names[j] for j in shared[:3]]) + (" ..." if shared.size > 3 else "")
            message = f"{name} and {other}, its sibling, share joints ({joints}): {why}, with no joint in common"
            raise _Problem(a.terms[0], message)

    def _rule_one(self, assignments: list[Assignment], notes: list[str]) -> list[Assignment]:
        """Rule 1 ahead of time: a child needs its parent's clip in its graph; narrow the
        parent's candidates to those the child can take over from."""
        by_layer = {a.layer: i for i, a in enumerate(assignments)}
        out = list(assignments)
        for i in sorted(range(len(out)), key=lambda i: -int(self.graph.tree.depth[out[i].layer])):
            a = out[i]
            p = self.graph.layers[a.layer].parent
            while p >= 0 and p not in by_layer:
                p = self.graph.layers[p].parent
            if p < 0:
                continue
            parent = out[by_layer[p]]
            fits = tuple(c for c in parent.clips if c in self.present[a.layer])
            lname, pname = self.graph.layers[a.layer].name, self.graph.layers[p].name
            if not fits:
                listed = ", ".join(self.graph.clip_names[c] for c in parent.clips)
                raise _Problem(
                    a.terms[0],
                    f"rule 1: none of the {pname} motions ({listed}) is in the {lname} graph, "
                    f"so {lname} cannot take over from it",
                )
            if len(fits) < len(parent.clips):
                dropped = [self.graph.clip_names[c] for c in parent.clips if c not in fits]
                notes.append(f"{pname} will not use {', '.join(dropped)}: not in the {lname} graph (rule 1)")
                out[by_layer[p]] = Assignment(parent.layer, fits, parent.terms, parent.why)
        return out


@dataclass(frozen=True)
class _Placed:
    """A command's terms placed: every assignment, the sibling groups, and its last level's scope
    (the layers it could use) and parts (one a ',' item)."""

    assignments: list[Assignment]
    siblings: tuple[tuple[int, ...], ...]
    scope: list[int]
    tops: list[Assignment]


def _listed(names: list[str]) -> str:
    """'A', 'A and B', 'A, B and C'."""
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def term_error(command: Command, term: Term | None, message: str, column: int | None = None) -> ScriptError:
    """A ScriptError about one term of a command, with a caret under it (or under ``column``)."""
    if column is None:
        column = term.column if term is not None else 1
    text = " " * (command.column - 1) + command.source_text
    caret = SyntaxProblem(command.line, column, message, text).caret
    indented = "\n".join("  " + line for line in caret.splitlines())
    return ScriptError(f"column {column}: {message}\n{indented}", line=command.line)
