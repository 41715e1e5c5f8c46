"""Small hand-built scenes with a stated physical expectation."""

import math

import numpy as np
import pytest

import sim
from sim.lattice import close_packing
from sim.params import SOLVERS
from sim.solver import list_capacity
from sim.state import FLAG_ASLEEP


def _box_sim(capacity=200, **kw):
    return sim.Simulator(sim.SimParams(**kw), domain_lo=[0, 0, 0], domain_hi=[2, 2, 1], capacity=capacity)


def test_pre_stabilization_separates_overlap_to_touching_without_velocity():
    s = _box_sim(gravity=0.0, sleep_speed=0.0, stabilization_iterations=1)
    r = s.params.radius
    s.add_particles([[1.0, 1.0, 0.5], [1.0 + 1.2 * r, 1.0, 0.5]])
    s.step(30)
    d = np.linalg.norm(s.lr.x[0] - s.lr.x[1])
    assert d == pytest.approx(2 * r, rel=1e-9)
    assert np.abs(s.lr.v).max() < 1e-12


def test_overlap_without_pre_stabilization_pushes_apart_conserving_momentum():
    s = _box_sim(gravity=0.0, sleep_speed=0.0)
    r = s.params.radius
    s.add_particles([[1.0, 1.0, 0.5], [1.0 + 1.2 * r, 1.0, 0.5]])
    s.step(5)
    assert np.linalg.norm(s.lr.x[0] - s.lr.x[1]) >= 2 * r
    np.testing.assert_allclose(s.momentum(), 0.0, atol=1e-12)


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_shock_propagation_splits_an_overlap_by_height(k):
    """Two equal particles overlapping one above the other, no gravity: with shock propagation k
    the upper one takes the share exp(k dz / d) / (1 + exp(k dz / d)) of the separation, dz their
    height difference and d a base diameter; without it each takes half (momentum kept)."""
    moves = {}
    for shock in (0.0, k):
        s = _box_sim(gravity=0.0, sleep_speed=0.0, iterations=1, substeps=1, relaxation=1.0, shock_propagation=shock)
        r = s.params.radius
        s.add_particles([[1.0, 1.0, 0.5], [1.0, 1.0, 0.5 + 1.5 * r]])
        s.step(1)
        moves[shock] = (0.5 - s.lr.x[0, 2], s.lr.x[1, 2] - (0.5 + 1.5 * r))
    np.testing.assert_allclose(moves[0.0], (0.25 * r, 0.25 * r), rtol=1e-9)
    up = math.exp(k * 1.5 * r / (2 * r))
    np.testing.assert_allclose(moves[k], (0.5 * r / (1 + up), 0.5 * r * up / (1 + up)), rtol=1e-9)


@pytest.mark.parametrize("iterations", [4, 5])
def test_a_particle_wedged_between_two_heavy_ones_stays_between_them(iterations):
    """Between two heavy particles 3.5 r apart a particle of radius r overlaps one or both: it
    settles where the overlaps balance (1.75 r from each) instead of swinging from one contact to
    the other under over-relaxation and leaving through one of them."""
    s = _box_sim(gravity=0.0, sleep_speed=0.0, iterations=iterations, substeps=1)
    r = s.params.radius
    s.add_particles([[1.0, 1.0, 0.5], [1.0 + 1.4 * r, 1.0, 0.5], [1.0 + 3.5 * r, 1.0, 0.5]], mass=[1e3, 1.0, 1e3])
    for _ in range(3):
        s.step(1)
        x = s.lr.x[:3, 0]
        assert x[0] < x[1] < x[2]
        assert abs((x[1] - x[0]) - (x[2] - x[1])) < 0.3 * r


def test_settling_particles_move_apart_without_gaining_speed_for_one_frame():
    """FLAG_SETTLE (set by adaptivity around its changes): the overlap resolves, the particles
    keep their velocities until the frame ends; afterwards contacts make velocity again."""
    from sim.state import FLAG_SETTLE

    s = _box_sim(gravity=0.0, sleep_speed=0.0)
    r = s.params.radius
    s.add_particles([[1.0, 1.0, 0.5], [1.0 + 1.2 * r, 1.0, 0.5]], v=[[0.0, 0.1, 0.0], [0.0, 0.1, 0.0]])
    s.state.flags[:2] |= FLAG_SETTLE
    s.settle_pending = True
    s.step(1)
    assert np.linalg.norm(s.lr.x[0] - s.lr.x[1]) > 1.9 * r  # the overlap was resolved ...
    np.testing.assert_array_equal(s.lr.v, [[0.0, 0.1, 0.0], [0.0, 0.1, 0.0]])  # ... without velocity
    assert not np.any(s.state.flags[:2] & FLAG_SETTLE) and not s.settle_pending
    s.state.x[1, 0] = s.state.x[0, 0] + 1.2 * r  # a new overlap, not settling: pushed apart
    s.step(1)
    assert abs(s.lr.v[0, 0]) > 0.1


