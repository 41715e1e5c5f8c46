"""Random agent: uniform random actions on ``GranEnv/Excavate-v0``, the lower baseline.

Usage::

    python examples/random_agent.py --episodes 2 --steps 100
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import gran_env  # noqa: F401  (registers the env ids)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--steps", type=int, default=gran_env.MAX_EPISODE_STEPS, help="steps per episode at most")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    env = gym.make("GranEnv/Excavate-v0", max_episode_steps=args.steps)
    for k in range(args.episodes):
        obs, info = env.reset(seed=args.seed + k)
        env.action_space.seed(args.seed + k)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            total += reward
            done = terminated or truncated
        print(f"episode {k}: return {total:.3f}, dumped {info['mass_dumped']:.3f} kg, "
              f"spilled {info['mass_spilled']:.3f} kg, success {info['success']}")  # fmt: skip
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
