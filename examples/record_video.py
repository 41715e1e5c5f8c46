"""Record an episode of the scripted excavator through ``gymnasium.wrappers.RecordVideo``.

Usage::

    python examples/record_video.py --out videos --steps 200
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import gran_env  # noqa: F401  (registers the env ids)
from gran_env.scripted import ScriptedExcavator


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="videos", help="folder for the MP4 files")
    ap.add_argument("--steps", type=int, default=gran_env.MAX_EPISODE_STEPS)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    env = gym.make("GranEnv/Excavate-v0", render_mode="rgb_array", max_episode_steps=args.steps)
    env = gym.wrappers.RecordVideo(env, args.out, episode_trigger=lambda k: True, name_prefix="excavate",
                                   disable_logger=True)  # fmt: skip
    policy = ScriptedExcavator(env)
    env.reset(seed=args.seed)
    done = False
    while not done:
        *_, terminated, truncated, info = env.step(policy.act())
        done = terminated or truncated
    env.close()
    print(f"dumped {info['mass_dumped']:.2f} kg; video in {args.out}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
