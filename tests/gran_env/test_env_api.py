"""The env against Gymnasium's and stable-baselines3's checkers, seeding, state, vector envs."""

import os
import pickle
import re
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import gran_env  # noqa: F401
import sim
from gran_env.config import ExcavationConfig
from gran_env.excavation_env import ExcavationEnv
from gran_env.rewards import DUMP_REWARD_TERMS

VARIANTS = [
    {},
    {"action_mode": "spatial"},
    {"heightmap_format": "float32"},
    {"action_mode": "spatial", "heightmap_format": "float32"},
]


@pytest.mark.parametrize("kwargs", VARIANTS)
def test_gymnasium_checker_passes_without_warnings(kwargs):
    env = gym.make("GranEnv/Excavate-v0", **kwargs)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in record] == []
    env.close()


@pytest.mark.parametrize("kwargs", VARIANTS)
def test_sb3_checker_passes_without_warnings(kwargs):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("GranEnv/Excavate-v0", **kwargs)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in record] == []
    env.close()


def test_spaces_and_observation_contract(make_env):
    env = make_env()
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (3,) and env.action_space.dtype == np.float32
    assert obs["heightmap"].shape == (1, 64, 64) and obs["heightmap"].dtype == np.uint8
    assert obs["heightmap"].max() > 0
    assert obs["bucket"].shape == (11,) and env.observation_space.contains(obs)
    env2 = make_env(heightmap_format="float32", heightmap_size=40)
    obs2, _ = env2.reset(seed=0)
    assert obs2["heightmap"].shape == (1600,) and obs2["heightmap"].dtype == np.float32


@pytest.mark.slow
def test_same_seed_gives_bit_identical_rollouts(make_env):
    runs = []
    for _ in range(2):
        env = make_env()
        obs, _ = env.reset(seed=7)
        env.action_space.seed(7)
        trace = [obs["heightmap"].copy()]
        rewards = []
        for _ in range(200):
            obs, r, term, trunc, _ = env.step(env.action_space.sample())
            trace.append(obs["heightmap"].copy())
            trace.append(obs["bucket"].copy())
            rewards.append(r)
            if term or trunc:
                break
        runs.append((trace, rewards))
    assert runs[0][1] == runs[1][1]
    for a, b in zip(runs[0][0], runs[1][0], strict=True):
        np.testing.assert_array_equal(a, b)


def test_get_state_set_state_continues_bit_identically(make_env):
    env = make_env()
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, 3).astype(np.float32))
    state = env.unwrapped.get_state()
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in state.values())
    actions = rng.uniform(-1, 1, (15, 3)).astype(np.float32)
    first = [env.step(a) for a in actions]
    env.unwrapped.set_state(state)
    second = [env.step(a) for a in actions]
    for (o1, r1, *_), (o2, r2, *_) in zip(first, second, strict=True):
        assert r1 == r2
        np.testing.assert_array_equal(o1["heightmap"], o2["heightmap"])
        np.testing.assert_array_equal(o1["bucket"], o2["bucket"])


def test_corrupt_state_raises_and_env_survives(make_env):
    env = make_env()
    env.reset(seed=0)
    state = env.unwrapped.get_state()
    for bad in ({}, {**state, "soil": np.array([np.nan, 1.0])}, {**state, "sim_lr_x": state["sim_lr_x"][:, :2]},
                {k: v for k, v in state.items() if k != "sim_hr_x"}):  # fmt: skip
        with pytest.raises(ValueError):
            env.unwrapped.set_state(bad)
    env.step(env.action_space.sample())


def test_measurements_and_elapsed_steps_are_read_only_views(make_env):
    env = make_env()
    _, info = env.reset(seed=0)
    e = env.unwrapped
    assert e.elapsed_steps == 0 and dict(e.measurements) == {k: info[k] for k in e.measurements}
    with pytest.raises(TypeError):
        e.measurements["mass_dumped"] = 1.0
    _, _, _, _, info = env.step(env.action_space.sample())
    assert e.elapsed_steps == 1 and e.measurements["mass_in_bucket"] == info["mass_in_bucket"]