def test_settle_brings_a_touching_lattice_to_rest_and_resets_the_clock():
    """A close-packed bed filling a bin rings under gravity at first; settled, it stays put."""
    s = sim.Simulator(sim.SimParams(), domain_lo=[0, 0, 0], domain_hi=[0.5, 0.5, 1.0], capacity=2000)
    r = s.params.radius
    s.add_particles(close_packing([0.0, 0.0, 0.0], [0.5, 0.5, 0.4], r))
    probe = sim.Simulator(sim.SimParams(), domain_lo=[0, 0, 0], domain_hi=[0.5, 0.5, 1.0], capacity=2000)
    probe.add_particles(s.lr.x)
    probe.step(3)
    assert np.linalg.norm(probe.lr.v, axis=1).max() > 0.05  # unsettled, the bed moves
    frames = s.settle()
    assert 15 <= frames < 300  # it rang, then held still for the hold time
    assert s.time == 0.0 and s.frame == 0
    assert np.abs(s.lr.v).max() == 0.0
    np.testing.assert_allclose(s.state.calm[: s.lr.n], 15 * s.params.frame_dt)  # the rest it ended with
    z = s.lr.x[:, 2].copy()
    s.step(30)
    speed = np.linalg.norm(s.lr.v, axis=1)
    assert speed.max() < s.params.sleep_speed
    assert np.abs(s.lr.x[:, 2] - z).max() < 0.01 * r


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_bed_settled_without_waking_stays_where_it_rests_and_a_woken_one_wakes(solver):
    """``settle(wake=False)`` keeps the sleeping particles asleep: 0.3 s later not one has moved.

    Woken (the default), every particle drops the velocity it held back and wakes.
    """
    beds = {}
    for wake in (False, True):
        s = sim.Simulator(sim.SimParams(solver=solver), domain_lo=[0, 0, 0], domain_hi=[0.3, 0.3, 0.6], capacity=1000)
        s.add_particles(close_packing([0.0, 0.0, 0.0], [0.3, 0.3, 0.2], s.params.radius))
        s.settle(wake=wake)
        n = s.lr.n
        assert np.abs(s.lr.v).max() == 0.0 and s.frame == 0
        asleep = s.state.flags[:n] & FLAG_ASLEEP != 0
        if wake:
            assert not asleep.any() and np.abs(s.state.v_held[:n]).max() == 0.0
        else:
            assert asleep.all() and np.abs(s.state.v_held[:n]).max() > 0.0  # the contacts balance it
        beds[wake] = (s, s.lr.x.copy())
    for s, _ in beds.values():
        s.step(18)
    kept, x_kept = beds[False]
    np.testing.assert_array_equal(kept.lr.x, x_kept)
    assert np.abs(kept.lr.v).max() == 0.0


@pytest.mark.parametrize("kw", [{"max_frames": 0}, {"max_frames": 2.5}, {"speed": 0.0}, {"speed": -1.0},
                                {"speed": math.nan}, {"hold": -0.1}, {"hold": math.inf}, {"hold": "1"},
                                {"wake": 1}, {"wake": "no"}])
def test_settle_rejects_bad_arguments_and_keeps_the_simulator_usable(kw):
    s = _box_sim()
    s.add_particles([[1.0, 1.0, 0.3]])
    with pytest.raises(ValueError):
        s.settle(**kw)
    s.step(1)
    assert s.frame == 1


def test_resting_particle_stays_at_rest_on_the_floor():
    s = _box_sim()
    r = s.params.radius
    s.add_particles([[1.0, 1.0, r]])
    s.step(60)
    assert s.lr.x[0, 2] == pytest.approx(r, abs=1e-9)
    assert np.abs(s.lr.v).max() < 1e-9


