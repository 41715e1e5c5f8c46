"""Env steps per second sampled by RLlib's env runners and by stable-baselines3's ``SubprocVecEnv``, as JSON.

For each worker count N in ``--workers``:

- ``rllib``: the PPO algorithm of ``examples/train_rllib.py`` with N env runners (Ray actors, one
  env and one numba thread each). After a warm-up, all runners start new episodes and sample
  ``--steps`` env steps at once (``EnvRunner.sample`` through
  ``algo.env_runner_group.foreach_env_runner``), once with random actions (``rllib-random``) and
  once with the PPO policy (``rllib-policy``: observation connectors and the RLModule's forward
  pass on every step, as in training).
- ``sb3``: ``make_vec_env(..., vec_env_cls=SubprocVecEnv)`` with N worker processes (one numba
  thread each) stepping ``--steps`` times with random actions.

The rate is the env steps of all workers over the wall time of the timed part. For each N the
backends are built and warmed up together, then timed in turn, ``--repeats`` rounds, so that a
change of machine load falls on all of them alike; each figure comes with the 1-minute load
average before it (``os.getloadavg``), since other work on the machine slows it.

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


def rllib_samplers(env_id: str, env_kwargs: dict, workers: int):
    """``({"rllib-random": f, "rllib-policy": g}, close)`` for ``workers`` env runners (Ray must be initialised).

    ``f(n)`` / ``g(n)``: every runner starts new episodes and samples ``n`` env steps, all at once
    (random actions / the PPO policy); returns the env steps of all runners. (A runner cannot go
    on with an episode of policy steps in random actions: RLlib 2.61 fails its episode check.)
    """
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    import train_rllib
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(train_rllib)  # the runners cannot import the script
    args = train_rllib.parse_args(["--env", env_id, "--num-env-runners", str(workers), "--envs-per-runner", "1"])
    train_rllib.register(env_id)
    algo = train_rllib.build_config(args, env_kwargs).build_algo()

    def sampler(random_actions: bool):
        def sample(n: int) -> int:
            counts = algo.env_runner_group.foreach_env_runner(
                lambda r: sum(len(e) for e in r.sample(num_timesteps=n, random_actions=random_actions,
                                                       force_reset=True)),
                local_env_runner=False)  # fmt: skip
            return sum(counts)

        return sample

    return {"rllib-random": sampler(True), "rllib-policy": sampler(False)}, algo.stop


def sb3_samplers(env_id: str, env_kwargs: dict, workers: int):
    """``({"sb3": f}, close)``: ``f(n)`` steps a ``SubprocVecEnv`` of ``workers`` processes ``n`` times at random."""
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

    return {"sb3": step}, env.close


def measure(samplers: dict, workers: int, steps: int, warm_up: int, repeats: int) -> list[dict]:
    """Warm every sampler up, then time each in turn, ``repeats`` rounds (so a change of load hits all alike).

    Raises:
        RuntimeError: a sampler stepped fewer than ``steps * workers`` env steps.
    """
    for sample in samplers.values():
        sample(warm_up)
    runs: dict[str, list] = {name: [] for name in samplers}
    for _ in range(repeats):
        for name, sample in samplers.items():
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            n = sample(steps)
            runs[name].append((n, time.perf_counter() - t0, load))
            if n < steps * workers:  # a failed RLlib runner returns nothing (RLlib restarts it)
                raise RuntimeError(f"{name}: {n} env steps sampled, expected {steps * workers}")
    return [_figure(name, workers, r) for name, r in runs.items()]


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
    backends = ["sb3", "rllib"] if args.backend == "both" else [args.backend]
    if "rllib" in backends:
        sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
        from train_rllib import connect

        connect(args.address)
    figures = []
    for n in args.workers:
        samplers, closers = {}, []
        for backend in backends:
            made, close = (sb3_samplers if backend == "sb3" else rllib_samplers)(args.env, env_kwargs, n)
            samplers.update(made)
            closers.append(close)
        figures += measure(samplers, n, args.steps, args.warm_up, args.repeats)
        for close in closers:
            close()
    if "rllib" in backends:
        import ray

        ray.shutdown()
    emit_json({"env": args.env, "env_kwargs": env_kwargs, "steps_per_worker": args.steps, "warm_up": args.warm_up,
               "cpus": os.cpu_count(), "figures": figures}, args.out)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
