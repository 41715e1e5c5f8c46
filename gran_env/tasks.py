"""Pluggable tasks: what counts as progress, success and spill on an excavation site.

A task measures the site after every env step and turns the change into reward terms. New
tasks (trench digging, levelling to a target height field) subclass :class:`Task` and are
registered as new env ids without touching the env core.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from gran_env.rewards import DUMP_REWARD_TERMS, dump_reward_terms

#: Masses are reported as multiples of 1 / MASS_GRID kg (a power of two, so sums are exact).
MASS_GRID = 2.0**32


class Task(ABC):
    """Interface of a task (see the module docstring)."""

    #: Names of the terms :meth:`reward` returns.
    reward_terms: tuple[str, ...] = ()

    @abstractmethod
    def reset(self, sim, layout, config) -> None:
        """Prepare for a new episode on ``sim``."""

    @abstractmethod
    def measure(self, sim) -> dict[str, float]:
        """Quantities the reward, success and ``info`` are built from."""

    @abstractmethod
    def reward(self, before: dict, after: dict, action: np.ndarray) -> tuple[float, dict[str, float]]:
        """The step reward and its terms (which sum to it)."""

    @abstractmethod
    def success(self, measured: dict) -> bool:
        """Whether the episode's goal is reached."""


class DumpTask(Task):
    """Dig soil from the bin and dump it into the zone until ``target_loads`` bucket loads are there.

    Every LR particle is in exactly one place: in the bucket's inner volume, else in the dump
    zone's footprint (dumped), else in the bin's footprint (bed), else spilled (on the divider,
    beside the zone or in flight outside both). The four masses therefore add up to the total,
    exactly: they are reported on a grid of 2^-32 kg, on which sums are exact in any order.
    """

    reward_terms = DUMP_REWARD_TERMS

    def reset(self, sim, layout, config) -> None:
        """Set the nominal bucket load (inner volume times bulk density) and the target."""
        self.layout = layout
        self.config = config
        length, width, height, _ = layout.bucket
        bulk = 0.6 * sim.params.density  # random close packing of spheres
        self.nominal_load = length * width * height * 0.5 * bulk  # a heaped half-full bucket
        self.target = config.target_loads * self.nominal_load

    def measure(self, sim) -> dict[str, float]:
        """Masses [kg] in the bucket, dumped, in the bed and spilled, their total, and load progress.

        Load progress is the mass in the bucket [kg] times the bucket's progress toward the zone
        in [0, 1]: half its height from the bed to above the divider, half its way from the bin
        to the zone.
        """
        x, m = sim.lr.x, sim.lr.mass
        lay = self.layout
        in_bucket = sim.bucket.inside(x)
        in_zone = (
            (x[:, 0] >= lay.zone_x[0]) & (x[:, 0] <= lay.zone_x[1])
            & (x[:, 1] >= lay.zone_y[0]) & (x[:, 1] <= lay.zone_y[1])
        )  # fmt: skip
        in_bin = x[:, 0] < lay.bin_x[1]
        place = np.where(in_bucket, 0, np.where(in_zone, 1, np.where(in_bin, 2, 3)))
        # on a 2^-32 kg grid: the four parts then add up exactly, in any order
        parts = np.round(np.bincount(place, weights=m, minlength=4) * MASS_GRID) / MASS_GRID
        b = sim.bucket
        lift = lay.divider_height + 0.05
        height = np.clip((b.position[2] - lay.bed_depth) / max(lift - lay.bed_depth, 1e-9), 0.0, 1.0)
        zone_mid = 0.5 * (lay.zone_x[0] + lay.zone_x[1])
        travel = np.clip((b.position[0] - lay.bin_x[0]) / (zone_mid - lay.bin_x[0]), 0.0, 1.0)
        return {
            "load_progress": float(parts[0]) * 0.5 * float(height + travel),
            "mass_in_bucket": float(parts[0]),
            "mass_dumped": float(parts[1]),
            "mass_in_bed": float(parts[2]),
            "mass_spilled": float(parts[3]),
            "total_mass": float(parts[0] + parts[1] + parts[2] + parts[3]),
        }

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