def test_falling_particle_lands_without_bounce():
    s = _box_sim(sleep_speed=0.0)
    r = s.params.radius
    s.add_particles([[1.0, 1.0, 0.5]])
    s.step(60)
    assert s.lr.x[0, 2] == pytest.approx(r, abs=1e-6)
    assert abs(s.lr.v[0, 2]) < 1e-6


def _block_on_tilted_floor(tilt_deg, mu=0.6):
    s = sim.Simulator(
        sim.SimParams(boundary_friction_static=mu, boundary_friction_kinetic=mu * 0.8),
        domain_lo=[0, 0, 0], domain_hi=[4, 4, 1], capacity=200,
    )  # fmt: skip
    s.add_particles(close_packing([1.8, 1.8, 0.0], [2.1, 2.1, 0.1], s.params.radius))
    a = math.radians(tilt_deg)
    s.gravity[:] = [9.81 * math.sin(a), 0.0, -9.81 * math.cos(a)]  # a tilted world
    x0 = s.lr.x[:, 0].mean()
    s.step(60)
    return s.lr.x[:, 0].mean() - x0


def test_friction_block_stays_below_and_slides_above_atan_mu():
    mu = 0.6
    limit = math.degrees(math.atan(mu))
    stay = _block_on_tilted_floor(limit - 6, mu)
    slide = _block_on_tilted_floor(limit + 6, mu)
    assert abs(stay) < 0.2 * 0.025  # under a fifth of a radius in one second
    assert slide > 0.2  # metres in one second: clearly sliding


@pytest.mark.parametrize("name", sim.scenes.NAMES)
def test_no_particle_leaves_the_container_or_sinks_in_the_floor(name):
    """Also particles asleep from the start (the piling column) stay out of the floor."""
    s = sim.scenes.build(name, scale=0.2, hr_per_lr=0)
    m0, n0 = s.stats()["total_mass"], s.lr.n
    for _ in range(40):
        s.step(1)
        x, r = s.lr.x, s.lr.radius
        assert np.all(x[:, 2] - r >= -1e-12)
        assert np.all(x[:, :2] - r[:, None] >= s.domain_lo[:2] - 1e-12)
        assert np.all(x[:, :2] + r[:, None] <= s.domain_hi[:2] + 1e-12)
    assert s.lr.n == n0 and s.stats()["total_mass"] == m0


@pytest.mark.parametrize(("speed", "adaptive"), [(0.5, False), (1.0, False), (0.5, True), (1.0, True)])
def test_bucket_dragged_through_bed_leaves_no_particle_inside_a_plate(speed, adaptive, plate_distance):
    """Also in adaptive mode, where split children hold their parents' larger distances to the floor."""
    s = sim.scenes.build("excavator", scale=0.2, adaptive=adaptive)
    s.controller = None
    b = s.bucket
    b.set_pose([0.15, s.domain_hi[1] / 2, 0.16], -0.2)  # clear of the wall and the floor
    b.set_velocity([speed, 0.0, 0.0], 0.3)
    n0, m0 = s.lr.n, s.stats()["total_mass"]
    inside_plate = 0
    for _ in range(int(0.25 / speed * 60)):  # stays clear of the divider wall
        s.step(1)
        phi = plate_distance(b, s.lr.x)
        inside_plate += int(np.sum(phi < s.lr.radius * 0.99))
        assert np.all(s.lr.x[:, 2] - s.lr.radius >= -1e-12)
    assert inside_plate == 0
    if adaptive:  # merges and splits change the count, never the mass
        assert s.stats()["total_mass"] == pytest.approx(m0, rel=1e-12)
    else:
        assert s.lr.n == n0 and s.stats()["total_mass"] == m0
    assert np.any(b.inside(s.lr.x)), "the bucket should have scooped some particles"


def test_non_finite_state_raises_simulation_error_and_object_survives():
    s = _box_sim()
    s.add_particles([[1.0, 1.0, 0.5]])
    s.state.v[0, 0] = np.inf
    with pytest.raises(sim.SimulationError, match="non-finite"):
        s.step(1)
    with pytest.raises(ValueError):
        s.step(0)


@pytest.mark.parametrize("solver", SOLVERS)
def test_snapshot_restore_continues_bit_identically(solver):
    s = sim.scenes.build("excavator", scale=0.1, solver=solver)
    s.step(10)
    snap = s.snapshot()
    s.step(10)
    ref = s.lr.x.copy()
    s.restore(snap)
    s.step(10)
    np.testing.assert_array_equal(s.lr.x, ref)
    with pytest.raises(ValueError):
        s.restore({"lr_n": np.array(1)})


