"""The levelling task (``GranEnv/Level``): grade a bed of mounds and hollows to a target plane."""

from __future__ import annotations

import numpy as np

from gran_env.rewards import LEVEL_REWARD_TERMS, level_reward_terms
from gran_env.tasks.base import MapGrid, Task, mass_parts
from sim.params import SimParams


class LevelTask(Task):
    """Grade the bed's middle (the graded area) to a plane, flat or gently sloped along x.

    The bed is the target plane plus a relief of three Gaussian mounds and hollows centred in
    the graded area, with zero mean there and a drawn RMS height. The plane lies a drawn cut
    below the heightmap's mean over the area at reset (so some soil has to leave the area:
    grading to a plane below the ground); the target height field is the plane over the area and
    the bed at reset elsewhere.

    Measured: ``level_rms``, the height RMS error over the area's heightmap cells [m];
    ``level_error``, that over its value at reset; ``spoil``, the mass out of the bin and not in
    the bucket [kg]. Success: ``level_rms`` at most one base LR radius.

    Args:
        relief_rms_range: the relief's RMS height in base LR radii.
        slope_range: largest |slope| of the plane along x; half the episodes are flat.
        cut_range: the plane's depth below the area's mean height at reset, in base LR radii.
        area_x, area_y: the graded area as fractions of the bin's length and width.
    """

    name = "level"
    reward_terms = LEVEL_REWARD_TERMS
    episode_keys = ("level_rms", "spoil", "success")
    episode_fields = ("target_heights", "area", "plane", "level_rms_at_reset")

    def __init__(self, relief_rms_range=(1.6, 2.4), slope_range=0.06, cut_range=(0.5, 1.0), area_x=(0.3, 0.8),
                 area_y=(0.1, 0.9)) -> None:  # fmt: skip
        super().__init__()
        self.relief_rms_range, self.slope_range, self.cut_range = relief_rms_range, slope_range, cut_range
        self.area_x, self.area_y = area_x, area_y

    def _area(self, layout) -> np.ndarray:
        (b0, b1), w = layout.bin_x, layout.width
        return np.array([b0 + self.area_x[0] * (b1 - b0), b0 + self.area_x[1] * (b1 - b0),
                         self.area_y[0] * w, self.area_y[1] * w])  # fmt: skip

    def draw_surface(self, layout, rng, config):
        """The plane (slope, then the relief's three bumps and its RMS) drawn from ``rng``."""
        area = self._area(layout)
        slope = 0.0 if rng.uniform() < 0.5 else rng.uniform(-self.slope_range, self.slope_range)
        size = area[1] - area[0]
        bumps = [(rng.uniform(area[0], area[1]), rng.uniform(area[2], area[3]),
                  rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0), rng.uniform(0.3, 0.45) * size)
                 for _ in range(3)]  # fmt: skip
        rms = rng.uniform(*self.relief_rms_range) * SimParams().radius  # the env's simulators keep it
        x_mid = 0.5 * (area[0] + area[1])

        def relief(x, y):
            h = np.zeros(np.shape(x))
            for cx, cy, amp, sigma in bumps:
                h = h + amp * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma**2))
            return h

        gx, gy = np.meshgrid(np.linspace(area[0], area[1], 64), np.linspace(area[2], area[3], 64), indexing="ij")
        sample = relief(gx, gy)
        mean, spread = float(sample.mean()), float(sample.std())
        gain = rms / max(spread, 1e-9)
        cut = rng.uniform(*self.cut_range) * SimParams().radius
        self._drawn = np.array([cut, slope, x_mid])

        def surface(x, y):
            h = layout.bed_depth + slope * (x - x_mid) + gain * (relief(x, y) - mean)
            return np.clip(h, 0.3 * layout.bed_depth, 2.0 * layout.bed_depth)

        return surface

    def reset(self, sim, layout, config, grid: MapGrid, heights: np.ndarray) -> None:
        """Set the plane's height (``cut`` below the area's mean height) and the target field."""
        area = self._area(layout)
        cells = grid.box(area[:2], area[2:])
        cut, slope, x_mid = self._drawn
        x, _ = grid.centres
        tilt = slope * (x - x_mid)
        z0 = float(np.mean(heights[cells] - tilt[cells])) - cut
        target = np.asarray(heights, dtype=np.float64).copy()
        target[cells] = z0 + tilt[cells]
        rms = float(np.sqrt(np.mean((heights[cells] - target[cells]) ** 2)))
        self.episode = {"target_heights": target, "area": area, "plane": np.array([z0, slope, x_mid]),
                        "level_rms_at_reset": np.array(rms)}  # fmt: skip
        self.prepare(sim, layout, config, grid)

    def prepare(self, sim, layout, config, grid: MapGrid) -> None:
        """The graded area's cells (``cells``, (nx, ny) bool) and the base radius."""
        super().prepare(sim, layout, config, grid)
        area = self.episode["area"]
        self.cells = grid.box(area[:2], area[2:])
        self._radius = sim.params.radius

    def measure(self, sim, heights: np.ndarray) -> dict[str, float]:
        """The four masses, the spoil and the level error (see the class docstring)."""
        masses = mass_parts(sim, self.layout)
        err = heights[self.cells] - self.episode["target_heights"][self.cells]
        rms = float(np.sqrt(np.mean(err**2)))
        return {**masses, "spoil": masses["mass_dumped"] + masses["mass_spilled"], "level_rms": rms,
                "level_error": rms / float(self.episode["level_rms_at_reset"])}  # fmt: skip

    def reward(self, before: dict, after: dict, action: np.ndarray) -> tuple[float, dict[str, float]]:
        """Reward terms of :func:`gran_env.rewards.level_reward_terms`."""
        c = self.config
        terms = level_reward_terms(
            before, after, action, self.nominal_load, c.error_weight, c.spill_weight, c.effort_weight,
            c.success_bonus, self.success(after) and not self.success(before),
        )  # fmt: skip
        return float(sum(terms.values())), terms

    def success(self, measured: dict) -> bool:
        """The height RMS error over the graded area is at most one base radius."""
        return measured["level_rms"] <= self._radius

    def progress(self, measured: dict) -> float:
        """The share of the way from the RMS error at reset to one base radius, in [0, 1]."""
        rms0 = float(self.episode["level_rms_at_reset"])
        return float(np.clip((rms0 - measured["level_rms"]) / max(rms0 - self._radius, 1e-9), 0.0, 1.0))

