"""Merge and split rules (paper Eq. 1 and 2) and their bookkeeping inside the fixed capacity."""

import numpy as np
import pytest

import sim
from sim.adaptivity import held_of, particles_of
from sim.kernels.adaptivity import (
    BOUNDARY,
    MERGEABLE,
    Columns,
    MergeScratch,
    column_extent,
    compact,
    flag_near,
    may_merge,
    may_split,
    merge_pairs,
    pair_for_merge,
    split_candidates,
    split_particles,
)
from sim.kernels.groups import Colliders, Grid, Neighbors
from sim.state import FLAG_SPLIT, HELD_SLOTS, ParticleState

#: A container far around the test particles, without obstacles or bucket.
_FAR_BOX = Colliders(np.full(3, -10.0), np.full(3, 10.0), np.zeros((0, 6)), False, np.zeros((0, 6)))


def _state(masses, velocities, radii):
    k = len(masses)
    s = ParticleState(2 * k)
    rng = np.random.default_rng(0)
    s.add(rng.random((k, 3)), np.asarray(velocities, float), np.asarray(masses, float), np.asarray(radii, float))
    return s


def _splitting(s, status, n):
    """The rows a pass would split, by the kernels' rule (split_candidates)."""
    out = np.zeros(s.capacity, dtype=np.bool_)
    split_candidates(status, particles_of(s), n, 1.0, out)
    return out


def _all_pairs(s):
    """Neighbour lists (8 slots) in which every live particle of ``s`` lists every other."""
    nbr = np.zeros((s.capacity, 8), dtype=np.int64)
    count = np.zeros(s.capacity, dtype=np.int64)
    for i in range(s.n):
        others = [j for j in range(s.n) if j != i]
        nbr[i, : len(others)] = others
        count[i] = len(others)
    return Neighbors(nbr, count)


def _one_cell(s):
    """A grid of one cell (around ``_FAR_BOX``) holding every live particle of ``s``."""
    return Grid(np.full(3, -10.0), 0.01, np.ones(3, dtype=np.int64), np.array([0, s.n]), np.arange(s.capacity))


def _scratch(s):
    """Merge/split scratch for ``s`` and the neighbour lists of :func:`_all_pairs`."""
    cap, width = s.capacity, 4 * (8 + HELD_SLOTS)
    return MergeScratch(dead=np.zeros(cap, dtype=np.bool_), second_child=np.full(cap, -1, dtype=np.int64),
                        cand=np.zeros(width, dtype=np.int64), touched=np.zeros(width, dtype=np.bool_),
                        load=np.zeros(width), listed=np.zeros(cap, dtype=np.bool_),
                        wall_touched=np.zeros(6, dtype=np.bool_), wall_load=np.zeros(6))  # fmt: skip


def _split(s, n, status, directions, capacity=None):
    """Split the boundary rows among the first ``n`` of ``s`` (base mass 1, cool-down 0.3 s); returns (n, unheld)."""
    return split_particles(particles_of(s), n, _splitting(s, status, n), 1.0, directions, 0.3,
                           s.capacity if capacity is None else capacity, _all_pairs(s), held_of(s), s.held_wall,
                           _FAR_BOX, _one_cell(s), 1.0, _scratch(s))  # fmt: skip


