"""The excavation site: a soil bed in a bin, a divider wall, a dump zone, and the bucket workspace."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import sim
from sim.lattice import close_packing
from sim.site import SiteLayout, length_factor

#: A bed surface: heights [m] at points given by x and y arrays [m] of one shape.
Surface = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Layout(SiteLayout):
    """The env's site [m]: a :class:`sim.site.SiteLayout` with the dump zone and the observed heights.

    Attributes:
        zone_x, zone_y: footprint of the dump zone (truck bed) inside the dump area.
        max_height: top of the observed height range.
    """

    zone_x: tuple[float, float]
    zone_y: tuple[float, float]
    max_height: float

    @classmethod
    def for_scale(cls, scale: float) -> Layout:
        """The layout of a site whose bed holds about ``scale`` times 5,760 LR particles.

        The divider's rise over the bed and the container's height shrink with the site.
        """
        c = length_factor(scale)
        site = SiteLayout.for_scale(scale, divider_rise=0.1 * c, top=1.5 * c + 0.5)
        d1 = site.divider_x[1]
        return cls(
            **{f.name: getattr(site, f.name) for f in dataclasses.fields(SiteLayout)},
            zone_x=(d1 + 0.1 * c, d1 + 0.7 * c),
            zone_y=(0.1 * site.width, 0.9 * site.width),
            max_height=site.bed_depth * 2.5,
        )


def draw_terrain(layout: Layout, rng: np.random.Generator, mound_height: float) -> Surface:
    """A random soil surface: the mean depth plus two Gaussian mounds and gentle noise [m].

    Draws the mounds (``mound_height``: the largest as a fraction of the mean depth) and the
    noise from ``rng`` and returns the surface function.
    """
    lo, hi = layout.bin_x
    mounds = []
    for _ in range(2):
        cx, cy = rng.uniform(lo, hi), rng.uniform(0.0, layout.width)
        amp = rng.uniform(-0.5, 1.0) * mound_height * layout.bed_depth
        sigma = rng.uniform(0.15, 0.3) * (hi - lo)
        mounds.append((cx, cy, amp, sigma))
    k = rng.uniform(2.0, 4.0) * 2 * math.pi / (hi - lo)
    phase = rng.uniform(0, 2 * math.pi, 2)

    def surface(x, y):
        h = np.full(np.shape(x), layout.bed_depth)
        for cx, cy, amp, sigma in mounds:
            h = h + amp * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma**2))
        h = h + 0.04 * layout.bed_depth * np.sin(k * x + phase[0]) * np.sin(k * y + phase[1])
        return np.clip(h, 0.3 * layout.bed_depth, 2.0 * layout.bed_depth)

    return surface


def build_site(layout: Layout, params: sim.SimParams, rng: np.random.Generator, surface: Surface, hr_per_lr: int,
               n_particles: int, start_x: float = 0.1, settle: bool = True) -> sim.Simulator:  # fmt: skip
    """A site: close-packed soil under ``surface`` (heights [m] of x, y), and the bucket.

    The bed is a hexagonal close packing cut at the surface; it holds exactly ``n_particles``
    LR particles (the lattice sites deepest below the surface), settled under gravity
    (:meth:`sim.Simulator.settle`, before the grains exist, so it costs only LR frames) so that an
    episode starts from a bed at rest, its sleeping particles still asleep (``wake=False``: the bed
    does not move until the bucket disturbs it); ``settle=False`` leaves the packing as built (it then
    compresses in its first frames). The bucket starts level above the bed at x = ``start_x``;
    ``rng`` becomes the simulator's generator (the ``hr_per_lr`` HR grains per LR particle are
    drawn from it, inside the settled spheres; 0: no grains).
    """
    r = params.radius
    lattice = close_packing([layout.bin_x[0], 0.0, 0.0], [layout.bin_x[1], layout.width, 2.5 * layout.bed_depth], r)
    h = surface(lattice[:, 0], lattice[:, 1])
    # exactly ``n_particles``: the lattice sites deepest below the surface (a level set)
    depth_order = np.argsort(lattice[:, 2] + r - h, kind="stable")
    x = lattice[np.sort(depth_order[:n_particles])]
    length, width, height, thickness = layout.bucket
    bucket = sim.Bucket(length, width, height, thickness,
                        position=(start_x, layout.width / 2, float(x[:, 2].max()) + r + 0.1), pitch=0.0)  # fmt: skip
    s = sim.Simulator(params, domain_lo=np.zeros(3), domain_hi=np.array(layout.domain_hi), capacity=2 * len(x),
                      obstacles=layout.divider_box(), bucket=bucket, max_radius=params.max_radius)  # fmt: skip
    s.rng = rng
    s.add_particles(x)
    if settle:
        s.settle(wake=False)
    if hr_per_lr > 0:
        s.enable_hr(hr_per_lr)
    return s


class Workspace:
    """Where the bucket may go: its plates keep a clearance from the floor, walls and divider.

    Args:
        layout: the site layout. clearance: minimum distance of any plate corner [m].
        pitch_limit: largest |pitch| [rad].
    """

    def __init__(self, layout: Layout, clearance: float, pitch_limit: float = 1.3) -> None:
        self.layout = layout
        self.clearance = clearance
        self.pitch_limit = pitch_limit
        length, width, height, t = layout.bucket
        hw = width / 2 + t
        xs, zs = (-t, length), (-t, height)
        self._corners = np.array([[x, y, z] for x in xs for y in (-hw, hw) for z in zs])
        self.lo = np.array([0.0, 0.0, 0.0])
        self.hi = np.array(layout.domain_hi)
        self.z_max = layout.max_height + height

    def corners(self, position: np.ndarray, pitch: float) -> np.ndarray:
        """World positions of the bucket's 8 outer corners, (8, 3) [m]."""
        return self._corners @ sim.bucket.pitch_rotation(pitch).T + position

    def allows(self, position: np.ndarray, pitch: float) -> bool:
        """Whether the bucket at this pose keeps its clearance everywhere."""
        if abs(pitch) > self.pitch_limit or position[2] > self.z_max:
            return False
        c = self.corners(position, pitch)
        m = self.clearance
        if np.any(c[:, :2] < self.lo[:2] + m) or np.any(c[:, :2] > self.hi[:2] - m) or np.any(c[:, 2] < m):
            return False
        d0, d1 = self.layout.divider_x
        lo_x, hi_x = c[:, 0].min(), c[:, 0].max()
        if hi_x > d0 - m and lo_x < d1 + m and c[:, 2].min() < self.layout.divider_height + m:
            return False
        return True

    def limit(self, position, pitch, velocity, pitch_rate, dt) -> tuple[np.ndarray, float]:
        """The commanded motion, or its largest allowed part (axes dropped in turn), for ``dt``."""
        velocity = np.asarray(velocity, dtype=np.float64)
        options = [(velocity, pitch_rate)]
        for drop in ((3,), (0,), (2,), (1,), (0, 3), (2, 3), (0, 2), (0, 1, 2)):
            v = velocity.copy()
            rate = pitch_rate
            for axis in drop:
                if axis == 3:
                    rate = 0.0
                else:
                    v[axis] = 0.0
            options.append((v, rate))
        for v, rate in options:
            if self.allows(position + dt * v, pitch + dt * rate):
                return v, rate
        return np.zeros(3), 0.0
