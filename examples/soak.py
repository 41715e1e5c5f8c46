"""Soak run of ``GranEnv/Excavate-v0``: many env steps of random and bang-bang actions, checked at every step.

Not a CI test: the default 100,000 steps took 44 minutes on one numba thread of a 2-core machine
(docs/environment.md has that run's figures). Episodes run back to
back, each reset with its own seed (``--seed``, ``--seed`` + 1, ...), alternating the env's
fixed and adaptive modes (``--modes``). Actions come in segments of 1 to ``--max-hold`` steps,
alternately uniform random (a new draw every step) and bang-bang (every component at its low or
high bound, drawn once and held for the segment).

After every reset and step it checks:

- ``nonfinite_obs``, ``obs_outside_space``, ``nonfinite_reward``: NaN or inf in the observation
  or the reward, an observation outside the observation space;
- ``mass_sum``: ``mass_in_bed + mass_in_bucket + mass_dumped + mass_spilled == total_mass``
  exactly (the env reports masses on a 2^-32 kg grid, where the sum is exact);
  ``mass_drift``: ``total_mass`` differs from the reset's by more than the parts' rounding allows
  (4 steps of 2^-32 kg) plus 1e-12 relative (merges add masses in floating point; the env test's
  relative tolerance), the largest drift is reported; ``hr_count``: the grain count changed;
  ``reward_terms``: the reward terms do not sum to the reward within 1e-12; ``diverged``;
  ``exception``: reset or step raised;
- ``{lr,hr}_outside_domain``, ``{lr,hr}_in_plate``, ``{lr,hr}_in_obstacle``: an LR particle or
  HR grain of radius r whose centre is closer than r (1 - ``--tol``) to the floor or a container
  wall (or beyond them), to a bucket plate (signed distance to the union of the plate boxes in
  the bucket's body frame) or to the divider. The solver's last projection of every substep
  puts LR centres exactly r from these colliders, and the grain update projects grains to their
  radius from the plates and divider and clamps them into the container, so only rounding
  should remain: the default ``--tol`` 0.01 (a hundredth of the radius, the env test's margin)
  separates rounding from a real overlap;
- ``rss_growth``: the resident memory grew by more than ``--rss-limit`` MiB between the first
  sample at or after a tenth of the run (numba's compilation and the envs' buffers are in place
  by then) and the last sample.

It writes a JSON report (the count of each failure, the first ``--examples`` of each, the RSS
and steps/s samples taken every ``--rss-every`` steps) and a PNG of RSS and steps/s against the
step. The exit status is 1 when anything failed.

Usage::

    python examples/soak.py --steps 100000 --json soak.json --png soak.png
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import gymnasium as gym
import numpy as np

import gran_env  # noqa: F401  (registers the env ids)
from gran_env.tasks import MASS_GRID

#: Every failure kind the soak counts (see the module docstring).
KINDS = ("nonfinite_obs", "obs_outside_space", "nonfinite_reward", "mass_sum", "mass_drift", "hr_count",
         "reward_terms", "diverged", "exception", "lr_outside_domain", "hr_outside_domain", "lr_in_plate",
         "hr_in_plate", "lr_in_obstacle", "hr_in_obstacle", "rss_growth")  # fmt: skip
MASS_KEYS = ("mass_in_bed", "mass_in_bucket", "mass_dumped", "mass_spilled")
#: ``total_mass`` is the sum of the four parts, each rounded to the nearest multiple of 1 / ``MASS_GRID``
#: kg (``gran_env.tasks``): each carries up to half a step of rounding, so two totals of the same mass
#: differ by up to 4 steps when mass changes place.
MASS_DRIFT_GRID_STEPS = 4


def rss_mib() -> float:
    """Resident set size of this process [MiB]: psutil if installed, else ``/proc/self/statm``, else the peak."""
    try:
        import psutil

        return psutil.Process().memory_info().rss / 2**20
    except ImportError:
        pass
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # peak, KiB on Linux


class Failures:
    """Counts of each failure kind of :data:`KINDS` and the first ``keep`` examples of each."""

    def __init__(self, keep: int) -> None:
        self.keep = keep
        self.counts = dict.fromkeys(KINDS, 0)
        self.examples: dict[str, list[dict]] = {k: [] for k in KINDS}
        self.max_mass_drift = 0.0  # largest |total_mass - total_mass at reset| seen [kg]

    def add(self, kind: str, where: dict, **detail) -> None:
        """Count one failure of ``kind`` at ``where`` (step, episode, seed, mode), keeping ``detail`` if early."""
        self.counts[kind] += 1
        if len(self.examples[kind]) < self.keep:
            self.examples[kind].append({**where, **detail})

    @property
    def total(self) -> int:
        """The number of failures of every kind."""
        return sum(self.counts.values())


class ActionSchedule:
    """Actions in segments of 1 to ``max_hold`` steps, alternately uniform random and bang-bang.

    A random segment draws a new action uniformly in the space's bounds every step; a bang-bang
    segment draws each component's low or high bound once and holds it for the segment.
    """

    def __init__(self, space: gym.spaces.Box, rng: np.random.Generator, max_hold: int) -> None:
        self.space, self.rng, self.max_hold = space, rng, max_hold
        self.left = 0
        self.bang = True  # the first segment is a random one
        self.held = None

    def __call__(self) -> np.ndarray:
        """The next action, shape and dtype of the space."""
        if self.left == 0:
            self.bang = not self.bang
            self.left = int(self.rng.integers(1, self.max_hold + 1))
            pick_high = self.rng.random(self.space.shape) < 0.5
            self.held = np.where(pick_high, self.space.high, self.space.low).astype(self.space.dtype)
        self.left -= 1
        if self.bang:
            return self.held.copy()
        return self.rng.uniform(self.space.low, self.space.high).astype(self.space.dtype)


def box_distance(q: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Signed distance [m] of points ``q`` (k, 3) to the union of boxes (B, 6) = centre, half extents, (k,).

    Negative inside a box; ``inf`` without boxes. All in one frame (transform ``q`` first).
    """
    if boxes.shape[0] == 0:
        return np.full(q.shape[0], np.inf)
    excess = np.abs(q[:, None, :] - boxes[None, :, :3]) - boxes[None, :, 3:]  # (k, B, 3)
    outside = np.linalg.norm(np.maximum(excess, 0.0), axis=2)
    return (outside + np.minimum(excess.max(axis=2), 0.0)).min(axis=1)


