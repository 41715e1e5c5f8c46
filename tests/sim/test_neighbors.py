import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.neighbors import NeighborGrid


def _brute(x, r, margin):
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    reach = r[:, None] + r[None] + margin
    close = d < reach
    np.fill_diagonal(close, False)
    return [set(np.nonzero(row)[0]) for row in close]


def _assert_lists_match_brute_force(grid, x, r, margin):
    n = len(x)
    grid.build(x, r, n, margin)
    expected = _brute(x, r, margin)
    for i in range(n):
        got = grid.nbr[i, : grid.count[i]]
        assert set(got.tolist()) == expected[i]
        assert len(got) == len(set(got.tolist()))  # each neighbour once


@settings(max_examples=15, deadline=None)
@given(st.integers(2, 300), st.integers(0, 2**31 - 1))
def test_lists_match_brute_force_with_unequal_radii(n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.zeros(3), np.array([1.0, 0.8, 0.6])
    r = rng.uniform(0.01, 0.04, n)
    x = rng.uniform(lo - 0.1, hi + 0.1, (n, 3))  # some points outside the gridded box
    margin = 0.01
    _assert_lists_match_brute_force(NeighborGrid(lo, hi, 2 * r.max() + margin, n, 64), x, r, margin)


@settings(max_examples=10, deadline=None)
@given(st.integers(2, 300), st.integers(0, 2**31 - 1), st.floats(0.2, 1.0))
def test_lists_match_brute_force_with_cells_smaller_than_the_reach(n, seed, cell_fraction):
    """A few big points among small ones: each point scans the cells its own reach spans."""
    rng = np.random.default_rng(seed)
    lo, hi = np.zeros(3), np.array([0.6, 0.5, 0.4])
    r = np.where(rng.uniform(size=n) < 0.1, 0.05, 0.02)
    x = rng.uniform(lo - 0.05, hi + 0.05, (n, 3))
    margin = 0.008
    _assert_lists_match_brute_force(NeighborGrid(lo, hi, cell_fraction * (2 * 0.02 + margin), n, 128), x, r, margin)


def test_counting_sort_groups_points_by_cell():
    rng = np.random.default_rng(1)
    n = 500
    x = rng.uniform(0, 1, (n, 3))
    grid = NeighborGrid(np.zeros(3), np.ones(3), 0.1, n, 8)
    grid.sort(x, n)
    cells = grid.cell[grid.order[:n]]
    assert np.all(np.diff(cells) >= 0)
    assert sorted(grid.order[:n].tolist()) == list(range(n))
    assert grid.start[grid.n_cells] == n


def test_overflow_is_reported_not_dropped():
    from sim import SimulationError

    x = np.zeros((20, 3)) + 0.5
    r = np.full(20, 0.05)
    grid = NeighborGrid(np.zeros(3), np.ones(3), 0.2, 20, 8)
    with pytest.raises(SimulationError, match="max_neighbors"):
        grid.build(x, r, 20, 0.0)
