"""Reproduce the paper's Figure 2: the three demo scenes (piling, compact box, excavator) after a run.

Each scene is ``sim.scenes.build(name, scale=..., adaptive=...)`` run for ``--frames`` frames
(adaptive sampling by default). Top row: a 3D view of the HR grains, coloured by height, with
the excavator's bucket and divider. Bottom row: a vertical section through the scene's middle
(the bucket's plane for the excavator): the LR spheres cut by it, coloured by their mass in base
masses (merged particles are heavier), and the grains within one grain radius of it as dots.
Panel titles give the simulated time, the particle counts and the median frame time
(``timings_ms["total"]``, timed as ``sim.bench`` does: after a warm-up run, first frame not
counted). Prints one JSON line of the frame times.

Usage::

    python examples/reproduce_figure2.py --scale 1.0 --frames 150 --png docs/figure2.png
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numba
import numpy as np

import sim
from sim import scenes

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the shared helpers sit beside this file
import figure_common as fc  # noqa: E402

#: Edges of a box as pairs of corner indices (the order of ``figure_common.box_corners``).
_EDGES = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7))


def view_box(s: sim.Simulator) -> tuple[np.ndarray, np.ndarray]:
    """Corners [m] of the 3D view of scene ``s``: its container (the pile's footprint for ``piling``), floor up."""
    r = s.params.max_radius
    x = s.hr.x if s.hr is not None else s.lr.x
    lo, hi = fc.particle_bounds([x], r)
    if s.scene == "piling":
        half = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1])
        mid = 0.5 * (lo[:2] + hi[:2])
        lo[:2], hi[:2] = mid - half, mid + half
    else:
        lo[:2], hi[:2] = s.domain_lo[:2], s.domain_hi[:2]
    if s.bucket is not None:
        b = s.bucket
        hi[2] = max(hi[2], float(fc.box_corners(b.boxes, b.rotation, b.position)[..., 2].max()))
    return lo, hi


def draw_outline(ax, lo, hi) -> None:
    """The edges of the box [lo, hi] [m] as thin grey lines in a 3D axes."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for i, j in _EDGES:
        ax.plot(*corners[[i, j]].T, color=(0.45, 0.45, 0.5), linewidth=0.6)


def draw_view(ax, s: sim.Simulator) -> None:
    """Top-row panel: the grains in 3D with the container's outline, the bucket and the obstacles."""
    lo, hi = view_box(s)
    fc.setup_axes(ax, lo, hi, zoom=1.3 if s.scene == "piling" else 1.0)  # a container's box fills the axes
    ax.figure.canvas.draw()
    x, radius = (s.hr.x, s.hr.radius) if s.hr is not None else (s.lr.x, s.lr.radius)
    fc.scatter_particles(ax, x, radius, hi[2], fc.points_per_metre(ax, 0.5 * (lo + hi)))
    if s.scene != "piling":
        draw_outline(ax, [*s.domain_lo[:2], 0.0], [*s.domain_hi[:2], hi[2]])
    if s.obstacles.shape[0]:
        fc.draw_boxes(ax, s.obstacles)
    if s.bucket is not None:
        fc.draw_boxes(ax, s.bucket.boxes, s.bucket.rotation, s.bucket.position)


def section_plane(s: sim.Simulator) -> float:
    """The y [m] of the section: the bucket's plane for a scene with a bucket, else the LR centre of mass."""
    if s.bucket is not None:
        return float(s.bucket.position[1])
    return float(np.average(s.lr.x[:, 1], weights=s.lr.mass))