def test_merge_conserves_mass_momentum_and_volume():
    s = _state([1.0, 3.0], [[1.0, 2.0, -1.0], [0.5, -1.0, 2.0]], [0.1, 0.2])
    mass0, mom0 = s.mass[:2].sum(), s.mass[:2] @ s.v[:2]
    com0 = s.mass[:2] @ s.x[:2] / mass0
    vol0 = (s.radius[:2] ** 3).sum()
    partner = np.array([1, 0, -1, -1])
    removed = np.zeros(4, dtype=np.int64)
    k, _ = merge_pairs(particles_of(s), 2, partner, 1.0, 0.3, _all_pairs(s), held_of(s), s.held_wall, _FAR_BOX,
                       _one_cell(s), 1.0, _scratch(s), removed, 0.0)  # fmt: skip
    n = compact((s.x, s.v, s.v_held), (s.mass, s.inv_mass, s.radius, s.cooldown), s.flags, s.level, held_of(s),
                s.held_wall, 2, removed, k)  # fmt: skip
    assert n == 1
    assert s.cooldown[0] == 0.3 and not s.flags[0] & FLAG_SPLIT
    np.testing.assert_allclose(s.mass[0], mass0, rtol=1e-12)
    np.testing.assert_allclose(s.mass[0] * s.v[0], mom0, rtol=1e-12)
    np.testing.assert_allclose(s.x[0], com0, rtol=1e-12)
    np.testing.assert_allclose(s.radius[0] ** 3, vol0, rtol=1e-12)
    assert s.level[0] == 2


@pytest.mark.parametrize("grade, pairs", [(0.0, 1), (8.0, 1), (4.0, 0)])
def test_grading_keeps_a_merge_within_grade_times_the_mass_of_every_touching_particle(grade, pairs):
    """Two mergeable particles of 4 base masses rest on a base particle (not mergeable): merged
    (8 base masses) they are within grade 8 of it but not within grade 4."""
    r4, r1 = 0.05 * 4 ** (1 / 3), 0.05
    s = ParticleState(3)
    s.add(np.array([[0.0, 0.0, r1 + r4], [2 * r4, 0.0, r1 + r4], [0.0, 0.0, 0.0]]), np.zeros((3, 3)),
          np.array([4.0, 4.0, 1.0]), np.array([r4, r4, r1]))  # fmt: skip
    status = np.array([MERGEABLE, MERGEABLE, BOUNDARY], dtype=np.int8)
    neighbors = Neighbors(np.array([[1, 2], [0, 2], [0, 1]]), np.full(3, 2))
    partner = np.zeros(3, dtype=np.int64)
    assert pair_for_merge(particles_of(s), 3, status, neighbors, 16.0, 0.05, np.inf, partner, grade) == pairs
    assert partner.tolist() == ([1, 0, -1] if pairs else [-1, -1, -1])


def test_split_conserves_mass_momentum_energy_and_appends_one_child():
    s = _state([2.0, 1.0], [[1.0, -2.0, 0.5], [0.0, 0.0, 0.0]], [0.126, 0.1])
    mass0, mom0 = s.mass[:2].sum(), s.mass[:2] @ s.v[:2]
    ke0 = 0.5 * s.mass[:2] @ (s.v[:2] ** 2).sum(1)
    status = np.array([BOUNDARY, BOUNDARY, 0, 0], dtype=np.int8)
    u = np.zeros((4, 3))
    u[0] = [0.0, 0.6, 0.8]
    n, _ = _split(s, 2, status, u)
    assert n == 3  # only the heavy particle splits
    assert np.all(s.cooldown[[0, 2]] == 0.3) and np.all(s.flags[[0, 2]] & FLAG_SPLIT) and not s.flags[1] & FLAG_SPLIT
    np.testing.assert_allclose(s.mass[:3].sum(), mass0, rtol=1e-12)
    np.testing.assert_allclose(s.mass[:3] @ s.v[:3], mom0, rtol=1e-12)
    np.testing.assert_allclose(0.5 * s.mass[:3] @ (s.v[:3] ** 2).sum(1), ke0, rtol=1e-12)
    np.testing.assert_allclose(s.radius[0], 0.126 / 2 ** (1 / 3), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(s.x[0] - s.x[2]), 2 * s.radius[0], rtol=1e-12)


