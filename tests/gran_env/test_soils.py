"""Soil presets: drawn per episode into the simulator; cohesive cuts stand, dry ones slump to repose."""

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import gran_env  # noqa: F401
import sim
from gran_env.config import KINETIC_FRICTION_RATIO, ExcavationConfig
from gran_env.soils import SOILS
from sim.params import SOLVERS
from sim.scenes import cut_edge, repose_angle, slope_angle, vertical_cut


@pytest.mark.parametrize("soil", sorted(SOILS))
def test_each_soil_draws_its_ranges_into_the_simulator_and_round_trips_the_state(soil):
    env = gym.make("GranEnv/Excavate-v1", soil=soil)
    ranges = env.unwrapped.config.soil_ranges()
    for seed in range(3):
        env.reset(seed=seed)
        p = env.unwrapped.sim.params
        assert ranges["friction_range"][0] <= p.friction_static <= ranges["friction_range"][1]
        assert ranges["cohesion_range"][0] <= p.cohesion <= ranges["cohesion_range"][1]
        assert ranges["density_range"][0] <= p.density <= ranges["density_range"][1]
        assert p.iterations == SOILS[soil].iterations(env.unwrapped.config.solver)
    env.step(env.action_space.sample())
    state = env.unwrapped.get_state()
    other = gym.make("GranEnv/Excavate-v1", soil=soil)
    other.reset(seed=50)
    other.unwrapped.set_state(state)
    assert other.unwrapped.sim.params == env.unwrapped.sim.params
    a = env.action_space.sample()
    np.testing.assert_array_equal(env.step(a)[0]["heightmap"], other.step(a)[0]["heightmap"])
    env.close()
    other.close()


def test_the_default_soil_is_todays_dry_sand_and_ranges_can_be_overridden():
    cfg = ExcavationConfig()
    assert cfg.soil == "dry_sand" and cfg.soil_ranges() == {
        "friction_range": (0.6, 0.9), "cohesion_range": (0.0, 0.0), "density_range": (1400.0, 1900.0)}  # fmt: skip
    clay = dataclasses.replace(cfg, soil="clay", cohesion_range=(1e3, 2e3))
    assert clay.soil_ranges()["cohesion_range"] == (1e3, 2e3)
    assert clay.soil_ranges()["friction_range"] == SOILS["clay"].friction_range
    with pytest.raises(ValueError, match="soil = 'mud'"):
        ExcavationConfig(soil="mud")
    with pytest.raises(ValueError, match="cohesion_range"):
        ExcavationConfig(cohesion_range=(5.0, 1.0))


@pytest.mark.parametrize(("soil", "gauss_seidel", "jacobi"),
                         [("dry_sand", 4, 6), ("gravel", 4, 6), ("moist_sand", 8, 18), ("clay", 8, 18)])  # fmt: skip
def test_the_env_solves_with_gauss_seidel_passes_by_default_and_each_soil_sets_both_counts(soil, gauss_seidel,
                                                                                          jacobi):  # fmt: skip
    assert ExcavationConfig().solver == "gauss_seidel"
    for solver, passes in (("gauss_seidel", gauss_seidel), ("jacobi", jacobi)):
        p = ExcavationConfig(soil=soil, solver=solver).sim_params(0.7, 1650.0)
        assert (p.solver, p.iterations) == (solver, passes)
    with pytest.raises(ValueError, match="solver = 'sor'; allowed 'jacobi', 'gauss_seidel'"):
        ExcavationConfig(solver="sor")


def _soil_params(soil: str, friction: float, cohesion: float, solver: str) -> sim.SimParams:
    return ExcavationConfig(soil=soil, solver=solver).sim_params(friction, 1650.0, cohesion)


def _cut(params, seed):
    return vertical_cut(params, np.random.default_rng(seed), block=0.6, width=1.0, runout=0.8)


@pytest.mark.slow
@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("soil", ["moist_sand", "clay"])
def test_a_vertical_cut_stands_for_2_s_in_the_cohesive_soils(soil, solver):
    """At the weakest end of the preset (least friction and cohesion): the top edge moves < one base radius."""
    s = SOILS[soil]
    for seed in (0, 1):
        cut = _cut(_soil_params(soil, s.friction_range[0], s.cohesion_range[0], solver), seed)
        face = cut.lr.x[:, 0].max()
        edge = cut_edge(cut)
        assert 0.28 <= edge[1] + cut.params.radius <= 0.38  # a face about 0.3 m high
        cut.step(120)  # 2 s
        assert np.linalg.norm(cut_edge(cut) - edge) < cut.params.radius
        assert cut.lr.x[:, 0].max() < face + cut.params.radius


@pytest.mark.slow
@pytest.mark.parametrize("solver", SOLVERS)
def test_a_dry_sand_cut_slumps_to_within_5_degrees_of_the_angle_of_repose_of_a_pile(solver):
    """The mean slump angle of three cuts, against a poured pile of the same sand (mid-range friction)."""
    mu = float(np.mean(SOILS["dry_sand"].friction_range))
    params = _soil_params("dry_sand", mu, 0.0, solver)
    angles = []
    for seed in range(3):
        cut = _cut(params, seed)
        edge = cut_edge(cut)
        cut.step(120)
        assert np.linalg.norm(cut_edge(cut) - edge) > 2 * params.radius  # it slumped
        angles.append(slope_angle(cut, (0.0, 1.4), (0.1, 0.9), bed_x=0.5))
    fields = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    pile = sim.scenes.build("piling", scale=0.3, **fields)
    pile.step(240)
    repose = repose_angle(pile)
    assert 28.0 <= repose <= 38.0
    assert abs(np.mean(angles) - repose) <= 5.0, (angles, repose)
    assert params.friction_kinetic == pytest.approx(KINETIC_FRICTION_RATIO * mu)