def _settled_bed(**overrides):
    """The excavator scene's settled bed at 0.2 scale, the bucket parked high above it."""
    s = sim.scenes.build("excavator", scale=0.2, hr_per_lr=0, **overrides)
    s.controller = None
    s.bucket.set_pose([s.domain_hi[0] / 2, s.domain_hi[1] / 2, s.domain_hi[2] - 0.2], 0.0)
    s.bucket.set_velocity([0.0, 0.0, 0.0], 0.0)
    return s


def test_a_resting_bed_freezes_and_rests_where_it_rests_unfrozen():
    """Freezing skips the work of particles that would repeat their substep: the bed ends the same."""
    frozen_bed, plain_bed = _settled_bed(), _settled_bed(rest_tolerance=0.0)
    fractions = []
    for _ in range(60):
        frozen_bed.step(1)
        plain_bed.step(1)
        fractions.append(frozen_bed.solver.contacts.frozen[: frozen_bed.lr.n].mean())
    assert np.median(fractions) > 0.5, fractions
    assert plain_bed.solver.contacts.frozen[: plain_bed.lr.n].max() == 0
    r = frozen_bed.params.radius
    a, b = frozen_bed.lr.x, plain_bed.lr.x  # the two solvers order their particles differently
    nearest = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2).min(axis=1)
    assert nearest.max() < 0.05 * r


def test_a_grain_dropped_on_a_frozen_bed_lands_on_it():
    """Particles near a moving one thaw: a dropped particle comes to rest on the bed, not in it."""
    s = _settled_bed()
    for _ in range(30):
        s.step(1)
    assert s.solver.contacts.frozen[: s.lr.n].mean() > 0.5
    bed = s.lr.x.copy()
    r = s.params.radius
    top = bed[np.argmax(bed[:, 2])]
    s.add_particles(np.array([[top[0], top[1], top[2] + 6 * r]]))
    for _ in range(90):
        s.step(1)
    x = s.lr.x
    # the solver reorders particles: the dropped one is the one far from every place of the bed
    far = np.linalg.norm(x[:, None, :] - bed[None, :, :], axis=2).min(axis=1)
    k = int(np.argmax(far))
    others = np.arange(s.lr.n) != k
    gaps = np.linalg.norm(x[others] - x[k], axis=1) - (s.lr.radius[others] + r)
    assert gaps.min() > -0.1 * r  # resting on the bed, not sunk into it
    assert x[k, 2] > top[2] + 0.5 * r  # on top
    assert np.all(far[others] < 0.5 * r)  # the bed took the landing without being stirred
    assert np.linalg.norm(s.lr.v[k]) < s.params.sleep_speed


def test_adaptive_lists_hold_a_merged_particle_buried_in_base_ones():
    """The lists are sized for the largest particle: one of 16 base masses among base ones that overlap it (as
    merges leave them, held) lists all of them (more than the 40 of ``max_neighbors``) instead of overflowing."""
    p = sim.SimParams(adaptive=True, adaptive_max_mass=16.0)
    r, big = p.radius, p.max_radius
    assert list_capacity(sim.SimParams(), p.radius) == 40  # fixed mode: the setting itself
    assert list_capacity(p, big) == math.ceil(((big + 1.4 * r) / r) ** 3)
    s = sim.Simulator(p, domain_lo=np.zeros(3), domain_hi=np.full(3, 0.6), capacity=4000, max_radius=big)
    lattice = close_packing([0.05, 0.05, 0.0], [0.55, 0.55, 0.5], r)
    centre = np.array([0.3, 0.3, 0.25])
    lattice = lattice[np.linalg.norm(lattice - centre, axis=1) >= 1.5 * r]  # a hole the big one fills and overlaps
    x = np.vstack([centre, lattice])
    masses = np.r_[16.0, np.ones(len(lattice))] * p.base_mass
    s.add_particles(x, radius=np.r_[big, np.full(len(lattice), r)], mass=masses)
    st = s.state
    s.grid.build(st.x, st.radius, st.n, s.solver.margin)  # the simulator's lists, at these positions
    count = int(s.grid.neighbors().count[0])
    gaps = np.linalg.norm(x - centre, axis=1) - st.radius[: st.n] - big
    assert count > 40 and count == np.count_nonzero(gaps < s.solver.margin) - 1
    s.step(1)  # and the solver runs with them
    assert np.all(np.isfinite(s.lr.x))
