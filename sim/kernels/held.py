"""Held contacts: the rest distances a merge or a split takes over from the packing around it.

A merged particle (at the pair's centre of mass, radius cbrt(r1^3 + r2^3)) or a pair of split
children does not fit the place the old particles took: it overlaps some neighbours and no
longer reaches others that leaned on the old particles. Pushing the overlapped neighbours out,
or letting the others fall into the gap, moves the packing around it, and in a pile at its
angle of repose that starts avalanches. So every contact the change touches is *held* at its
current centre distance: the solver keeps the two centres at least that far apart, as it keeps
r_i + r_j for an ordinary contact, with the same friction. Nothing moves when the change
happens. A held overlap opens as the centres part (its rest distance follows them) and ends
when it reaches r_i + r_j; pushed closer, it holds at the new distance (see :func:`update_held`).
A held gap (a neighbour that leaned on the old particle) lasts while the two stay in touch and
move together, and ends when they part.

The static colliders are held the same way: ``held_wall[i, slot]`` (slots 0-3 the walls x-,
x+, y-, y+, 4 the floor, 5 the obstacles) is a distance the particle keeps from that collider
where it exceeds its radius, so a merged particle whose lower half rested on the floor does not
drop onto it. (Overlaps with colliders are not held: changed particles are pushed out.)

The held contacts are a :class:`~sim.kernels.groups.Held` group: per particle up to
``HELD_SLOTS`` entries (row, rest distance [m]), kept symmetric: i holds (j, d) exactly when j
holds (i, d). Rows are renumbered when particles are reordered (:func:`permute_held`) or
removed (``sim.kernels.adaptivity.compact``). Collider distances are measured against the
container and obstacles of a :class:`~sim.kernels.groups.Colliders` group (its bucket is not
held).
"""

import math

import numpy as np
from numba import prange

from sim._jit import njit, pnjit
from sim.kernels.geometry import boxes_sdf
from sim.kernels.neighbors import gather_rows

#: A neighbour counts as touching when its centre distance is below the rest distance times
#: (1 + TOUCH_TOLERANCE); the same margin ends a held gap.
TOUCH_TOLERANCE = 0.002
#: A held gap pushed together by more than this fraction of r_i + r_j holds at the new distance.
SQUEEZE_TOLERANCE = 0.1


@njit(inline="always")
def held_slot(i, j, count, row):
    """Slot of ``j`` among the held contacts of ``i`` (``count``, ``row`` of a Held group), or -1."""
    for s in range(count[i]):
        if row[i, s] == j:
            return s
    return -1


@njit(inline="always")
def rest_distance(i, j, radius, held):
    """Rest distance of the contact i-j [m]: the one ``held``, or r_i + r_j."""
    s = held_slot(i, j, held.count, held.row)
    return held.dist[i, s] if s >= 0 else radius[i] + radius[j]


@njit(inline="always")
def awake(v, i):
    """True unless particle ``i`` sleeps (``v`` is exactly 0, see ``sim.kernels.pbd.update_velocities``)."""
    return v[i, 0] != 0.0 or v[i, 1] != 0.0 or v[i, 2] != 0.0


@njit()
def _drop(i, s, count, row, dist):
    """Remove entry ``s`` of particle ``i`` (its side only), keeping the order of the others."""
    for t in range(s, count[i] - 1):
        row[i, t] = row[i, t + 1]
        dist[i, t] = dist[i, t + 1]
    count[i] -= 1


@njit()
def forget_held(i, held):
    """End every held contact of particle ``i``, on both sides."""
    count, row, dist = held.count, held.row, held.dist
    for s in range(count[i]):
        k = row[i, s]
        t = held_slot(k, i, count, row)
        if t >= 0:
            _drop(k, t, count, row, dist)
    count[i] = 0


@njit()
def hold(i, k, d, held):
    """Hold the contact i-k at centre distance ``d`` [m] on both sides; False if either has no free slot."""
    count, row, dist = held.count, held.row, held.dist
    slots = row.shape[1]
    if count[i] >= slots or count[k] >= slots:
        return False
    row[i, count[i]] = k
    dist[i, count[i]] = d
    count[i] += 1
    row[k, count[k]] = i
    dist[k, count[k]] = d
    count[k] += 1
    return True


@njit()
def distance(x, i, k):
    """Centre distance of particles i and k [m]."""
    return math.sqrt((x[i, 0] - x[k, 0]) ** 2 + (x[i, 1] - x[k, 1]) ** 2 + (x[i, 2] - x[k, 2]) ** 2)


