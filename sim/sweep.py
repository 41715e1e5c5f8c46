"""The slabs of the Gauss-Seidel solve (``SimParams.solver = "gauss_seidel"``) and their buffers."""

from __future__ import annotations

import numba
import numpy as np

from sim.kernels.groups import Contacts, Slabs
from sim.kernels.sweep import MAX_WORKERS, order_slabs

#: Most slabs (a wider slab than needed is still race-free; see :func:`sim.kernels.sweep.order_slabs`).
MAX_SLABS = 4096


class SlabSweep:
    """Cuts the particles into the x-slabs that :func:`sim.kernels.sweep.gauss_seidel_iterations` sweeps.

    Args:
        capacity: most particles.

    Attributes:
        slab: slab of each particle at the last :meth:`update`, (capacity,) int64.
        start, order: slab ``s`` holds the particles ``order[start[s]:start[s + 1]]``, ascending.
        count: number of slabs.
    """

    def __init__(self, capacity: int) -> None:
        self.slab = np.zeros(capacity, dtype=np.int64)
        self.start = np.zeros(MAX_SLABS + 1, dtype=np.int64)
        self.order = np.zeros(capacity, dtype=np.int64)
        self.count = 1
        self._widest = np.zeros(capacity)
        self._bounds = np.zeros((2, MAX_WORKERS + 1), dtype=np.int64)

    def update(self, x: np.ndarray, n: int, contacts: Contacts) -> None:
        """Cut the first ``n`` particles at ``x`` (>= n, 3) [m]; a contact of ``contacts`` spans at most two slabs."""
        self.count = order_slabs(x, n, contacts, MAX_SLABS, self.slab, self.start, self.order, self._widest)

    def slabs(self) -> Slabs:
        """The slabs as the sweep's kernel argument group, shared among the current numba threads."""
        return Slabs(self.start, self.order, self.count, min(numba.get_num_threads(), MAX_WORKERS), self._bounds)
