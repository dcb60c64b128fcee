"""Motion time from command to target, by number of layers (thesis section 6.3), as a picture.

The same trials as benchmarks/runtime.py (8 start/target pairs x random start frames for 1, 2
and 3 layers): box plots of the motion seconds until every named layer plays its target, and
back to a single layer, beside the thesis' own means (about 1.5, 3 and 4.4 s).

    python experiments/latency.py [--graph bandai.mlmg] [--trials 20] [--out experiments/out]
"""

from __future__ import annotations

import json

import numpy as np
from common import arguments, save_figure, save_json
from runtime import COMMANDS, random_start, until

from mlmg.runtime.controller import Settings
from mlmg.script.runner import ScriptRunner

THESIS = {1: 1.5, 2: 3.0, 3: 4.4}


def samples(graph, layers: int, trials: int) -> tuple[list[float], list[float]]:
    """Seconds to the target and back, one value per trial that got there."""
    rng = np.random.default_rng(layers)
    to, back = [], []
    for start, command in COMMANDS[layers]:
        for _ in range(trials):
            controller = random_start(graph, start, rng, Settings())
            runner = ScriptRunner(controller, record=False)
            named = [a.layer for a in runner.submit(command).assignments]
            t = until(runner, lambda c=controller, n=named: all(c.arrived(li) for li in n))
            if t is None:
                continue
            to.append(t)
            if layers > 1:
                runner.submit("WALK" if "WALK" in command else "IDLE")
                t = until(runner, lambda c=controller, n=named: not any(c.active(li) for li in n if li))
                if t is not None:
                    back.append(t)
    return to, back


def main() -> None:
    args, graph = arguments(__doc__, trials=20)
    data = {n: samples(graph, n, args.trials) for n in (1, 2, 3)}

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    style = {"widths": 0.3, "patch_artist": True, "medianprops": {"color": "black"}, "showfliers": False}
    ax.boxplot([data[n][0] for n in (1, 2, 3)], positions=np.array([1, 2, 3]) - 0.18,
               boxprops={"facecolor": "#4c8bd6"}, **style)  # fmt: skip
    ax.boxplot([data[n][1] for n in (2, 3)], positions=np.array([2, 3]) + 0.18,
               boxprops={"facecolor": "#f5a623"}, **style)  # fmt: skip
    ax.plot([1, 2, 3], [THESIS[n] for n in (1, 2, 3)], "k--o", label="thesis (to target)")
    ax.plot([], [], "s", color="#4c8bd6", label="mlmg: to target")
    ax.plot([], [], "s", color="#f5a623", label="mlmg: back to one layer")
    ax.set_xticks([1, 2, 3], ["1 layer", "2 layers", "3 layers"])
    ax.set_ylabel("motion seconds from the command")
    ax.set_title("Time to reach the commanded motion (boxes: quartiles, whiskers: 1.5 IQR)")
    ax.legend(frameon=False, loc="upper left")
    fig.tight_layout()
    save_figure(fig, args.out / "latency.png")
    summary = {
        n: {
            "to_median_s": float(np.median(data[n][0])),
            "back_median_s": float(np.median(data[n][1])) if data[n][1] else None,
            "trials": len(data[n][0]),
            "thesis_s": THESIS[n],
        }
        for n in (1, 2, 3)
    }
    save_json(summary, args.out / "latency.json")
    print(json.dumps(summary, indent=1))
    print(f"wrote {args.out / 'latency.png'}")


if __name__ == "__main__":
    main()
