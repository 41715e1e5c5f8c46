"""Regular packings used to lay out initial particle blocks."""

from __future__ import annotations

import math

import numpy as np


def close_packing(lo, hi, radius: float) -> np.ndarray:
    """Hexagonal close packing (ABC stacking) of spheres of ``radius`` inside the box [lo, hi].

    Sphere centres keep ``radius`` from every face, touching spheres are ``2 radius`` apart, and
    rows come out sorted by layer (z), then y, then x.

    Args:
        lo, hi: box corners [m], (3,).
        radius: sphere radius [m].

    Returns:
        Centres [m], (k, 3), float64.
    """
    lo = np.asarray(lo, dtype=np.float64) + radius
    hi = np.asarray(hi, dtype=np.float64) - radius
    d = 2.0 * radius
    row = d * math.sqrt(3.0) / 2.0
    layer = d * math.sqrt(2.0 / 3.0)
    pts = []
    k = 0
    while lo[2] + k * layer <= hi[2] + 1e-12:
        z = lo[2] + k * layer
        # ABC stacking: each layer shifts by one third of the triangle
        ox = (k % 3) * d / 2.0
        oy = (k % 3) * row / 3.0
        j = 0
        while lo[1] + oy + j * row <= hi[1] + 1e-12:
            y = lo[1] + oy + j * row
            x0 = lo[0] + (ox + (j % 2) * d / 2.0) % d
            xs = np.arange(x0, hi[0] + 1e-12, d)
            pts.append(np.column_stack([xs, np.full(xs.size, y), np.full(xs.size, z)]))
            j += 1
        k += 1
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def cubic_packing(counts, spacing: float, origin) -> np.ndarray:
    """Simple cubic grid of ``counts`` = (nx, ny, nz) points ``spacing`` [m] apart from ``origin``.

    Returns:
        Points [m], (nx * ny * nz, 3), sorted by z, then y, then x.
    """
    nx, ny, nz = (int(c) for c in counts)
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    grid = np.column_stack([i.ravel(), j.ravel(), k.ravel()]).astype(np.float64)
    return np.asarray(origin, dtype=np.float64) + spacing * grid
