"""Env steps per second sampled by RLlib's env runners and by stable-baselines3's ``SubprocVecEnv``, as JSON.

For each worker count N in ``--workers``:

- ``rllib``: the PPO algorithm of ``examples/train_rllib.py`` with N env runners (Ray actors, one
  env and one numba thread each). After a warm-up, all runners sample ``--steps`` env steps at
  once (``EnvRunner.sample`` through ``algo.env_runner_group.foreach_env_runner``), once with
  random actions (``rllib-random``) and once with the PPO policy (``rllib-policy``: observation
  connectors and the RLModule's forward pass on every step, as in training).
- ``sb3``: ``make_vec_env(..., vec_env_cls=SubprocVecEnv)`` with N worker processes (one numba
  thread each) stepping ``--steps`` times with random actions.

The rate is the env steps of all workers over the wall time of the timed part. Each figure is
measured ``--repeats`` times and reported with the 1-minute load average before it
(``os.getloadavg``), since other work on the machine slows it.

Usage::

    python examples/rllib_throughput.py --workers 1 2 --steps 300 --out throughput.json
    python examples/rllib_throughput.py --backend sb3 --workers 2 --set scale=0.05
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import time


def _figure(name: str, workers: int, runs: list[tuple[int, float, float]]) -> dict:
    """One benchmark entry from ``(env steps, seconds, load before)`` per repeat."""
    rates = [steps / s for steps, s, _ in runs]
    return {"backend": name, "workers": workers, "env_steps": [r[0] for r in runs], "seconds": [r[1] for r in runs],
            "steps_per_s": rates, "steps_per_s_median": statistics.median(rates),
            "load_1min_before": [r[2] for r in runs]}  # fmt: skip


def time_rllib(env_id: str, env_kwargs: dict, workers: int, steps: int, warm_up: int, repeats: int) -> list[dict]:
    """``rllib-random`` and ``rllib-policy`` figures of ``workers`` env runners (Ray must be initialised)."""
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    import train_rllib
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(train_rllib)  # the runners cannot import the script
    args = train_rllib.parse_args(["--env", env_id, "--num-env-runners", str(workers), "--envs-per-runner", "1"])
    train_rllib.register(env_id)
    algo = train_rllib.build_config(args, env_kwargs).build_algo()
    group = algo.env_runner_group

    def sample(n: int, random_actions: bool) -> int:
        counts = group.foreach_env_runner(
            lambda r: sum(len(e) for e in r.sample(num_timesteps=n, random_actions=random_actions)),
            local_env_runner=False)  # fmt: skip
        return sum(counts)

    figures = []
    for name, random_actions in (("rllib-random", True), ("rllib-policy", False)):
        sample(warm_up, random_actions)
        runs = []
        for _ in range(repeats):
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            n = sample(steps, random_actions)
            runs.append((n, time.perf_counter() - t0, load))
        figures.append(_figure(name, workers, runs))
    algo.stop()
    return figures


def time_sb3(env_id: str, env_kwargs: dict, workers: int, steps: int, warm_up: int, repeats: int) -> dict:
    """The ``sb3`` figure: a ``SubprocVecEnv`` of ``workers`` processes stepping with random actions."""
    import numpy as np
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = make_vec_env(f"gran_env:{env_id}", n_envs=workers, seed=0, vec_env_cls=SubprocVecEnv,
                       vec_env_kwargs={"start_method": "spawn"},
                       env_kwargs={"num_threads": 1, **env_kwargs})  # fmt: skip
    env.action_space.seed(0)
    env.reset()

    def step(n: int) -> int:
        for _ in range(n):
            env.step(np.stack([env.action_space.sample() for _ in range(workers)]))
        return n * workers

    step(warm_up)
    runs = []
    for _ in range(repeats):
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        n = step(steps)
        runs.append((n, time.perf_counter() - t0, load))
    env.close()
    return _figure("sb3", workers, runs)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: measure, print and (``--out``) write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="GranEnv/Excavate-v0")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="env option, value as JSON")
    ap.add_argument("--backend", choices=["rllib", "sb3", "both"], default="both")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=300, help="timed env steps per worker")
    ap.add_argument("--warm-up", type=int, default=20, help="untimed env steps per worker first")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--address", default="", help="as in train_rllib.py: empty for a local Ray, or 'auto'")
    ap.add_argument("--out", help="also write the JSON here")
    args = ap.parse_args(argv)

    from gran_env.bench import parse_overrides
    from sim.bench import emit_json

    env_kwargs = parse_overrides(args.set)
    timing = (args.steps, args.warm_up, args.repeats)
    figures = []
    if args.backend in ("sb3", "both"):
        figures += [time_sb3(args.env, env_kwargs, n, *timing) for n in args.workers]
    if args.backend in ("rllib", "both"):
        import ray

        sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
        from train_rllib import connect

        connect(args.address)
        for n in args.workers:
            figures += time_rllib(args.env, env_kwargs, n, *timing)
        ray.shutdown()
    emit_json({"env": args.env, "env_kwargs": env_kwargs, "steps_per_worker": args.steps, "warm_up": args.warm_up,
               "cpus": os.cpu_count(), "figures": figures}, args.out)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
