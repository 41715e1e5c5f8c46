"""The Gauss-Seidel solve (``SimParams.solver = "gauss_seidel"``, :mod:`sim.kernels.sweep`)."""

import numpy as np
import pytest

import sim
from sim.kernels.sweep import order_slabs
from sim.sweep import MAX_SLABS


def _column(solver, iterations):
    """20 touching particles stacked on the floor, falling at 1 m/s: one substep presses them together."""
    p = sim.SimParams(solver=solver, iterations=iterations, substeps=1, sleep_speed=0.0)
    s = sim.Simulator(p, domain_lo=[0, 0, 0], domain_hi=[1, 1, 2], capacity=20)
    r = p.radius
    s.add_particles([[0.5, 0.5, r + 2.0 * r * k] for k in range(20)], v=np.tile([0.0, 0.0, -1.0], (20, 1)))
    return s


def _worst_overlap(s):
    z = np.sort(s.lr.x[:, 2])
    return max(float(2 * s.params.radius - np.diff(z).min()), 0.0)


@pytest.mark.parametrize("iterations", [2, 3, 4])
def test_gauss_seidel_leaves_less_overlap_than_jacobi_in_twice_the_passes(iterations):
    """In place, the floor's push climbs the falling column within a pass; Jacobi's one contact a pass."""
    worst = {}
    for solver, passes in (("jacobi", 2 * iterations), ("gauss_seidel", iterations)):
        s = _column(solver, passes)
        s.step(1)
        worst[solver] = _worst_overlap(s)
    assert 0.0 < worst["gauss_seidel"] < worst["jacobi"], worst


@pytest.mark.parametrize("adaptive", [False, True])
def test_slabs_keep_every_contact_within_one_slab_or_two_neighbouring_ones(adaptive):
    """Also the held contacts of adaptive mode (merged and split particles)."""
    s = sim.scenes.build("excavator", scale=0.1, hr_per_lr=0, solver="gauss_seidel", adaptive=adaptive)
    s.step(40 if adaptive else 10)
    s.substep()  # the lists and slabs of the current particles (a pass may have changed them)
    if adaptive:
        assert s.state.held_count[: s.lr.n].sum() > 0
    sv, n = s.solver, s.lr.n
    slab, start, order, count = sv.sweep.slab, sv.sweep.start, sv.sweep.order, sv.sweep.count
    assert 3 <= count <= MAX_SLABS
    c = sv.contacts
    for i in range(n):
        partners = c.row[i, : c.count[i]]
        assert np.all(np.abs(slab[partners] - slab[i]) <= 1)
    members = [order[start[k] : start[k + 1]] for k in range(count)]
    assert sorted(np.concatenate(members).tolist()) == list(range(n))  # each particle once
    assert all(np.all(np.diff(m) > 0) for m in members)  # ascending within a slab
    xb = sv.build_positions()[:, 0]
    assert all(xb[a].max() <= xb[b].min() for a, b in zip(members, members[1:], strict=False) if len(a) and len(b))


def test_slab_count_is_capped():
    s = sim.scenes.build("excavator", scale=0.1, hr_per_lr=0, solver="gauss_seidel")
    s.step(1)
    sv, n = s.solver, s.lr.n
    slab, start, order, widest = (
        np.zeros(n, dtype=np.int64),
        np.zeros(3, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
        np.zeros(n),
    )
    assert order_slabs(sv.build_positions(), n, sv.contacts, 2, slab, start, order, widest) == 2
    assert set(slab[:n].tolist()) == {0, 1} and start[2] == n


@pytest.mark.parametrize("adaptive", [False, True])
def test_gauss_seidel_is_bit_identical_with_one_and_two_threads(adaptive, threads):
    runs = []
    for k in (1, 2):
        threads(k)
        s = sim.scenes.build("excavator", seed=3, scale=0.1, adaptive=adaptive, solver="gauss_seidel")
        s.step(40)
        runs.append(s.snapshot())
    for key in runs[0]:
        np.testing.assert_array_equal(runs[0][key], runs[1][key], err_msg=key)


@pytest.mark.parametrize("bad", [np.inf, np.nan])
def test_a_non_finite_state_makes_one_slab_raises_and_the_simulator_goes_on_from_a_snapshot(bad):
    s = sim.Simulator(sim.SimParams(solver="gauss_seidel"), domain_lo=[0, 0, 0], domain_hi=[2, 2, 1], capacity=10)
    s.add_particles([[0.5 + 0.1 * k, 1.0, 0.5] for k in range(8)])
    s.step(2)
    snap = s.snapshot()
    s.state.x[3, 0] = bad
    s.invalidate_neighbors()
    with pytest.raises(sim.SimulationError, match="non-finite"):
        s.step(1)
    assert s.solver.sweep.count == 1
    s.restore(snap)
    s.step(2)
    assert np.all(np.isfinite(s.lr.x)) and s.solver.sweep.count > 1


def test_an_unknown_solver_is_refused_by_name():
    with pytest.raises(ValueError, match=r"SimParams.solver = 'sor'; allowed 'jacobi', 'gauss_seidel'"):
        sim.SimParams(solver="sor")
