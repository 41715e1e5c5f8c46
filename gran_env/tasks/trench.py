"""The trench task (``GranEnv/Trench``): dig a straight trench and put the spoil over the divider."""

from __future__ import annotations

import numpy as np

from gran_env.rewards import TRENCH_REWARD_TERMS, trench_reward_terms
from gran_env.site import draw_terrain
from gran_env.tasks.base import MASS_GRID, MapGrid, Task, mass_parts


class TrenchTask(Task):
    """Dig a trench of a drawn width, depth and length along x in the middle of the bin.

    The bed is level (gentle noise only). The trench's footprint is a rectangle centred across
    the bin; its target floor lies ``depth`` below the mean height of the footprint at reset.
    The target height field is the bed at reset with the footprint at the floor.

    Measured, with M the trench's soil at reset (its LR mass, centres in the footprint above the
    floor): ``trench_depth_ok``, the fraction of the footprint's heightmap cells within one base
    radius of the floor; ``trench_mass``, the LR mass in the trench's volume now, not in the
    bucket [kg]; ``spoil``, the mass out of the bin and not in the bucket [kg];
    ``trench_error`` = (mean |height - floor| / depth + trench_mass / M + max(0, 1 - spoil / M))
    / 3, 1 at reset and 0 when done. Success: ``trench_depth_ok`` >= 0.9 and at most 10 % of M
    in the trench (left or fallen back) and in the bucket (the error, and so the reward, asks
    for the spoil over the divider as well).

    Args:
        width_range: trench width as a fraction of the bucket's inner width.
        depth_range: depth in base LR radii.
        length_range: length as a fraction of the bin's length.
        x_range: where the trench may lie along the bin, as fractions of its length (the
            bucket, its edge at either end of the trench, fits in the bin).
    """

    name = "trench"
    reward_terms = TRENCH_REWARD_TERMS
    episode_keys = ("trench_depth_ok", "trench_mass", "spoil", "success")
    episode_fields = ("target_heights", "footprint", "floor", "depth", "trench_mass_at_reset")

    def __init__(self, width_range=(0.5, 0.8), depth_range=(2.0, 3.0), length_range=(0.3, 0.45),
                 x_range=(0.36, 0.85)) -> None:  # fmt: skip
        super().__init__()
        for name, (lo, hi) in (("width_range", width_range), ("depth_range", depth_range),
                               ("length_range", length_range), ("x_range", x_range)):  # fmt: skip
            if not 0.0 < lo <= hi:
                raise ValueError(f"TrenchTask.{name} = {(lo, hi)}; expected 0 < low <= high")
        if length_range[1] > x_range[1] - x_range[0] or x_range[1] > 1.0:
            raise ValueError(f"TrenchTask: a trench up to {length_range[1]} of the bin long does not fit in "
                             f"x_range = {x_range} (fractions of the bin's length, at most 1)")  # fmt: skip
        self.width_range, self.depth_range = width_range, depth_range
        self.length_range, self.x_range = length_range, x_range

    def draw_surface(self, layout, rng, config):
        """A level bed (gentle noise, no mounds); then the trench's width, depth, length and start."""
        surface = draw_terrain(layout, rng, 0.0)
        bin_len = layout.bin_x[1] - layout.bin_x[0]
        width = rng.uniform(*self.width_range) * layout.bucket[1]
        self._depth = rng.uniform(*self.depth_range)  # in base radii until the reset knows the radius
        length = rng.uniform(*self.length_range) * bin_len
        lo, hi = self.x_range
        x0 = layout.bin_x[0] + rng.uniform(lo * bin_len, hi * bin_len - length)
        yc = layout.width / 2
        self._footprint = np.array([x0, x0 + length, yc - width / 2, yc + width / 2])
        return surface

    def reset(self, sim, layout, config, grid: MapGrid, heights: np.ndarray) -> None:
        """Fix the floor below the footprint's mean height, the target field and the trench's soil mass."""
        fp = self._footprint
        cells = grid.box(fp[:2], fp[2:])
        depth = self._depth * sim.params.radius
        floor = float(np.mean(heights[cells])) - depth
        target = np.asarray(heights, dtype=np.float64).copy()
        target[cells] = floor
        self.episode = {"target_heights": target, "footprint": fp.copy(), "floor": np.array(floor),
                        "depth": np.array(depth), "trench_mass_at_reset": np.array(0.0)}  # fmt: skip
        self.prepare(sim, layout, config, grid)
        self.episode["trench_mass_at_reset"] = np.array(self._trench_mass(sim))
        if self.episode["trench_mass_at_reset"] <= 0.0:
            raise RuntimeError("the trench's footprint holds no soil above its floor")

    def prepare(self, sim, layout, config, grid: MapGrid) -> None:
        """The footprint's cells (``cells``, (nx, ny) bool) and the base radius."""
        super().prepare(sim, layout, config, grid)
        fp = self.episode["footprint"]
        self.cells = grid.box(fp[:2], fp[2:])
        self._radius = sim.params.radius

    def _trench_mass(self, sim) -> float:
        x, fp = sim.lr.x, self.episode["footprint"]
        inside = (
            (x[:, 0] >= fp[0]) & (x[:, 0] <= fp[1]) & (x[:, 1] >= fp[2]) & (x[:, 1] <= fp[3])
            & (x[:, 2] > self.episode["floor"]) & ~sim.bucket.inside(x)
        )  # fmt: skip
        return float(np.round(sim.lr.mass[inside].sum() * MASS_GRID) / MASS_GRID)

    def measure(self, sim, heights: np.ndarray) -> dict[str, float]:
        """The four masses and the trench's measures (see the class docstring)."""
        masses = mass_parts(sim, self.layout)
        err = heights[self.cells] - float(self.episode["floor"])
        trench_mass = self._trench_mass(sim)
        m0 = float(self.episode["trench_mass_at_reset"])
        spoil = masses["mass_dumped"] + masses["mass_spilled"]
        depth_error = float(np.mean(np.abs(err))) / float(self.episode["depth"])
        return {
            **masses,
            "spoil": spoil,
            "trench_depth_ok": float(np.mean(np.abs(err) <= self._radius)),
            "trench_mass": trench_mass,
            "trench_error": (depth_error + trench_mass / m0 + max(0.0, 1.0 - spoil / m0)) / 3.0,
        }

    def reward(self, before: dict, after: dict, action: np.ndarray) -> tuple[float, dict[str, float]]:
        """Reward terms of :func:`gran_env.rewards.trench_reward_terms`."""
        c = self.config
        terms = trench_reward_terms(
            before, after, action, float(self.episode["trench_mass_at_reset"]), c.error_weight, c.carry_weight,
            c.effort_weight, c.success_bonus, self.success(after) and not self.success(before),
        )  # fmt: skip
        return float(sum(terms.values())), terms

    def success(self, measured: dict) -> bool:
        """The footprint at depth, the trench's soil out of it and out of the bucket."""
        m0 = float(self.episode["trench_mass_at_reset"])
        return (measured["trench_depth_ok"] >= 0.9 and measured["trench_mass"] <= 0.1 * m0
                and measured["mass_in_bucket"] <= 0.1 * m0)  # fmt: skip

    def progress(self, measured: dict) -> float:
        """One minus the trench error, in [0, 1]."""
        return float(np.clip(1.0 - measured["trench_error"], 0.0, 1.0))
