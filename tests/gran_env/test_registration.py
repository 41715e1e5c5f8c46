import importlib

import gymnasium as gym

import gran_env


def test_both_ids_make_the_env_with_a_time_limit():
    for env_id in ("GranEnv/Excavate-v0", "gran_env:GranEnv/Excavate-v0"):
        env = gym.make(env_id)
        assert env.spec.max_episode_steps == gran_env.MAX_EPISODE_STEPS
        assert type(env.unwrapped).__name__ == "ExcavationEnv"
        env.close()


def test_registration_is_idempotent():
    importlib.reload(gran_env)
    gran_env._register_envs()
    assert "GranEnv/Excavate-v0" in gym.registry


def test_sim_does_not_import_gymnasium():
    import subprocess
    import sys

    code = "import sys, sim; sim.scenes.build('piling', scale=0.01); assert 'gymnasium' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
