import gymnasium as gym
import pytest

import gran_env  # noqa: F401


@pytest.fixture
def make_env():
    envs = []

    def make(**kwargs):
        env = gym.make("GranEnv/Excavate-v0", **kwargs)
        envs.append(env)
        return env

    yield make
    for env in envs:
        env.close()