def near_box_distance(x: np.ndarray, reach: np.ndarray, boxes: np.ndarray, bucket=None) -> np.ndarray:
    """:func:`box_distance` of world points ``x`` (k, 3) to ``boxes`` (B, 6), ``inf`` for points clear of them.

    The boxes are in the ``bucket``'s body frame if given (its plates), else in the world. Only
    points within ``reach`` (k,) [m] of the boxes' bounding sphere are measured exactly; the
    others are farther than ``reach`` from every box and get ``inf``.
    """
    out = np.full(x.shape[0], np.inf)
    if boxes.shape[0] == 0:
        return out
    lo, hi = (boxes[:, :3] - boxes[:, 3:]).min(axis=0), (boxes[:, :3] + boxes[:, 3:]).max(axis=0)
    centre, radius = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))
    if bucket is not None:
        centre = bucket.rotation @ centre + bucket.position
    d2 = np.einsum("ij,ij->i", x - centre, x - centre)
    near = np.flatnonzero(d2 < (radius + reach) ** 2)
    q = x[near] if bucket is None else bucket.to_body(x[near])
    out[near] = box_distance(q, boxes)
    return out


def geometry_failures(s, tol: float) -> list[tuple[str, dict]]:
    """Particles of simulator ``s`` too close to (or inside) the container, a bucket plate or an obstacle.

    A particle of radius r fails a collider when its centre is closer than r (1 - ``tol``) to it
    (non-finite positions fail the container). Returns (kind, detail) per failing kind: the count,
    the first failing index, its position [m] and the worst clearance in units of the radius
    (distance / r; 1 is touching, below 0 the centre is inside).
    """
    out = []
    groups = [("lr", s.lr.x, s.lr.radius)]
    if s.hr is not None:
        groups.append(("hr", s.hr.x, np.full(s.hr.n, s.hr.radius)))
    lo, hi = s.domain_lo, s.domain_hi
    for name, x, r in groups:
        walls = np.minimum.reduce([x[:, 0] - lo[0], hi[0] - x[:, 0], x[:, 1] - lo[1], hi[1] - x[:, 1], x[:, 2] - lo[2]])
        clearance = {"outside_domain": np.where(np.isfinite(walls), walls, -np.inf)}
        if s.bucket is not None:
            clearance["in_plate"] = near_box_distance(x, r, s.bucket.boxes, s.bucket)
        clearance["in_obstacle"] = near_box_distance(x, r, s.obstacles)
        for what, d in clearance.items():
            ratio = d / r
            bad = np.flatnonzero(ratio < 1.0 - tol)
            if bad.size:
                i = int(bad[np.argmin(ratio[bad])])
                out.append((f"{name}_{what}", {"count": int(bad.size), "index": i, "position": x[i].tolist(),
                                               "radius": float(r[i]), "clearance_radii": float(ratio[i])}))  # fmt: skip
    return out


