"""Uniform-grid neighbour search with a counting sort, for particles of different radii."""

import numpy as np
from numba import prange

from sim._jit import njit, pnjit


@njit(inline="always")
def cell_coords(p0, p1, p2, origin, inv_h, dims):
    """Integer cell coordinates of point (p0, p1, p2), clamped into the grid."""
    i = int(np.floor((p0 - origin[0]) * inv_h))
    j = int(np.floor((p1 - origin[1]) * inv_h))
    k = int(np.floor((p2 - origin[2]) * inv_h))
    i = min(max(i, 0), dims[0] - 1)
    j = min(max(j, 0), dims[1] - 1)
    k = min(max(k, 0), dims[2] - 1)
    return i, j, k


@pnjit()
def assign_cells(x, n, origin, inv_h, dims, cell):
    """Write the flat cell index of each of the first ``n`` points.

    Args:
        x: positions [m], (>= n, 3).
        n: number of points.
        origin: grid corner [m], (3,).
        inv_h: 1 / cell size [1/m].
        dims: cells per axis, (3,) int64.
        cell: output flat cell index, (>= n,) int64.
    """
    for p in prange(n):
        i, j, k = cell_coords(x[p, 0], x[p, 1], x[p, 2], origin, inv_h, dims)
        cell[p] = (i * dims[1] + j) * dims[2] + k


@njit()
def counting_sort(cell, n, n_cells, start, order):
    """Sort point indices by cell (stable, deterministic, O(n + n_cells)).

    Args:
        cell: flat cell index per point, (>= n,) int64.
        n: number of points.
        n_cells: number of cells.
        start: output, (n_cells + 1,) int64; points of cell c are ``order[start[c]:start[c+1]]``.
        order: output point indices sorted by cell, (>= n,) int64.
    """
    start[: n_cells + 1] = 0
    for p in range(n):
        start[cell[p] + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    # now start[c + 1] is the end of cell c; fill each cell from its end, walking points backwards
    for p in range(n - 1, -1, -1):
        c = cell[p] + 1
        start[c] -= 1
        order[start[c]] = p
    # now start[c + 1] is the beginning of cell c: shift left by one
    for c in range(n_cells):
        start[c] = start[c + 1]
    start[n_cells] = n


@pnjit()
def build_neighbor_lists(x, radius, n, origin, inv_h, dims, start, order, identity, r_big, margin, nbr, count):
    """List, for every point, the other points closer than the sum of radii plus ``margin``.

    Gather form: each point writes only its own row. Point ``p`` scans the cells within
    r_p + ``r_big`` + ``margin`` of it (any cell size works), so a small particle among big ones
    scans a smaller box than a big one. Rows list neighbours in ascending cell and index order,
    so the result is deterministic.

    Args:
        x: positions [m], (>= n, 3).
        radius: radii [m], (>= n,).
        n: number of points.
        origin, inv_h, dims: the grid (see :func:`assign_cells`).
        start, order: output of :func:`counting_sort`.
        identity: the points are already in cell order (``order`` is the identity).
        r_big: at least the largest radius of the first ``n`` points [m].
        margin: extra distance beyond contact [m].
        nbr: output neighbour indices, (>= n, K) int32; only the first ``min(count, K)`` are valid.
        count: output true neighbour count per point, (>= n,) int64 (may exceed K: overflow).
    """
    cap = nbr.shape[1]
    for p in prange(n):
        px = x[p, 0]
        py = x[p, 1]
        pz = x[p, 2]
        rp = radius[p]
        w = rp + r_big + margin
        a0, b0, c0 = cell_coords(px - w, py - w, pz - w, origin, inv_h, dims)
        a1, b1, c1 = cell_coords(px + w, py + w, pz + w, origin, inv_h, dims)
        c = 0
        for i in range(a0, a1 + 1):
            for j in range(b0, b1 + 1):
                # the cells along z are consecutive in the sorted order: one run
                base = (i * dims[1] + j) * dims[2]
                for s in range(start[base + c0], start[base + c1 + 1]):
                    q = s if identity else order[s]
                    if q == p:
                        continue
                    dx = x[q, 0] - px
                    dy = x[q, 1] - py
                    dz = x[q, 2] - pz
                    limit = rp + radius[q] + margin
                    if dx * dx + dy * dy + dz * dz < limit * limit:
                        if c < cap:
                            nbr[p, c] = q
                        c += 1
        count[p] = c


@njit(inline="always")
def gather_rows(arr, order, n, tmp):
    """Row p of ``arr`` (>= n, k) takes row ``order[p]``, for p < n; ``tmp`` (>= n, >= k) is scratch."""
    k = arr.shape[1]
    for p in range(n):
        q = order[p]
        for a in range(k):
            tmp[p, a] = arr[q, a]
    for p in range(n):
        for a in range(k):
            arr[p, a] = tmp[p, a]


@njit(inline="always")
def gather_values(arr, order, n, tmp1):
    """Entry p of ``arr`` (>= n,) takes entry ``order[p]``, for p < n; ``tmp1`` (>= n,) is scratch."""
    for p in range(n):
        tmp1[p] = arr[order[p]]
    for p in range(n):
        arr[p] = tmp1[p]


@njit()
def permute_particles(order, n, rows3, rows1, flags, level, tmp3, tmp1):
    """Reorder the first ``n`` rows of every particle array so that row p takes row ``order[p]``.

    Used to keep particles sorted by grid cell, so neighbours sit close together in memory.
    ``rows3`` is a tuple of (>= n, 3) float64 arrays, ``rows1`` of (>= n,) float64 arrays;
    ``flags`` (int32) and ``level`` (int8) pass through ``tmp1`` exactly (their values are exact
    in float64). ``tmp3`` (>= n, 3) and ``tmp1`` (>= n,) float64 are scratch.
    """
    for arr in rows3:
        gather_rows(arr, order, n, tmp3)
    for arr1 in rows1:
        gather_values(arr1, order, n, tmp1)
    for p in range(n):
        tmp1[p] = flags[order[p]]
    for p in range(n):
        flags[p] = np.int32(tmp1[p])
    for p in range(n):
        tmp1[p] = level[order[p]]
    for p in range(n):
        level[p] = np.int8(tmp1[p])
