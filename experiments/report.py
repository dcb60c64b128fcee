"""Write docs/experiments.md: the thesis' results beside ours, from the JSON the experiments wrote.

`make experiments` runs every experiment with ``--out docs/experiments`` and then this script,
so the page, its figures and its numbers always come from the same run.

    python experiments/report.py [--results docs/experiments] [--page docs/experiments.md]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mlmg._version import __version__
from mlmg.fileio import atomic_write_bytes
from mlmg.graph.plausibility import MEASURE_WORDS

REPO = Path(__file__).resolve().parents[1]
# the thesis' reported results (docs/experiments.md puts them beside ours)
THESIS_OMS = {"oms": 20, "path": 16, "trials": 20}  # local search fell into local minima 4 of 20 times
THESIS_LATENCY = {1: 1.5, 2: 3.0, 3: 4.4}
THESIS_COMBINATIONS = {"clips": 8, "combinations": 49, "usable": 24}


def fmt(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def compare(a: float, b: float, lower: str = "lower", higher: str = "higher") -> str:
    """The word for how ``a`` stands to ``b``, so the page's sentences follow its numbers."""
    return lower if a < b else higher if a > b else "the same"


def oms_section(r: dict) -> str:
    oms, path = r["oms"], r["path"]
    rows = [
        "| | thesis | mlmg |",
        "|---|---|---|",
        f"| best-fitting TALK clip picked with OMS | {THESIS_OMS['oms']}/{THESIS_OMS['trials']} "
        f"| {oms['best_fit_picked']}/{oms['trials']} |",
        f"| best-fitting TALK clip picked by local search alone | {THESIS_OMS['path']}/{THESIS_OMS['trials']} "
        f"| {path['best_fit_picked']}/{path['trials']} |",
        f"| TALK clips to choose from | 2 (in its example) | {len(r['oms_table'])} |",
    ]
    for h in ("3s", "10s", "20s"):
        rows.append(
            f"| upper body's distance to the walk's own over {h[:-1]} s, summed (cm), OMS / local "
            f"| shown in fig. 6.5, no numbers in the text | {oms['distance'][h]['sum_mean']:.0f} / "
            f"{path['distance'][h]['sum_mean']:.0f} |"
        )
    further = [h for h in ("3s", "10s", "20s") if path["distance"][h]["sum_mean"] > oms["distance"][h]["sum_mean"]]
    costs = (
        "the upper body chosen by local search alone strays further from the walk's own at every horizon"
        if len(further) == 3
        else f"local search alone strays further at {', '.join(further) or 'no horizon'}"
    )
    table = ", ".join(f"{name} {value:.1f}" for name, value in sorted(r["oms_table"].items(), key=lambda x: x[1]))
    chosen = ", ".join(f"{name} {n}" for name, n in path["chosen"].items())
    return f"""## OMS validation (thesis fig. 6.4 and 6.5)

`walk_normal with Upper-Body TALK` from 20 start frames spread over the walk, once choosing the TALK
clip by Overall Motion Similarity against the walk (the thesis' method) and once by local search
alone (the nearest TALK clip reachable). Then the upper body that plays is compared with the walk's
own upper body at the same moment, over 3, 10 and 20 s after it arrives. `experiments/oms_validation.py`

{chr(10).join(rows)}

OMS against `walk_normal` (cm, lower fits better): {table}. Local search alone took {chosen}.

![OMS validation](experiments/oms_validation.png)

**Where and why ours differs.** OMS picks the best-fitting clip every time, as in the thesis. The
baseline picks the best one {path['best_fit_picked']} times in 20 where the thesis' did
{THESIS_OMS['path']}: it has more to get wrong: the
sample has {len(r['oms_table'])} clips tagged TALK on the upper body where the thesis' example compares two
(Talk_01 and Talk_02), so the nearest one reachable is more often not the best-fitting one. The
distances show what the choice costs: {costs}.
"""