@pnjit()
def update_held(x, v, radius, n, held):
    """Once per pass: held overlaps follow their centres apart, finished holds end.

    An overlap (rest distance below r_i + r_j) takes max(rest, min(d, r_i + r_j)) and ends at
    r_i + r_j, unless both particles sleep: a resting pair keeps the slack it crept into, since
    tightening it would push a sleeping particle awake with the energy of that push.

    A gap (rest distance above r_i + r_j) ends once d exceeds it by ``TOUCH_TOLERANCE``: the
    two have parted. While they stay in touch it keeps its distance, also when they slide along
    each other, since shrinking it would drop what it carries by the shrink within one substep.

    A hold (gap or overlap) that something pushed closer by more than ``SQUEEZE_TOLERANCE`` of
    r_i + r_j is held at the new distance: it no longer carries anything, and holding the old
    distance would throw the two apart once the push stops.

    Both sides compute the same from the same positions, so the entries stay symmetric; each
    particle writes only its own entries (race-free).

    Args:
        x: positions [m], (>= n, 3).
        v: velocities [m/s], (>= n, 3); exactly 0 for a sleeping particle.
        radius: radii [m], (>= n,).
        n: live particles.
        held: the held contacts (updated).
    """
    count, row, dist = held.count, held.row, held.dist
    for i in prange(n):
        s = 0
        while s < count[i]:
            k = row[i, s]
            d = distance(x, i, k)
            natural = radius[i] + radius[k]
            rest = dist[i, s]
            if rest < natural:
                if awake(v, i) or awake(v, k):  # a sleeping pair keeps its slack
                    rest = max(rest, min(d, natural))
                keep = rest < natural
            else:
                keep = d <= rest * (1.0 + TOUCH_TOLERANCE)  # still in touch
            if d < rest - SQUEEZE_TOLERANCE * natural:  # pushed together (by the bucket, a fall, the pile)
                rest = d
            if keep:
                dist[i, s] = rest
                s += 1
            else:
                _drop(i, s, count, row, dist)


@njit()
def permute_held(order, n, rank, held, held_wall, tmp):
    """Reorder the held contacts with the particles (row p takes row ``order[p]``) and renumber.

    Args:
        order: the new order, (>= n,) int64: row p takes row ``order[p]``.
        n: live particles.
        rank: scratch, (>= n,) float64.
        held: the held contacts (reordered and renumbered).
        held_wall: held collider distances [m], (>= n, 6) (reordered).
        tmp: scratch of the shapes of ``held``; ``tmp.dist`` also serves ``held_wall``.
    """
    count, row, dist = held.count, held.row, held.dist
    count_tmp, row_tmp, dist_tmp = tmp.count, tmp.row, tmp.dist
    for p in range(n):
        rank[order[p]] = p
    for p in range(n):
        q = order[p]
        count_tmp[p] = count[q]
        for s in range(count[q]):
            row_tmp[p, s] = int(rank[row[q, s]])
            dist_tmp[p, s] = dist[q, s]
    for p in range(n):
        count[p] = count_tmp[p]
        for s in range(count_tmp[p]):
            row[p, s] = row_tmp[p, s]
            dist[p, s] = dist_tmp[p, s]
    gather_rows(held_wall, order, n, dist_tmp)


@njit()
def tighten_held(x, before, radius, n, moved, held, held_wall, colliders):
    """Held contacts of particles flagged in ``moved`` follow their move from ``before`` to ``x``.

    Used after a changed particle was pushed out of a collider: a held rest distance changes by
    as much as the pair's centre distance did, so it keeps the compression it carried and the
    particle stays where it is instead of pushing its neighbours (both sides are updated, a pair
    of moved particles once); its held collider distances shrink to the new distances.

    Args:
        x: positions after the move [m], (>= n, 3).
        before: positions before it [m], (>= n, 3).
        radius: radii [m], (>= n,).
        n: live particles.
        moved: (>= n,) bool, the particles that moved.
        held: the held contacts (updated).
        held_wall: held collider distances [m], (>= n, 6) (updated).
        colliders: the container and obstacles.
    """
    count, row, dist = held.count, held.row, held.dist
    lo, hi, obstacles = colliders.lo, colliders.hi, colliders.obstacles
    for i in range(n):
        if not moved[i]:
            continue
        for slot in range(6):
            if held_wall[i, slot] > radius[i]:
                phi = collider_distance(slot, x[i, 0], x[i, 1], x[i, 2], lo, hi, obstacles)
                if phi < held_wall[i, slot]:
                    held_wall[i, slot] = phi if phi > radius[i] else 0.0
        for s in range(count[i]):
            k = row[i, s]
            if moved[k] and k < i:
                continue  # done from k's side
            change = distance(x, i, k) - distance(before, i, k)
            rest = max(dist[i, s] + change, 0.0)
            dist[i, s] = rest
            dist[k, held_slot(k, i, count, row)] = rest


