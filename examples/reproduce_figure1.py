"""Reproduce the paper's Figure 1: four ways to simulate the ``piling`` pile, side by side, with frame times.

(a) the LR particles alone; (b) every grain simulated as a PBD particle: the ``piling`` column
filled with ``hr_per_lr`` (20) times as many particles of the grain radius
(``radius * hr_per_lr ** (-1/3)``, 129,200 at full scale); (c) fixed sampling with upsampling:
LR particles carry the HR grains; (d) adaptive sampling with upsampling. (a), (c) and (d) are
``sim.scenes.build("piling", ...)``; (c) and (d) show their grains.

Each panel is titled with its frame time: the median of ``timings_ms["total"]`` over the timed
frames [ms/frame]. As in ``sim.bench``, a small warm-up run compiles or loads the kernels first
and the first frame is not counted; the four simulators take turns frame by frame, so they
share the machine's load. (b) costs about 20 times (a): ``--scale`` shrinks every panel's
particle count, ``--frames`` the run. The script prints what it runs, then one JSON line and a
markdown table of the frame times, and saves the picture of the last frame.

Usage::

    python examples/reproduce_figure1.py --scale 1.0 --frames 180 --png docs/figure1.png
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys

import numba
import numpy as np

import sim
from sim import scenes
from sim.lattice import close_packing

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))  # the shared helpers sit beside this file
import figure_common as fc  # noqa: E402

#: Panel keys, in order, with their titles.
PANELS = {
    "lr_only": "(a) LR particles only",
    "all_grains": "(b) every grain a PBD particle",
    "fixed_hr": "(c) fixed sampling + upsampling",
    "adaptive_hr": "(d) adaptive sampling + upsampling",
}


#: Neighbour-list capacity of the grain-radius particles of panel (b) (see :func:`grain_column`).
GRAIN_MAX_NEIGHBORS = 64


def grain_column(template: sim.Simulator, per_lr: int, seed: int) -> sim.Simulator:
    """The column of an unstepped ``piling`` scene filled with ``per_lr`` times as many PBD particles.

    The particles have the HR grain radius ``r0 * per_lr ** (-1/3)`` (the same volume in all), are
    close-packed like the scene's, in the same cylinder (its axis at the container's centre, its
    radius the template's farthest particle plus a base radius) from the floor up, with the
    scene's 1 % jitter, in the same container; parameters are the template's, radius aside, with
    room for :data:`GRAIN_MAX_NEIGHBORS` neighbours: the solver's iterations cannot hold up a stack
    this many particles tall, and the compressed bottom of the full-scale column overflows 40.

    Raises:
        AssertionError: the packing does not yield the requested count.
    """
    p = template.params
    r = p.radius * per_lr ** (-1.0 / 3.0)
    params = dataclasses.replace(p, radius=r, hr_per_lr=0, max_neighbors=max(p.max_neighbors, GRAIN_MAX_NEIGHBORS))
    lo, hi = template.domain_lo, template.domain_hi
    x = template.lr.x
    centre = 0.5 * (lo[:2] + hi[:2])
    column_r = float(np.hypot(x[:, 0] - centre[0], x[:, 1] - centre[1]).max()) + p.radius
    top = 1.5 * float(x[:, 2].max()) + 10 * r
    block = close_packing([centre[0] - column_r, centre[1] - column_r, 0.0],
                          [centre[0] + column_r, centre[1] + column_r, top], r)  # fmt: skip
    inside = np.hypot(block[:, 0] - centre[0], block[:, 1] - centre[1]) <= column_r - r
    n = per_lr * template.lr.n
    pts = block[inside][:n]
    if pts.shape[0] < n:
        raise AssertionError(f"the grain column holds {pts.shape[0]} particles, {n} requested")
    pts = pts + np.random.default_rng(seed).uniform(-0.01 * r, 0.01 * r, size=pts.shape)
    s = sim.Simulator(params, domain_lo=lo, domain_hi=hi, capacity=n, seed=seed)
    s.add_particles(pts)
    return s


def build_panels(scale: float, seed: int) -> dict[str, sim.Simulator]:
    """The four simulators of :data:`PANELS` at particle-count ``scale``, unstepped."""
    lr_only = scenes.build("piling", seed=seed, scale=scale, hr_per_lr=0)
    per_lr = sim.SimParams().hr_per_lr
    return {
        "lr_only": lr_only,
        "all_grains": grain_column(lr_only, per_lr, seed),
        "fixed_hr": scenes.build("piling", seed=seed, scale=scale),
        "adaptive_hr": scenes.build("piling", seed=seed, scale=scale, adaptive=True),
    }


def shown(s: sim.Simulator) -> tuple[np.ndarray, float]:
    """What a panel shows: the grains (positions (k, 3) [m] and radius [m]) if any, else the LR particles."""
    if s.hr is not None:
        return s.hr.x, s.hr.radius
    return s.lr.x, float(s.lr.radius.mean())


def describe(key: str, s: sim.Simulator) -> str:
    """One line: what panel ``key`` simulates and shows."""
    r_mm = 1e3 * float(s.lr.radius.mean())
    text = f"{PANELS[key]}: {s.lr.n:,} PBD particles of radius {r_mm:.1f} mm"
    if s.hr is not None:
        text += f", {s.hr.n:,} HR grains of radius {1e3 * s.hr.radius:.1f} mm"
    return text + (" (adaptive)" if s.params.adaptive else "")


def render(sims: dict[str, sim.Simulator], times: dict[str, dict], png: str, caption: str, dpi: int) -> None:
    """Save the four panels side by side as ``png``: each a 3D view of what it shows, titled with its frame time."""
    plt = fc.agg_pyplot()
    shows = {k: shown(s) for k, s in sims.items()}
    r0 = sims["lr_only"].params.radius
    lo, hi = fc.particle_bounds([x for x, _ in shows.values()], r0)
    half = 0.5 * max(hi[0] - lo[0], hi[1] - lo[1])
    mid = 0.5 * (lo[:2] + hi[:2])
    lo[:2], hi[:2] = mid - half, mid + half
    z_top = hi[2]
    fig = plt.figure(figsize=(16, 4.4), dpi=dpi)
    axes = [fig.add_subplot(1, 4, k + 1, projection="3d") for k in range(4)]
    for ax in axes:
        fc.setup_axes(ax, lo, hi)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.05, top=0.87, wspace=0.0)
    fig.canvas.draw()
    for ax, (key, s) in zip(axes, sims.items(), strict=True):
        x, radius = shows[key]
        fc.scatter_particles(ax, x, radius, z_top, fc.points_per_metre(ax, [mid[0], mid[1], 0.0]))
        t = times[key]
        count = f"{s.lr.n:,} LR" if s.hr is None else f"{round(t['n_lr_mean']):,} LR + {s.hr.n:,} HR"
        if key == "all_grains":
            count = f"{s.lr.n:,} PBD grains"
        ax.set_title(f"{PANELS[key]}\n{t['median_ms']:.1f} ms/frame  ({count})", fontsize=10)
    fig.text(0.5, 0.015, caption, ha="center", fontsize=9)
    fig.savefig(png)
    plt.close(fig)


def report(times: dict[str, dict], meta: dict) -> tuple[str, str]:
    """The frame times as one JSON line and as a markdown table."""
    line = json.dumps({**meta, "ms_per_frame": {k: round(t["median_ms"], 3) for k, t in times.items()},
                       "n_lr_mean": {k: round(t["n_lr_mean"], 1) for k, t in times.items()},
                       "n_hr": {k: t["n_hr"] for k, t in times.items()}})  # fmt: skip
    rows = ["| panel | LR / PBD particles (mean) | HR grains | median ms/frame | mean ms/frame |",
            "|---|---|---|---|---|"]  # fmt: skip
    for k, t in times.items():
        rows.append(f"| {PANELS[k]} | {t['n_lr_mean']:,.0f} | {t['n_hr']:,} "
                    f"| {t['median_ms']:.2f} | {t['mean_ms']:.2f} |")  # fmt: skip
    return line, "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=1.0, help="particle-count factor of every panel, in (0, 1]")
    ap.add_argument("--frames", type=int, default=300, help="timed frames (the picture shows the last)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", default="figure1.png")
    ap.add_argument("--dpi", type=int, default=110)
    ap.add_argument("--json", default=None, help="also write the timings to this file")
    args = ap.parse_args(argv)
    if args.frames < 1:
        ap.error("--frames must be positive")
    if not 0.0 < args.scale <= 1.0:
        ap.error("--scale must be in (0, 1]")
    sims = build_panels(args.scale, args.seed)
    seconds = args.frames * sims["lr_only"].params.frame_dt
    threads = f"{numba.get_num_threads()} numba thread{'s' if numba.get_num_threads() > 1 else ''}"
    print(f"piling at scale {args.scale:g}, {args.frames} timed frames ({seconds:.2f} s), {threads}:")
    for key, s in sims.items():
        print("  " + describe(key, s))
    fc.warm_up(args.seed)
    times = fc.time_frames(sims, args.frames, progress=True)
    meta = {"figure": 1, "scene": "piling", "scale": args.scale, "frames": args.frames, "seed": args.seed,
            "threads": numba.get_num_threads()}  # fmt: skip
    line, table = report(times, meta)
    print(line)
    print(table)
    caption = f"piling at scale {args.scale:g} after {seconds:.2f} s; median over {args.frames} frames on {threads}"
    render(sims, times, args.png, caption, args.dpi)
    print(f"wrote {args.png}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({**meta, "panels": times}, fh, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