def test_a_split_leaves_no_child_lighter_than_the_base_mass():
    """Odd multiples split into whole base masses about their centre of mass; below two base masses nothing splits."""
    s = _state([3.0, 1.5, 5.0], [[0.5, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0]], [0.144, 0.114, 0.171])
    com0 = s.mass[:3, None] * s.x[:3]
    vol0 = s.radius[:3] ** 3
    status = np.array([BOUNDARY] * 3 + [0] * 3, dtype=np.int8)
    u = np.zeros((6, 3))
    u[:, 2] = 1.0
    n, _ = _split(s, 3, status, u)
    assert n == 5  # 1.5 base masses cannot split into two of at least one
    assert sorted(s.mass[[0, 3]]) == [1.0, 2.0] and sorted(s.mass[[2, 4]]) == [2.0, 3.0] and s.mass[1] == 1.5
    for parent, child in ((0, 3), (2, 4)):
        pair = [parent, child]
        np.testing.assert_allclose(s.mass[pair] @ s.x[pair], com0[parent], rtol=1e-12)
        np.testing.assert_allclose((s.radius[pair] ** 3).sum(), vol0[parent], rtol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(s.x[parent] - s.x[child]), s.radius[pair].sum(), rtol=1e-12)
        np.testing.assert_array_equal(s.v[parent], s.v[child])


def test_cool_down_blocks_only_the_change_back():
    mass = np.array([4.0, 4.0, 4.0])
    calm = np.full(3, 1.0)
    cooldown = np.array([0.2, 0.2, -0.1])  # merged / split child, both cooling down; one long done
    flags = np.array([0, FLAG_SPLIT, FLAG_SPLIT], dtype=np.int32)
    # a merged particle may merge on at once but not split back; a split child the other way round
    assert [may_merge(i, calm, cooldown, flags, 0.5) for i in range(3)] == [True, False, True]
    assert [may_split(i, mass, cooldown, flags, 1.0) for i in range(3)] == [False, True, True]
    # and neither without the calm time or the mass
    assert not any(may_merge(i, calm, cooldown, flags, 1.5) for i in range(3))
    assert not any(may_split(i, mass, cooldown, flags, 4.0) for i in range(3))


def test_flag_near_flags_the_rows_within_the_reach_in_cells_of_a_selected_row():
    rng = np.random.default_rng(5)
    dims = np.array([7, 5, 6])
    inv_h = 10.0  # cells of 0.1 m
    # flag_near reads only the grid's geometry (origin, cell size, dims), not its sort
    grid = Grid(np.zeros(3), inv_h, dims, np.zeros(dims.prod() + 1, dtype=np.int64), np.arange(300))
    x = rng.random((300, 3)) * dims / inv_h
    own = np.floor(x * inv_h).astype(int)
    for reach, share in ((0.0, 0.02), (0.05, 0.02), (0.1, 0.01), (0.25, 0.01), (0.1, 0.0)):
        select = rng.random(300) < share
        flags = np.zeros(300, dtype=np.int32)
        cells = np.ones(dims.prod(), dtype=np.uint8)  # scratch: whatever it held does not matter
        flag_near(x, 300, select, reach, grid, cells, np.ones_like(cells), flags, np.int32(8))
        k = int(np.ceil(reach * inv_h))
        expected = (np.abs(own[:, None, :] - own[select][None]).max(axis=2) <= k).any(axis=1)
        np.testing.assert_array_equal(flags == 8, expected)


def test_split_overflow_reports_without_writing():
    s = _state([2.0, 2.0], [[0, 0, 0], [0, 0, 0]], [0.1, 0.1])
    before = s.x.copy()
    status = np.array([BOUNDARY, BOUNDARY, 0, 0], dtype=np.int8)
    n, _ = _split(s, 2, status, np.ones((4, 3)) / np.sqrt(3), capacity=3)
    assert n == -1
    np.testing.assert_array_equal(s.x, before)
    assert MERGEABLE != BOUNDARY


