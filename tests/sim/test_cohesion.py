"""Cohesive bonds: they hold a touching pair within their strength and gap, and nothing else."""

import numpy as np
import pytest

import sim


def _pair(cohesion, gap=0.0, speed=0.0, **params):
    """Two base particles side by side along x in zero gravity, ``gap`` [m] apart, separating at ``speed`` each."""
    p = sim.SimParams(cohesion=cohesion, **params)
    s = sim.Simulator(p, domain_lo=np.zeros(3), domain_hi=np.ones(3), capacity=4)
    s.gravity[:] = 0.0
    d = 2 * p.radius + gap
    s.add_particles(np.array([[0.5 - d / 2, 0.5, 0.5], [0.5 + d / 2, 0.5, 0.5]]))
    s.lr.v[0, 0], s.lr.v[1, 0] = -speed, speed
    return s


def _apart(s):
    return float(np.linalg.norm(s.lr.x[1] - s.lr.x[0]) - 2 * s.params.radius)


def test_a_bond_holds_a_separating_pair_and_a_dry_pair_flies_apart():
    dry, wet = _pair(0.0, speed=0.05), _pair(2000.0, speed=0.05)
    dry.step(30)
    wet.step(30)
    assert _apart(dry) == pytest.approx(0.05, rel=1e-6)  # 0.1 m/s for 0.5 s
    assert abs(_apart(wet)) < 1e-3 * wet.params.radius and np.abs(wet.lr.v[:2]).max() < 1e-3
    np.testing.assert_allclose(wet.momentum(), 0.0, atol=1e-12)


def test_a_pull_beyond_the_bonds_strength_breaks_it():
    """A bond of 10 Pa holds 0.025 N over its 5 mm gap: 1.3e-4 J, a tenth of the pair's 1e-3 J at 0.2 m/s apart."""
    weak, strong = _pair(10.0, speed=0.1), _pair(2000.0, speed=0.1)
    weak.step(30)
    strong.step(30)
    assert _apart(weak) > 0.05 and abs(_apart(strong)) < 0.02 * strong.params.radius


def test_only_pairs_within_the_gap_are_bonded():
    p = sim.SimParams()
    near = _pair(2000.0, gap=0.5 * p.cohesion_gap * p.radius)
    far = _pair(2000.0, gap=2.0 * p.cohesion_gap * p.radius)
    near.step(30)
    far.step(30)
    assert abs(_apart(near)) < 0.02 * p.radius  # the last creep of a pair falls asleep
    assert _apart(far) == pytest.approx(2.0 * p.cohesion_gap * p.radius, abs=1e-12)


def test_cohesion_settings_are_validated_and_set_cohesion_keeps_the_simulator_usable():
    with pytest.raises(ValueError, match="cohesion = -1"):
        sim.SimParams(cohesion=-1.0)
    with pytest.raises(ValueError, match="cohesion_gap = 0.5 is out of range"):
        sim.SimParams(cohesion_gap=0.5, neighbor_margin=0.4)
    s = _pair(0.0, speed=0.05)
    with pytest.raises(ValueError, match="cohesion"):
        s.set_cohesion(float("nan"))
    assert s.params.cohesion == 0.0
    s.set_cohesion(2000.0)
    s.step(5)  # the pair touches at the start: bonded from the next substep on
    assert abs(_apart(s)) < 0.01 and s.params.cohesion == 2000.0
