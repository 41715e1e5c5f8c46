"""Benchmark the excavation env as training runs it: env steps per second, per-phase step time, as JSON.

Usage::

    python -m gran_env.bench --preset fast --steps 300                  # scripted digging, one process
    python -m gran_env.bench --preset fast --policy random
    python -m gran_env.bench --preset fast --workers 2                  # 2 processes, 1 numba thread each
    python -m gran_env.bench --preset paper --steps 60 --set adaptive=false
    python -m gran_env.bench --preset fast --kernels                    # and the time of each kernel per step

``--policy scripted`` (the default) drives the bucket with :class:`gran_env.scripted.ScriptedExcavator`,
which digs, carries and dumps, as a trained policy does; random actions barely touch the soil.
Each process first runs one warm-up episode start and a few steps (numba cache load or
compilation, not timed), then ``--steps`` timed steps, starting a new episode (seed + 1, ...)
whenever one ends. The env runs with ``report_timings=True``: ``step_phase_ms_median`` holds the
median over the timed steps of each phase of ``info["timings_ms"]`` [ms]
(:data:`gran_env.excavation_env.STEP_PHASES`).

With ``--workers N`` the N processes (spawned, ``num_threads=1`` each unless ``--threads``
says otherwise, like a ``SubprocVecEnv``'s workers) start their timed steps together;
``steps_per_second`` is the sum of their steps over the wall time until the last one finishes.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import statistics
import sys
import time

import gymnasium as gym
import numba

import gran_env  # noqa: F401
from gran_env.config import PRESETS
from gran_env.scripted import ScriptedExcavator
from sim.bench import emit_json
from sim.kernel_timer import KernelTimer

#: Steps each process runs before timing (after its first reset).
WARM_UP_STEPS = 5


def parse_overrides(items: list[str]) -> dict:
    """``["adaptive=false", "scale=0.1"]`` -> ``{"adaptive": False, "scale": 0.1}`` (values as JSON, else str)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. adaptive=false")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def run(preset: str, steps: int, policy: str = "scripted", seed: int = 0, overrides: dict | None = None,
        ready=None, kernels: bool = False) -> dict:  # fmt: skip
    """Time ``steps`` env steps of ``GranEnv/Excavate-v0`` under ``policy`` in this process.

    ``ready``: a barrier (``multiprocessing.Barrier``) to wait at after the warm-up, so that
    workers start their timed steps together. ``kernels``: also time each kernel
    (:class:`sim.kernel_timer.KernelTimer`), reported per step as ``kernel_ms_per_step``.
    """
    if policy not in ("scripted", "random"):
        raise ValueError(f"policy {policy!r}: expected 'scripted' or 'random'")
    env = gym.make("GranEnv/Excavate-v0", preset=preset, report_timings=True, **(overrides or {}))
    driver = ScriptedExcavator(env)
    t0 = time.perf_counter()
    env.reset(seed=seed)
    env.action_space.seed(seed)
    first_reset_s = time.perf_counter() - t0

    def act():
        return driver.act() if policy == "scripted" else env.action_space.sample()

    for _ in range(WARM_UP_STEPS):
        env.step(act())
    episode = seed + 1
    env.reset(seed=episode)
    driver.reset()
    if ready is not None:
        ready.wait()
    started_at = time.time()
    step_s, resets_s = [], []
    phases: dict[str, list[float]] = {}
    timer = KernelTimer() if kernels else contextlib.nullcontext()
    t_start = time.perf_counter()
    with timer:
        info, episode = _timed_steps(env, act, driver, steps, episode, step_s, resets_s, phases)
    wall = time.perf_counter() - t_start
    finished_at = time.time()
    cfg = env.unwrapped.config
    env.close()
    return {
        "preset": preset,
        "policy": policy,
        "adaptive": cfg.adaptive,
        "n_lr": info["n_lr"],
        "n_hr": info["n_hr"],
        "sim_seconds_per_step": cfg.frames_per_step * cfg.frame_dt,
        "steps": steps,
        "episodes_started": episode - seed,
        "steps_per_second": steps / wall,
        "steps_per_second_median": 1.0 / statistics.median(step_s),
        "first_reset_seconds": first_reset_s,
        "reset_seconds_median": statistics.median(resets_s) if resets_s else None,
        "step_phase_ms_median": {name: statistics.median(ms) for name, ms in phases.items()},
        "threads": numba.get_num_threads(),
        "wall_seconds": wall,
        "started_at": started_at,
        "finished_at": finished_at,
        **({"kernel_ms_per_step": {k: v["ms"] for k, v in timer.per(steps).items()}} if kernels else {}),
    }


def _timed_steps(env, act, driver, steps, episode, step_s, resets_s, phases) -> tuple[dict, int]:
    """Run the timed steps, appending each step's and reset's seconds and phase times; returns (last info, episode)."""
    for _ in range(steps):
        t = time.perf_counter()
        obs, r, term, trunc, info = env.step(act())
        step_s.append(time.perf_counter() - t)
        for name, ms in info["timings_ms"].items():
            phases.setdefault(name, []).append(ms)
        if term or trunc:
            episode += 1
            t = time.perf_counter()
            env.reset(seed=episode)
            resets_s.append(time.perf_counter() - t)
            driver.reset()
    return info, episode


_READY = None  # the start barrier of a worker process (set by _init_worker)


def _init_worker(ready) -> None:
    global _READY
    _READY = ready


def _worker(job: tuple) -> dict:
    return run(*job, ready=_READY)


def run_workers(workers: int, preset: str, steps: int, policy: str = "scripted", seed: int = 0,
                overrides: dict | None = None) -> dict:  # fmt: skip
    """``workers`` spawned processes (seeds ``seed``, ``seed + 1000``, ...) timing ``steps`` steps each.

    They wait for each other after their warm-up; ``steps_per_second`` is all their timed steps
    over the wall time from the common start to the last one's end.
    """
    overrides = {"num_threads": 1, **(overrides or {})}
    ctx = multiprocessing.get_context("spawn")
    ready = ctx.Barrier(workers)
    jobs = [(preset, steps, policy, seed + 1000 * k, overrides) for k in range(workers)]
    with ctx.Pool(workers, initializer=_init_worker, initargs=(ready,)) as pool:
        results = pool.map(_worker, jobs, chunksize=1)
    wall = max(r["finished_at"] for r in results) - min(r["started_at"] for r in results)
    return {
        "workers": workers,
        "preset": preset,
        "policy": policy,
        "steps_per_worker": steps,
        "steps_per_second": workers * steps / wall,
        "per_worker": results,
    }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=tuple(PRESETS), default="fast")
    ap.add_argument("--policy", choices=("scripted", "random"), default="scripted")
    ap.add_argument("--steps", type=int, default=300, help="timed steps per process")
    ap.add_argument("--workers", type=int, default=1, help="processes (one numba thread each when > 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                    help="env config override, e.g. --set adaptive=false (repeatable)")  # fmt: skip
    ap.add_argument("--kernels", action="store_true", help="also time each numba kernel (one process only)")
    ap.add_argument("--json", metavar="PATH", help="also write the result to this file")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.workers < 1:
        ap.error("--steps and --workers must be positive")
    try:
        overrides = parse_overrides(args.set)
    except ValueError as err:
        ap.error(str(err))
    if args.kernels and args.workers > 1:
        ap.error("--kernels times one process: leave out --workers")
    if args.workers == 1:
        result = run(args.preset, args.steps, args.policy, args.seed, overrides, kernels=args.kernels)
    else:
        result = run_workers(args.workers, args.preset, args.steps, args.policy, args.seed, overrides)
    emit_json(result, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