def latency_section(r: dict) -> str:
    rows = ["| layers | thesis, to target (s) | mlmg, to target, median (s) | mlmg, back to one layer, median (s) "
            "| trials |", "|---|---|---|---|---|"]  # fmt: skip
    for n in ("1", "2", "3"):
        s = r[n]
        rows.append(
            f"| {n} | {THESIS_LATENCY[int(n)]:.1f} | {fmt(s['to_median_s'])} | {fmt(s['back_median_s'])} "
            f"| {s['trials']} |"
        )
    thesis_step = (THESIS_LATENCY[3] - THESIS_LATENCY[1]) / 2
    ours_step = (r["3"]["to_median_s"] - r["1"]["to_median_s"]) / 2
    return f"""## Latency by number of layers (thesis fig. 6.6 to 6.9)

Motion seconds from a command to every named layer playing its target, for 8 start/target pairs per
number of layers from random start frames (the run-time benchmark's tasks), and back to a single
layer. `experiments/latency.py`

{chr(10).join(rows)}

![Latency](experiments/latency.png)

**Where and why ours differs.** The thesis' time to the target grows by {thesis_step:.2f} s a layer,
ours by {ours_step:.2f} s (medians; the thesis gives one figure per number of layers). In the
thesis a layer is sent its request once the layer above it has arrived, so the times add up layer
by layer; here it goes out as soon as the layer above has its path, unless its way from where the
body is now is rougher than from where the layer above will land (`Settings.early_children`), so
the layers move together. Each layer's way is shorter too: the local search finds the cheapest
way over playback seconds plus transition cost (scipy's Dijkstra on the node graph) where the
thesis searched frame by frame (BFS). Some tasks start with the body already playing a motion with its target tag (WALK
from a walk), so only the parts move. Going back to one layer uses the sync-blend: a part blends
into its parent's motion as soon as a transition would be as good as the graph's, instead of
time-warping to the parent's exact frame first (`benchmarks/runtime.py` measures both). The data
differ too: the thesis had 8 clips of about 3,000 frames, the sample 21 Bandai-Namco clips of
3,579 frames.
"""


def combinations_section(r: dict) -> str:
    pairs = r["clips"] * (r["clips"] - 1)
    thesis_pairs = THESIS_COMBINATIONS["clips"] * (THESIS_COMBINATIONS["clips"] - 1)
    rows = [
        "| | thesis | mlmg |",
        "|---|---|---|",
        f"| clips | {THESIS_COMBINATIONS['clips']} | {r['clips']} |",
        f"| playable (full body x upper body) combinations | {THESIS_COMBINATIONS['combinations']} "
        f"({THESIS_COMBINATIONS['combinations'] / thesis_pairs:.0%} of {thesis_pairs} ordered pairs) "
        f"| {r['combinations']} ({r['combinations'] / pairs:.0%} of {pairs}) |",
        f"| usable | {THESIS_COMBINATIONS['usable']} (by eye) "
        f"| {r['usable']} (OMS <= {r['usable_bound_oms']:.1f} cm) |",
        f"| usable, body and upper body from different kinds of clip | – | {r['usable_across_kinds']} |",
        f"| flagged as implausible by the build (avoided at run time) | – (future work in its chapter 7) "
        f"| {r['flagged']} ({r['flagged'] / r['combinations']:.0%}; {r['flagged_usable']} of them usable) |",
    ]
    by = ", ".join(f"{n} {MEASURE_WORDS[m]}" for m, n in r["flagged_by"].items())
    thesis_usable = THESIS_COMBINATIONS["usable"] / THESIS_COMBINATIONS["combinations"]
    every = r["combinations"] == r["bodies"] * (r["bodies"] - 1)
    kept = (f"every ordered pair of the {r['bodies']} that remain plays" if every
            else f"of the pairs of the {r['bodies']} that remain, some have no path")  # fmt: skip
    return f"""## New combinations (thesis section 6.1, fig. 6.11)

A combination is a full-body clip with the upper body of another clip, played through the graphs
(rule 1 holds and the Upper-Body graph leads from one to the other). `experiments/combinations.py`

{chr(10).join(rows)}

The contact sheet shows the best-fitting combinations across kinds of clip, then the six worst, each
1 s after the upper body arrived (full body grey, upper body orange):

![Combinations](experiments/combinations.png)

**Where and why ours differs.** More clips make more pairs, so the counts are not comparable as
such; per ordered pair the sample plays a smaller share ({r['combinations'] / pairs:.0%} against
{THESIS_COMBINATIONS['combinations'] / thesis_pairs:.0%}) because pruning to the largest strong
component leaves {r['clips'] - r['bodies']} of the {r['clips']} clips out of the graphs a combination
needs; {kept}. "Usable" is a judgement by eye in the thesis; here it is an OMS bound
(1.5 x the Upper-Body threshold, about the fit of a clip's own graph neighbours), which counts
{r['usable'] / r['combinations']:.0%} of the combinations usable where the thesis' eye counted
{thesis_usable:.0%}. The contact sheet is there to judge by eye.

**Plausibility.** The build composes the pairs the Upper-Body graph can play (here every one) as the run time does
(`construct/plausibility.py`: 8 frames of each clip with 8 of the other) and flags it where it goes
deeper than the upper body's own clip does over its own body by 0.035 of the figure's height (4.7 cm)
with a bone into the body or a hand into the torso or head, or 0.02 of it (2.7 cm) below the floor:
{r['flagged']} of the {r['combinations']} here ({by}). The second sheet draws every flagged one
and {r['judged_clean']} random clean ones where each goes deepest, front and side, the two segments
that go deepest in red:

![Flagged and clean combinations](experiments/combinations-flags.png)

Checked by eye on the whole 174-clip Bandai-Namco set, every playable pair measured (the build
measures the 64 part clips of the lowest OMS under each parent clip, all of them on the sample;
measured so, 582 of the 25,200 are flagged), 30 random flagged and 30 random clean ones (the 60 of
`--judge 30 --seed 0 --remeasure 1` on a build of the set, looked at 12 at a time, enlarged): 26 of the
flagged show a forearm or a hand inside the pelvis, the belly or a lifted thigh (a bow's hands
clasped at the groin over a body whose pelvis does not bow, an arm hanging through a lunging or
dancing thigh); 4 are borderline (hands clasped on the belly pushed about 5 cm deeper than the
clip's own capture, which the capsules show and a person might pass). All 30 clean ones show
nothing through the body. What the measure does not judge: an upper body leaning like a run's over
a walking body is clean.
"""


