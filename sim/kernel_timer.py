"""Wall time per numba kernel: where a frame's time goes, for the benchmarks.

Python's profilers see a compiled kernel as one opaque call. While a :class:`KernelTimer` is
active, every kernel (numba dispatcher) that the simulator's orchestrating modules call is
replaced in those modules by a wrapper that adds up its wall time and calls. Kernels that call
each other do so directly, so only the calls from Python are timed, and a kernel's time
includes the kernels it calls. The wrapper costs about a microsecond per call.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable

from numba.core.registry import CPUDispatcher

#: The modules whose Python code calls the kernels.
CALLERS = ("sim.simulator", "sim.solver", "sim.sweep", "sim.neighbors", "sim.upsample", "sim.adaptivity", "sim.bucket")


class KernelTimer:
    """Context manager that times the kernels called from ``modules`` (default :data:`CALLERS`).

    Attributes:
        seconds: wall time per kernel name [s] since entering or the last :meth:`clear`.
        calls: calls per kernel name.
    """

    def __init__(self, modules: tuple[str, ...] = CALLERS) -> None:
        self._modules = [importlib.import_module(name) for name in modules]
        self._replaced: list[tuple[object, str, CPUDispatcher]] = []
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def __enter__(self) -> KernelTimer:
        for module in self._modules:
            for attr, value in list(vars(module).items()):
                if isinstance(value, CPUDispatcher):
                    self._replaced.append((module, attr, value))
                    setattr(module, attr, self._timed(value))
        return self

    def __exit__(self, *exc) -> None:
        for module, attr, kernel in self._replaced:
            setattr(module, attr, kernel)
        self._replaced.clear()

    def clear(self) -> None:
        """Forget the times and calls so far (e.g. those of a warm-up)."""
        self.seconds.clear()
        self.calls.clear()

    def per(self, count: int) -> dict[str, dict[str, float]]:
        """Mean time [ms] and calls of each kernel per one of ``count`` (steps, frames), slowest first."""
        order = sorted(self.seconds, key=self.seconds.get, reverse=True)
        return {name: {"ms": self.seconds[name] / count * 1e3, "calls": self.calls[name] / count} for name in order}

    def _timed(self, kernel: CPUDispatcher) -> Callable:
        name = kernel.py_func.__name__

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return kernel(*args, **kwargs)
            finally:
                self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0
                self.calls[name] = self.calls.get(name, 0) + 1

        return timed
