"""Held contacts (sim.kernels.held): symmetric bookkeeping, opening overlaps, ending gaps."""

import numpy as np
import pytest

from sim.kernels.groups import Held
from sim.kernels.held import forget_held, hold, permute_held, update_held
from sim.state import HELD_SLOTS


def _held(cap):
    """No held contacts for ``cap`` particles."""
    return Held(np.zeros(cap, dtype=np.int64), np.zeros((cap, HELD_SLOTS), dtype=np.int64), np.zeros((cap, HELD_SLOTS)))


def test_held_overlap_only_opens_and_a_gap_ends_when_the_pair_parts():
    x = np.array([[0.0, 0.0, 0.0], [0.015, 0.0, 0.0], [0.0, 0.06, 0.0]])
    radius = np.full(3, 0.01)
    v = np.zeros((3, 3))
    held = _held(3)
    count, row, dist = held.count, held.row, held.dist
    assert hold(0, 1, 0.015, held)  # overlap: natural distance 0.02
    assert hold(0, 2, 0.06, held)  # gap: a neighbour that leaned on a bigger particle
    x[1, 0] = 0.017  # the overlap opens a little
    update_held(x, v, radius, 3, held)
    assert count[0] == 2 and dist[0, 0] == dist[1, 0] == 0.015  # both asleep (v = 0): the slack stays
    v[1, 0] = 0.001  # one of them moves: the rest distance follows
    update_held(x, v, radius, 3, held)
    assert count[0] == 2 and dist[0, 0] == dist[1, 0] == 0.017
    x[1, 0] = 0.016  # and does not come back
    update_held(x, v, radius, 3, held)
    assert dist[0, 0] == 0.017
    x[1, 0] = 0.021  # opened past r_i + r_j: the hold ends on both sides
    x[2, 1] = 0.06005  # the gap neighbour stays in touch (within the tolerance)
    update_held(x, v, radius, 3, held)
    assert count[1] == 0 and count[0] == 1 and row[0, 0] == 2 and dist[2, 0] == 0.06
    x[2, 1] = 0.07  # parted
    update_held(x, v, radius, 3, held)
    assert count.sum() == 0


def test_a_gap_keeps_its_distance_while_the_pair_touches_sliding_or_loaded():
    """Shrinking a loaded gap would drop what it carries within a substep: it only ends when the two part."""
    x = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.03]])
    radius = np.full(2, 0.01)
    held = _held(2)
    count, dist = held.count, held.dist
    assert hold(0, 1, 0.03, held)
    for v1 in ([0.0, 0.0, -0.2], [0.2, 0.0, 0.0], [0.0, 0.0, 0.0]):  # falling onto it, sliding off, at rest
        v = np.array([[0.0, 0.0, 0.0], v1])
        update_held(x, v, radius, 2, held)
        assert count.tolist() == [1, 1] and dist[0, 0] == dist[1, 0] == 0.03
    x[1] = [0.002, 0.0, 0.0299]  # slid a little along it, still in touch
    update_held(x, v, radius, 2, held)
    assert dist[0, 0] == dist[1, 0] == 0.03
    x[1] = [0.02, 0.0, 0.03]  # slid off: parted
    update_held(x, v, radius, 2, held)
    assert count.sum() == 0


def test_a_gap_pushed_together_holds_at_the_new_distance():
    """A gap squeezed by more than SQUEEZE_TOLERANCE of r_i + r_j (the bucket pressing the two
    together) no longer holds its old distance, which would throw them apart; a small squeeze
    (a loaded gap) keeps it."""
    from sim.kernels.held import SQUEEZE_TOLERANCE

    x = np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0]])
    radius = np.full(2, 0.01)
    v = np.array([[0.0, 0.0, 0.0], [-0.5, 0.0, 0.0]])
    held = _held(2)
    count, dist = held.count, held.dist
    assert hold(0, 1, 0.06, held)
    x[1, 0] = 0.06 - 0.5 * SQUEEZE_TOLERANCE * 0.02  # within the tolerance: kept
    update_held(x, v, radius, 2, held)
    assert dist[0, 0] == dist[1, 0] == 0.06
    x[1, 0] = 0.04  # pressed together by 2 cm: held where they are now, on both sides
    update_held(x, v, radius, 2, held)
    assert count.tolist() == [1, 1] and dist[0, 0] == dist[1, 0] == 0.04
    x[1, 0] = 0.015  # pressed into an overlap: an overlap hold at that distance
    update_held(x, v, radius, 2, held)
    assert dist[0, 0] == dist[1, 0] == 0.015
    x[1, 0] = 0.017  # which then only opens
    update_held(x, v, radius, 2, held)
    assert dist[0, 0] == 0.017