def test_diverged_step_reports_every_reward_term_as_zero(make_env):
    env = make_env()
    env.reset(seed=0)
    env.unwrapped.sim.lr.x[0] = np.nan
    _, reward, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
    assert info["diverged"] and terminated and not truncated and reward == 0.0
    assert info["reward_terms"] == dict.fromkeys(DUMP_REWARD_TERMS, 0.0)


def test_bad_actions_raise_and_env_stays_usable(make_env):
    env = make_env()
    with pytest.raises(Exception, match="reset"):
        env.step(np.zeros(3, dtype=np.float32))
    env.reset(seed=0)
    for bad in (np.zeros(2), np.array([np.nan, 0, 0]), np.array([np.inf, 0, 0]), np.zeros((3, 1))):
        with pytest.raises(ValueError, match="shape|finite"):
            env.unwrapped.step(bad)
    obs, r, *_ = env.step(np.array([5.0, -5.0, 0.0], dtype=np.float32))  # clipped, documented
    assert np.isfinite(r)


def test_presets_set_their_fields_and_given_values_win():
    """``paper`` is the paper's excavator scale in adaptive mode; a value given beside a preset overrides it."""
    paper = ExcavationConfig.from_dict(preset="paper")
    assert (paper.scale, paper.hr_per_lr, paper.adaptive) == (1.0, 20, True)
    assert not ExcavationConfig.from_dict({"adaptive": False}, preset="paper").adaptive
    assert ExcavationConfig.from_dict(preset="fast") == ExcavationConfig()


def test_config_validation_names_the_problem():
    with pytest.raises(ValueError, match="heightmap_sise"):
        gym.make("GranEnv/Excavate-v0", config={"heightmap_sise": 64})
    with pytest.raises(ValueError, match="heightmap_size"):
        gym.make("GranEnv/Excavate-v0", heightmap_size=10)
    with pytest.raises(ValueError, match="action_mode"):
        ExcavationConfig(action_mode="flying")
    with pytest.raises(ValueError, match="grain_update = 'hourly'; allowed 'frame', 'step'"):
        ExcavationConfig(grain_update="hourly")
    with pytest.raises(ValueError, match="preset"):
        gym.make("GranEnv/Excavate-v0", preset="huge")
    with pytest.raises(ValueError, match="unknown preset 'huge'; valid presets: fast, paper"):
        ExcavationConfig.from_dict(preset="huge")
    with pytest.raises(ValueError, match="adaptive_max_mass"):
        ExcavationConfig(adaptive_max_mass=0.5)


def test_the_bucket_keeps_one_base_diameter_from_the_fixed_colliders_in_either_mode():
    """One base diameter plus 5 mm, also in adaptive mode (its particles near the bucket split to the base size)."""
    r = sim.SimParams().radius
    for kw in ({}, {"adaptive": True}, {"adaptive": True, "adaptive_max_mass": 2.0}, {"scale": 0.01, "adaptive": True}):
        env = gym.make("GranEnv/Excavate-v0", **kw)
        assert env.unwrapped.workspace.clearance == pytest.approx(2.0 * r + 0.005), kw
        env.close()


def test_config_accepts_numpy_scalars_and_names_wrong_types():
    env = gym.make("GranEnv/Excavate-v0", heightmap_size=np.int64(40), scale=np.float32(0.05),
                   friction_range=(np.float32(0.6), np.float64(0.8)), adaptive=np.bool_(False))  # fmt: skip
    cfg = env.unwrapped.config
    assert type(cfg.heightmap_size) is int and type(cfg.scale) is float and type(cfg.adaptive) is bool
    assert env.observation_space["heightmap"].shape == (1, 40, 40)
    env.close()
    for key, value, expected in (("control_dt", "0.1", "a number"), ("heightmap_size", 64.0, "an int"),
                                 ("hr_per_lr", True, "an int"), ("dump_weight", None, "a number")):  # fmt: skip
        with pytest.raises(ValueError, match=rf"{key} = {re.escape(repr(value))} \(\w+\); expected {expected}"):
            gym.make("GranEnv/Excavate-v0", **{key: value})
    with pytest.raises(ValueError, match="adaptive"):
        ExcavationConfig(adaptive="yes")


