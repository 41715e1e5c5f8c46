"""A quicker first start: the solver's kernels compile in two more processes while the first one compiles the grains'.

numba compiles each kernel at its first call and keeps the machine code in its disk cache. With
an empty cache, the first episode of a process compiles them all on one core: the solver's in
``reset`` (it settles the bed) and the grains' and the heightmap's as the grains appear.
:func:`compile_kernels_ahead` runs a grain-less frame of a small site of the same configuration
in a spawned process (:func:`compile_step_kernels`), and in another one that site's collider
projection (:func:`compile_projection_kernels`, the larger part of the frame's last kernel),
while the first process compiles the grains' kernels on a small site of its own
(:func:`compile_grain_kernels`); the reset then loads them all from the cache. With a warm cache
nothing compiles and the processes are stopped at once.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable

import numpy as np
from numba.core import event

from gran_env.config import ExcavationConfig
from gran_env.site import Layout, build_site

#: LR particles of the small site that compiles the solver's kernels (their types do not depend on the count).
WARMUP_PARTICLES = 200


def _small_site(config: ExcavationConfig, hr_per_lr: int = 0):
    """A small, level site of ``config`` with the bucket over it, not settled; ``hr_per_lr`` grains per particle."""
    layout = Layout.for_scale(config.scale)
    ranges = config.soil_ranges()
    middle = [sum(ranges[key]) / 2 for key in ("friction_range", "density_range", "cohesion_range")]
    level = layout.bed_depth
    return build_site(layout, config.sim_params(*middle), np.random.default_rng(0),
                      lambda x, y: np.full(np.shape(x), level), hr_per_lr, WARMUP_PARTICLES,
                      start_x=layout.bin_x[0] + layout.bucket[0], settle=False)  # fmt: skip


def compile_grain_kernels(config: ExcavationConfig) -> None:
    """Sample, advance and map the grains of a small site of ``config``: numba compiles the grains' kernels.

    Sampling and the projection out of the colliders (at creation), one grain update through the
    LR field as a frame makes it, and a heightmap, with the argument types of the env.
    """
    site = _small_site(config, max(1, config.hr_per_lr))
    site.hr.update(config.frame_dt)
    lo, hi = site.domain_lo, site.domain_hi
    site.hr.heightmap((lo[0], lo[1], hi[0], hi[1]), (config.heightmap_size, config.heightmap_size))


def compile_projection_kernels(config: ExcavationConfig) -> None:
    """Push a small site of ``config`` out of its colliders: numba compiles the collider projection.

    The projection's helpers are the larger part of :func:`compile_step_kernels`' last kernel (the
    velocity update); compiled by a process of their own, they are in the cache when it needs them.
    """
    _small_site(config).project_positions()


def compile_step_kernels(config: ExcavationConfig) -> None:
    """Run one frame of a small, grain-less site of ``config`` with the bucket moving into it.

    Calls every kernel of the simulator's solver that an env step of ``config`` calls, with the
    argument types of the env, so numba compiles them into its disk cache or loads them from it.
    The adaptive passes (``adaptive``) are not among them: they compile at their first pass.
    """
    site = _small_site(config)
    site.bucket.set_velocity((0.2, 0.0, -0.2), 0.3)
    site.step(1)


def compile_kernels_ahead(config: ExcavationConfig, notice: Callable[[str], None] = print) -> None:
    """Compile the kernels of ``config``'s env on both cores before its first ``reset``.

    Spawned processes run :func:`compile_step_kernels` and :func:`compile_projection_kernels`
    while this one runs :func:`compile_grain_kernels`. If that compiled any kernel (numba's cache
    was cold), say so through ``notice`` and wait for the processes, so that the reset finds the
    solver's kernels in the cache; otherwise stop them. Without a way to spawn a process the
    grains' kernels compile here and the reset compiles the rest.
    """
    procs = []
    try:
        for target in (compile_step_kernels, compile_projection_kernels):
            proc = multiprocessing.get_context("spawn").Process(target=target, args=(config,), daemon=True)
            proc.start()
            procs.append(proc)
    except OSError:
        pass
    try:
        with event.install_recorder("numba:compile") as compiled:
            compile_grain_kernels(config)
    except BaseException:
        for proc in procs:
            proc.terminate()
            proc.join()
        raise
    if compiled.buffer and procs:
        notice("compiling the simulator's solver kernels in two more processes (first run only)")
    for proc in procs:
        if not compiled.buffer:
            proc.terminate()
        proc.join()