def test_an_overlap_pushed_together_holds_at_the_new_distance():
    """An overlap hold pressed closer by more than SQUEEZE_TOLERANCE of r_i + r_j (a particle
    wedged in by the pile), asleep or not, takes the new distance instead of storing the push."""
    from sim.kernels.held import SQUEEZE_TOLERANCE

    x = np.array([[0.0, 0.0, 0.0], [0.015, 0.0, 0.0]])
    radius = np.full(2, 0.01)
    v = np.zeros((2, 3))  # both asleep
    held = _held(2)
    count, dist = held.count, held.dist
    assert hold(0, 1, 0.015, held)
    x[1, 0] = 0.015 - 0.5 * SQUEEZE_TOLERANCE * 0.02  # within the tolerance: kept
    update_held(x, v, radius, 2, held)
    assert dist[0, 0] == dist[1, 0] == 0.015
    x[1, 0] = 0.01  # pressed 5 mm closer
    update_held(x, v, radius, 2, held)
    assert count.tolist() == [1, 1] and dist[0, 0] == dist[1, 0] == 0.01


def test_hold_refuses_a_full_row_and_forget_clears_both_sides():
    held = _held(HELD_SLOTS + 2)
    count = held.count
    for k in range(1, HELD_SLOTS + 1):
        assert hold(0, k, 0.01, held)
    assert not hold(0, HELD_SLOTS + 1, 0.01, held)
    assert count[HELD_SLOTS + 1] == 0
    forget_held(0, held)
    assert count.sum() == 0


def test_permute_held_keeps_every_pair_with_the_same_particles():
    rng = np.random.default_rng(3)
    n = 40
    held = _held(n)
    count, row, dist = held.count, held.row, held.dist
    ident = np.arange(n)  # particle identity, permuted like any particle field
    for _ in range(60):
        i, k = rng.choice(n, 2, replace=False)
        if k not in row[i, : count[i]]:
            hold(i, k, float(rng.random()), held)
    before = {(min(a, b), max(a, b), dist[a, s]) for a in range(n) for s, b in enumerate(row[a, : count[a]])}
    order = rng.permutation(n)
    permute_held(order, n, np.zeros(n), held, np.zeros((n, 6)), _held(n))
    ident = ident[order]
    after = set()
    for p in range(n):
        for s in range(count[p]):
            q = row[p, s]
            a, b = ident[p], ident[q]
            after.add((min(a, b), max(a, b), dist[p, s]))
    assert after == before


def test_a_held_floor_distance_yields_to_a_bucket_plate_pressing_down():
    """The final push-out puts the particle a radius from the plate, not back into it by its held floor distance."""
    from sim.kernels.groups import BucketPose, Colliders, WallContacts
    from sim.kernels.pbd import project_colliders

    r, held_floor = 0.03, 0.12
    plate = np.array([[0.0, 0.0, 0.0, 0.2, 0.2, 0.01]])  # body frame: a horizontal plate 2 cm thick
    col = Colliders(np.zeros(3), np.ones(3), np.zeros((0, 6)), True, plate)
    pose = BucketPose(np.eye(3), np.array([0.5, 0.5, 0.15]))  # plate bottom at z = 0.14
    walls = WallContacts(np.zeros((2, 6)), np.zeros((2, 7)), np.zeros((2, 7)), np.zeros((2, 3)))
    walls.held[:, 4] = held_floor
    x = np.array([[0.5, 0.5, 0.10], [0.9, 0.9, 0.10]])  # under the plate; clear of it
    project_colliders(x, 2, np.full(2, r), walls, col, pose)
    assert x[0, 2] == pytest.approx(0.14 - r, abs=1e-12)  # out of the plate, below it
    assert walls.held[0, 4] == pytest.approx(0.14 - r, abs=1e-12)  # the hold shrank to where it is
    assert x[1, 2] == pytest.approx(held_floor) and walls.held[1, 4] == held_floor  # no plate: the hold stands