@pytest.mark.slow
def test_mass_bookkeeping_over_random_steps(make_env, plate_distance):
    env = make_env(max_episode_steps=2000)
    obs, info = env.reset(seed=1)
    total0 = info["total_mass"]
    n_hr = info["n_hr"]
    env.action_space.seed(1)
    keys = ("mass_in_bucket", "mass_dumped", "mass_spilled", "mass_in_bed")
    for _ in range(2000):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert sum(info[k] for k in keys) == info["total_mass"]
        assert info["total_mass"] == pytest.approx(total0, rel=1e-12)
        assert info["n_hr"] == n_hr and np.isfinite(r) and not info["diverged"]
        assert sum(info["reward_terms"].values()) == pytest.approx(r, abs=1e-12)
        if term or trunc:
            obs, info = env.reset()
    s = env.unwrapped.sim
    assert np.all(plate_distance(s.bucket, s.lr.x) >= s.lr.radius * 0.99)
    assert np.all(s.lr.x[:, 2] >= s.lr.radius - 1e-9)


def test_pickle_and_async_vector_env():
    env = gym.make("GranEnv/Excavate-v0")
    env2 = pickle.loads(pickle.dumps(env))
    env2.reset(seed=0)
    env2.close()
    env.close()
    vec = gym.make_vec("GranEnv/Excavate-v0", num_envs=2, vectorization_mode="async",
                       vector_kwargs={"context": "spawn"}, num_threads=1)  # fmt: skip
    obs, _ = vec.reset(seed=0)
    assert obs["heightmap"].shape == (2, 1, 64, 64)
    obs, r, term, trunc, _ = vec.step(vec.action_space.sample())
    assert r.shape == (2,)
    vec.close()


def _run_python(code: str, timeout: float = 600.0, **env_vars) -> subprocess.CompletedProcess:
    env = {**os.environ, **env_vars}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env)


def test_async_vector_env_with_the_default_fork_context():
    """The README's ``make_vec(..., vectorization_mode="async", num_threads=1)``: forked workers
    reset and step; the parent never starts numba's thread pool (a GNU OpenMP pool in the parent
    makes a forked child abort)."""
    code = (
        "import gymnasium as gym, gran_env\n"
        "from numba.np.ufunc import parallel\n"
        "v = gym.make_vec('GranEnv/Excavate-v0', num_envs=2, vectorization_mode='async', num_threads=1,"
        " scale=0.05)\n"
        "obs, _ = v.reset(seed=0)\n"
        "assert obs['heightmap'].shape == (2, 1, 64, 64)\n"
        "obs, r, term, trunc, _ = v.step(v.action_space.sample())\n"
        "assert r.shape == (2,)\n"
        "v.close()\n"
        "assert not parallel._is_initialized\n"
        "print('ok')\n"
    )
    res = _run_python(code)
    assert res.returncode == 0 and "fork()" not in res.stderr, res.stderr[-3000:]
    assert res.stdout.strip().endswith("ok")


def test_num_threads_is_applied_at_reset_and_step_not_at_construction():
    code = (
        "import threading, numba, gymnasium as gym, gran_env\n"
        "from numba.np.ufunc import parallel\n"
        "env = gym.make('GranEnv/Excavate-v0', num_threads=1, scale=0.05)\n"
        "assert not parallel._is_initialized, 'the constructor started the thread pool'\n"
        "env.reset(seed=0)\n"
        "assert numba.get_num_threads() == 1, numba.get_num_threads()\n"
        "seen = []\n"
        "def worker():\n"
        "    env.step(env.action_space.sample())\n"
        "    seen.append(numba.get_num_threads())\n"
        "t = threading.Thread(target=worker); t.start(); t.join()\n"
        "assert seen == [1], seen\n"
        "print('ok')\n"
    )
    res = _run_python(code, NUMBA_NUM_THREADS="2")
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.strip().endswith("ok")