def step_failures(env, obs, reward, info, ref: dict) -> list[tuple[str, dict]]:
    """The observation, reward and bookkeeping failures of one reset (``reward`` None) or step."""
    out = []
    bad_obs = [k for k, v in obs.items() if not np.all(np.isfinite(v))]
    if bad_obs:
        out.append(("nonfinite_obs", {"keys": bad_obs}))
    if not env.observation_space.contains(obs):
        out.append(("obs_outside_space", {"keys": [k for k in obs if not env.observation_space[k].contains(obs[k])]}))
    if reward is not None and not np.isfinite(reward):
        out.append(("nonfinite_reward", {"reward": float(reward)}))
    parts = {k: info[k] for k in MASS_KEYS}
    if sum(parts.values()) != info["total_mass"]:
        out.append(("mass_sum", {**parts, "total_mass": info["total_mass"]}))
    drift = abs(info["total_mass"] - ref["total_mass"])
    ref["max_drift"] = max(ref.get("max_drift", 0.0), drift)
    if drift > MASS_DRIFT_GRID_STEPS / MASS_GRID + 1e-12 * ref["total_mass"]:
        out.append(("mass_drift", {"total_mass": info["total_mass"], "at_reset": ref["total_mass"],
                                   "grid_steps": drift * MASS_GRID}))  # fmt: skip
    if info["n_hr"] != ref["n_hr"]:
        out.append(("hr_count", {"n_hr": info["n_hr"], "at_reset": ref["n_hr"]}))
    if reward is not None and abs(sum(info["reward_terms"].values()) - reward) > 1e-12:
        out.append(("reward_terms", {"reward": float(reward), "terms": info["reward_terms"]}))
    if info.get("diverged"):
        out.append(("diverged", {}))
    return out


def check(env, obs, reward, info, ref: dict, where: dict, failures: Failures, tol: float) -> None:
    """Run every per-step check (:func:`step_failures`, :func:`geometry_failures`) and record what fails."""
    for kind, detail in step_failures(env, obs, reward, info, ref) + geometry_failures(env.unwrapped.sim, tol):
        failures.add(kind, where, **detail)
    failures.max_mass_drift = max(failures.max_mass_drift, ref.get("max_drift", 0.0))


def run_episode(env, seed: int, budget: int, schedule: ActionSchedule, where: dict, failures: Failures,
                tol: float, on_step) -> int:  # fmt: skip
    """Reset ``env`` with ``seed`` and step it until the episode ends or ``budget`` steps ran; returns the steps.

    ``where`` (step at the episode's start, episode, seed, mode) locates the failures recorded in
    ``failures``; ``on_step()`` is called after every step (the caller's RSS and speed sampling).
    """
    def at(k: int) -> dict:
        return {**where, "step": where["step"] + k, "episode_step": k}

    try:
        obs, info = env.reset(seed=seed)
    except Exception as err:  # a soak records every failure and goes on
        failures.add("exception", at(0), error=repr(err), during="reset")
        return 0
    ref = {"total_mass": info["total_mass"], "n_hr": info["n_hr"]}
    check(env, obs, None, info, ref, at(0), failures, tol)
    steps = 0
    while steps < budget:
        action = schedule()
        try:
            obs, reward, terminated, truncated, info = env.step(action)
        except Exception as err:
            failures.add("exception", at(steps + 1), error=repr(err), action=action.tolist(), during="step")
            on_step()
            return steps + 1
        steps += 1
        check(env, obs, reward, info, ref, at(steps), failures, tol)
        on_step()
        if terminated or truncated:
            break
    return steps


