"""The one place where numba compilation flags are set for every kernel in :mod:`sim.kernels`."""

import numba

#: Flags shared by all kernels. ``cache=True`` keeps compiled code on disk so only the first run
#: pays the compile time. ``fastmath`` stays off: NaN checks and bit-exact reproducibility matter
#: more here than the few per cent it would buy.
JIT_FLAGS = {"cache": True, "nogil": True, "error_model": "numpy"}

#: Flags for kernels whose outer loop is a race-free ``prange`` over particles.
PARALLEL_FLAGS = {**JIT_FLAGS, "parallel": True}


def njit(**overrides):
    """Return ``numba.njit`` configured with :data:`JIT_FLAGS` updated by ``overrides``."""
    return numba.njit(**{**JIT_FLAGS, **overrides})


def pnjit(**overrides):
    """Return ``numba.njit`` configured for a parallel kernel (``parallel=True``)."""
    return numba.njit(**{**PARALLEL_FLAGS, **overrides})