@pytest.mark.slow
def test_sb3_subproc_vec_env_and_ppo_smoke():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # the "module:id" form imports gran_env in each worker process, which registers the id
    vec = make_vec_env("gran_env:GranEnv/Excavate-v0", n_envs=2, vec_env_cls=SubprocVecEnv,
                       vec_env_kwargs={"start_method": "spawn"}, env_kwargs={"num_threads": 1})  # fmt: skip
    model = PPO("MultiInputPolicy", vec, n_steps=64, batch_size=64, n_epochs=1, verbose=0, seed=0)
    assert type(model.policy.features_extractor.extractors["heightmap"]).__name__ == "NatureCNN"
    model.learn(total_timesteps=256)
    vec.close()


def test_rgb_render_and_record_video(tmp_path):
    env = gym.make("GranEnv/Excavate-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # a picture, not a blank
    env.close()
    videos = tmp_path / "videos"
    env = gym.wrappers.RecordVideo(gym.make("GranEnv/Excavate-v0", render_mode="rgb_array", max_episode_steps=8),
                                   str(videos), episode_trigger=lambda k: True, disable_logger=True)  # fmt: skip
    env.reset(seed=0)
    done = False
    while not done:
        *_, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    assert list(videos.glob("*.mp4"))


def test_close_is_idempotent_and_render_without_mode_warns(make_env):
    env = make_env()
    env.reset(seed=0)
    with pytest.warns(UserWarning):
        env.unwrapped.render()
    env.close()
    env.close()


def test_human_mode_names_the_extra_when_pygame_is_missing(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "pygame":
            raise ImportError("no pygame")
        return real_import(name, *args, **kwargs)

    env = gym.make("GranEnv/Excavate-v0", render_mode="human")
    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(gym.error.DependencyNotInstalled, match=r"gran-env\[human\]"):
        env.reset(seed=0)
    monkeypatch.undo()
    env.close()


@pytest.mark.slow
def test_adaptive_env_keeps_its_contracts_and_merges(make_env, plate_distance):
    """``adaptive=True``: checker, seeded bit-identical rollouts, mass bookkeeping, no particle
    inside the bucket or the floor, fewer LR particles (under 60 % once the bed rests)."""
    env = make_env(adaptive=True)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in record] == []
    keys = ("mass_in_bucket", "mass_dumped", "mass_spilled", "mass_in_bed")
    runs = []
    for _ in range(2):
        env = make_env(adaptive=True, max_episode_steps=1000)
        obs, info = env.reset(seed=3)
        n0, total0 = env.unwrapped.sim.lr.n, info["total_mass"]
        lr_mass0 = env.unwrapped.sim.lr.mass.sum()
        env.action_space.seed(3)
        trace = []
        for _ in range(150):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            assert sum(info[k] for k in keys) == info["total_mass"]
            assert env.unwrapped.sim.lr.mass.sum() == pytest.approx(lr_mass0, rel=1e-12)
            # the four reported parts are each rounded to the task's 2^-32 kg grid
            assert info["total_mass"] == pytest.approx(total0, abs=4 * 2.0**-32)
            trace.append((obs["heightmap"].copy(), r))
            assert not (term or trunc)
        runs.append(trace)
        s = env.unwrapped.sim
        assert s.lr.n < n0 and max(s.stats()["n_lr_per_level"]) >= 1
        assert np.all(plate_distance(s.bucket, s.lr.x) >= s.lr.radius * 0.99)
        assert np.all(s.lr.x[:, 2] >= s.lr.radius - 1e-9)
    for (h0, r0), (h1, r1) in zip(*runs, strict=True):
        assert np.array_equal(h0, h1) and r0 == r1
    env = make_env(adaptive=True)  # a bucket held still: the resting bed merges
    env.reset(seed=3)
    for _ in range(25):
        env.step(np.zeros(3, dtype=np.float32))
    assert env.unwrapped.sim.lr.n < 0.6 * n0


def _time_left_trace(env, steps):
    """Time-left entries from reset on, and the truncation flags of the steps."""
    obs, _ = env.reset(seed=0)
    left, truncs = [float(obs["bucket"][10])], []
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert not term
        left.append(float(obs["bucket"][10]))
        truncs.append(trunc)
    return left, truncs


def test_time_left_counts_down_to_the_time_limit_of_gym_make():
    env = gym.make("GranEnv/Excavate-v0", max_episode_steps=5, scale=0.05)
    # the limit survives re-making from the spec and pickling
    for e in (env, gym.make(env.spec), pickle.loads(pickle.dumps(env))):
        left, truncs = _time_left_trace(e, 5)
        assert left == pytest.approx([1.0, 0.8, 0.6, 0.4, 0.2, 0.0], abs=1e-6)
        assert truncs == [False] * 4 + [True]
        assert e.unwrapped.episode_steps == 5
        e.close()
    env.close()
    vec = gym.make_vec("GranEnv/Excavate-v0", num_envs=1, vectorization_mode="sync", max_episode_steps=4, scale=0.05)
    assert vec.envs[0].unwrapped.episode_steps == 4
    vec.close()
    env = gym.make("GranEnv/Excavate-v0", scale=0.05)  # the registered limit
    left, _ = _time_left_trace(env, 1)
    assert left[1] == pytest.approx(1.0 - 1 / gran_env.MAX_EPISODE_STEPS)
    env.close()


def test_time_left_of_a_directly_built_env_follows_episode_steps():
    env = ExcavationEnv(scale=0.05, episode_steps=4)
    assert _time_left_trace(env, 4)[0] == pytest.approx([1.0, 0.75, 0.5, 0.25, 0.0], abs=1e-6)
    with pytest.raises(ValueError, match="episode_steps"):
        env.set_episode_steps(0)
    env = gym.make("GranEnv/Excavate-v0", max_episode_steps=-1, scale=0.05, episode_steps=8)  # no TimeLimit
    assert env.unwrapped.episode_steps == 8
    from gran_env.excavation_env import FollowTimeLimit

    with pytest.raises(ValueError, match="ExcavationEnv"):
        FollowTimeLimit(gym.make("CartPole-v1"))


def test_solver_fields_of_the_config_reach_the_simulator(make_env):
    env = make_env(scale=0.05, hr_per_lr=4, sleep_speed=0.03, shock_propagation=1.5, substeps=2)
    env.reset(seed=0)
    p = env.unwrapped.sim.params
    assert (p.sleep_speed, p.shock_propagation, p.substeps) == (0.03, 1.5, 2)
    default = make_env(scale=0.05, hr_per_lr=4)
    default.reset(seed=0)
    assert (default.unwrapped.sim.params.sleep_speed, default.unwrapped.sim.params.shock_propagation) == (0.02, 0.0)
    with pytest.raises(ValueError, match="shock_propagation"):
        make_env(shock_propagation=-1.0)



def test_an_episode_starts_from_a_bed_at_rest(make_env):
    """The reset bed is settled and asleep: with the bucket held above it, 0.3 s later nothing has moved.

    (A close packing left unsettled drops by 2.4-2.7 mm on average in its first 0.3 s and its
    surface by 0.55 base radii RMS; a settled one woken at the reset sags by 0.2-0.55 mm.) The solver
    may reorder the particles, so the heights are compared sorted.
    """
    env = make_env()
    for seed in (0, 1):
        env.reset(seed=seed)
        s = env.unwrapped.sim
        z0, heights0 = np.sort(s.lr.x[:, 2]), env.unwrapped.site_heights()
        assert np.all(s.lr.v == 0.0)
        for _ in range(3):
            env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        drop = np.abs(z0 - np.sort(s.lr.x[:, 2])).max()
        change = np.sqrt(np.mean((env.unwrapped.site_heights() - heights0) ** 2))
        assert drop == 0.0 and change == 0.0, (drop, change)
        assert np.all(s.lr.v == 0.0)


def test_state_of_another_configuration_raises_and_env_survives(make_env):
    env = make_env(scale=0.05, hr_per_lr=4)
    env.reset(seed=0)
    own = env.unwrapped.get_state()
    for other, field in (({"hr_per_lr": 8}, "hr_per_lr"), ({"scale": 0.06, "hr_per_lr": 4}, "scale"),
                         ({"hr_per_lr": 4, "substeps": 3}, "substeps"),
                         ({"hr_per_lr": 4, "shock_propagation": 1.0}, "shock_propagation")):  # fmt: skip
        donor = make_env(**{"scale": 0.05, **other})
        donor.reset(seed=1)
        with pytest.raises(ValueError, match=rf"another configuration: {field}=\S+ in the state, \S+ in this env"):
            env.unwrapped.set_state(donor.unwrapped.get_state())
    for bad in ({k: v for k, v in own.items() if k != "config"}, {**own, "config": np.zeros(3)}):
        with pytest.raises(ValueError, match="config"):
            env.unwrapped.set_state(bad)
    # the env is untouched and still restores its own states; other fields may differ
    assert env.unwrapped.sim.hr.n == 4 * env.unwrapped.sim.lr.n
    env.step(env.action_space.sample())
    env.unwrapped.set_state(own)
    env.step(env.action_space.sample())
    reweighted = make_env(scale=0.05, hr_per_lr=4, dump_weight=1.0, heightmap_size=40)
    reweighted.reset(seed=2)
    reweighted.unwrapped.set_state(own)
    reweighted.step(reweighted.action_space.sample())
    # a value recorded in its field's type: scale=1 and scale=1.0 are the same configuration
    assert ExcavationEnv(scale=1)._state_config() == ExcavationEnv(scale=1.0)._state_config()


def test_reset_rejects_unknown_options_and_lists_the_accepted_ones(make_env):
    env = make_env(scale=0.05)
    for bad in ({"unknown": 1}, {"seed": 3, "mound_height": 0.1}):
        with pytest.raises(ValueError, match=r"unknown option key\(s\) .*accepted option keys: none"):
            env.reset(seed=0, options=bad)
    with pytest.raises(ValueError, match="options must be a dict"):
        env.unwrapped.reset(seed=0, options=[("unknown", 1)])
    obs, info = env.reset(seed=0, options={})
    assert env.observation_space.contains(obs)
    env.reset(seed=0, options=None)


def test_info_is_deterministic_and_timings_are_opt_in(make_env):
    from gymnasium.utils.env_checker import data_equivalence

    from gran_env import excavation_env

    assert not hasattr(excavation_env, "Timings")
    infos = []
    for _ in range(2):
        env = make_env(scale=0.05)
        _, info = env.reset(seed=5)
        env.action_space.seed(5)
        trace = [info]
        for _ in range(3):
            trace.append(env.step(env.action_space.sample())[4])
        infos.append(trace)
    assert all("timings_ms" not in info for info in infos[0])
    assert data_equivalence(infos[0], infos[1], exact=True)
    env = make_env(scale=0.05, report_timings=True)
    _, info = env.reset(seed=5)
    info = env.step(env.action_space.sample())[4]
    timings = info["timings_ms"]
    assert type(timings) is dict and set(timings) == set(excavation_env.STEP_PHASES) > set(sim.PHASES)
    assert timings["total"] > 0 and timings["observation"] > 0 and all(v >= 0 for v in timings.values())
    # the frames' phases and the env's own work add up to no more than the whole step
    assert timings["total"] + timings["task"] + timings["observation"] <= timings["step"]
    with pytest.raises(ValueError, match="report_timings"):
        ExcavationConfig(report_timings=1)


def test_grains_once_per_step_keep_the_lr_run_and_the_heightmap_while_the_bucket_digs_in():
    """grain_update="step": bit-identical LR particles, heightmap within half a base radius RMS of "frame".

    Over the scripted policy's approach, lowering and its first 3 drag steps; once it curls
    and carries a load the grains around the moving bucket differ more (docs/performance.md).
    """
    from gran_env.scripted import ScriptedExcavator

    envs = {g: gym.make("GranEnv/Excavate-v0", grain_update=g, heightmap_format="float32") for g in ("frame", "step")}
    for env in envs.values():
        env.reset(seed=0)
    policy = ScriptedExcavator(envs["frame"])
    radius = envs["frame"].unwrapped.sim.params.radius
    dragged = 0
    for _ in range(40):
        if dragged == 3:
            break
        action = policy.act()
        dragged += policy.phase == "drag"
        (obs_f, *_), (obs_s, *_) = (env.step(action) for env in envs.values())
        sims = [env.unwrapped.sim for env in envs.values()]
        np.testing.assert_array_equal(sims[0].lr.x, sims[1].lr.x)
        rms = float(np.sqrt(np.mean((obs_f["heightmap"] - obs_s["heightmap"]) ** 2)))
        assert rms <= 0.5 * radius, (policy.phase, rms / radius)
    assert policy.phase == "drag" and sims[0].bucket.position[2] < 0.5 * sims[0].domain_hi[2]


@pytest.mark.parametrize("adaptive", [False, True])
def test_reset_frees_the_old_simulator_without_the_garbage_collector(adaptive):
    """No reference cycle keeps a simulator alive (it would hold its arrays until a full collection, and grow RSS)."""
    import gc
    import weakref

    env = gym.make("GranEnv/Excavate-v0", adaptive=adaptive)
    env.reset(seed=0)
    env.step(env.action_space.sample())
    old = weakref.ref(env.unwrapped.sim)
    gc.disable()
    try:
        env.reset(seed=1)
        assert old() is None, "the replaced simulator is only freed by the cyclic garbage collector"
    finally:
        gc.enable()
    env.step(env.action_space.sample())  # the new simulator works
    env.close()


def test_info_carries_the_force_on_the_bucket_and_observe_force_adds_it_to_the_bucket_vector(make_env):
    """Held still over the zone with a scripted load, the bucket reads the load's weight (within 10 %)."""
    from gran_env.excavation_env import BUCKET_OBS, FORCE_OBS, FORCE_SCALE_LOADS
    from gran_env.scripted import ScriptedExcavator

    env = make_env(observe_force=True)
    assert env.observation_space["bucket"].shape == (BUCKET_OBS + FORCE_OBS,)
    obs, info = env.reset(seed=0)
    assert not info["bucket_force"].any() and not info["bucket_torque"].any() and not obs["bucket"][BUCKET_OBS:].any()
    policy = ScriptedExcavator(env)
    while policy.phase != "dump":
        obs, _, _, _, info = env.step(policy.act())
    for _ in range(10):
        obs, _, _, _, info = env.step(np.zeros(3, dtype=np.float32))
    e = env.unwrapped
    b, r = e.sim.bucket, e.sim.params.radius
    q = b.to_body(e.sim.lr.x)
    near = ((q[:, 0] >= -b.thickness - r) & (q[:, 0] <= b.length + 2 * r)
            & (np.abs(q[:, 1]) <= b.width / 2 + b.thickness + 2 * r) & (q[:, 2] >= -b.thickness - 2 * r))  # fmt: skip
    weight = e.sim.lr.mass[near].sum() * e.sim.params.gravity
    assert info["bucket_force"][2] == pytest.approx(-weight, rel=0.1) and weight > 0
    scale = FORCE_SCALE_LOADS * e.task.nominal_load * e.sim.params.gravity
    np.testing.assert_allclose(obs["bucket"][BUCKET_OBS:BUCKET_OBS + 3], info["bucket_force"] / scale, rtol=1e-6)
    assert env.observation_space.contains(obs)
