"""Train PPO with RLlib (new API stack) on a ``GranEnv/*`` env, on a local Ray or on a running Ray cluster.

The env is registered with ``ray.tune.register_env``; RLlib's env runners (Ray actors, one CPU
each) step ``--envs-per-runner`` envs each, with one numba thread per env (``num_threads=1``).
RLlib's own connectors handle the ``Dict`` observation: ``FlattenObservations`` joins the
heightmap and the bucket vector into one vector and ``MeanStdFilter`` normalizes it for the
default MLP RLModule. Each env is seeded by :func:`seed_for` from the run seed, its runner's
index and its index in the runner. Every iteration prints the env steps sampled, their rate
(per second of the iteration's wall time), the mean episode return and the env steps of each
runner; ``--out`` receives ``progress.jsonl`` (one line per iteration),
``summary.json`` and the checkpoint (``algo.save``) in ``checkpoint/``.

Usage::

    python examples/train_rllib.py --iterations 10 --num-env-runners 2 --out runs/rllib   # a local Ray
    python examples/train_rllib.py --address auto --num-env-runners 8 --out runs/rllib    # the running cluster
    python examples/train_rllib.py --set scale=0.05 --set hr_per_lr=2 --train-batch 64 --iterations 1
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import pathlib
import time

#: Env runner indices the seeding rule keeps apart: 0 is RLlib's local runner, 1, 2, ... its remote ones.
MAX_RUNNERS = 10_000
#: Envs per runner the seeding rule keeps apart.
MAX_ENVS_PER_RUNNER = 1_000
#: Episodes per env runner in the reported mean return (RLlib's smoothing window).
RETURN_WINDOW = 10


def seed_for(run_seed: int, runner_index: int, env_index: int) -> int:
    """The reset seed of env ``env_index`` of env runner ``runner_index`` in the run seeded ``run_seed``.

    ``(run_seed * MAX_RUNNERS + runner_index) * MAX_ENVS_PER_RUNNER + env_index``: distinct for
    distinct arguments, so no two envs of a run (nor of two runs) share a seed.

    Raises:
        ValueError: ``run_seed < 0``, or an index outside ``[0, MAX_RUNNERS)`` / ``[0, MAX_ENVS_PER_RUNNER)``.
    """
    if run_seed < 0:
        raise ValueError(f"run_seed must be >= 0, got {run_seed}")
    if not 0 <= runner_index < MAX_RUNNERS:
        raise ValueError(f"runner_index must be in [0, {MAX_RUNNERS}), got {runner_index}")
    if not 0 <= env_index < MAX_ENVS_PER_RUNNER:
        raise ValueError(f"env_index must be in [0, {MAX_ENVS_PER_RUNNER}), got {env_index}")
    return (run_seed * MAX_RUNNERS + runner_index) * MAX_ENVS_PER_RUNNER + env_index


def make_env(env_id: str, env_config: dict):
    """RLlib env creator: ``gym.make(env_id, **env_config)`` in the env runner's process.

    Imports ``gran_env`` there, which registers the ``GranEnv/*`` ids.
    """
    import gymnasium as gym

    import gran_env  # noqa: F401

    return gym.make(env_id, **dict(env_config))


def register(env_id: str) -> None:
    """Register ``env_id`` with ``ray.tune.register_env`` (creator :func:`make_env`) under its own name."""
    from ray.tune.registry import register_env

    register_env(env_id, functools.partial(make_env, env_id))


def seed_envs(*, env_runner, env, run_seed: int, **kwargs) -> None:
    """``on_environment_created`` callback: reset env ``i`` of the runner with ``seed_for(run_seed, runner, i)``.

    RLlib's first reset afterwards passes no seed, so each env goes on from its seeded generator.
    The runner's torch generator (action sampling) is seeded with the seed of its env 0.
    """
    import torch

    seeds = [seed_for(run_seed, env_runner.worker_index, i) for i in range(env.num_envs)]
    env.reset(seed=seeds)
    torch.manual_seed(seeds[0])


def count_env_steps(*, env_runner, metrics_logger, samples, **kwargs) -> None:
    """``on_sample_end`` callback: add the runner's sampled env steps to ``env_steps_by_runner/<index>``."""
    steps = sum(len(episode) for episode in samples)
    metrics_logger.log_value(("env_steps_by_runner", str(env_runner.worker_index)), steps, reduce="lifetime_sum")


def observation_connectors(env, spaces, device) -> list:
    """Env-to-module connector pieces: flatten the ``Dict`` observation, then normalize it (running mean, std)."""
    from ray.rllib.connectors.env_to_module import FlattenObservations, MeanStdFilter

    return [FlattenObservations(), MeanStdFilter()]


def build_config(args: argparse.Namespace, env_kwargs: dict):
    """The ``PPOConfig`` of a run: env, env runners, connectors, PPO hyperparameters, callbacks.

    ``env_kwargs`` go to ``gym.make`` on every runner, with ``num_threads=1`` unless they set it.
    The env ``args.env`` must be registered first (:func:`register`).
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    return (
        PPOConfig()
        .environment(args.env, env_config={"num_threads": 1, **env_kwargs})
        # sample_timeout_s=None: wait for every runner's share of the batch (RLlib drops a share
        # that takes over 60 s by default, which a slow site or a busy node can exceed)
        .env_runners(num_env_runners=args.num_env_runners, num_envs_per_env_runner=args.envs_per_runner,
                     env_to_module_connector=observation_connectors, sample_timeout_s=None)  # fmt: skip
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=args.train_batch, minibatch_size=args.minibatch,
                  num_epochs=args.epochs, lr=args.lr, gamma=0.99, lambda_=0.95, clip_param=0.2,
                  entropy_coeff=args.entropy_coeff)  # fmt: skip
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[256, 256], fcnet_activation="relu"))
        # the reported mean return: over each runner's last RETURN_WINDOW episodes, about one iteration's
        .reporting(metrics_num_episodes_for_smoothing=RETURN_WINDOW)
        .callbacks(on_environment_created=functools.partial(seed_envs, run_seed=args.seed),
                   on_sample_end=count_env_steps)  # fmt: skip
    )


def _number(value) -> float | None:
    """``value`` as a float, ``None`` if it is missing or not finite."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def iteration_record(result: dict, iteration: int, wall_s: float) -> dict:
    """The figures of one ``algo.train()`` result: env steps, their rate, return, steps per runner.

    ``steps_per_s``: the env steps sampled in the iteration over ``wall_s``, its wall time
    (sampling on all runners, then the update). ``return_mean`` (RLlib's mean over each runner's
    last :data:`RETURN_WINDOW` episodes) is ``None`` while no episode has ended;
    ``env_steps_by_runner`` counts since the start.
    """
    runners = result.get("env_runners", {})
    steps = int(float(runners.get("num_env_steps_sampled", 0)))
    by_runner = runners.get("env_steps_by_runner", {})
    return {
        "iteration": iteration,
        "env_steps": steps,
        "env_steps_lifetime": int(float(runners.get("num_env_steps_sampled_lifetime", 0))),
        "iteration_s": wall_s,
        "steps_per_s": steps / wall_s if wall_s > 0 else None,
        "return_mean": _number(runners.get("episode_return_mean")),
        "episodes": int(float(runners.get("num_episodes_lifetime", 0))),
        "env_steps_by_runner": {k: int(float(by_runner[k])) for k in sorted(by_runner, key=int)},
    }


def describe(record: dict) -> str:
    """One line for the console from an :func:`iteration_record`."""
    ret = record["return_mean"]
    return (f"iteration {record['iteration']}: {record['env_steps']} env steps in {record['iteration_s']:.1f} s, "
            f"{record['steps_per_s']:.1f} env steps/s, return {'n/a' if ret is None else f'{ret:.2f}'} "
            f"({record['episodes']} episodes), env steps by runner {record['env_steps_by_runner']}")  # fmt: skip


def connect(address: str) -> None:
    """Start a local Ray (``address`` empty) or join a running cluster (``auto``, ``host:port``)."""
    import ray

    if address:
        ray.init(address=address)
    else:
        ray.init(address="local", include_dashboard=False)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line of :func:`main`."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="GranEnv/Excavate-v0", help="a registered GranEnv/* id")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="env option (gym.make keyword), value as JSON, e.g. --set scale=0.05; repeatable")
    ap.add_argument("--address", default="", help="empty: start a local Ray; 'auto': join the running cluster "
                    "(RAY_ADDRESS if set); or the head's host:port")
    ap.add_argument("--num-env-runners", type=int, default=2, help="env runner actors (one CPU each)")
    ap.add_argument("--envs-per-runner", type=int, default=1)
    ap.add_argument("--iterations", type=int, default=10, help="algo.train() calls")
    ap.add_argument("--train-batch", type=int, default=2048, help="env steps per iteration")
    ap.add_argument("--minibatch", type=int, default=128)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--entropy-coeff", type=float, default=0.005)
    ap.add_argument("--seed", type=int, default=0, help="run seed: env seeds, network initialisation")
    ap.add_argument("--checkpoint-every", type=int, default=0, help="also save every N iterations (0: at the end)")
    ap.add_argument("--resume", metavar="CHECKPOINT", help="go on from this checkpoint (its env, env options, "
                    "runners and hyperparameters; --env must name its env)")
    ap.add_argument("--out", default="runs/rllib")
    return ap.parse_args(argv)  # fmt: skip


def train(algo, iterations: int, out: pathlib.Path, checkpoint_every: int = 0, append: bool = False) -> list[dict]:
    """Run ``iterations`` ``algo.train()`` calls; print each, write it to ``out/progress.jsonl``, return them all.

    ``append``: add to an existing ``progress.jsonl`` (a resumed run) instead of starting it anew.
    Also saves ``out/checkpoint_NNNN`` every ``checkpoint_every`` iterations (0: never) before the last.
    """
    records = []
    with open(out / "progress.jsonl", "a" if append else "w") as progress:
        for k in range(1, iterations + 1):
            t0 = time.perf_counter()
            result = algo.train()
            records.append(iteration_record(result, int(result["training_iteration"]), time.perf_counter() - t0))
            print(describe(records[-1]), flush=True)
            progress.write(json.dumps(records[-1]) + "\n")
            if checkpoint_every and k % checkpoint_every == 0 and k < iterations:
                algo.save(str((out / f"checkpoint_{records[-1]['iteration']:04d}").resolve()))
    return records


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: build (or restore) the algorithm, train, record, save the checkpoint."""
    args = parse_args(argv)
    import gymnasium as gym

    import gran_env
    from gran_env.bench import parse_overrides

    if not args.env.startswith("GranEnv/") or args.env not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("GranEnv/"))
        raise SystemExit(f"--env {args.env!r}: not a registered GranEnv/* id ({', '.join(known)})")
    env_kwargs = parse_overrides(args.set)
    connect(args.address)
    import ray
    from ray.rllib.algorithms.algorithm import Algorithm
    from ray.rllib.utils.debug import update_global_seed_if_necessary

    register(args.env)
    if args.resume:
        algo = Algorithm.from_checkpoint(str(pathlib.Path(args.resume).resolve()))
    else:
        update_global_seed_if_necessary("torch", args.seed)  # the learner's network initialisation
        algo = build_config(args, env_kwargs).build_algo()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    records = train(algo, args.iterations, out, args.checkpoint_every, append=bool(args.resume))
    checkpoint = algo.save(str((out / "checkpoint").resolve())).checkpoint.path
    cfg = algo.config
    summary = {"env": cfg.env, "env_config": dict(cfg.env_config), "address": args.address or "local",
               "resumed_from": args.resume, "num_env_runners": cfg.num_env_runners,
               "envs_per_runner": cfg.num_envs_per_env_runner, "seed": None if args.resume else args.seed,
               "ray": ray.__version__,
               "gran_env": gran_env.__version__, "iterations": records, "checkpoint": str(checkpoint),
               "env_steps_by_runner": records[-1]["env_steps_by_runner"] if records else {}}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"checkpoint: {checkpoint}")
    algo.stop()
    ray.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