def transition_section(r: dict) -> str:
    lay, plain = r["layered"], r["plain"]

    def ratio(s: dict) -> float:
        return s["velocity_jump_boundary_mean"] / s["velocity_jump_elsewhere_mean"]

    rows = [
        "| | layered graph | plain full-body graph | thesis |",
        "|---|---|---|---|",
        f"| terms of the command shown after 3 s | {lay['terms_shown']}/{lay['terms']} "
        f"| {plain['terms_shown']}/{plain['terms']} | – |",
        f"| could play the request | {lay['playable']}/{lay['trials']} | {plain['playable']}/{plain['trials']} | – |",
        f"| reached the target within 20 s | {lay['arrived']}/{lay['trials']} | {plain['arrived']}/{plain['trials']} "
        "| – |",
        f"| seconds to the target, median | {fmt(lay['arrive_median_s'])} | {fmt(plain['arrive_median_s'])} | – |",
        f"| transitions per request, mean | {lay['transitions_mean']:.1f} | {plain['transitions_mean']:.1f} | – |",
        "| whole-body transitions: RMS point error, mean (cm) "
        f"| {fmt(lay['root_rms_mean'])} ({lay['root_transitions']}) "
        f"| {fmt(plain['root_rms_mean'])} ({plain['root_transitions']}) | – |",
        f"| part transitions: RMS point error of the part, mean (cm) | {fmt(lay['part_rms_mean'])} "
        f"({lay['part_transitions']}) | – | – |",
        f"| velocity jump at blends / elsewhere | {ratio(lay):.2f} | {ratio(plain):.2f} | – |",
        f"| foot skating, share of planted frames (source clips {r['source_foot_skating']:.1%}) "
        f"| {lay['foot_skating_mean']:.1%} | {plain['foot_skating_mean']:.1%} | – |",
    ]
    return f"""## Transition quality: layered graph against a plain full-body graph

The run-time benchmark's layered requests (2 and 3 layers, e.g. `WALK with Upper-Body TALK`),
{lay['trials']} in all from random start frames. The layered graph plays them as written. A plain
motion graph (Kovar 2002: one graph for the whole body, built here from the same clips with the same
threshold) cannot put a talking upper body on a walk; the closest it can come is to play, whole,
the clip the layered run put on the most specific part, if that clip is in its graph (the quality
figures are over the requests it could play). Both then hold for 3 s.
`experiments/transition_quality.py`

{chr(10).join(rows)}

![Transition quality](experiments/transition_quality.png)

**What it shows.** The thesis reports no such comparison, so there is no number of its to set
beside these. The layered graph shows {lay['terms_shown'] / lay['terms']:.0%} of what the commands ask
for, the plain graph {plain['terms_shown'] / plain['terms']:.0%} (it gives up the walk to show the
gesture). The plain graph gets there sooner and with fewer transitions because it only has to
reach one clip; the layered graph also keeps the body's motion going, with the transitions that
takes. The whole-body transitions the layered graph takes have {compare(lay['root_rms_mean'], plain['root_rms_mean'])}
RMS error than the plain graph's ({lay['root_rms_mean']:.2f} against {plain['root_rms_mean']:.2f} cm): the
plain graph's body has to go wherever the gesture is, often from a walk or a run to a standing
clip (locomotion and standing motion are rarely close), the layered graph's keeps to its motion
and loops in it while the parts arrive. Its blends stand out
{compare(ratio(lay), ratio(plain), "less", "more")} from the motion around them (the velocity jump
at a blend against the one elsewhere). Foot skating is {compare(lay['foot_skating_mean'], plain['foot_skating_mean'])}
in the layered runs, which keep walking, than in the plain ones, which end in standing clips: the
source clips skate too ({r['source_foot_skating']:.1%} over all clips).
"""


