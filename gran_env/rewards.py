"""Reward terms as pure functions of measured quantities (testable without the simulator)."""

from __future__ import annotations

import numpy as np

#: Names of the dump task's reward terms, in the order :func:`dump_reward_terms` returns them.
DUMP_REWARD_TERMS = ("reward_dump", "reward_carry", "reward_spill", "reward_effort", "reward_success",
                     "reward_progress")  # fmt: skip


def dump_reward_terms(before: dict, after: dict, action: np.ndarray, target: float, dump_weight: float,
                      carry_weight: float, spill_weight: float, effort_weight: float, success_bonus: float,
                      reached: bool, progress_weight: float = 0.0) -> dict[str, float]:  # fmt: skip
    """Terms of the dump task's step reward, keyed by :data:`DUMP_REWARD_TERMS` (their sum is the reward).

    With masses normalised by the target mass T:

    - ``reward_dump`` = dump_weight * (dumped' - dumped) / T
    - ``reward_carry`` = carry_weight * (in_bucket' - in_bucket) / T (shaping: what is lifted
      and then dumped nets zero, so the dump term is what pays in the end)
    - ``reward_spill`` = -spill_weight * (spilled' - spilled) / T
    - ``reward_effort`` = -effort_weight * mean(action^2)
    - ``reward_success`` = success_bonus on the step the target is first reached
    - ``reward_progress`` = progress_weight * (load_progress' - load_progress) / T, with
      load_progress = mass in bucket * progress of the bucket toward the zone in [0, 1]
      (potential-based shaping: it changes no optimal policy; off by default)
    """
    inv = 1.0 / target
    values = (
        dump_weight * (after["mass_dumped"] - before["mass_dumped"]) * inv,
        carry_weight * (after["mass_in_bucket"] - before["mass_in_bucket"]) * inv,
        -spill_weight * (after["mass_spilled"] - before["mass_spilled"]) * inv,
        -effort_weight * float(np.mean(np.square(action))),
        success_bonus if reached else 0.0,
        progress_weight * (after["load_progress"] - before["load_progress"]) * inv,
    )
    return dict(zip(DUMP_REWARD_TERMS, values, strict=True))


#: Names of the trench task's reward terms, in the order :func:`trench_reward_terms` returns them.
TRENCH_REWARD_TERMS = ("reward_error", "reward_carry", "reward_effort", "reward_success")


def trench_reward_terms(before: dict, after: dict, action: np.ndarray, trench_mass: float, error_weight: float,
                        carry_weight: float, effort_weight: float, success_bonus: float,
                        reached: bool) -> dict[str, float]:  # fmt: skip
    """Terms of the trench task's step reward, keyed by :data:`TRENCH_REWARD_TERMS` (their sum is the reward).

    With M the soil mass in the trench's volume at reset:

    - ``reward_error`` = error_weight * (trench_error - trench_error'), the trench error being 1
      at reset and 0 for a clean trench at its target depth with its soil over the divider
    - ``reward_carry`` = carry_weight * (in_bucket' - in_bucket) / M (shaping)
    - ``reward_effort`` = -effort_weight * mean(action^2)
    - ``reward_success`` = success_bonus on the step the trench is first done
    """
    values = (
        error_weight * (before["trench_error"] - after["trench_error"]),
        carry_weight * (after["mass_in_bucket"] - before["mass_in_bucket"]) / trench_mass,
        -effort_weight * float(np.mean(np.square(action))),
        success_bonus if reached else 0.0,
    )
    return dict(zip(TRENCH_REWARD_TERMS, values, strict=True))


#: Names of the levelling task's reward terms, in the order :func:`level_reward_terms` returns them.
LEVEL_REWARD_TERMS = ("reward_error", "reward_spill", "reward_effort", "reward_success")


def level_reward_terms(before: dict, after: dict, action: np.ndarray, load: float, error_weight: float,
                       spill_weight: float, effort_weight: float, success_bonus: float,
                       reached: bool) -> dict[str, float]:  # fmt: skip
    """Terms of the levelling task's step reward, keyed by :data:`LEVEL_REWARD_TERMS` (their sum is the reward).

    - ``reward_error`` = error_weight * (level_error - level_error'), the level error being the
      height RMS error over the graded area divided by its value at reset
    - ``reward_spill`` = -spill_weight * (spoil' - spoil) / load: soil carried out of the bin,
      per nominal bucket load
    - ``reward_effort`` = -effort_weight * mean(action^2)
    - ``reward_success`` = success_bonus on the step the bed is first level
    """
    values = (
        error_weight * (before["level_error"] - after["level_error"]),
        -spill_weight * (after["spoil"] - before["spoil"]) / load,
        -effort_weight * float(np.mean(np.square(action))),
        success_bonus if reached else 0.0,
    )
    return dict(zip(LEVEL_REWARD_TERMS, values, strict=True))
