"""Benchmark the excavation env: env steps per second and reset time, as JSON.

Usage::

    python -m gran_env.bench --preset fast --steps 300
    python -m gran_env.bench --preset paper --steps 30

Single process, random actions, after one warm-up episode start (numba cache load). The env
runs with ``report_timings=True``; ``frame_phase_ms_median`` is the median over the timed steps of
the simulator's phase times (``info["timings_ms"]``: the last frame of each step) [ms].
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import gymnasium as gym
import numba

import gran_env  # noqa: F401
from gran_env.config import PRESETS
from sim.bench import emit_json


def run(preset: str, steps: int, resets: int = 10, seed: int = 0) -> dict:
    """Time ``resets`` resets and ``steps`` random steps of ``GranEnv/Excavate-v0`` with ``preset``."""
    env = gym.make("GranEnv/Excavate-v0", preset=preset, max_episode_steps=10**9, report_timings=True)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(3):
        env.step(env.action_space.sample())
    reset_s = []
    for k in range(resets):
        t = time.perf_counter()
        obs, info = env.reset(seed=seed + 1 + k)
        reset_s.append(time.perf_counter() - t)
    step_s = []
    phases: dict[str, list[float]] = {}
    for _ in range(steps):
        t = time.perf_counter()
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        step_s.append(time.perf_counter() - t)
        for name, ms in info["timings_ms"].items():
            phases.setdefault(name, []).append(ms)
        if term or trunc:
            env.reset()
    cfg = env.unwrapped.config
    env.close()
    return {
        "preset": preset,
        "n_lr": info["n_lr"],
        "n_hr": info["n_hr"],
        "sim_seconds_per_step": cfg.frames_per_step * cfg.frame_dt,
        "steps": steps,
        "steps_per_second_median": 1.0 / statistics.median(step_s),
        "steps_per_second_mean": steps / sum(step_s),
        "reset_seconds_median": statistics.median(reset_s),
        "reset_seconds_max": max(reset_s),
        "frame_phase_ms_median": {name: statistics.median(ms) for name, ms in phases.items()},
        "threads": numba.get_num_threads(),
    }


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=tuple(PRESETS), default="fast")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--resets", type=int, default=10)
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    emit_json(run(args.preset, args.steps, args.resets), args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