@njit(inline="always")
def collider_distance(slot, px, py, pz, lo, hi, obstacles):
    """Distance of a point to wall ``slot`` (0-3: x-, x+, y-, y+; 4: floor; 5: obstacles) [m]."""
    if slot == 5:
        if obstacles.shape[0] == 0:
            return math.inf
        phi, _, _, _ = boxes_sdf(px, py, pz, obstacles, math.inf)
        return phi
    q = px if slot < 2 else (py if slot < 4 else pz)
    axis = 0 if slot < 2 else (1 if slot < 4 else 2)
    return q - lo[axis] if slot % 2 == 0 else hi[axis] - q


@njit()
def wall_touch(q, x, radius, held_wall, colliders, touched, load):
    """Mark in ``touched`` / ``load`` [m] (6,) the static colliders particle ``q`` touches now, and how hard.

    ``load`` keeps the largest compression (rest distance minus distance) per collider slot.
    """
    lo, hi, obstacles = colliders.lo, colliders.hi, colliders.obstacles
    for slot in range(6):
        rest = max(radius[q], held_wall[q, slot])
        phi = collider_distance(slot, x[q, 0], x[q, 1], x[q, 2], lo, hi, obstacles)
        if phi < rest * (1.0 + TOUCH_TOLERANCE):
            touched[slot] = True
            load[slot] = max(load[slot], rest - phi)


@njit()
def hold_walls(c, x, radius, held_wall, colliders, touched, load):
    """Particle ``c`` keeps its distance (plus the ``load`` [m]) to every collider the old one ``touched``."""
    lo, hi, obstacles = colliders.lo, colliders.hi, colliders.obstacles
    for slot in range(6):
        held_wall[c, slot] = 0.0
        if touched[slot]:
            phi = collider_distance(slot, x[c, 0], x[c, 1], x[c, 2], lo, hi, obstacles)
            if phi > radius[c]:
                held_wall[c, slot] = phi + load[slot]


@pnjit()
def update_walls(x, radius, n, held_wall, colliders):
    """Once per pass: a held collider distance [m] of ``held_wall`` (>= n, 6) ends when the particle has left it."""
    lo, hi, obstacles = colliders.lo, colliders.hi, colliders.obstacles
    for i in prange(n):
        for slot in range(6):
            rest = held_wall[i, slot]
            if rest > radius[i]:
                phi = collider_distance(slot, x[i, 0], x[i, 1], x[i, 2], lo, hi, obstacles)
                if phi > rest * (1.0 + TOUCH_TOLERANCE):
                    held_wall[i, slot] = 0.0
            elif rest != 0.0:
                held_wall[i, slot] = 0.0


@pnjit()
def attach_held(n, radius, neighbors, held, contacts):
    """The solver's contact lists: the neighbour list with held rest distances, then the other holds.

    Run after every neighbour-list build and every change of the holds. Row ``i`` of
    ``contacts.row`` / ``contacts.rest`` lists first every neighbour-list entry with its rest
    distance (the held one, or r_i + r_j) [m], then every held contact the neighbour list does
    not cover (a held gap wider than the list's margin); ``contacts.count`` counts them. The
    solver then reads one list per particle.

    Args:
        n: live particles.
        radius: radii [m], (>= n,).
        neighbors: the neighbour lists (``Neighbors``).
        held: the held contacts (``Held``).
        contacts: the solver's lists (``Contacts``); only ``row``, ``count`` and ``rest`` are written.
    """
    nbr, nbr_count = neighbors.nbr, neighbors.count
    count, row, dist = held.count, held.row, held.dist
    contact_row, contact_count, contact_rest = contacts.row, contacts.count, contacts.rest
    cap = nbr.shape[1]
    for i in prange(n):
        listed = np.uint64(0)  # bit s: held contact s is in the neighbour list (HELD_SLOTS <= 64)
        c = 0
        for a in range(min(nbr_count[i], cap)):
            j = nbr[i, a]
            rest = radius[i] + radius[j]
            for s in range(count[i]):
                if row[i, s] == j:
                    rest = dist[i, s]
                    listed |= np.uint64(1) << np.uint64(s)
                    break
            contact_row[i, c] = j
            contact_rest[i, c] = rest
            c += 1
        for s in range(count[i]):
            if not (listed >> np.uint64(s)) & np.uint64(1):
                contact_row[i, c] = row[i, s]
                contact_rest[i, c] = dist[i, s]
                c += 1
        contact_count[i] = c
