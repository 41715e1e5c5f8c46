"""The one place where numba compilation flags are set for every kernel in :mod:`sim.kernels`.

Compiled kernels are cached on disk (``cache=True``) so only the first run pays the compile
time. numba writes the cache to the folder named by the environment variable
``NUMBA_CACHE_DIR`` when it is set, else to ``__pycache__`` beside the kernel's source file,
else to the user's cache folder (``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba``). Where none of
them is writable (a read-only install run by a user without a writable home), the kernels are
built without a disk cache instead: :mod:`sim` imports and runs, every process compiles the
kernels it calls, and a :class:`RuntimeWarning` (once per process) says so. Set
``NUMBA_CACHE_DIR`` to a writable folder to keep the cache in that case.

Inlining: ``njit(inline="always")`` copies a helper into every caller at numba's IR level, which
costs compile time per copy; a called helper costs a call (with reference counting of its array
arguments) every time. The helpers of the hot loops (a particle's contacts, a grain's field sums)
are inlined; the helpers that only rare paths reach behind a cheap broad phase (the collider
distances, the push-out) are called. docs/performance.md#first-start has the measurements.
"""

import warnings

import numba

#: Flags shared by all kernels. ``cache=True`` keeps compiled code on disk (see the module
#: docstring for where, and for the fallback when no place is writable). ``fastmath`` stays off:
#: NaN checks and bit-exact reproducibility matter more here than the few per cent it would buy.
JIT_FLAGS = {"cache": True, "nogil": True, "error_model": "numpy"}

#: Flags for kernels whose outer loop is a race-free ``prange`` over particles.
PARALLEL_FLAGS = {**JIT_FLAGS, "parallel": True}

_warned_no_cache = False


def _decorator(flags: dict):
    """Return a decorator applying ``numba.njit(**flags)``, without the disk cache if it has no place."""

    def decorate(func):
        try:
            return numba.njit(**flags)(func)
        except RuntimeError as err:
            # numba raises RuntimeError("cannot cache function ...: no locator available ...")
            # when no cache folder is writable; any other error recurs without the cache
            if not flags.get("cache"):
                raise
            global _warned_no_cache
            if not _warned_no_cache:
                _warned_no_cache = True
                warnings.warn(
                    f"sim: numba cannot write its kernel cache ({err}); kernels are compiled in every "
                    "process. Set NUMBA_CACHE_DIR to a writable folder to cache them.",
                    RuntimeWarning,
                    stacklevel=2,
                )
            return numba.njit(**{**flags, "cache": False})(func)

    return decorate


def njit(**overrides):
    """Return a ``numba.njit`` decorator configured with :data:`JIT_FLAGS` updated by ``overrides``.

    The decorated function is cached on disk where a cache folder is writable and compiled
    without a cache otherwise (see the module docstring).
    """
    return _decorator({**JIT_FLAGS, **overrides})


def pnjit(**overrides):
    """Return a ``numba.njit`` decorator for a parallel kernel (``parallel=True``), cached as :func:`njit`."""
    return _decorator({**PARALLEL_FLAGS, **overrides})
