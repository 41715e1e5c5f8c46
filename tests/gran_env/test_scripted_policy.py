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
@pytest.mark.parametrize("max_mass", [2.0, 16.0])
def test_scripted_policy_succeeds_for_seeds_0_to_9_in_adaptive_mode(max_mass):
    """One merge level (the paper's) and the default four: the bucket digs, carries and tips as in fixed mode."""
    env = gym.make("GranEnv/Excavate-v0", adaptive=True, adaptive_max_mass=max_mass)
    policy = scripted.ScriptedExcavator(env)
    results = [scripted.run_episode(env, seed, policy) for seed in range(10)]
    assert all(r["success"] for r in results), results
    env.close()


def _random_successes(env, seeds) -> int:
    count = 0
    for seed in seeds:
        env.reset(seed=seed)
        env.action_space.seed(seed)
        while True:
            *_, term, trunc, info = env.step(env.action_space.sample())
            if term or trunc:
                break
        count += bool(info["success"])
    return count


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["GranEnv/Trench-v0", "GranEnv/Level-v0"])
def test_each_tasks_baseline_succeeds_on_8_of_seeds_0_to_9_and_random_on_at_most_1(env_id):
    env = gym.make(env_id)
    policy = scripted.policy_for(env)
    assert type(policy) is scripted.BASELINES[env.unwrapped.task.name]
    results = [scripted.run_episode(env, seed, policy) for seed in range(10)]
    assert sum(r["success"] for r in results) >= 8, results
    assert _random_successes(env, range(10)) <= 1
    env.close()


def test_policy_for_names_the_tasks_with_baselines():
    from gran_env.excavation_env import ExcavationEnv
    from gran_env.tasks import DumpTask

    class Moat(DumpTask):
        name = "moat"

    with pytest.raises(ValueError, match="no scripted baseline for task 'moat'"):
        scripted.policy_for(ExcavationEnv(task=Moat()))
    with pytest.raises(ValueError, match="Leveler needs action_mode='spatial'"):
        scripted.Leveler(ExcavationEnv(task="level"))
