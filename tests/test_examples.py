"""Every example and the main job run end to end with tiny step counts; the README quick start runs."""

import importlib.util
import json
import pathlib
import re
import runpy
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

EXAMPLES = {
    "random_agent.py": ["--episodes", "1", "--steps", "5"],
    "scripted_excavator.py": ["--episodes", "1", "--max-steps", "5"],
    "record_video.py": ["--steps", "4"],
    "train_ppo.py": ["--timesteps", "256", "--n-envs", "1", "--n-steps", "64", "--eval-every", "128",
                     "--eval-episodes", "1", "--no-progress"],  # fmt: skip
    "reproduce_table1.py": ["--frames", "2", "--scale", "0.02"],
    "reproduce_figure1.py": ["--frames", "2", "--scale", "0.02"],
    "reproduce_figure2.py": ["--frames", "2", "--scale", "0.02"],
    # fixed mode: in adaptive mode a held wall distance can keep an LR particle inside a bucket plate
    # (docs/environment.md, Soak run), which the soak counts as a failure
    "soak.py": ["--steps", "30", "--modes", "fixed", "--episode-steps", "15", "--max-hold", "4", "--rss-every", "10"],
}
#: The examples that write a picture, with its option.
PICTURES = {"reproduce_table1.py": "--png", "reproduce_figure1.py": "--png", "reproduce_figure2.py": "--png",
            "soak.py": "--png"}  # fmt: skip


#: examples whose tiny run still takes a minute (training): the slow tier
SLOW_EXAMPLES = {"train_ppo.py"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_EXAMPLES else n for n in sorted(EXAMPLES)]
)
def test_example_runs(name, tmp_path, monkeypatch, capsys):
    args = list(EXAMPLES[name])
    if name == "record_video.py":
        args += ["--out", str(tmp_path / "videos")]
    if name == "train_ppo.py":
        args += ["--out", str(tmp_path / "ppo")]
    png = tmp_path / "picture.png"
    if name in PICTURES:
        args += [PICTURES[name], str(png)]
    if name == "soak.py":
        args += ["--json", str(tmp_path / "soak.json")]
    monkeypatch.setattr(sys, "argv", [name, *args])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(ROOT / "examples" / name), run_name="__main__")
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.strip()
    if name == "record_video.py":
        assert list((tmp_path / "videos").glob("*.mp4"))
    if name == "train_ppo.py":
        assert (tmp_path / "ppo" / "evaluation.json").exists()
    if name in PICTURES:
        assert png.stat().st_size > 0
    if name == "reproduce_table1.py":
        assert "| piling | adaptive |" in out
    if name == "reproduce_figure1.py":
        line = json.loads(next(s for s in out.splitlines() if s.startswith("{")))
        assert set(line["ms_per_frame"]) == {"lr_only", "all_grains", "fixed_hr", "adaptive_hr"}
        assert line["n_lr_mean"]["all_grains"] == 20 * line["n_lr_mean"]["lr_only"]
    if name == "reproduce_figure2.py":
        line = json.loads(next(s for s in out.splitlines() if s.startswith("{")))
        assert set(line["ms_per_frame"]) == {"piling", "compact_box", "excavator"}
    if name == "soak.py":
        report = json.loads((tmp_path / "soak.json").read_text())
        assert report["steps"] == 30 and report["episodes"] == 2 and report["modes"] == ["fixed"]
        assert report["n_failures"] == 0, report["examples"]
        assert [s["step"] for s in report["rss"]] == [0, 10, 20, 30]


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_example_has_help_and_docstring(name):
    text = (ROOT / "examples" / name).read_text()
    assert text.startswith('"""')
    res = subprocess.run([sys.executable, str(ROOT / "examples" / name), "--help"], capture_output=True, text=True)
    assert res.returncode == 0 and "usage" in res.stdout.lower()


def test_main_job_runs_and_writes_a_video(tmp_path):
    """The MP4 is named as ``gymnasium.wrappers.RecordVideo`` names its files, in a folder made for it."""
    out = tmp_path / "videos"
    res = subprocess.run([sys.executable, "-m", "gran_env", "--max-steps", "6", "--out", str(out)],
                         capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "env steps per second" in res.stdout and "dumped" in res.stdout
    video = out / "excavation-episode-0.mp4"
    assert video.stat().st_size > 0 and f"wrote {video}" in res.stdout
    assert [p.name for p in out.iterdir()] == [video.name]


def test_readme_quick_start_runs():
    readme = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks, "the README has Python examples"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})