@pytest.mark.parametrize("name", sim.scenes.NAMES)
def test_adaptive_run_conserves_mass_and_momentum_bookkeeping_and_reduces_count(name):
    s = sim.scenes.build(name, adaptive=True, scale=0.2, hr_per_lr=0)
    m0, n0 = s.stats()["total_mass"], s.lr.n
    merges = 0
    for _ in range(90):
        s.step(1)
        st = s.stats()
        merges += st["n_merges"]
        assert st["total_mass"] == pytest.approx(m0, rel=1e-12)
        assert sum(st["n_lr_per_level"].values()) == s.lr.n
        assert np.all(s.lr.x[:, 2] - s.lr.radius >= -1e-12)
        _assert_held_contacts_symmetric(s.state)
    assert merges > 0 and s.lr.n < n0


def _assert_held_contacts_symmetric(st):
    """Every held contact names a live row and is held by both sides at the same distance."""
    for i in range(st.n):
        for slot in range(st.held_count[i]):
            j = st.held_row[i, slot]
            assert 0 <= j < st.n and j != i
            back = np.flatnonzero(st.held_row[j, : st.held_count[j]] == i)
            assert len(back) == 1 and st.held_dist[j, back[0]] == st.held_dist[i, slot]


def test_settled_pile_stays_settled_when_adaptivity_starts():
    """A pile at rest (fixed mode) switched to adaptive: it merges down to under 60 % and stays put.

    Over the last second of 2.5 s the median kinetic energy per particle is that of a base
    particle below 1 cm/s and the angle of repose moved by less than 3 degrees.
    """
    s = sim.scenes.build("piling", adaptive=True, scale=0.2, hr_per_lr=0)
    adaptivity, s.adaptivity = s.adaptivity, None
    s.step(150)
    angle0, n0 = sim.scenes.repose_angle(s), s.lr.n
    s.adaptivity = adaptivity
    merges = 0
    for _ in range(30):  # the calm time runs first, then most of the pile merges at once
        s.step(1)
        merges += s.stats()["n_merges"]
    assert merges > 0.2 * n0
    energy = []
    for _ in range(150):
        s.step(1)
        energy.append(s.kinetic_energy() / s.lr.n)
    assert np.median(energy[-60:]) < 0.5 * s.params.base_mass * 0.01 * 0.01  # a base particle at 1 cm/s
    assert abs(sim.scenes.repose_angle(s) - angle0) < 3.0
    assert s.lr.n < 0.6 * n0


def test_only_sand_calm_for_the_calm_time_merges():
    """The piling column stands still at first, then collapses: nothing merges before the calm time."""
    s = sim.scenes.build("piling", adaptive=True, scale=0.2, hr_per_lr=0)
    calm_frames = int(s.params.adaptive_calm_time / s.params.frame_dt)
    for _ in range(calm_frames - 1):
        s.step(1)
        assert s.stats()["n_merges"] == 0
    assert np.all(s.state.calm[: s.lr.n] < s.params.adaptive_calm_time)
    merged = 0
    for _ in range(60):
        s.step(1)
        merged += s.stats()["n_merges"]
    assert merged > 0