def draw_section(ax, s: sim.Simulator, lo, hi, norm, cmap) -> None:
    """Bottom-row panel: the x-z section at :func:`section_plane` of the LR spheres, grains, bucket and obstacles."""
    from matplotlib.collections import EllipseCollection
    from matplotlib.patches import Polygon, Rectangle

    y0 = section_plane(s)
    dy = s.lr.x[:, 1] - y0
    cut = np.abs(dy) < s.lr.radius
    d = 2.0 * np.sqrt(s.lr.radius[cut] ** 2 - dy[cut] ** 2)
    level = np.log2(s.lr.mass[cut] / s.params.base_mass)
    ax.add_collection(EllipseCollection(d, d, np.zeros_like(d), units="xy", offsets=s.lr.x[cut][:, [0, 2]],
                                        offset_transform=ax.transData, facecolors=cmap(norm(level)),
                                        edgecolors=(0.2, 0.2, 0.2), linewidths=0.3))  # fmt: skip
    if s.hr is not None:
        g = s.hr.x[np.abs(s.hr.x[:, 1] - y0) < s.hr.radius]
        ax.scatter(g[:, 0], g[:, 2], s=0.6, color="black", linewidths=0)
    for box in s.obstacles:
        ax.add_patch(Rectangle((box[0] - box[3], box[2] - box[5]), 2 * box[3], 2 * box[5], color=(0.45, 0.45, 0.5)))
    if s.bucket is not None:
        b = s.bucket
        for box in b.boxes[:2]:  # floor and back plates: the side plates lie off the bucket's middle plane
            body = np.array([[box[0] + sx * box[3], 0.0, box[2] + sz * box[5]] for sx, sz in
                             ((-1, -1), (1, -1), (1, 1), (-1, 1))])  # fmt: skip
            world = body @ b.rotation.T + b.position
            ax.add_patch(Polygon(world[:, [0, 2]], closed=True, color=(0.3, 0.3, 0.35)))
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(-0.02 * (hi[2] - lo[2]), hi[2])
    ax.set_aspect("equal")
    ax.set_xlabel(f"x [m]  (section at y = {y0:.2f} m)", fontsize=8)
    ax.set_ylabel("z [m]", fontsize=8)
    ax.tick_params(labelsize=7)


def render(sims: dict[str, sim.Simulator], times: dict[str, dict], png: str, dpi: int) -> None:
    """Save the 2 x 3 figure (3D grains over LR sections, one column per scene) as ``png``."""
    plt = fc.agg_pyplot()
    from matplotlib import colors

    fig = plt.figure(figsize=(16, 8.2), dpi=dpi)
    grid = fig.add_gridspec(2, 3, height_ratios=(1.25, 1.0), left=0.04, right=0.93, bottom=0.06, top=0.93,
                            hspace=0.12, wspace=0.12)  # fmt: skip
    max_mass = max(s.params.adaptive_max_mass if s.params.adaptive else 1 for s in sims.values())
    norm = colors.Normalize(0.0, max(np.log2(max_mass), 1.0))
    cmap = plt.get_cmap("viridis")
    for col, (name, s) in enumerate(sims.items()):
        t = times[name]
        ax = fig.add_subplot(grid[0, col], projection="3d")
        draw_view(ax, s)
        grains = f" / {s.hr.n:,} HR" if s.hr is not None else ""
        mode = "adaptive" if s.params.adaptive else "fixed"
        ax.set_title(f"{name.replace('_', ' ')} ({mode}), t = {s.time:.2f} s\n{s.lr.n:,} LR{grains}, "
                     f"{t['median_ms']:.1f} ms/frame", fontsize=10)  # fmt: skip
        lo, hi = view_box(s)
        draw_section(fig.add_subplot(grid[1, col]), s, lo, hi, norm, cmap)
    bar = fig.add_axes((0.945, 0.08, 0.012, 0.3))
    cb = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), cax=bar)
    ticks = np.arange(0, int(norm.vmax) + 1)
    cb.set_ticks(ticks, labels=[f"{2**k:d}" for k in ticks])
    cb.set_label("LR mass [base masses]", fontsize=8)
    fig.savefig(png)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=1.0, help="particle-count factor of every scene, in (0, 1]")
    ap.add_argument("--frames", type=int, default=150, help="frames to run (timed; the picture shows the last)")
    ap.add_argument("--mode", choices=("fixed", "adaptive"), default="adaptive")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", default="figure2.png")
    ap.add_argument("--dpi", type=int, default=100)
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be positive")
    if not 0.0 < args.scale <= 1.0:
        ap.error("--scale must be in (0, 1]")
    adaptive = args.mode == "adaptive"
    fc.warm_up(args.seed, modes=(adaptive,))
    sims, times = {}, {}
    for name in scenes.NAMES:
        sims[name] = scenes.build(name, seed=args.seed, scale=args.scale, adaptive=adaptive)
        print(f"{name}: {sims[name].lr.n:,} LR particles, {sims[name].hr.n:,} HR grains, {args.mode}, "
              f"{args.frames} frames")  # fmt: skip
        times.update(fc.time_frames({name: sims[name]}, args.frames))
    print(json.dumps({"figure": 2, "scale": args.scale, "frames": args.frames, "mode": args.mode, "seed": args.seed,
                      "threads": numba.get_num_threads(),
                      "ms_per_frame": {k: round(t["median_ms"], 3) for k, t in times.items()},
                      "n_lr_mean": {k: round(t["n_lr_mean"], 1) for k, t in times.items()}}))  # fmt: skip
    render(sims, times, args.png, args.dpi)
    print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
