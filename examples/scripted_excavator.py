"""Scripted baselines: run a task's heuristic controller (``gran_env.scripted.policy_for``) for episodes.

Usage::

    python examples/scripted_excavator.py --episodes 3 --seed 0
    python examples/scripted_excavator.py --env-id GranEnv/Trench-v0
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import gran_env  # noqa: F401  (registers the env ids)
from gran_env.scripted import policy_for, run_episode


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env-id", default="GranEnv/Excavate-v0", help="a registered gran-env id (gran_env.ENV_IDS)")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=None, help="episode limit (default: the registered one)")
    args = ap.parse_args(argv)
    kwargs = {} if args.max_steps is None else {"max_episode_steps": args.max_steps}
    env = gym.make(args.env_id, **kwargs)
    policy = policy_for(env)
    for k in range(args.episodes):
        res = run_episode(env, args.seed + k, policy)
        measures = ", ".join(f"{key} {res[key]:.3f}" for key in env.unwrapped.task.episode_keys if key != "success")
        print(f"seed {res['seed']}: success {res['success']}, {res['steps']} steps, return {res['return']:.2f}; "
              f"{measures}")  # fmt: skip
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