def test_adaptive_mode_is_deterministic_across_threads(threads):
    runs = []
    for k in (1, 2):
        threads(k)
        s = sim.scenes.build("compact_box", adaptive=True, seed=2, scale=0.1, hr_per_lr=0)
        s.step(40)
        runs.append((s.lr.n, s.lr.x.copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_adaptive_params_are_validated():
    with pytest.raises(ValueError, match="adaptive_merge_offset"):
        sim.SimParams(adaptive_merge_offset=0.3, adaptive_split_offset=0.2)
    with pytest.raises(ValueError, match="adaptive"):
        sim.SimParams(adaptive=1)


def test_merge_room_limit_keeps_crowded_pairs_apart():
    """With a tight room limit almost no pair of the dense pack may merge; without one many do."""
    merges = {}
    for room in (0.0, 0.05):
        s = sim.scenes.build("piling", adaptive=True, scale=0.2, hr_per_lr=0, adaptive_merge_room=room)
        total = 0
        for _ in range(90):
            s.step(1)
            total += s.adaptivity.n_merges
        merges[room] = total
    assert merges[0.0] > 10 * max(merges[0.05], 1)


def _weightless_block():
    p = sim.SimParams(gravity=0.0, adaptive=True, adaptive_calm_time=0.0, hr_per_lr=0)
    s = sim.Simulator(p, domain_lo=np.zeros(3), domain_hi=np.full(3, 1.0), capacity=1200)
    cells = np.stack(np.meshgrid(*[np.arange(5)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    s.add_particles(0.3 + 2.0 * np.sqrt(2.0) * p.radius * (cells + basis).reshape(-1, 3))  # fcc, touching
    return s


def test_merges_and_splits_move_no_neighbour():
    """Weightless close-packed block at rest: a merged sphere overlaps the pair's common
    neighbours by half a radius, but every contact it touches is held, so nothing moves."""
    s = _weightless_block()
    before = {tuple(np.round(x, 12)) for x in s.lr.x}
    merges = 0
    for _ in range(20):
        s.step(1)
        merges += s.stats()["n_merges"]
        assert s.kinetic_energy() == 0.0
    assert merges > 10
    unchanged = s.state.level[: s.lr.n] == 0
    after = {tuple(np.round(x, 12)) for x in s.lr.x[unchanged]}
    assert after <= before  # every base particle left is exactly where it started


@pytest.mark.parametrize("name", ["excavator", "piling", "weightless block"])
def test_classifying_only_where_something_moved_matches_a_full_classification(name):
    """A pass reclassifies only particles with something changed near them; forcing a full
    classification every pass gives the same statuses and bit-identical states (in the
    weightless block only merges change anything)."""
    def build():
        if name == "weightless block":
            return _weightless_block()
        return sim.scenes.build(name, scale=0.15, hr_per_lr=0, adaptive=True)

    runs = [build() for _ in range(2)]
    partial = 0
    # the bucket keeps most of the small bed moving for its first 3.3 s, the small pile merges
    # nearly all of its interior within 1.6 s and then changes little: run on past both
    for _ in range({"excavator": 260, "piling": 130}.get(name, 100)):
        runs[1].adaptivity.seed[:] = 1  # every cell changed: classify everything
        before = runs[0].state.n  # the pass classifies the particles alive before it
        for s in runs:
            s.step(1)
        a, b = (s.adaptivity for s in runs)
        n = runs[0].state.n
        ran = b.n_classified > 0  # a pass ran (not every frame has one, and a pass may be skipped)
        # the full classification examines every particle that could split or merge
        assert runs[1].state.n == n and b.n_classified <= before and a.n_skipped == b.n_skipped
        np.testing.assert_array_equal(a.status[:n], b.status[:n])
        np.testing.assert_array_equal(runs[0].state.x[:n], runs[1].state.x[:n])
        # rows renumbered between passes sum their neighbours in another order: equal to rounding
        np.testing.assert_allclose(runs[0].state.surface[:n], runs[1].state.surface[:n], rtol=1e-12, atol=0)
        partial += ran and a.n_classified < b.n_classified
    assert partial >= 3  # the incremental path was exercised


def test_column_extent_is_the_union_of_the_spheres():
    x = np.array([[0.5, 0.5, 0.3], [0.5, 0.5, 0.1], [0.9, 0.1, 0.5]])
    radius = np.array([0.05, 0.05, 0.02])
    tops, bottoms = np.zeros((10, 10)), np.zeros((10, 10))
    column_extent(x, radius, 3, np.zeros(3), Columns(tops, bottoms, 0.1))
    # cell (5, 5) spans [0.5, 0.6]^2: the spheres' centres lie on its corner
    assert tops[5, 5] == pytest.approx(0.35) and bottoms[5, 5] == pytest.approx(0.05)
    assert tops[9, 1] == pytest.approx(0.52) and bottoms[9, 1] == pytest.approx(0.48)
    assert tops[0, 0] == -np.inf and bottoms[0, 0] == np.inf
