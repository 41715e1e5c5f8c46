"""The Gauss-Seidel solve: particles updated in place, slab by slab, two colours of slabs in turn.

The particles are cut along x into slabs wider than the x-extent of any pair in the contact
lists, so a contact joins particles of one slab or of two neighbouring ones. The even slabs are
swept first, each by one thread in particle order, then the odd ones: no two slabs swept at the
same time share a contact, so the sweep is race-free, and its order (and so its result) does
not depend on the number of threads. Each particle takes the same correction as in a Jacobi pass
(:func:`sim.kernels.pbd.jacobi_pass`), but from its partners' newest positions, so a correction
crosses the packing within one pass: the solve converges in fewer passes than Jacobi's.
"""

import math

from numba import prange

from sim._jit import njit, pnjit
from sim.kernels.neighbors import counting_sort
from sim.kernels.pbd import _collide_point, _particle_correction, bucket_sphere

#: Most threads that share a colour's slabs (more threads than this leave the rest idle).
MAX_WORKERS = 256


@pnjit()
def _widest_contact(x, n, contacts, out):
    """Write, for each particle, the largest x-distance [m] to a partner in its contact list; ``out`` (>= n,)."""
    row = contacts.row
    count = contacts.count
    for i in prange(n):
        widest = 0.0
        for a in range(count[i]):
            widest = max(widest, abs(x[i, 0] - x[row[i, a], 0]))
        out[i] = widest


@njit()
def order_slabs(x, n, contacts, max_slabs, slab, start, order, widest):
    """Cut the first ``n`` particles at ``x`` (>= n, 3) [m] into x-slabs; returns the number of slabs.

    A slab is wider than the largest x-distance between two partners of ``contacts``, so
    partners share a slab or lie in neighbouring ones; at most ``max_slabs`` slabs. Writes
    ``slab`` (>= n,) int64, the slab of each particle, and (:func:`counting_sort`) ``start``
    (>= max_slabs + 1,) and ``order`` (>= n,) int64 of a :class:`~sim.kernels.groups.Slabs`.
    ``widest`` (>= n,) is scratch. Positions that are not finite make one slab (never an index
    out of range).
    """
    if n == 0:
        start[0] = 0
        start[1] = 0
        return 1
    _widest_contact(x, n, contacts, widest)
    lo = math.inf
    hi = -math.inf
    reach = 0.0
    finite = True
    for i in range(n):
        finite = finite and math.isfinite(x[i, 0]) and math.isfinite(widest[i])
        lo = min(lo, x[i, 0])
        hi = max(hi, x[i, 0])
        reach = max(reach, widest[i])
    count = 1  # one slab (swept by one thread) if a position is not finite: the caller reports it
    width = 1.0
    if finite and math.isfinite(hi - lo):
        # strictly wider than every contact: floor((x_i - lo) / width) then differs by at most one
        width = max(reach, (hi - lo) / max_slabs) * (1.0 + 1e-9) + 1e-12
        count = min(int((hi - lo) / width) + 1, max_slabs)
    for i in range(n):
        q = (x[i, 0] - lo) / width if count > 1 else 0.0
        slab[i] = count - 1 if q >= count - 1 else int(q)
    counting_sort(slab, n, count, start, order)
    return count


@njit()
def _share_slabs(colour, slabs, frozen, bounds):
    """Split the slabs ``colour``, ``colour`` + 2, ... into ``slabs.workers`` runs of about equal work.

    The work of a slab is its particles that are not frozen. Run ``w`` is the slabs
    ``colour + 2 k`` for ``bounds[w] <= k < bounds[w + 1]``; ``bounds`` (>= workers + 1,) int64.
    """
    start, order, workers = slabs.start, slabs.order, slabs.workers
    m = (slabs.count - colour + 1) // 2
    total = 0
    for k in range(m):
        s = colour + 2 * k
        for t in range(start[s], start[s + 1]):
            total += 1 - frozen[order[t]]
    bounds[0] = 0
    w = 1
    done = 0
    for k in range(m):
        s = colour + 2 * k
        for t in range(start[s], start[s + 1]):
            done += 1 - frozen[order[t]]
        while w < workers and done * workers >= w * total:  # run w - 1 ends after this slab
            bounds[w] = k + 1
            w += 1
    while w <= workers:
        bounds[w] = m
        w += 1


@pnjit()
def _sweep_colour(colour, bounds, slabs, pos, ref, radius, inv_mass, contacts, walls, col, pose, motion, mu, first,
                  ball):  # fmt: skip
    """Sweep the runs of slabs of :func:`_share_slabs`, one thread a run: each slab in particle order, in place."""
    start, order = slabs.start, slabs.order
    frozen = contacts.frozen
    for w in prange(slabs.workers):
        for k in range(bounds[w], bounds[w + 1]):
            s = colour + 2 * k
            for t in range(start[s], start[s + 1]):
                i = order[t]
                if frozen[i]:  # sits the substep out (mark_frozen): no neighbour of it moves
                    continue
                cx, cy, cz = _particle_correction(i, pos, ref, inv_mass, contacts, True, mu, first)
                px, py, pz = _collide_point(i, (pos[i, 0] + cx, pos[i, 1] + cy, pos[i, 2] + cz), radius[i], ref,
                                            True, first, walls, col, pose, ball, motion, mu)  # fmt: skip
                pos[i, 0] = px
                pos[i, 1] = py
                pos[i, 2] = pz


@njit()
def gauss_seidel_iterations(iterations, pos, ref, slabs, radius, inv_mass, contacts, walls, col, pose, motion, mu):
    """``iterations`` friction passes of one substep over the :class:`~sim.kernels.groups.Slabs`, ``pos`` in place.

    Each pass sweeps the even slabs, then the odd ones, each colour's slabs shared among
    ``slabs.workers`` threads by their particles that are not frozen (which thread sweeps a
    slab does not change the result); the first pass resets the accumulators. Arguments
    otherwise as for :func:`sim.kernels.pbd.jacobi_pass` (``pos`` is its ``src`` and ``dst``).
    """
    ball = bucket_sphere(col.bucket_boxes, pose.rot, pose.trans)
    bounds = slabs.bounds
    for colour in range(2):
        _share_slabs(colour, slabs, contacts.frozen, bounds[colour])
    for it in range(iterations):
        for colour in range(2):
            _sweep_colour(colour, bounds[colour], slabs, pos, ref, radius, inv_mass, contacts, walls, col, pose,
                          motion, mu, it == 0, ball)  # fmt: skip
