"""What every task shares: the interface, the heightmap's cells, the site's mass bookkeeping."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from gran_env.site import Surface

#: Masses are reported as multiples of 1 / MASS_GRID kg (a power of two, so sums are exact).
MASS_GRID = 2.0**32

#: The mass bookkeeping's places, in the order :func:`mass_parts` assigns them.
MASS_PLACES = ("mass_in_bucket", "mass_dumped", "mass_in_bed", "mass_spilled")


@dataclass(frozen=True)
class MapGrid:
    """The observed heightmap's cells: ``nx`` x ``ny`` equal cells over (x0, y0, x1, y1) [m]; axis 0 is x."""

    bounds: tuple[float, float, float, float]
    shape: tuple[int, int]

    @property
    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres as (nx, ny) arrays of x and of y [m]."""
        x0, y0, x1, y1 = self.bounds
        nx, ny = self.shape
        xc = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
        yc = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
        return np.meshgrid(xc, yc, indexing="ij")

    @property
    def cell_area(self) -> float:
        """Area of one cell [m^2]."""
        x0, y0, x1, y1 = self.bounds
        return (x1 - x0) * (y1 - y0) / (self.shape[0] * self.shape[1])

    def box(self, x_range: tuple[float, float], y_range: tuple[float, float]) -> np.ndarray:
        """Mask (nx, ny) of the cells whose centres lie in the box x_range x y_range [m]."""
        x, y = self.centres
        return (x >= x_range[0]) & (x <= x_range[1]) & (y >= y_range[0]) & (y <= y_range[1])


def nominal_load(layout, density: float) -> float:
    """Mass [kg] of a heaped half-full bucket of soil whose particles have ``density`` [kg/m^3]."""
    length, width, height, _ = layout.bucket
    bulk = 0.6 * density  # random close packing of spheres
    return length * width * height * 0.5 * bulk


def mass_parts(sim, layout) -> dict[str, float]:
    """The LR mass [kg] in each of :data:`MASS_PLACES`, and their total, on a 2^-32 kg grid.

    Every LR particle is in exactly one place: in the bucket's inner volume, else in the dump
    zone's footprint (dumped), else in the bin's footprint (bed), else spilled (on the divider,
    beside the zone or in flight outside both). On the grid the four parts add up to the total
    exactly, in any order.
    """
    x, m = sim.lr.x, sim.lr.mass
    in_bucket = sim.bucket.inside(x)
    in_zone = (
        (x[:, 0] >= layout.zone_x[0]) & (x[:, 0] <= layout.zone_x[1])
        & (x[:, 1] >= layout.zone_y[0]) & (x[:, 1] <= layout.zone_y[1])
    )  # fmt: skip
    in_bin = x[:, 0] < layout.bin_x[1]
    place = np.where(in_bucket, 0, np.where(in_zone, 1, np.where(in_bin, 2, 3)))
    parts = np.round(np.bincount(place, weights=m, minlength=4) * MASS_GRID) / MASS_GRID
    masses = {name: float(parts[k]) for k, name in enumerate(MASS_PLACES)}
    masses["total_mass"] = float(parts[0] + parts[1] + parts[2] + parts[3])
    return masses


class Task(ABC):
    """Interface of a task: it shapes the bed, sets the target height field, measures and rewards.

    An episode's reset calls :meth:`draw_surface` (before the site is built), then :meth:`reset`
    with the site and its first heightmap; every step calls :meth:`measure` and :meth:`reward`.
    What the reset fixed lives in :attr:`episode` (plain arrays, so an env state can carry it).
    """

    #: Name the env's ``config.task`` selects the task by.
    name: str = ""
    #: Names of the terms :meth:`reward` returns.
    reward_terms: tuple[str, ...] = ()
    #: The measurements worth keeping per episode (e.g. an evaluation ``Monitor``'s ``info_keywords``).
    episode_keys: tuple[str, ...] = ()
    #: The keys of :attr:`episode`; ``target_heights`` is the target height field, (nx, ny) [m].
    episode_fields: tuple[str, ...] = ("target_heights",)

    def __init__(self) -> None:
        self.episode: dict[str, np.ndarray] = {}
        self.nominal_load = 0.0

    @property
    def target_heights(self) -> np.ndarray:
        """The episode's target height field on the heightmap's cells, (nx, ny) [m]."""
        return self.episode["target_heights"]

    @abstractmethod
    def draw_surface(self, layout, rng: np.random.Generator, config) -> Surface:
        """Draw the episode's bed (and task parameters) from ``rng``; the bed's surface function."""

    @abstractmethod
    def reset(self, sim, layout, config, grid: MapGrid, heights: np.ndarray) -> None:
        """Fix the episode on ``sim`` (whose heightmap on ``grid`` is ``heights``, (nx, ny) [m]) and :meth:`prepare`."""

    def prepare(self, sim, layout, config, grid: MapGrid) -> None:
        """Derive what the measurements need from :attr:`episode` and the site (the nominal load here)."""
        self.layout, self.config, self.grid = layout, config, grid
        self.nominal_load = nominal_load(layout, sim.params.density)

    def restore(self, sim, layout, config, grid: MapGrid, episode: dict[str, np.ndarray]) -> None:
        """Take back an :attr:`episode` (from a saved state) on a restored ``sim``.

        A target height field saved on another heightmap size is resampled to ``grid`` (nearest cell).

        Raises:
            ValueError: ``episode`` lacks one of :attr:`episode_fields`, has another key or a
                non-finite value, or its target height field is not 2-D.
        """
        if set(episode) != set(self.episode_fields):
            raise ValueError(f"{type(self).__name__} episode fields are {sorted(self.episode_fields)}, "
                             f"got {sorted(episode)}")  # fmt: skip
        values = {k: np.array(v, dtype=np.float64) for k, v in episode.items()}
        if not all(np.all(np.isfinite(v)) for v in values.values()):
            raise ValueError(f"{type(self).__name__} episode fields must be finite")
        target = values["target_heights"]
        if target.ndim != 2 or min(target.shape) < 1:
            raise ValueError(f"target_heights must be a (nx, ny) height field, got shape {target.shape}")
        if target.shape != tuple(grid.shape):  # another heightmap size: the nearest saved cell of each cell
            ix = (np.arange(grid.shape[0]) + 0.5) * target.shape[0] // grid.shape[0]
            iy = (np.arange(grid.shape[1]) + 0.5) * target.shape[1] // grid.shape[1]
            values["target_heights"] = target[np.ix_(ix.astype(int), iy.astype(int))]
        self.episode = values
        self.prepare(sim, layout, config, grid)

    @abstractmethod
    def measure(self, sim, heights: np.ndarray) -> dict[str, float]:
        """Quantities the reward, success and ``info`` are built from (``heights``: the heightmap)."""

    @abstractmethod
    def reward(self, before: dict, after: dict, action: np.ndarray) -> tuple[float, dict[str, float]]:
        """The step reward and its terms (which sum to it)."""

    @abstractmethod
    def success(self, measured: dict) -> bool:
        """Whether the episode's goal is reached."""

    @abstractmethod
    def progress(self, measured: dict) -> float:
        """Progress toward the goal in [0, 1] (the bucket vector's entry 9)."""
