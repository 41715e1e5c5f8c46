"""Scripted excavator: run the heuristic dig-and-dump baseline (``gran_env.scripted``) for episodes.

Usage::

    python examples/scripted_excavator.py --episodes 3 --seed 0
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import gran_env  # noqa: F401  (registers the env ids)
from gran_env.scripted import ScriptedExcavator, run_episode


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-steps", type=int, default=None, help="episode limit (default: the registered one)")
    args = ap.parse_args(argv)
    kwargs = {} if args.max_steps is None else {"max_episode_steps": args.max_steps}
    env = gym.make("GranEnv/Excavate-v0", **kwargs)
    policy = ScriptedExcavator(env)
    for k in range(args.episodes):
        res = run_episode(env, args.seed + k, policy)
        print(f"seed {res['seed']}: dumped {res['mass_dumped']:.2f} / {res['target']:.2f} kg, "
              f"success {res['success']}, {res['steps']} steps, return {res['return']:.2f}")  # fmt: skip
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
