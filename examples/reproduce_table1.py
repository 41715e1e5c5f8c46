"""Reproduce the paper's Table 1: the three demo scenes, fixed and adaptive, side by side.

Runs ``sim.bench`` for piling, compact box and excavator in both modes (frames alternating
between the modes, so both see the same machine load), prints the Table 1 layout with the
paper's figures beside ours, and saves a bar chart of the mean frame time per phase.

Usage::

    python examples/reproduce_table1.py --frames 300 --png table1.png
"""

from __future__ import annotations

import argparse
import json

from sim import bench, scenes


def bar_chart(results: list[dict], png: str) -> None:
    """Stacked bars of LR update, HR update and neighbour search per scene and mode.

    The paper's total frame time (12 cores) is drawn as a black tick over each bar.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    labels, paper, parts = [], [], {"lr_update": [], "hr_update": [], "neighbor_search": []}
    for res in results:
        for mode in ("fixed", "adaptive"):
            labels.append(f"{res['scene'].replace('_', ' ')}\n{mode}")
            paper.append(bench.PAPER[res["scene"]][mode][4])
            for k in parts:
                parts[k].append(res[mode]["mean_ms"][k])
    fig, ax = plt.subplots(figsize=(8, 3.8), dpi=120)
    x = np.arange(len(labels))
    bottom = np.zeros(len(labels))
    for k, values in parts.items():
        ax.bar(x, values, bottom=bottom, label=k.replace("_", " "))
        bottom += np.asarray(values)
    ax.hlines(paper, x - 0.4, x + 0.4, colors="black", label="paper total (12 cores)")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("mean ms per frame")
    ax.set_title("Frame time per phase (this machine, 2 cores)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--png", default="table1.png")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    results = [bench.run(name, args.frames, scale=args.scale, modes=("fixed", "adaptive")) for name in scenes.NAMES]
    print(bench.table(results))
    for res in results:
        ratio = res["adaptive"]["mean_ms"]["total"] / res["fixed"]["mean_ms"]["total"]
        paper = bench.PAPER[res["scene"]]
        paper_ratio = paper["adaptive"][4] / paper["fixed"][4]
        print(f"{res['scene']}: adaptive/fixed total {ratio:.2f} (paper {paper_ratio:.2f})")
    bar_chart(results, args.png)
    print(f"wrote {args.png}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
