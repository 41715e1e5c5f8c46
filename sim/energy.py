"""Energy check of adaptivity: does a merge/split pass inject kinetic energy? Prints JSON.

Usage::

    python -m sim.energy --scene piling --frames 240 --scale 0.4

The scene runs in adaptive mode without frozen particles (``rest_tolerance`` 0, see
``sim.kernels.pbd.mark_frozen``): a pass thaws the particles around its changes, and a thawed
resting bed resumes the slow creep that freezing stills, which the check would charge to the
pass. Every frame the adaptivity pass is taken out of the frame and
run by hand: the state is saved, the pass and one more substep run, the state is restored and
the substep runs without the pass, then the run continues with the pass applied. For each frame
whose pass merged or split something this gives the kinetic energy before and after the pass,
and after the next substep (and the next whole frame) with and without it; the issue's
criterion compares the last two (gravity and contacts change the energy in a substep either
way). A pass that changed something makes the next substep rebuild the neighbour lists (and
re-sort the particles); the run without it rebuilds them too, so that the comparison sees the
changes and not the rounding of another summation order (which can wake a particle resting
at the sleep threshold anywhere in the scene). The absolute floor per pass is the kinetic
energy of one base particle at 1 cm/s per changed particle.
"""

from __future__ import annotations

import argparse
import statistics
import sys

from sim import scenes
from sim.bench import emit_json

#: Speed [m/s] of the absolute floor: a base particle at this speed per changed particle.
FLOOR_SPEED = 0.01
#: Relative tolerance of the criterion.
TOLERANCE = 0.01


def run(scene: str, frames: int, *, scale: float = 1.0, seed: int = 0) -> dict:
    """Run ``scene`` adaptively for ``frames`` frames, checking every pass; returns the summary.

    Returns:
        dict with ``n_lr_start`` (LR count at the start), ``passes`` (frames whose pass changed
        something), ``changes`` (merges plus splits in them), ``pass_ratio_max`` (largest
        KE after / before a pass), ``substep_ratio_median`` and ``substep_ratio_max`` (KE after
        the next substep with / without the pass), ``over_tolerance`` (passes above 1 % plus the
        floor), ``over_before`` (passes after whose next substep the energy is above its value
        before the pass by more than 1 % plus the floor, the weaker test: gravity alone can fail
        it in a falling scene), the same after the rest of that frame (``frame_ratio_median``,
        ``frame_ratio_max``, ``over_tolerance_frame``: energy a pass only defers shows there) and
        ``worst`` (the frame most over after the substep).
    """
    # without frozen particles (rest_tolerance 0): a pass thaws the particles around its changes,
    # and a thawed bed resumes the slow creep that freezing stills, which would be charged to the pass
    sim = scenes.build(scene, seed=seed, scale=scale, hr_per_lr=0, adaptive=True, rest_tolerance=0.0)
    adaptivity = sim.adaptivity
    floor_per_particle = 0.5 * sim.params.base_mass * FLOOR_SPEED**2
    n_start = sim.state.n
    rows = []
    for frame in range(frames):
        sim.adaptivity = None  # the frame without its pass ...
        sim.step(1)
        sim.adaptivity = adaptivity
        snap = sim.snapshot()
        before = sim.kinetic_energy()
        if adaptivity.apply():  # ... which runs here, by hand (and flags particles to settle, as in a frame)
            sim.settle_pending = True
        after = sim.kinetic_energy()
        changed = adaptivity.n_merges + adaptivity.n_splits
        rebuild = not sim.neighbors_valid  # the pass made the next substep rebuild the neighbour lists
        sim.substep()
        with_pass = sim.kinetic_energy()
        for _ in range(sim.params.substeps - 1):
            sim.substep()
        with_frame = sim.kinetic_energy()
        sim.restore(snap)
        if rebuild:  # so does the run without it: the comparison measures the changes, not the rebuild
            sim.invalidate_neighbors()
        sim.substep()
        without = sim.kinetic_energy()
        for _ in range(sim.params.substeps - 1):
            sim.substep()
        without_frame = sim.kinetic_energy()
        sim.restore(snap)
        if adaptivity.apply():
            sim.settle_pending = True
        if changed:
            rows.append({"frame": frame, "changed": changed, "before": before, "after_pass": after,
                         "after_substep": with_pass, "after_substep_without_pass": without,
                         "after_frame": with_frame, "after_frame_without_pass": without_frame})  # fmt: skip
    pass_ratios = [r["after_pass"] / r["before"] for r in rows if r["before"] > 0]
    sub_ratios = [r["after_substep"] / r["after_substep_without_pass"] for r in rows
                  if r["after_substep_without_pass"] > 0]  # fmt: skip
    def excess(r, key):
        return r[key] - (1 + TOLERANCE) * r[key + "_without_pass"] - r["changed"] * floor_per_particle

    frame_ratios = [r["after_frame"] / r["after_frame_without_pass"] for r in rows
                    if r["after_frame_without_pass"] > 0]  # fmt: skip
    substep_excess = [excess(r, "after_substep") for r in rows]
    worst = rows[max(range(len(rows)), key=substep_excess.__getitem__)] if rows else None
    return {
        "scene": scene, "frames": frames, "scale": scale, "n_lr_start": n_start, "passes": len(rows),
        "changes": sum(r["changed"] for r in rows),
        "pass_ratio_max": max(pass_ratios, default=1.0),
        "substep_ratio_median": statistics.median(sub_ratios) if sub_ratios else 1.0,
        "substep_ratio_max": max(sub_ratios, default=1.0),
        "over_tolerance": sum(e > 0 for e in substep_excess),
        "over_before": sum(r["after_substep"] > (1 + TOLERANCE) * r["before"] + r["changed"] * floor_per_particle
                           for r in rows),
        "frame_ratio_median": statistics.median(frame_ratios) if frame_ratios else 1.0,
        "frame_ratio_max": max(frame_ratios, default=1.0),
        "over_tolerance_frame": sum(excess(r, "after_frame") > 0 for r in rows),
        "worst": worst,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", choices=(*scenes.NAMES, "all"), default="piling")
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be positive")
    names = scenes.NAMES if args.scene == "all" else (args.scene,)
    results = [run(name, args.frames, scale=args.scale, seed=args.seed) for name in names]
    emit_json(results[0] if len(results) == 1 else {"results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
