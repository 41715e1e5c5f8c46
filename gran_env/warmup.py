"""A quicker first start: the solver's kernels compile in a second process while the first one resets.

numba compiles each kernel at its first call and keeps the machine code in its disk cache. With
an empty cache, the first episode of a process compiles them all on one core: the grains' and
the heightmap's kernels in ``reset``, the solver's in the first step. :func:`solver_compiled_ahead`
runs a grain-less frame of a small site of the same configuration in a spawned process
meanwhile, so the solver's kernels compile on the second core and the first step loads them from
the cache. With a warm cache the block compiles nothing and the process is stopped at once.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections.abc import Callable, Iterator

import numpy as np
from numba.core import event

from gran_env.config import ExcavationConfig
from gran_env.site import Layout, build_site

#: LR particles of the small site that compiles the solver's kernels (their types do not depend on the count).
WARMUP_PARTICLES = 200


def compile_step_kernels(config: ExcavationConfig) -> None:
    """Run one frame of a small, grain-less site of ``config`` with the bucket moving into it.

    Calls every kernel of the simulator's solver that an env step of ``config`` calls, with the
    argument types of the env, so numba compiles them into its disk cache or loads them from it.
    The adaptive passes (``adaptive``) are not among them: they compile at their first pass.
    """
    layout = Layout.for_scale(config.scale)
    ranges = config.soil_ranges()
    middle = [sum(ranges[key]) / 2 for key in ("friction_range", "density_range", "cohesion_range")]
    params = config.sim_params(*middle)
    level = layout.bed_depth
    site = build_site(layout, params, np.random.default_rng(0), lambda x, y: np.full(np.shape(x), level), 0,
                      WARMUP_PARTICLES, start_x=layout.bin_x[0] + layout.bucket[0])  # fmt: skip
    site.bucket.set_velocity((0.2, 0.0, -0.2), 0.3)
    site.step(1)


@contextlib.contextmanager
def solver_compiled_ahead(config: ExcavationConfig, notice: Callable[[str], None] = print) -> Iterator[None]:
    """Run the block (an env's ``reset``) while a spawned process runs :func:`compile_step_kernels`.

    On leaving: if the block compiled any kernel (numba's cache was cold), say so through
    ``notice`` and wait for the process, so that the first step finds the solver's kernels in the
    cache; otherwise stop it. Without a way to spawn a process the block just runs.
    """
    try:
        proc = multiprocessing.get_context("spawn").Process(target=compile_step_kernels, args=(config,), daemon=True)
        proc.start()
    except OSError:
        proc = None
    with event.install_recorder("numba:compile") as compiled:
        yield
    if proc is None:
        return
    if compiled.buffer:
        notice("compiling the simulator's solver kernels in a second process (first run only)")
        proc.join()
    else:
        proc.terminate()
        proc.join()