class Sampler:
    """RSS [MiB] and env steps per second, sampled every ``every`` steps (and at step 0)."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.step = 0
        self.t0 = self.t_last = time.perf_counter()
        self.samples = [{"step": 0, "rss_mib": rss_mib(), "steps_per_s": None, "elapsed_s": 0.0}]

    def __call__(self) -> None:
        """Count one step; take a sample every ``every`` steps."""
        self.step += 1
        if self.step % self.every == 0:
            self.sample()

    def sample(self) -> None:
        """Record the RSS and the speed since the last sample, unless this step is already sampled."""
        last = self.samples[-1]
        if last["step"] == self.step:
            return
        now = time.perf_counter()
        rate = (self.step - last["step"]) / max(now - self.t_last, 1e-9)
        self.samples.append({"step": self.step, "rss_mib": rss_mib(), "steps_per_s": rate,
                             "elapsed_s": now - self.t0})  # fmt: skip
        self.t_last = now


def rss_growth(samples: list[dict], steps: int) -> float:
    """RSS growth [MiB] from the first sample at or after a tenth of ``steps`` to the last sample."""
    base = next((s for s in samples if s["step"] >= steps / 10), samples[-1])
    return samples[-1]["rss_mib"] - base["rss_mib"]


def soak(args) -> dict:
    """Run the soak described by the parsed ``args``; returns the report (see the module docstring)."""
    modes = ("fixed", "adaptive") if args.modes == "both" else (args.modes,)
    limit = {} if args.episode_steps is None else {"max_episode_steps": args.episode_steps}
    envs = {m: gym.make("GranEnv/Excavate-v0", preset=args.preset, adaptive=(m == "adaptive"), **limit) for m in modes}
    first = envs[modes[0]]
    schedule = ActionSchedule(first.action_space, np.random.default_rng(args.seed), args.max_hold)
    failures = Failures(args.examples)
    sampler = Sampler(args.rss_every)
    done = episode = 0
    while done < args.steps:
        mode = modes[episode % len(modes)]
        seed = args.seed + episode
        where = {"step": done, "episode": episode, "seed": seed, "mode": mode}
        done += max(1, run_episode(envs[mode], seed, args.steps - done, schedule, where, failures, args.tol, sampler))
        episode += 1
    sampler.sample()
    for env in envs.values():
        env.close()
    growth = rss_growth(sampler.samples, args.steps)
    if growth > args.rss_limit:
        failures.add("rss_growth", {"step": done}, growth_mib=growth, limit_mib=args.rss_limit)
    elapsed = sampler.samples[-1]["elapsed_s"]
    return {
        "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
        "steps": done, "episodes": episode, "seeds": [args.seed, args.seed + episode - 1], "modes": list(modes),
        "preset": args.preset, "episode_steps": args.episode_steps, "max_hold": args.max_hold, "tol_radii": args.tol,
        "elapsed_s": elapsed, "steps_per_s": done / max(elapsed, 1e-9),
        "n_failures": failures.total, "failures": failures.counts,
        "max_mass_drift_kg": failures.max_mass_drift, "max_mass_drift_grid_steps": failures.max_mass_drift * MASS_GRID,
        "examples": {k: v for k, v in failures.examples.items() if v},
        "rss_growth_mib": growth, "rss_limit_mib": args.rss_limit, "rss_every": args.rss_every,
        "rss": sampler.samples,
    }  # fmt: skip


def plot(report: dict, png: str) -> None:
    """Save RSS [MiB] and steps/s against the step as two stacked plots in ``png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = report["rss"]
    steps = [s["step"] for s in samples]
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 5), dpi=110)
    top.plot(steps, [s["rss_mib"] for s in samples], marker=".", color="tab:blue")
    top.set_ylabel("RSS [MiB]")
    top.set_title(f"soak: {report['steps']:,} steps, {report['episodes']} episodes, "
                  f"{report['n_failures']} failures")  # fmt: skip
    rated = [s for s in samples if s["steps_per_s"] is not None]
    bottom.plot([s["step"] for s in rated], [s["steps_per_s"] for s in rated], marker=".", color="tab:orange")
    bottom.set_ylabel("env steps / s")
    bottom.set_xlabel("env step")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=100_000, help="env steps in all")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first episode and of the actions")
    ap.add_argument("--modes", choices=("fixed", "adaptive", "both"), default="both")
    ap.add_argument("--preset", default="fast", choices=("fast", "paper"))
    ap.add_argument("--episode-steps", type=int, default=None, help="TimeLimit of an episode (default: the env's 300)")
    ap.add_argument("--max-hold", type=int, default=30, help="longest action segment [steps]")
    ap.add_argument("--tol", type=float, default=0.01, help="allowed overlap with a collider, in radii")
    ap.add_argument("--rss-every", type=int, default=1000, help="steps between RSS samples")
    ap.add_argument("--rss-limit", type=float, default=256.0, help="allowed RSS growth [MiB]")
    ap.add_argument("--examples", type=int, default=5, help="examples kept of each failure kind")
    ap.add_argument("--json", default="soak.json")
    ap.add_argument("--png", default="soak.png")
    args = ap.parse_args(argv)
    for name in ("steps", "max_hold", "rss_every", "episode_steps"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be positive")
    report = soak(args)
    with open(args.json, "w") as fh:
        json.dump(report, fh, indent=2)
    plot(report, args.png)
    print(json.dumps({k: report[k] for k in ("steps", "episodes", "n_failures", "failures", "rss_growth_mib",
                                              "steps_per_s")}))  # fmt: skip
    print(f"wrote {args.json} and {args.png}")
    return 1 if report["n_failures"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
