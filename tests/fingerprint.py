"""Digests of the simulated state: the same code and seed must give the same digests.

Run with a tree on the path to fingerprint that tree, e.g. to check that a restructure keeps
results bit-identical against a commit checked out in ``/tmp/base``::

    PYTHONPATH=/tmp/base python tests/fingerprint.py --out base.json
    PYTHONPATH=. python tests/fingerprint.py --out head.json
    python tests/fingerprint.py --compare base.json head.json

It uses only the public API (``sim.scenes.build``, ``Simulator.snapshot``, ``gymnasium.make``,
``get_state``), so it runs on any tree that has it. Each case digests the full snapshot
(SHA-256 of every array's bytes in key order) after a number of frames or env steps.

The kernels are compiled afresh into a private numba cache directory (unless ``--cached``), so
two runs compare the same kind of machine code whatever other processes left in the cache.
"""

from __future__ import annotations

import argparse
import atexit
import hashlib
import json
import os
import shutil
import sys
import tempfile

if "--cached" not in sys.argv:  # before numba is imported
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="fingerprint-numba-")
    atexit.register(shutil.rmtree, os.environ["NUMBA_CACHE_DIR"], ignore_errors=True)

import numpy as np  # noqa: E402

#: (name, scene, frames, SimParams overrides): every scene in fixed and adaptive mode with grains.
SCENE_CASES = (
    ("piling_fixed", "piling", 90, {"hr_per_lr": 4}),
    ("piling_adaptive", "piling", 150, {"hr_per_lr": 4, "adaptive": True}),
    ("compact_box_adaptive", "compact_box", 120, {"hr_per_lr": 4, "adaptive": True}),
    ("excavator_fixed", "excavator", 90, {"hr_per_lr": 4}),
    ("excavator_adaptive", "excavator", 150, {"hr_per_lr": 4, "adaptive": True}),
)


def digest(arrays: dict) -> str:
    """SHA-256 over the keys and the raw bytes of every array of ``arrays``, in sorted key order."""
    h = hashlib.sha256()
    for key in sorted(arrays):
        a = np.ascontiguousarray(np.asarray(arrays[key]))
        h.update(key.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes() if a.dtype != object else repr(a.tolist()).encode())
    return h.hexdigest()


def scene_digests(scale: float) -> dict[str, str]:
    """Digest of each :data:`SCENE_CASES` case after its frames (seed 3)."""
    import sim

    out = {}
    for name, scene, frames, overrides in SCENE_CASES:
        s = sim.scenes.build(scene, seed=3, scale=scale, **overrides)
        s.step(frames)
        out[name] = digest(s.snapshot())
    return out


def env_digests(steps: int) -> dict[str, str]:
    """Digest of a scripted ``GranEnv/Excavate-v0`` episode (fixed and adaptive), state and observations."""
    import gymnasium as gym

    import gran_env  # noqa: F401
    from gran_env.scripted import ScriptedExcavator

    out = {}
    for adaptive in (False, True):
        env = gym.make("GranEnv/Excavate-v0", adaptive=adaptive)
        obs, _ = env.reset(seed=5)
        policy = ScriptedExcavator(env)
        h = hashlib.sha256()
        for _ in range(steps):
            obs, reward, terminated, truncated, _ = env.step(policy.act())
            h.update(digest(obs).encode())
            h.update(np.float64(reward).tobytes())
            if terminated or truncated:
                break
        h.update(digest(env.unwrapped.get_state()).encode())
        out[f"env_{'adaptive' if adaptive else 'fixed'}"] = h.hexdigest()
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    """Print (or write) the digests as JSON, or compare two such files (exit 1 on a difference)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=0.15, help="scene particle-count factor")
    ap.add_argument("--steps", type=int, default=60, help="env steps per episode")
    ap.add_argument("--out", help="write the JSON here")
    ap.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two JSON files")
    ap.add_argument("--cached", action="store_true", help="use the project's numba cache (faster)")
    args = ap.parse_args(argv)
    if args.compare:
        a, b = (json.load(open(p)) for p in args.compare)
        diff = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
        print(json.dumps({"same": not diff, "different": diff}, indent=1))
        return 1 if diff else 0
    result = {**scene_digests(args.scale), **env_digests(args.steps)}
    text = json.dumps(result, indent=1)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
