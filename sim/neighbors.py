"""The LR neighbour grid: preallocated arrays plus the kernels of :mod:`sim.kernels.neighbors`."""

from __future__ import annotations

import math

import numpy as np

from sim.errors import SimulationError
from sim.kernels.groups import Grid, Neighbors
from sim.kernels.neighbors import assign_cells, build_neighbor_lists, counting_sort


class NeighborGrid:
    """Dense uniform grid over a box, rebuilt by counting sort, with fixed-capacity neighbour lists.

    Args:
        lo, hi: corners of the gridded box [m], (3,); points outside are clamped into the border
            cells, so they are still found (only less efficiently).
        cell_size: cell edge [m]; any size works (each point scans the cells its reach spans);
            about half the reach of two base-size points keeps the scanned boxes tight.
        capacity: maximum number of points.
        max_neighbors: capacity K of each neighbour list.

    Attributes:
        cell: flat cell index per point, (capacity,) int64.
        start: first sorted slot of each cell, (n_cells + 1,) int64.
        order: point indices sorted by cell, (capacity,) int64.
        nbr: neighbour indices, (capacity, K) int32.
        count: neighbour count per point, (capacity,) int64.
    """

    def __init__(self, lo, hi, cell_size: float, capacity: int, max_neighbors: int) -> None:
        lo = np.asarray(lo, dtype=np.float64)
        hi = np.asarray(hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or np.any(hi <= lo):
            raise ValueError(f"grid box needs lo < hi, both shape (3,); got {lo}, {hi}")
        if not cell_size > 0:
            raise ValueError(f"cell_size must be positive, got {cell_size!r}")
        self.origin = lo.copy()
        self.cell_size = float(cell_size)
        self.inv_h = 1.0 / self.cell_size
        self.dims = np.maximum(np.ceil((hi - lo) * self.inv_h).astype(np.int64), 1)
        self.n_cells = int(np.prod(self.dims))
        self.max_cells = self.n_cells
        self.cell = np.zeros(capacity, dtype=np.int64)
        self.start = np.zeros(self.n_cells + 1, dtype=np.int64)
        self.order = np.zeros(capacity, dtype=np.int64)
        self._identity = np.arange(capacity, dtype=np.int64)
        self.nbr = np.zeros((capacity, max_neighbors), dtype=np.int32)
        self.count = np.zeros(capacity, dtype=np.int64)

    @property
    def max_neighbors(self) -> int:
        """Capacity K of each neighbour list."""
        return self.nbr.shape[1]

    def refit(self, lo, hi) -> None:
        """Move the grid onto the box [lo, hi] [m] (keeping the cell size), within its allocation.

        Axes that would need more cells than allocated keep the allocated count (points beyond
        are clamped into the border cells, which stays correct, only slower). A non-finite box
        leaves the grid where it is.
        """
        lo = [float(v) for v in lo]  # three numbers: plain floats are quicker than numpy here
        hi = [float(v) for v in hi]
        if not all(math.isfinite(v) for v in (*lo, *hi)):
            return  # non-finite points: keep the current fit (the caller reports the state)
        dims = [min(max(math.ceil((b - a) * self.inv_h), 1), self.max_cells) for a, b in zip(lo, hi, strict=True)]
        while dims[0] * dims[1] * dims[2] > self.max_cells:
            dims[dims.index(max(dims))] -= 1
        self.origin[:] = lo
        self.dims[:] = dims
        self.n_cells = dims[0] * dims[1] * dims[2]

    def cells(self) -> Grid:
        """The grid as a kernel argument group (views of the current fit and sort)."""
        return Grid(self.origin, self.inv_h, self.dims, self.start, self.order)

    def neighbors(self) -> Neighbors:
        """The neighbour lists of the last :meth:`build` as a kernel argument group."""
        return Neighbors(self.nbr, self.count)

    def sort(self, x: np.ndarray, n: int) -> None:
        """Bin the first ``n`` points of ``x`` (capacity, 3) [m] into the grid."""
        assign_cells(x, n, self.origin, self.inv_h, self.dims, self.cell)
        counting_sort(self.cell, n, self.n_cells, self.start, self.order)

    def build(self, x: np.ndarray, radius: np.ndarray, n: int, margin: float, sorted_: bool = False) -> None:
        """Sort the points, then list the pairs closer than ``r_i + r_j + margin`` [m].

        With ``sorted_`` the sort is skipped: :meth:`sort` ran on exactly these positions and the
        points were then reordered by it, so they already sit in cell order.

        Raises:
            SimulationError: a neighbour list overflowed (raise ``max_neighbors``).
        """
        if sorted_:
            self.order[:n] = self._identity[:n]  # the points sit in cell order: the sort is the identity
        else:
            self.sort(x, n)
        r_big = float(radius[:n].max()) if n else 0.0
        build_neighbor_lists(
            x, radius, n, self.origin, self.inv_h, self.dims, self.start, self.order, sorted_, r_big, margin,
            self.nbr, self.count,
        )  # fmt: skip
        if n and int(self.count[:n].max()) > self.nbr.shape[1]:
            worst = int(self.count[:n].max())
            raise SimulationError(
                f"a particle has {worst} neighbours but the lists hold {self.nbr.shape[1]}; "
                "raise SimParams.max_neighbors"
            )
