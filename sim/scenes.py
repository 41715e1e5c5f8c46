"""The paper's three demo scenes at its LR particle counts: piling, compact box and excavator.

``build(name, seed=..., scale=..., **overrides)`` returns a ready :class:`~sim.Simulator`;
``overrides`` are :class:`~sim.SimParams` fields. ``scale`` in (0, 1] multiplies the particle
count (lengths of the particle block shrink by its cube root), for fast tests.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from sim.bucket import Bucket
from sim.lattice import close_packing, cubic_packing
from sim.params import SimParams
from sim.simulator import Simulator
from sim.site import SiteLayout, length_factor

#: LR particle counts of the paper's Table 1 at ``scale=1``.
FULL_COUNTS = {"piling": 6460, "compact_box": 5760, "excavator": 5760}


def _piling(params: SimParams, rng: np.random.Generator, scale: float) -> Simulator:
    """A free-standing cylindrical column collapses onto a rough floor into a pile."""
    r = params.radius
    n = max(8, round(FULL_COUNTS["piling"] * scale))
    c = scale ** (1.0 / 3.0)
    column_r = 0.6 * c
    half = max(1.8 * c, column_r + 0.3)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([2 * half, 2 * half, 3.0 * c + 0.5])
    block = close_packing([half - column_r, half - column_r, 0.0], [half + column_r, half + column_r, 10.0], r)
    inside = np.hypot(block[:, 0] - half, block[:, 1] - half) <= column_r - r
    x = block[inside][:n]
    if x.shape[0] < n:
        raise AssertionError("column too small for the requested particle count")
    x = x + rng.uniform(-0.01 * r, 0.01 * r, size=x.shape)
    sim = Simulator(params, domain_lo=lo, domain_hi=hi, capacity=2 * n, max_radius=params.max_radius)
    sim.add_particles(x)
    return sim


def _compact_box(params: SimParams, rng: np.random.Generator, scale: float) -> Simulator:
    """A loose block drops and settles into a dense packing inside a closed box."""
    r = params.radius
    c = scale ** (1.0 / 3.0)
    nxy, nz = max(2, round(24 * c)), max(2, round(10 * c))
    side = nxy * 2 * r
    lo, hi = np.zeros(3), np.array([side, side, 1.5 * nz * 2 * r + 0.5])
    spacing = side / nxy
    x = cubic_packing((nxy, nxy, nz), spacing, [spacing / 2, spacing / 2, r + 0.05])
    x[:, 2] += (x[:, 2] - r) * 0.15  # looser vertically: the block compacts as it settles
    x[:, :2] += rng.uniform(-0.15 * r, 0.15 * r, size=(x.shape[0], 2))
    x[:, :2] = np.clip(x[:, :2], r, side - r)
    sim = Simulator(params, domain_lo=lo, domain_hi=hi, capacity=2 * x.shape[0], max_radius=params.max_radius)
    sim.add_particles(x)
    return sim


#: The excavator scene's scripted scoop cycle: (duration [s], vx [m/s], vz [m/s], pitch rate [rad/s]).
SCOOP_CYCLE = (
    (0.5, 0.0, -0.5, 0.0),  # descend into the bed
    (1.0, 0.6, 0.0, 0.0),  # drag through the bed, opening first
    (0.6, 0.0, 0.2, 1.0),  # curl the bucket up
    (0.6, 0.0, 0.6, 0.0),  # lift
    (1.0, -0.6, 0.0, 0.0),  # travel back
    (0.6, 0.0, -0.23 / 0.6, -1.0),  # uncurl and lower to the start pose
)


def scoop_controller(cycle=SCOOP_CYCLE, length_scale: float = 1.0) -> Callable[[Simulator], None]:
    """A controller that replays the piecewise-constant bucket velocity ``cycle`` forever.

    Linear velocities are multiplied by ``length_scale`` (for scaled-down scenes).
    """
    period = sum(seg[0] for seg in cycle)
    cycle = tuple((d, vx * length_scale, vz * length_scale, rate) for d, vx, vz, rate in cycle)

    def control(sim: Simulator) -> None:
        t = sim.time % period
        for duration, vx, vz, rate in cycle:
            if t < duration - 1e-9:
                sim.bucket.set_velocity((vx, 0.0, vz), rate)
                return
            t -= duration
        sim.bucket.set_velocity((0.0, 0.0, 0.0), 0.0)

    return control


def _excavator(params: SimParams, rng: np.random.Generator, scale: float) -> Simulator:
    """A close-packed soil bed in a bin beside a dump zone; a scripted bucket scoops through it.

    The bed is an exact close packing, settled at rest before the run (``rng`` is unused: every
    builder takes the same arguments).
    """
    r = params.radius
    n = max(8, round(FULL_COUNTS["excavator"] * scale))
    lay = SiteLayout.for_scale(scale)
    x = close_packing([0.0, 0.0, 0.0], [lay.bin_x[1], lay.width, 5.0], r)[:n]
    c = length_factor(scale)
    bucket = Bucket(*lay.bucket, position=(0.15 * c, lay.width / 2, lay.bed_depth + 0.18), pitch=-0.3)
    sim = Simulator(params, domain_lo=np.zeros(3), domain_hi=np.array(lay.domain_hi), capacity=2 * n,
                    obstacles=lay.divider_box(), bucket=bucket, max_radius=params.max_radius)  # fmt: skip
    sim.add_particles(x)
    sim.settle()
    sim.controller = scoop_controller(length_scale=c)
    return sim


_BUILDERS = {"piling": _piling, "compact_box": _compact_box, "excavator": _excavator}

#: Valid scene names.
NAMES = tuple(_BUILDERS)


def build(name: str, *, seed: int = 0, scale: float = 1.0, **overrides) -> Simulator:
    """Build scene ``name`` with ``SimParams`` overrides.

    Args:
        name: one of :data:`NAMES`.
        seed: seed of the simulator's random generator (initial jitter, later splits).
        scale: particle-count factor in (0, 1].
        **overrides: :class:`SimParams` fields.

    Raises:
        ValueError: unknown scene or override, or an invalid value (the message lists valid ones).
    """
    if name not in _BUILDERS:
        raise ValueError(f"unknown scene {name!r}; valid scenes: {', '.join(NAMES)}")
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (0.0 < scale <= 1.0):
        raise ValueError(f"scale must be a number in (0, 1], got {scale!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    valid = set(SimParams.field_names())
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(f"unknown override(s) {unknown}; valid overrides: {', '.join(sorted(valid))}")
    params = dataclasses.replace(SimParams(), **overrides)
    rng = np.random.default_rng(seed)
    sim = _BUILDERS[name](params, rng, float(scale))
    sim.rng = rng
    sim.scene = name
    if params.hr_per_lr > 0:
        sim.enable_hr(params.hr_per_lr)
    return sim


def vertical_cut(params: SimParams, rng: np.random.Generator, height: float = 0.3, block: float = 0.35,
                 width: float = 0.3, runout: float = 0.6) -> Simulator:  # fmt: skip
    """A settled bed ``height`` m deep against the x- wall, cut off vertically at x = ``block`` [m].

    The cohesion test (not one of the paper's scenes): a loose, jittered lattice of the particles
    that fill ``block`` x ``width`` x ``height`` [m] at a solid fraction of 0.42 settles dry
    against a retaining plate at the cut; then it gets ``params``' cohesion, the plate is taken away (moved out of the
    container), and the run starts with the face standing, the container reaching ``runout`` m
    beyond it.
    """
    r = params.radius
    lo, hi = np.zeros(3), np.array([block + runout, width, height + 0.5])
    # a loose jittered lattice of as many particles as fill the cut at the solid fraction a
    # frictional random packing settles to against the walls here (about 0.42)
    n = round(0.42 * block * width * height / (4.0 / 3.0 * math.pi * r**3))
    spacing = 2.3 * r
    cx, cy = int((block - 2 * r) // spacing) + 1, int((width - 2 * r) // spacing) + 1
    x = cubic_packing((cx, cy, -(-n // (cx * cy))), spacing, [r, r, r + 0.01])[:n]
    x += rng.uniform(-0.3 * r, 0.3 * r, size=x.shape)
    x[:, 0] = np.clip(x[:, 0], r, block - r)
    x[:, 1] = np.clip(x[:, 1], r, width - r)
    x[:, 2] = np.maximum(x[:, 2], r)
    plate = np.array([[block + 0.025, width / 2, hi[2] / 2, 0.025, width / 2, hi[2] / 2]])
    sim = Simulator(dataclasses.replace(params, cohesion=0.0), domain_lo=lo, domain_hi=hi, capacity=2 * x.shape[0],
                    obstacles=plate, max_radius=params.max_radius)  # fmt: skip
    sim.add_particles(x)
    sim.settle()  # dry, so that every soil starts from the same packing
    sim.set_cohesion(params.cohesion)
    sim.obstacles[0, 0] = hi[0] + 10.0  # the plate leaves: the face stands free
    return sim


def cut_edge(sim: Simulator) -> np.ndarray:
    """The top edge of a cut facing +x, (x, z) [m].

    The mean of the LR particles within 1.5 base radii of the greatest x + z: the corner of a
    standing face; on a slumped one, its toe.
    """
    x = sim.lr.x
    reach = x[:, 0] + x[:, 2]
    edge = reach >= reach.max() - 1.5 * sim.params.radius
    return x[edge][:, [0, 2]].mean(axis=0)


def slope_angle(sim: Simulator, x_range: tuple[float, float], y_range: tuple[float, float], bed_x: float) -> float:
    """Angle [deg] of the LR surface's face falling along +x over ``x_range`` x ``y_range`` [m] (a slumped cut).

    The height field (cell = one base radius) is averaged across y. The bed's height is the
    median over x < ``bed_x``; the face runs from the crest (the last column at 85 % of it or more)
    to the toe (15 %), and a least-squares line through the columns between gives atan(-slope).
    A face with fewer than two columns between (standing) is 90.
    """
    r = sim.params.radius
    nx = max(4, int(math.ceil((x_range[1] - x_range[0]) / r)))
    ny = max(1, int(math.ceil((y_range[1] - y_range[0]) / (2 * r))))
    h = sim.surface_heights((x_range[0], y_range[0], x_range[1], y_range[1]), (nx, ny)).mean(axis=1)
    h = h - sim.domain_lo[2]
    xs = x_range[0] + (np.arange(nx) + 0.5) * (x_range[1] - x_range[0]) / nx
    level = float(np.median(h[xs < bed_x]))
    crest = int(np.flatnonzero(h >= 0.85 * level).max())
    face = np.arange(nx) > crest
    face &= (h > 0.15 * level) & (h < 0.85 * level)
    if face.sum() < 2:
        return 90.0
    b, _ = np.polyfit(xs[face], h[face], 1)
    return float(math.degrees(math.atan(-b)))


def repose_angle(sim: Simulator, cell: float | None = None) -> float:
    """Angle of repose [deg] fitted from the LR surface of a pile around its centre of mass.

    Method: an LR height field (cell = one base diameter) is sampled around the pile's centre;
    cells whose height lies between 15 % and 85 % of the pile height form the flank. A straight
    line h = a + b s is fitted to height against horizontal distance s by least squares, twice
    (the second fit drops points farther than 2 sigma from the first). The angle is atan(-b).
    """
    r = sim.params.radius
    cell = 2 * r if cell is None else cell
    x = sim.lr.x
    cx, cy = x[:, 0].mean(), x[:, 1].mean()
    extent = np.max(np.hypot(x[:, 0] - cx, x[:, 1] - cy)) + 2 * r
    nx = max(4, int(math.ceil(2 * extent / cell)))
    h = sim.surface_heights((cx - extent, cy - extent, cx + extent, cy + extent), (nx, nx))
    centres = (np.arange(nx) + 0.5) * (2 * extent / nx) - extent
    sx, sy = np.meshgrid(centres, centres, indexing="ij")
    s = np.hypot(sx, sy).ravel()
    hv = h.ravel() - sim.domain_lo[2]
    top = hv.max()
    flank = (hv > 0.15 * top) & (hv < 0.85 * top)
    if flank.sum() < 5:
        return float("nan")
    s, hv = s[flank], hv[flank]
    b, a = np.polyfit(s, hv, 1)
    resid = hv - (a + b * s)
    keep = np.abs(resid) < 2 * resid.std() + 1e-12
    b, a = np.polyfit(s[keep], hv[keep], 1)
    return float(math.degrees(math.atan(-b)))
