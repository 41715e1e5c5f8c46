"""RL Baselines3 Zoo trains PPO on ``GranEnv/Excavate-v0`` from ``hyperparams/ppo.yml``."""

import importlib.util
import pathlib
import subprocess
import sys

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONF = ROOT / "hyperparams" / "ppo.yml"
ENV_ID = "GranEnv/Excavate-v0"


def _train_ppo():
    spec = importlib.util.spec_from_file_location("example_train_ppo", ROOT / "examples" / "train_ppo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_zoo_hyperparams_are_those_of_the_ppo_example_for_every_id():
    import gran_env

    conf = yaml.safe_load(CONF.read_text())
    assert set(conf) == set(gran_env.ENV_IDS) and all(conf[k] == conf[ENV_ID] for k in conf)
    params = dict(conf[ENV_ID])
    assert params.pop("policy") == "MultiInputPolicy"
    assert params.pop("n_envs") == 2  # train_ppo.py --n-envs default
    assert params.pop("n_timesteps") == 100_000
    assert params.pop("env_kwargs") == {"num_threads": 1}
    example = _train_ppo().PPO_HYPERPARAMS
    assert params == example
    assert {k: type(v) for k, v in params.items()} == {k: type(v) for k, v in example.items()}


@pytest.mark.slow  # a training smoke run: the whole suite (CI) runs it
def test_zoo_trains_ppo_from_the_hyperparams_file(tmp_path):
    """A few hundred steps on one env (hyperparams overridden small), no evaluation; the model is saved."""
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--gym-packages", "gran_env", "--env", ENV_ID, "--algo", "ppo",
           "--conf-file", str(CONF), "-n", "256", "-params", "n_envs:1", "n_steps:128", "batch_size:64",
           "n_epochs:1", "--eval-freq", "-1", "-f", str(tmp_path / "logs"), "--seed", "0", "--num-threads", "1",
           "--device", "cpu"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    run = tmp_path / "logs" / "ppo" / "GranEnv-Excavate-v0_1"
    assert (run / "GranEnv-Excavate-v0.zip").stat().st_size > 0
    used = dict(yaml.unsafe_load((run / "GranEnv-Excavate-v0" / "config.yml").read_text()))  # an OrderedDict
    assert used["policy"] == "MultiInputPolicy" and used["n_steps"] == 128
    assert used["env_kwargs"] == {"num_threads": 1} and used["learning_rate"] == 3e-4
    assert list(run.glob("*.monitor.csv")), "the training envs log through Monitor"
