"""Drawing and timing helpers shared by ``reproduce_figure1.py`` and ``reproduce_figure2.py``.

Not a command: the figure scripts import it from their own folder. Particles are drawn as a
matplotlib 3D scatter (Agg) in the sand colours of :mod:`gran_env.render`, shaded by height,
with each marker as wide as the particle; boxes (bucket plates, divider) as translucent faces.
Frame times follow :mod:`sim.bench`: kernels are compiled or loaded by a small warm-up run
first, and the first frame of each timed simulator is not counted.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from gran_env.render import SAND_HIGH, SAND_LOW
from sim import bench, scenes

#: Corner signs of a box, (8, 3), and its six faces as corner indices into them.
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
_FACES = ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5))


def agg_pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def warm_up(seed: int = 0, modes: tuple[bool, ...] = (False, True)) -> None:
    """Compile or load every kernel a timed run calls, as :func:`sim.bench.run` does.

    For each adaptive flag in ``modes`` a ``piling`` copy at ``bench.WARM_UP_SCALE`` (with HR
    grains) runs ``bench.WARM_UP_FRAMES`` frames; the kernels depend on the array types only,
    so this covers every scene and particle radius.
    """
    for adaptive in modes:
        scenes.build("piling", seed=seed, scale=bench.WARM_UP_SCALE, adaptive=adaptive).step(bench.WARM_UP_FRAMES)


def time_frames(sims: dict, frames: int, progress: bool = False) -> dict[str, dict]:
    """Step every simulator of ``sims`` one uncounted frame, then ``frames`` timed frames, alternating.

    The simulators take turns frame by frame, so they all see the same machine load. With
    ``progress`` a line reports the frames done and the wall time every tenth of the run.

    Returns:
        per key: ``median_ms`` and ``mean_ms`` (the frame's ``timings_ms["total"]`` [ms]),
        ``median_phase_ms`` (per :data:`sim.PHASES` phase), ``n_lr_mean`` (mean LR count over the
        timed frames) and ``n_hr`` (grain count).
    """
    for s in sims.values():
        s.step(1)
    totals = {k: [] for k in sims}
    phases = {k: {p: [] for p in sims[k].timings_ms} for k in sims}
    counts = {k: [] for k in sims}
    t0 = time.perf_counter()
    for f in range(frames):
        if progress and f and f % max(1, frames // 10) == 0:
            print(f"  frame {f}/{frames}, {time.perf_counter() - t0:.0f} s", flush=True)
        for k, s in sims.items():
            s.step(1)
            totals[k].append(s.timings_ms["total"])
            for p, ms in s.timings_ms.items():
                phases[k][p].append(ms)
            counts[k].append(s.lr.n)
    return {
        k: {
            "median_ms": statistics.median(totals[k]),
            "mean_ms": statistics.fmean(totals[k]),
            "median_phase_ms": {p: statistics.median(v) for p, v in phases[k].items()},
            "n_lr_mean": statistics.fmean(counts[k]),
            "n_hr": 0 if sims[k].hr is None else sims[k].hr.n,
        }
        for k in sims
    }


def sand_colours(z: np.ndarray, z_top: float) -> np.ndarray:
    """RGB colours (k, 3) in [0, 1] of points at heights ``z`` (k,) [m]: dark sand at 0, light at ``z_top``."""
    t = np.clip(z / max(z_top, 1e-9), 0.0, 1.0)[:, None]
    return (SAND_LOW + (SAND_HIGH - SAND_LOW) * t) / 255.0


def setup_axes(ax, lo, hi, elev: float = 28.0, azim: float = -58.0, zoom: float = 1.3) -> None:
    """Fix the view of a 3D axes on the box [lo, hi] [m] with equal scale on every axis, no panes.

    ``zoom`` enlarges the box within the axes (matplotlib leaves a wide margin around it).
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo, zoom=zoom)
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def points_per_metre(ax, centre) -> float:
    """Size [typographic points] of one metre near ``centre`` (3,) [m] in a drawn 3D axes.

    Measured by projecting a 1 cm step along the screen-horizontal world direction; the figure
    must have been drawn once (``fig.canvas.draw()``) after the limits and view were set.
    """
    from mpl_toolkits.mplot3d import proj3d

    c = np.asarray(centre, dtype=np.float64)
    azim = np.radians(ax.azim)
    step = 0.01 * np.array([-np.sin(azim), np.cos(azim), 0.0])
    pts = [proj3d.proj_transform(*p, ax.get_proj())[:2] for p in (c, c + step)]
    px = ax.transData.transform(np.array(pts))
    return float(np.linalg.norm(px[1] - px[0])) * 100.0 * 72.0 / ax.figure.dpi


def scatter_particles(ax, x: np.ndarray, radius, z_top: float, ppm: float, colours=None) -> None:
    """Draw spheres at ``x`` (k, 3) [m] of ``radius`` (scalar or (k,)) [m] as 3D markers.

    ``ppm`` is :func:`points_per_metre` of the axes; colours default to :func:`sand_colours`
    over [0, ``z_top``]. Markers are drawn far to near (matplotlib sorts them by depth).
    """
    if x.shape[0] == 0:
        return
    size = (2.0 * np.broadcast_to(np.asarray(radius, dtype=np.float64), (x.shape[0],)) * ppm) ** 2
    colours = sand_colours(x[:, 2], z_top) if colours is None else colours
    ax.scatter(x[:, 0], x[:, 1], x[:, 2], s=size, c=colours, marker="o", linewidths=0, depthshade=True,
               alpha=1.0)  # fmt: skip


def box_corners(boxes: np.ndarray, rot=None, trans=None) -> np.ndarray:
    """World corners (B, 8, 3) [m] of boxes (B, 6) = centre, half extents in a body frame posed by ``rot``, ``trans``.

    Corner k has the signs of bits 2, 1, 0 of k along x, y, z (0: minus); default pose: the world.
    """
    rot = np.eye(3) if rot is None else np.asarray(rot)
    trans = np.zeros(3) if trans is None else np.asarray(trans)
    return (boxes[:, None, :3] + boxes[:, None, 3:] * _SIGNS) @ rot.T + trans


def draw_boxes(ax, boxes: np.ndarray, rot=None, trans=None, colour=(0.35, 0.36, 0.4), alpha: float = 0.45) -> None:
    """Draw boxes (B, 6) = centre, half extents [m] as translucent faces with edges.

    The boxes are in a body frame posed by ``rot`` (3, 3) and ``trans`` (3,) (default: the world).
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    corners = box_corners(boxes, rot, trans)
    faces = [corners[b, list(f)] for b in range(boxes.shape[0]) for f in _FACES]
    ax.add_collection3d(Poly3DCollection(faces, facecolors=colour, edgecolors=(0.15, 0.15, 0.18), linewidths=0.6,
                                         alpha=alpha))  # fmt: skip


def particle_bounds(arrays: list[np.ndarray], radius: float, floor: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Corners [m] of a box around every point of ``arrays`` (each (k, 3)), padded by ``radius``, from ``floor``."""
    allx = np.concatenate([a for a in arrays if a.shape[0]])
    lo = allx.min(axis=0) - radius
    hi = allx.max(axis=0) + radius
    lo[2] = floor
    return lo, hi
