"""The main job: ``python -m gran_env`` runs the scripted excavator for one episode.

It shows a progress bar, prints what was dug and dumped and the env steps per second, and
writes a video of the episode through ``gymnasium.utils.save_video``: the MP4
``<out>/<name-prefix>-episode-0.mp4``, named as ``gymnasium.wrappers.RecordVideo`` names its
files. The video needs moviepy, the video extra (``pip install "gran-env[video]"``): without it
the default run writes no video and says so, and an explicit ``--out`` raises
``gymnasium.error.DependencyNotInstalled`` before the episode; an ``--out`` that is a file, or is
named like a video file, is a usage error.

Usage::

    python -m gran_env --seed 0 --out videos
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import threading
import time

import gymnasium as gym

import gran_env  # noqa: F401
from gran_env.scripted import ScriptedExcavator
from gran_env.warmup import compile_kernels_ahead


def check_video_writer():
    """Return ``gymnasium.utils.save_video.save_video``, or raise ``DependencyNotInstalled`` naming the video extra.

    ``save_video`` writes MP4 through moviepy, which the ``video`` extra installs.
    """
    try:
        from gymnasium.utils.save_video import save_video
    except (ImportError, gym.error.DependencyNotInstalled) as e:
        raise gym.error.DependencyNotInstalled(
            'writing the video needs moviepy: pip install "gran-env[video]" (or --out "" for no video)'
        ) from e
    return save_video


def _has_video_extra() -> bool:
    """Whether moviepy, which ``save_video`` writes with, imports."""
    try:
        import moviepy  # noqa: F401
    except ImportError:
        return False
    return True


def _video_path(ap: argparse.ArgumentParser, args: argparse.Namespace) -> pathlib.Path | None:
    """The MP4 that ``save_video`` writes for ``args``, or None for ``--out ''``; exits on a bad ``--out``."""
    if not args.out:
        return None
    folder = pathlib.Path(args.out)
    if folder.suffix.lower() in (".gif", ".mp4"):
        ap.error(f"--out {args.out!r}: expected the folder for the video, not a file name")
    if folder.exists() and not folder.is_dir():
        ap.error(f"--out {args.out!r}: a file, expected a folder")
    return folder / f"{args.name_prefix}-episode-0.mp4"


#: Seconds the first reset and step may take before the main job says that numba is compiling.
COMPILE_NOTICE_AFTER = 2.0


def compile_notice(after: float = COMPILE_NOTICE_AFTER) -> threading.Timer:
    """A started timer that prints, unless cancelled within ``after`` seconds, that the kernels compile.

    A fresh install compiles the simulator's numba kernels in its first reset and steps (they are
    cached on disk afterwards); cancel the timer once the first step has returned.
    """
    timer = threading.Timer(after, print, args=(
        "compiling the simulator's numba kernels: the first run takes about 35 s on two cores (they are cached on "
        "disk for later runs)",), kwargs={"file": sys.stderr, "flush": True})  # fmt: skip
    timer.daemon = True
    timer.start()
    return timer


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="fast", choices=("fast", "paper"))
    ap.add_argument("--max-steps", type=int, default=gran_env.MAX_EPISODE_STEPS)
    ap.add_argument("--out", default=None, help="folder for the MP4 (made if missing); '' for no video "
                    "(default: videos, when the video extra is installed)")  # fmt: skip
    ap.add_argument("--name-prefix", default="excavation", help="the MP4's name: <prefix>-episode-0.mp4")
    ap.add_argument("--every", type=int, default=2, help="keep every k-th frame in the video")
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = "videos" if _has_video_extra() else ""
        if not args.out:
            print('no video: the video extra is not installed (pip install "gran-env[video]")')
    video = _video_path(ap, args)
    save_video = check_video_writer() if video else None

    from tqdm import tqdm

    env = gym.make("GranEnv/Excavate-v0", preset=args.preset, render_mode="rgb_array",
                   max_episode_steps=args.max_steps)  # fmt: skip
    policy = ScriptedExcavator(env)
    notice = compile_notice()
    compile_kernels_ahead(env.unwrapped.config, notice=lambda text: print(text, file=sys.stderr, flush=True))
    obs, info = env.reset(seed=args.seed)
    frames = [env.render()] if video else []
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
            else:
                notice.cancel()
            if video and steps % args.every == 0:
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
    if video:
        save_video(frames, str(video.parent), episode_trigger=lambda episode: True, name_prefix=args.name_prefix,
                   fps=env.metadata["render_fps"] / args.every)  # fmt: skip
        print(f"wrote {video} ({len(frames)} frames)")
    env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
