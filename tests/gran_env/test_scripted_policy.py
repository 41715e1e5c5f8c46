"""The task is solvable (scripted policy) and not trivial (random policy)."""

import gymnasium as gym
import numpy as np
import pytest

import gran_env  # noqa: F401
from gran_env import scripted


@pytest.mark.slow
def test_scripted_policy_succeeds_for_seeds_0_to_9_and_random_does_not():
    env = gym.make("GranEnv/Excavate-v0")
    policy = scripted.ScriptedExcavator(env)
    results = [scripted.run_episode(env, seed, policy) for seed in range(10)]
    assert all(r["success"] for r in results), results
    random_success = []
    for seed in range(10):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        while True:
            *_, term, trunc, info = env.step(env.action_space.sample())
            if term or trunc:
                break
        random_success.append(info["success"])
    assert not any(random_success)
    assert np.mean([r["mass_dumped"] for r in results]) > 0
    env.close()


@pytest.mark.slow
def test_scripted_policy_succeeds_in_adaptive_mode_with_one_merge_level():
    """adaptive_max_mass=2 (the paper's one merge level) keeps the bucket's clearance small enough to dig."""
    env = gym.make("GranEnv/Excavate-v0", adaptive=True, adaptive_max_mass=2.0)
    policy = scripted.ScriptedExcavator(env)
    results = [scripted.run_episode(env, seed, policy) for seed in range(10)]
    assert all(r["success"] for r in results), results
    env.close()
