"""Benchmark: mean wall time per frame for each phase, plus particle counts, as JSON.

Usage::

    python -m sim.bench --scene piling --frames 300 --json bench.json
    python -m sim.bench --scene all --mode both --frames 300    # the paper's Table 1 layout
    python -m sim.bench --scene excavator --solver gauss_seidel --iterations 3

Numba compilation and cache loading are excluded from the statistics: before the timed run a
small copy of the scene runs :data:`WARM_UP_FRAMES` frames in each mode (long enough for the
adaptivity's merges and splits to call their kernels once), and the first frame of the timed
run is not counted either. With
``--mode both`` the fixed and adaptive runs of a scene alternate frame by frame in one process,
so both see the same machine load.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

import numba

from sim import PHASES, scenes
from sim.params import SOLVERS


def _stats(samples: dict[str, list[float]], counts: list[int], hr: list[int]) -> dict:
    return {
        "n_lr_mean": statistics.fmean(counts),
        "n_hr": hr[-1] if hr else 0,
        "mean_ms": {k: statistics.fmean(v) for k, v in samples.items()},
        "median_ms": {k: statistics.median(v) for k, v in samples.items()},
    }


#: Frames and particle-count scale of the warm-up run before the timed one (see the module docstring).
WARM_UP_FRAMES = 120
WARM_UP_SCALE = 0.05


def run(scene: str, frames: int, *, scale: float = 1.0, seed: int = 0, modes=("fixed",), **overrides) -> dict:
    """Build ``scene`` once per mode and time ``frames`` frames after a warm-up (see the module docstring).

    The modes' frames alternate (fixed frame, adaptive frame, ...) so they share machine load.

    Returns:
        dict with ``scene``, ``frames`` and, per mode, ``n_lr_mean``, ``mean_ms`` and
        ``median_ms`` per phase (``lr_update``, ``hr_update``, ``neighbor_search``, ``total``, and
        ``adaptivity``: the adaptivity passes, part of ``lr_update``),
        and ``heightmap_ms``: the median of 20 ``Simulator.heightmap`` calls of
        ``HEIGHTMAP_SHAPE`` cells over the container floor at the end of the run.
    """
    for m in modes:  # compile or load every kernel the run will call, adaptivity's included
        small = scenes.build(scene, seed=seed, scale=WARM_UP_SCALE, adaptive=(m == "adaptive"), **overrides)
        small.step(WARM_UP_FRAMES)
    sims = {m: scenes.build(scene, seed=seed, scale=scale, adaptive=(m == "adaptive"), **overrides) for m in modes}
    for sim in sims.values():
        sim.step(1)
    samples = {m: {k: [] for k in PHASES} for m in modes}
    counts = {m: [] for m in modes}
    hr = {m: [] for m in modes}
    for _ in range(frames):
        for m, sim in sims.items():
            sim.step(1)
            for k in PHASES:
                samples[m][k].append(sim.timings_ms[k])
            counts[m].append(sim.lr.n)
            hr[m].append(sim.stats()["n_hr"])
    out = {"scene": scene, "frames": frames, "scale": scale, "threads": numba.get_num_threads(),
           "cpu": platform.processor() or platform.machine(), "overrides": overrides}  # fmt: skip
    for m in modes:
        out[m] = _stats(samples[m], counts[m], hr[m])
        out[m]["heightmap_ms"] = _heightmap_ms(sims[m])
    out["heightmap_shape"] = list(HEIGHTMAP_SHAPE)
    return out


#: Cells of the heightmap the benchmark times.
HEIGHTMAP_SHAPE = (128, 128)


def _heightmap_ms(sim, repeats: int = 20) -> float:
    """Median wall time [ms] of a ``HEIGHTMAP_SHAPE`` heightmap over the container floor."""
    if sim.hr is None:
        return 0.0
    bounds = (sim.domain_lo[0], sim.domain_lo[1], sim.domain_hi[0], sim.domain_hi[1])
    sim.heightmap(bounds, HEIGHTMAP_SHAPE)  # compile or load from the cache
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        sim.heightmap(bounds, HEIGHTMAP_SHAPE)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


#: The paper's Table 1 (Ryzen 5900X, 12 cores): LR count and LR / HR / neighbour / total ms.
PAPER = {
    "piling": {"fixed": (6460, 13.29, 10.21, 24.18, 47.68), "adaptive": (3902, 6.46, 8.59, 21.66, 36.71)},
    "compact_box": {"fixed": (5760, 14.59, 9.08, 25.52, 49.20), "adaptive": (2881, 7.068, 7.19, 22.49, 36.75)},
    "excavator": {"fixed": (5760, 16.05, 11.39, 25.89, 53.33), "adaptive": (3544, 7.46, 9.32, 24.53, 41.30)},
}


def table(results: list[dict]) -> str:
    """The paper's Table 1 layout for ``results`` of :func:`run` with both modes, ours beside the paper's."""
    lines = [
        "| scene | mode | LR (ours / paper) | HR | LR update ms | HR update ms | neighbour ms | total ms "
        "| adaptive/fixed total (ours / paper) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for res in results:
        paper = PAPER[res["scene"]]
        for m in ("fixed", "adaptive"):
            if m not in res:
                continue
            r, p = res[m], paper[m]
            ms = r["mean_ms"]
            ratio = ""
            if m == "adaptive" and "fixed" in res:
                ours = ms["total"] / res["fixed"]["mean_ms"]["total"]
                ratio = f"{ours:.2f} / {p[4] / paper['fixed'][4]:.2f}"
            lines.append(
                f"| {res['scene']} | {m} | {r['n_lr_mean']:,.0f} / {p[0]:,} | {r['n_hr']:,} "
                f"| {ms['lr_update']:.2f} / {p[1]} | {ms['hr_update']:.2f} / {p[2]} "
                f"| {ms['neighbor_search']:.2f} / {p[3]} | {ms['total']:.2f} / {p[4]} | {ratio} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", choices=(*scenes.NAMES, "all"), default="piling")
    ap.add_argument("--mode", choices=("fixed", "adaptive", "both"), default="fixed")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solver", choices=SOLVERS, default="jacobi", help="the substep's passes (SimParams.solver)")
    ap.add_argument("--iterations", type=int, default=None, help="passes per substep (default: SimParams')")
    ap.add_argument("--json", metavar="PATH", help="also write the result to this file")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be positive")
    if args.iterations is not None and args.iterations < 1:
        ap.error("--iterations must be positive")
    solve = {"solver": args.solver} | ({} if args.iterations is None else {"iterations": args.iterations})
    modes = ("fixed", "adaptive") if args.mode == "both" else (args.mode,)
    names = scenes.NAMES if args.scene == "all" else (args.scene,)
    results = [run(name, args.frames, scale=args.scale, seed=args.seed, modes=modes, **solve) for name in names]
    emit_json(results[0] if len(results) == 1 else {"results": results}, args.json)
    if args.mode == "both":
        print(table(results))
    return 0


def emit_json(result: dict, path: str | None = None) -> None:
    """Print ``result`` as indented JSON and, if ``path`` is given, also write it there."""
    text = json.dumps(result, indent=2)
    print(text)
    if path:
        with open(path, "w") as fh:
            fh.write(text + "\n")


if __name__ == "__main__":
    sys.exit(main())
