"""Benchmark: mean wall time per frame for each phase, plus particle counts, as JSON.

Usage::

    python -m sim.bench --scene piling --frames 300 --json bench.json

The first frame (numba compilation or cache load) is excluded from the statistics.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys

import numba

from sim import PHASES, scenes


def run(scene: str, frames: int, *, scale: float = 1.0, seed: int = 0, **overrides) -> dict:
    """Build ``scene`` and time ``frames`` frames after one warm-up frame.

    Returns:
        dict with ``scene``, ``frames``, ``n_lr_mean``, ``mean_ms`` and ``median_ms`` per phase.
    """
    sim = scenes.build(scene, seed=seed, scale=scale, **overrides)
    sim.step(1)
    samples = {k: [] for k in PHASES}
    counts = []
    for _ in range(frames):
        sim.step(1)
        for k in PHASES:
            samples[k].append(sim.timings_ms[k])
        counts.append(sim.lr.n)
    return {
        "scene": scene,
        "frames": frames,
        "scale": scale,
        "n_lr_mean": statistics.fmean(counts),
        "mean_ms": {k: statistics.fmean(v) for k, v in samples.items()},
        "median_ms": {k: statistics.median(v) for k, v in samples.items()},
        "neighbor_builds": sim.n_neighbor_builds,
        "threads": numba.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
    }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", choices=scenes.NAMES, default="piling")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="PATH", help="also write the result to this file")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be positive")
    result = run(args.scene, args.frames, scale=args.scale, seed=args.seed)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