def _load_example(name):
    spec = importlib.util.spec_from_file_location(f"example_{name[:-3]}", ROOT / "examples" / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_train_ppo_builds_training_and_evaluation_envs_with_the_same_env_kwargs(tmp_path, monkeypatch):
    """The training, periodic-evaluation and final-evaluation envs all get ``--progress-weight``
    (PPO replaced by a stand-in that does not train)."""
    import stable_baselines3
    from stable_baselines3.common import env_util

    train_ppo = _load_example("train_ppo.py")
    made, evaluated = [], []
    real_make_vec_env = env_util.make_vec_env

    def recording_make_vec_env(*args, **kwargs):
        made.append(kwargs.get("env_kwargs"))
        return real_make_vec_env(*args, **kwargs)

    def recording_evaluate(make_policy, episodes, seed0=1000, env_kwargs=None, deterministic=True, env_id=None):
        evaluated.append(env_kwargs)
        return {}

    class StandInPPO:
        def __init__(self, *args, **kwargs):
            pass

        def learn(self, *args, **kwargs):
            return self

        def save(self, path):
            pathlib.Path(f"{path}.zip").write_bytes(b"")

        @classmethod
        def load(cls, path, device=None):
            return cls()

    monkeypatch.setattr(env_util, "make_vec_env", recording_make_vec_env)
    monkeypatch.setattr(stable_baselines3, "PPO", StandInPPO)
    monkeypatch.setattr(train_ppo, "evaluate", recording_evaluate)
    out = tmp_path / "run"
    args = ["--timesteps", "64", "--n-envs", "1", "--eval-episodes", "1", "--no-progress", "--out", str(out)]
    assert train_ppo.main([*args, "--progress-weight", "0.5"]) == 0
    assert made == [{"num_threads": 1, "progress_weight": 0.5}] * 2
    assert evaluated == [{"progress_weight": 0.5}] * 4
    assert json.loads((out / "evaluation.json").read_text())["env_kwargs"] == {"progress_weight": 0.5}
    evaluated.clear()
    assert train_ppo.main([*args, "--evaluate", str(out / "final.zip"), "--progress-weight", "0"]) == 0
    assert evaluated == [{"progress_weight": 0.0}] * 4
    evaluated.clear()
    assert train_ppo.main([*args, "--evaluate", str(out / "final.zip")]) == 0
    assert evaluated == [{}] * 4
    evaluated.clear()
    made.clear()
    assert train_ppo.main([*args, "--env-kwargs", '{"spill_weight": 0.5}', "--progress-weight", "1"]) == 0
    assert made == [{"num_threads": 1, "spill_weight": 0.5, "progress_weight": 1.0}] * 2
    assert evaluated == [{"spill_weight": 0.5, "progress_weight": 1.0}] * 4
    with pytest.raises(SystemExit, match="JSON object"):
        train_ppo.main([*args, "--env-kwargs", "[1]"])


def test_train_ppo_evaluates_through_evaluate_policy_on_episodes_seeded_1000_and_up():
    """``evaluate`` gives each episode its own seed (env reset and action space) and reads the Monitor's records."""
    import gymnasium as gym

    train_ppo = _load_example("train_ppo.py")
    kw = {"max_episode_steps": 3, "num_threads": 1}
    result = train_ppo.evaluate(train_ppo.RandomPolicy, 2, seed0=1000, env_kwargs=kw)
    assert result["episodes"] == 2 and result["mean_steps"] == 3.0
    env = gym.make("GranEnv/Excavate-v0", **kw)
    returns, dumped, spilled, success = [], [], [], []
    for seed in (1000, 1001):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, info = env.step(env.action_space.sample())
            total += reward
            done = terminated or truncated
        returns.append(total)
        dumped.append(info["mass_dumped"])
        spilled.append(info["mass_spilled"])
        success.append(info["success"])
    env.close()
    assert result["mean_return"] == pytest.approx(sum(returns) / 2, abs=1e-9)
    assert result["mean_mass_dumped"] == pytest.approx(sum(dumped) / 2, abs=1e-12)
    assert result["mean_mass_spilled"] == pytest.approx(sum(spilled) / 2, abs=1e-12)
    assert result["success_rate"] == sum(success) / 2


def test_train_ppo_clones_the_scripted_baseline_from_its_demonstrations():
    """The demonstrations are the baseline's actions with their discounted returns-to-go; cloning fits them."""
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import obs_as_tensor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from gran_env.scripted import policy_for

    train_ppo = _load_example("train_ppo.py")
    kw = {"max_episode_steps": 30, "num_threads": 1}
    obs, actions, returns = train_ppo.scripted_demonstrations(1, 0.9, kw)
    assert len(actions) == len(returns) == len(obs["heightmap"]) == 30 and actions.shape[1] == 3
    env = gym.make("GranEnv/Excavate-v0", **kw)  # the same episode again: the same actions and rewards
    first, _ = env.reset(seed=train_ppo.DEMO_SEED)
    controller = policy_for(env)
    assert np.array_equal(first["heightmap"], obs["heightmap"][0])
    rewards = []
    for action in actions:
        assert np.array_equal(controller.act(), action)
        rewards.append(env.step(action)[1])
    env.close()
    np.testing.assert_allclose(returns[:-1] - 0.9 * returns[1:], rewards[:-1], atol=1e-5)
    assert returns[-1] == pytest.approx(rewards[-1], abs=1e-6)

    model = PPO("MultiInputPolicy", DummyVecEnv([lambda: gym.make("GranEnv/Excavate-v0", **kw)]), n_steps=64,
                batch_size=32, seed=0)  # fmt: skip

    def error():
        with torch.no_grad():
            mean = model.policy.get_distribution(obs_as_tensor(obs, model.device)).distribution.mean
        return float(((mean.numpy() - actions) ** 2).mean())

    before = error()
    losses = train_ppo.clone_behaviour(model, (obs, actions, returns), epochs=30, batch_size=16)
    after = error()
    assert losses[-1] < losses[0] and after < 0.75 * before, (losses, before, after)


def test_train_ppo_learning_curve_plots_the_monitor_logs(tmp_path):
    """A PNG from logs with ended episodes (fewer than the mean's window), none from logs without."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor

    train_ppo = _load_example("train_ppo.py")
    env = Monitor(gym.make("GranEnv/Excavate-v0", max_episode_steps=2, num_threads=1), str(tmp_path / "0"))
    png = tmp_path / "curve.png"
    train_ppo.learning_curve(tmp_path, png)
    assert not png.exists()
    for seed in range(3):
        env.reset(seed=seed)
        done = False
        while not done:
            *_, terminated, truncated, _ = env.step(env.action_space.sample())
            done = terminated or truncated
    env.close()
    train_ppo.learning_curve(tmp_path, png)
    assert png.stat().st_size > 0



@pytest.mark.slow
def test_train_ppo_resumes_a_saved_model_and_appends_to_its_logs(tmp_path, monkeypatch, capsys):
    out = tmp_path / "ppo"
    common = ["--n-envs", "1", "--n-steps", "64", "--eval-every", "128", "--eval-episodes", "1", "--no-progress",
              "--env-kwargs", '{"max_episode_steps": 40}', "--out", str(out)]  # fmt: skip
    for extra in (["--timesteps", "128"], ["--timesteps", "128", "--resume", str(out / "final.zip")]):
        monkeypatch.setattr(sys, "argv", ["train_ppo.py", *common, *extra])
        with pytest.raises(SystemExit) as done:
            runpy.run_path(str(ROOT / "examples" / "train_ppo.py"), run_name="__main__")
        assert done.value.code == 0
    capsys.readouterr()
    record = json.loads((out / "evaluation.json").read_text())
    assert record["resumed_from"] == str(out / "final.zip") and record["timesteps"] >= 256
    logs = sorted(p.name for p in (out / "monitor").glob("*.monitor.csv"))
    assert logs == ["0.monitor.csv", "1.monitor.csv"]  # the second leg's worker logs as the next rank
    for log in logs:  # three 40-step episodes in each leg of 128 steps, after the two header lines
        assert len((out / "monitor" / log).read_text().splitlines()) == 2 + 3
