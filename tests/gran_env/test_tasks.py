"""The tasks behind the env ids: target channel, checkers, determinism, masses, state, measures."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.utils.env_checker import data_equivalence

import gran_env
from gran_env.config import ExcavationConfig
from gran_env.excavation_env import ExcavationEnv
from gran_env.tasks import MASS_PLACES, TASKS, LevelTask, TrenchTask

TARGET_IDS = ["GranEnv/Excavate-v1", "GranEnv/Trench-v0", "GranEnv/Level-v0"]


@pytest.fixture
def make():
    envs = []

    def build(env_id, **kwargs):
        env = gym.make(env_id, **kwargs)
        envs.append(env)
        return env

    yield build
    for env in envs:
        env.close()


def test_every_id_is_registered_with_its_task():
    assert set(gran_env.ENV_IDS) == {"GranEnv/Excavate-v0", *TARGET_IDS}
    for env_id, task in zip(["GranEnv/Excavate-v0", *TARGET_IDS], ["dump", "dump", "trench", "level"], strict=True):
        env = gym.make(env_id)
        assert env.unwrapped.task.name == task and type(env.unwrapped.task) is TASKS[task]
        assert env.spec.max_episode_steps == gran_env.MAX_EPISODE_STEPS
        env.close()


@pytest.mark.parametrize("env_id", TARGET_IDS)
@pytest.mark.parametrize("fmt", ["uint8", "float32"])
def test_the_second_channel_is_the_target_at_the_heightmaps_scale(make, env_id, fmt):
    env = make(env_id, heightmap_format=fmt, heightmap_size=40)
    obs, _ = env.reset(seed=1)
    e = env.unwrapped
    top = e.layout.max_height
    target = np.clip(e.task.target_heights.T, 0.0, top)
    if fmt == "uint8":
        assert obs["heightmap"].shape == (2, 40, 40) and obs["heightmap"].dtype == np.uint8
        np.testing.assert_array_equal(obs["heightmap"][1], (target / top * 255.0).astype(np.uint8))
    else:
        assert obs["heightmap"].shape == (2 * 40 * 40,)
        np.testing.assert_array_equal(obs["heightmap"][1600:], target.astype(np.float32).ravel())
    assert env.observation_space.contains(obs)


def test_excavate_v0_keeps_one_channel_and_v1_differs_only_by_the_target(make):
    obs0, info0 = make("GranEnv/Excavate-v0").reset(seed=2)
    obs1, info1 = make("GranEnv/Excavate-v1").reset(seed=2)
    assert obs0["heightmap"].shape == (1, 64, 64)
    np.testing.assert_array_equal(obs0["heightmap"][0], obs1["heightmap"][0])
    np.testing.assert_array_equal(obs0["bucket"], obs1["bucket"])
    assert data_equivalence(info0, info1, exact=True)


@pytest.mark.parametrize("env_id", TARGET_IDS)
@pytest.mark.parametrize("fmt", ["uint8", "float32"])
def test_gymnasium_and_sb3_checkers_pass_without_warnings(make, env_id, fmt):
    from stable_baselines3.common.env_checker import check_env

    soil = "clay" if fmt == "uint8" else "gravel"
    env = make(env_id, heightmap_format=fmt, observe_force=fmt == "float32", soil=soil)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
        check_env(env)
    assert [str(w.message) for w in record] == []


@pytest.mark.parametrize("env_id", TARGET_IDS)
def test_same_seed_same_episode_and_the_masses_add_up_exactly(make, env_id):
    runs = []
    for _ in range(2):
        env = make(env_id)
        obs, info = env.reset(seed=5)
        env.action_space.seed(5)
        total = info["total_mass"]
        steps = [(obs, 0.0, info)]
        for _ in range(12):
            obs, reward, _, _, info = env.step(env.action_space.sample())
            assert sum(info[k] for k in MASS_PLACES) == info["total_mass"] == total
            assert sum(info["reward_terms"].values()) == pytest.approx(reward, abs=1e-12)
            assert tuple(info["reward_terms"]) == env.unwrapped.task.reward_terms
            assert info["is_success"] == info["success"]
            steps.append((obs, reward, info))
        runs.append(steps)
    for (o1, r1, i1), (o2, r2, i2) in zip(*runs, strict=True):
        np.testing.assert_array_equal(o1["heightmap"], o2["heightmap"])
        np.testing.assert_array_equal(o1["bucket"], o2["bucket"])
        assert r1 == r2 and data_equivalence(i1, i2, exact=True)


@pytest.mark.parametrize("env_id", TARGET_IDS)
def test_get_state_set_state_continues_bit_identically_with_the_episodes_target(make, env_id):
    env = make(env_id)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    shape = env.action_space.shape
    for _ in range(6):
        env.step(rng.uniform(-1, 1, shape).astype(np.float32))
    state = env.unwrapped.get_state()
    assert all(isinstance(v, np.ndarray) and v.dtype != object for v in state.values())
    actions = rng.uniform(-1, 1, (8, *shape)).astype(np.float32)
    first = [env.step(a) for a in actions]
    other = make(env_id)
    other.reset(seed=99)  # another episode: another bed and target
    other.unwrapped.set_state(state)
    np.testing.assert_array_equal(other.unwrapped.task.target_heights, env.unwrapped.task.target_heights)
    second = [other.step(a) for a in actions]
    for (o1, r1, *_, i1), (o2, r2, *_, i2) in zip(first, second, strict=True):
        assert r1 == r2 and data_equivalence(i1, i2, exact=True)
        np.testing.assert_array_equal(o1["heightmap"], o2["heightmap"])


def test_a_state_of_another_task_raises_and_the_env_survives(make):
    trench, level = make("GranEnv/Trench-v0"), make("GranEnv/Level-v0")
    trench.reset(seed=0)
    level.reset(seed=0)
    with pytest.raises(ValueError, match="task='trench' in the state, 'level' in this env"):
        level.unwrapped.set_state(trench.unwrapped.get_state())
    state = trench.unwrapped.get_state()
    del state["task_floor"]
    with pytest.raises(ValueError, match="episode fields"):
        trench.unwrapped.set_state(state)
    level.step(level.action_space.sample())
    trench.step(trench.action_space.sample())


def test_the_trench_target_is_its_floor_over_the_footprint_and_the_bed_elsewhere(make):
    env = make("GranEnv/Trench-v0")
    _, info = env.reset(seed=4)
    e = env.unwrapped
    ep = e.task.episode
    x0, x1, y0, y1 = ep["footprint"]
    cells = e.grid.box((x0, x1), (y0, y1))
    heights = e.site_heights()
    assert cells.sum() > 20
    np.testing.assert_array_equal(e.task.target_heights[cells], float(ep["floor"]))
    assert float(ep["floor"]) == pytest.approx(heights[cells].mean() - float(ep["depth"]), abs=0.01)
    np.testing.assert_allclose(e.task.target_heights[~cells], heights[~cells], atol=0.01)  # the bed settles a little
    assert 2 * e.sim.params.radius <= float(ep["depth"]) <= 3 * e.sim.params.radius
    assert info["trench_error"] == pytest.approx(1.0, abs=0.02) and info["trench_depth_ok"] < 0.2
    assert info["trench_mass"] == float(ep["trench_mass_at_reset"]) > 0 and not info["success"]


def test_the_level_target_is_a_plane_over_the_area_a_cut_below_the_mean(make):
    env = make("GranEnv/Level-v0")
    _, info = env.reset(seed=6)
    e = env.unwrapped
    ep = e.task.episode
    area = ep["area"]
    cells = e.grid.box(area[:2], area[2:])
    z0, slope, x_mid = ep["plane"]
    x, _ = e.grid.centres
    np.testing.assert_allclose(e.task.target_heights[cells], z0 + slope * (x[cells] - x_mid), atol=1e-12)
    r = e.sim.params.radius
    cut = e.site_heights()[cells].mean() - e.task.target_heights[cells].mean()
    assert 0.4 * r <= cut <= 1.1 * r  # the drawn cut, less what the bed settled since the reset
    assert abs(slope) <= 0.06 and info["level_error"] == pytest.approx(1.0, abs=1e-6)
    assert info["level_rms"] > 1.5 * r and not info["success"]


def test_the_excavate_target_moves_the_target_volume_from_the_bin_to_the_zone(make):
    env = make("GranEnv/Excavate-v1")
    env.reset(seed=0)
    e = env.unwrapped
    heights = e.site_heights()
    change = (e.task.target_heights - heights) * e.grid.cell_area
    volume = e.task.target / (0.6 * e.sim.params.density)
    lay = e.layout
    zone = e.grid.box(lay.zone_x, lay.zone_y)
    assert change[zone].sum() == pytest.approx(volume, rel=1e-3)
    assert change[e.grid.box(lay.bin_x, (0.0, lay.width))].sum() == pytest.approx(-volume, rel=0.05)


def test_task_settings_and_names_are_validated():
    with pytest.raises(ValueError, match="task = 'moat'"):
        ExcavationConfig(task="moat")
    with pytest.raises(ValueError, match="observe_target"):
        ExcavationConfig(observe_target=1)
    with pytest.raises(ValueError, match="does not fit in x_range"):
        TrenchTask(length_range=(0.3, 0.9))
    with pytest.raises(ValueError, match="depth_range"):
        TrenchTask(depth_range=(3.0, 2.0))
    with pytest.raises(TypeError, match="task must be a gran_env.tasks.Task"):
        ExcavationEnv(task=42)
    env = ExcavationEnv(task=LevelTask(relief_rms_range=(3.0, 3.0)), action_mode="spatial", observe_target=True)
    _, info = env.reset(seed=0)
    assert info["level_rms"] > 2.5 * 0.025
    env.close()
