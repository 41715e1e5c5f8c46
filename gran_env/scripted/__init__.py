"""Scripted baselines: a heuristic controller per task, reading the env's state (privileged, as a baseline may).

:func:`policy_for` gives the controller of an env's task; each has ``reset()`` (start an
episode) and ``act()`` (the next action in [-1, 1]).
"""

from __future__ import annotations

import gymnasium as gym

from gran_env.scripted.dump import ScriptedExcavator
from gran_env.scripted.level import Leveler
from gran_env.scripted.trench import TrenchExcavator

#: The baseline controller of each task, by ``ExcavationConfig.task`` name.
BASELINES = {"dump": ScriptedExcavator, "trench": TrenchExcavator, "level": Leveler}


def policy_for(env: gym.Env):
    """The scripted baseline of ``env``'s task (:data:`BASELINES`), built on ``env``.

    Raises:
        ValueError: the env's task has no baseline.
    """
    name = env.unwrapped.task.name
    if name not in BASELINES:
        raise ValueError(f"no scripted baseline for task {name!r}; baselines exist for {', '.join(BASELINES)}")
    return BASELINES[name](env)


def run_episode(env: gym.Env, seed: int, policy=None) -> dict:
    """One episode with the task's scripted baseline (or ``policy``): return, length, success, task measures."""
    policy = policy or policy_for(env)
    obs, info = env.reset(seed=seed)
    policy.reset()
    total = 0.0
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy.act())
        total += reward
        steps += 1
        if terminated or truncated:
            break
    keys = env.unwrapped.task.episode_keys
    return {"seed": seed, "return": total, "steps": steps, **{k: info[k] for k in keys},
            "success": bool(info["success"])}  # fmt: skip


__all__ = ["BASELINES", "Leveler", "ScriptedExcavator", "TrenchExcavator", "policy_for", "run_episode"]