def path_section(r: dict) -> str:
    rows = ["| run | asked (m) | deviation mean / p95 (m) | at rest from the end (m) | time / asked at walking speed "
            "| Full-Body transitions | heading warp, mean (deg/s) |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, s in [*r["paths"].items(), *(("to " + n, s) for n, s in r["points"].items())]:
        deviation = "–" if name.startswith("to ") else f"{s['deviation_m_mean']:.2f} / {s['deviation_m_p95']:.2f}"
        ratio = "not reached" if s["time_ratio"] is None else f"{s['time_ratio']:.2f}x"
        rows.append(f"| {name} | {s['length_m']:.1f} | {deviation} | {s['arrival_m']:.2f} | {ratio} "
                    f"| {s['transitions']} | {s['warp_deg_per_s']:.0f} |")  # fmt: skip
    paths = [s for n, s in r["paths"].items()]
    worst_mean = max(s["deviation_m_mean"] for s in paths)
    worst_p95 = max(s["deviation_m_p95"] for s in paths)
    wave = next(s for s in paths if "upper_wave_share" in s)
    slowest_name, slowest = max(r["points"].items(), key=lambda x: x[1]["time_ratio"] or float("inf"))
    return f"""## Path following (Kovar 2002, section 5)

Kovar, Gleicher and Pighin's first use of a motion graph is path synthesis: given a path on the
ground, search the graph walks (branch and bound, scored by the squared distance of the motion's
path from the asked one over a horizon), keep the start of the best walk and search again from
its end; the character follows by the choice of clips alone. mlmg steers instead
(`runtime/steering`): at the Full-Body transitions within 1 s, among the clips asked, it takes
the one whose trajectory (the root's place and facing 1/3, 2/3 and 1 s on, stored per clip frame)
best matches the desired one from the path, re-planning every 3 frames, and turns the root toward
the path with a heading warp bounded to 120 deg/s; at the end it stops through a transition into a
standing clip. The character starts on `{r['start_clip']}` (seed {r['seed']}), walks 1 s, then gets
each goal; the walking clips' mean speed is {r['walking_speed_m_s']:.2f} m/s, the arrival radius
{r['radius_m']:.2f} m. The random path is `benchmarks/steering.py`'s (seed {r['random_path_seed']}),
which measures 20 goals and 10 such paths against two baselines. `experiments/path_following.py`

{chr(10).join(rows)}

"At rest" is the distance from the path's end (or the point) 1 s after arriving; the time is to
arrival, against the asked length (for a point, the straight line) at the walking clips' mean
speed, so it falls below 1 where the start clip walks faster than that mean.

![Path following](experiments/path_following.png)

**What it shows.** The root keeps within {worst_mean:.2f} m of the asked paths on average and
{worst_p95:.2f} m at the 95th percentile on every one (the issue asks for 0.25 and 0.5 m), the
sharp corner of the L included, which it rounds. The sample's walks all go straight ahead, so the
turning is the warp's (the last column; well under its bound); the transitions keep the walk
going and take the stop at the end. Along the S curve with `WALK with Upper-Body WAVE` the upper
body is on a WAVE clip {wave['upper_wave_share']:.0%} of the time while the root's track stays within
{wave['root_vs_without_wave_m_max']:.2f} m of the S curve's without it: steering plans the Full-Body
layer only, and the parts play what they were told. The slowest arrival is the point
{slowest_name} ({slowest['time_ratio']:.2f}x): the character walks on while it turns round (the walks
go straight and the warp turns at most 120 deg/s), a detour the straight line does not count.
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=REPO / "docs" / "experiments")
    parser.add_argument("--page", type=Path, default=REPO / "docs" / "experiments.md")
    args = parser.parse_args()

    def load(name: str) -> dict:
        return json.loads((args.results / f"{name}.json").read_text(encoding="utf-8"))

    page = f"""# Experiments: the thesis' results beside ours

Written by `make experiments` (mlmg {__version__}) on the bundled sample (21 Bandai-Namco clips,
four layers: Full-Body, Upper-Body, Left-Arm, Right-Arm); each experiment is a script in
`experiments/` that writes a figure and a JSON file into `docs/experiments/`, and
`experiments/report.py` writes this page from them. The thesis' numbers are those its text reports.

{oms_section(load("oms_validation"))}
{latency_section(load("latency"))}
{combinations_section(load("combinations"))}
{transition_section(load("transition_quality"))}
{path_section(load("path_following"))}"""
    atomic_write_bytes(args.page, page.encode("utf-8"))
    print(f"wrote {args.page}")


if __name__ == "__main__":
    main()
