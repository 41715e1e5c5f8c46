"""The main job: ``python -m gran_env`` runs the scripted excavator for one episode.

It shows a progress bar, prints what was dug and dumped and the env steps per second, and
writes an animation of the episode (GIF, or MP4 when the name ends in .mp4). Before the
episode it checks the output: an MP4 needs the video extra (``pip install "gran-env[video]"``,
for imageio-ffmpeg), else ``gymnasium.error.DependencyNotInstalled`` is raised at once; another
extension or a missing folder is a usage error.

Usage::

    python -m gran_env --seed 0 --out excavation.gif
"""

from __future__ import annotations

import argparse
import importlib
import pathlib
import time

import gymnasium as gym

import gran_env  # noqa: F401
from gran_env.scripted import ScriptedExcavator


def check_video_writer() -> None:
    """Raise ``DependencyNotInstalled`` naming the ``video`` extra unless imageio can write MP4.

    imageio writes MP4 through imageio-ffmpeg (the ``video`` extra) or PyAV.
    """
    for module in ("imageio_ffmpeg", "av"):
        try:
            importlib.import_module(module)
            return
        except ImportError:
            continue
    raise gym.error.DependencyNotInstalled(
        'writing an MP4 needs imageio-ffmpeg: pip install "gran-env[video]" (or write a .gif)'
    )


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="fast", choices=("fast", "paper"))
    ap.add_argument("--max-steps", type=int, default=gran_env.MAX_EPISODE_STEPS)
    ap.add_argument("--out", default="excavation.gif", help="animation path (.gif or .mp4); '' for none")
    ap.add_argument("--every", type=int, default=2, help="keep every k-th frame in the animation")
    args = ap.parse_args(argv)
    if args.out:
        out = pathlib.Path(args.out)
        if out.suffix.lower() not in (".gif", ".mp4"):
            ap.error(f"--out {args.out!r}: expected a .gif or .mp4 file name, or '' for none")
        if not out.parent.is_dir():
            ap.error(f"--out {args.out!r}: the folder {str(out.parent)!r} does not exist")
        if out.suffix.lower() == ".mp4":
            check_video_writer()

    import imageio.v2 as imageio
    from tqdm import tqdm

    env = gym.make("GranEnv/Excavate-v0", preset=args.preset, render_mode="rgb_array",
                   max_episode_steps=args.max_steps)  # fmt: skip
    policy = ScriptedExcavator(env)
    obs, info = env.reset(seed=args.seed)
    frames = [env.render()] if args.out else []
    sim_time = 0.0
    t0 = time.perf_counter()
    steps = 0
    with tqdm(total=args.max_steps, desc="excavating", unit="step") as bar:
        while True:
            obs, reward, terminated, truncated, info = env.step(policy.act())
            steps += 1
            t1 = time.perf_counter()
            if steps > 1:  # the first step loads or compiles the numba kernels
                sim_time += t1 - t0
            if args.out and steps % args.every == 0:
                frames.append(env.render())
            t0 = time.perf_counter()
            bar.update(1)
            bar.set_postfix(dumped=f"{info['mass_dumped']:.2f}kg", load=f"{info['mass_in_bucket']:.2f}kg")
            if terminated or truncated:
                break
    dug = info["total_mass"] - info["mass_in_bed"]
    print(f"dug {dug:.2f} kg from the bed, dumped {info['mass_dumped']:.2f} kg of a {info['target_mass']:.2f} kg "
          f"target (success: {info['success']}), spilled {info['mass_spilled']:.2f} kg")  # fmt: skip
    timed = max(steps - 1, 1)
    print(f"{timed} steps after the first in {sim_time:.2f} s of env time: {timed / max(sim_time, 1e-9):.1f} "
          "env steps per second "
          f"({info['n_lr']} LR particles, {info['n_hr']} HR grains)")  # fmt: skip
    if args.out:
        fps = env.metadata["render_fps"] / args.every
        if args.out.lower().endswith(".mp4"):
            imageio.mimsave(args.out, frames, fps=fps)
        else:
            imageio.mimsave(args.out, frames, duration=1000.0 / fps, loop=0)
        print(f"wrote {args.out} ({len(frames)} frames)")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
