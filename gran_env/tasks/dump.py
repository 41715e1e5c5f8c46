"""The dump task (``GranEnv/Excavate``): dig soil from the bin and dump it into the zone."""

from __future__ import annotations

import numpy as np

from gran_env.rewards import DUMP_REWARD_TERMS, dump_reward_terms
from gran_env.site import draw_terrain
from gran_env.tasks.base import MapGrid, Task, mass_parts


class DumpTask(Task):
    """Dig soil from the bin and dump it into the zone until ``target_loads`` bucket loads are there.

    The bed has random mounds (``config.mound_height``). The masses are :func:`mass_parts`'s
    four places, which add up to the total exactly. The target height field is the bed at
    reset with the target's volume (at bulk density) taken evenly off the bin and laid evenly
    on the zone's footprint.
    """

    name = "dump"
    reward_terms = DUMP_REWARD_TERMS
    episode_keys = ("mass_dumped", "mass_spilled", "success")

    def draw_surface(self, layout, rng, config):
        """The bed with two random mounds and gentle noise (:func:`gran_env.site.draw_terrain`)."""
        return draw_terrain(layout, rng, config.mound_height)

    def reset(self, sim, layout, config, grid: MapGrid, heights: np.ndarray) -> None:
        """Set the target (``target_loads`` nominal loads) and its height field."""
        self.prepare(sim, layout, config, grid)
        volume = self.target / (0.6 * sim.params.density)  # at the bulk density of random close packing
        cell = grid.cell_area
        in_bin = grid.box(layout.bin_x, (0.0, layout.width))
        in_zone = grid.box(layout.zone_x, layout.zone_y)
        target = np.asarray(heights, dtype=np.float64).copy()
        target[in_bin] -= volume / (cell * max(in_bin.sum(), 1))
        target[in_zone] += volume / (cell * max(in_zone.sum(), 1))
        self.episode = {"target_heights": target}

    def prepare(self, sim, layout, config, grid: MapGrid) -> None:
        """The nominal load and the target mass."""
        super().prepare(sim, layout, config, grid)
        self.target = config.target_loads * self.nominal_load

    def measure(self, sim, heights: np.ndarray) -> dict[str, float]:
        """Masses [kg] in the bucket, dumped, in the bed and spilled, their total, and load progress.

        Load progress is the mass in the bucket [kg] times the bucket's progress toward the zone
        in [0, 1]: half its height from the bed to above the divider, half its way from the bin
        to the zone.
        """
        masses = mass_parts(sim, self.layout)
        lay = self.layout
        b = sim.bucket
        lift = lay.divider_height + 0.05
        height = np.clip((b.position[2] - lay.bed_depth) / max(lift - lay.bed_depth, 1e-9), 0.0, 1.0)
        zone_mid = 0.5 * (lay.zone_x[0] + lay.zone_x[1])
        travel = np.clip((b.position[0] - lay.bin_x[0]) / (zone_mid - lay.bin_x[0]), 0.0, 1.0)
        return {"load_progress": masses["mass_in_bucket"] * 0.5 * float(height + travel), **masses,
                "target_mass": self.target}  # fmt: skip

    def reward(self, before: dict, after: dict, action: np.ndarray) -> tuple[float, dict[str, float]]:
        """Reward terms of :func:`gran_env.rewards.dump_reward_terms`."""
        c = self.config
        terms = dump_reward_terms(
            before, after, action, self.target, c.dump_weight, c.carry_weight, c.spill_weight, c.effort_weight,
            c.success_bonus, self.success(after) and not self.success(before), c.progress_weight,
        )  # fmt: skip
        return float(sum(terms.values())), terms

    def success(self, measured: dict) -> bool:
        """Dumped mass reached the target."""
        return measured["mass_dumped"] >= self.target

    def progress(self, measured: dict) -> float:
        """Dumped mass over the target, at most 1."""
        return min(measured["mass_dumped"] / self.target, 1.0)
