"""Train PPO (stable-baselines3, ``MultiInputPolicy``) on ``GranEnv/Excavate-v0``.

Vector envs in worker processes (one numba thread each), a progress bar, periodic evaluation,
checkpoints, TensorBoard logs when tensorboard is installed, and a learning-curve PNG. At the
end the policy is evaluated on seeded episodes and the result is written as JSON.

Usage::

    python examples/train_ppo.py --timesteps 100000 --n-envs 2 --out runs/ppo
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import pathlib

import numpy as np


def env_kwargs(args: argparse.Namespace) -> dict:
    """The env keyword arguments of a run, the same for its training, periodic and final evaluation envs.

    The training and periodic-evaluation workers add ``num_threads=1`` (a runtime setting, not part
    of the task); the final evaluation runs in the main process with its thread count.
    """
    return {} if args.progress_weight is None else {"progress_weight": args.progress_weight}


def evaluate(policy_fn, episodes: int, seed0: int = 1000, env_kwargs: dict | None = None) -> dict:
    """Mean dumped and spilled mass, success rate, return and length of ``policy_fn(obs, env) -> action``.

    Episodes are seeded ``seed0``, ``seed0 + 1``, ...; masses in kg.
    """
    import gymnasium as gym

    import gran_env  # noqa: F401

    env = gym.make("GranEnv/Excavate-v0", **(env_kwargs or {}))
    dumped, spilled, success, returns, lengths = [], [], [], [], []
    for k in range(episodes):
        obs, info = env.reset(seed=seed0 + k)
        env.action_space.seed(seed0 + k)
        total = 0.0
        steps = 0
        while True:
            obs, r, term, trunc, info = env.step(policy_fn(obs, env))
            total += r
            steps += 1
            if term or trunc:
                break
        dumped.append(info["mass_dumped"])
        spilled.append(info["mass_spilled"])
        success.append(info["success"])
        returns.append(total)
        lengths.append(steps)
    env.close()
    return {"episodes": episodes, "mean_dumped_kg": float(np.mean(dumped)), "mean_spilled_kg": float(np.mean(spilled)),
            "success_rate": float(np.mean(success)), "mean_return": float(np.mean(returns)),
            "mean_steps": float(np.mean(lengths))}  # fmt: skip


def learning_curve(monitor_dir: pathlib.Path, png: pathlib.Path) -> None:
    """Plot episode return against environment steps from the Monitor logs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from stable_baselines3.common.monitor import load_results

    df = load_results(str(monitor_dir))
    if df.empty:
        return
    df = df.sort_values("t")
    steps = np.cumsum(df["l"].to_numpy())
    ret = df["r"].to_numpy()
    # mean return of the episodes ending in each of 24 equal spans of environment steps
    edges = np.linspace(0, steps[-1], 25)
    which = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, 23)
    filled = [b for b in range(24) if np.any(which == b)]
    means = [ret[which == b].mean() for b in filled]
    centres = [(edges[b] + edges[b + 1]) / 2 for b in filled]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.plot(steps, ret, ".", alpha=0.3, label="episode return")
    ax.plot(centres, means, "-o", ms=3, label=f"mean per {edges[1]:,.0f} steps")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title("PPO on GranEnv/Excavate-v0")
    ax.legend()
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def evaluate_against_baselines(model, episodes: int, out: pathlib.Path, extra: dict | None = None,
                               env_kwargs: dict | None = None) -> dict:  # fmt: skip
    """Evaluate a PPO model (or a saved one's path), the random policy and the scripted excavator.

    All run on the same seeded episodes of envs made with ``env_kwargs``; the PPO policy both
    deterministic and sampled. The result (with ``env_kwargs``) is printed and written to
    ``out/evaluation.json``.
    """
    from stable_baselines3 import PPO

    from gran_env.scripted import ScriptedExcavator

    if not isinstance(model, PPO):
        model = PPO.load(model, device="cpu")
    scripted: dict = {}

    def scripted_policy(obs, env):
        if env not in scripted:
            scripted[env] = ScriptedExcavator(env)
        ctrl = scripted[env]
        if env.unwrapped.elapsed_steps == 0:
            ctrl.reset()
        return ctrl.act()

    kw = dict(env_kwargs or {})
    result = {**(extra or {}), "env_kwargs": kw}
    result.update({
        "ppo_deterministic": evaluate(lambda obs, env: model.predict(obs, deterministic=True)[0], episodes,
                                      env_kwargs=kw),
        "ppo_stochastic": evaluate(lambda obs, env: model.predict(obs, deterministic=False)[0], episodes,
                                   env_kwargs=kw),
        "random": evaluate(lambda obs, env: env.action_space.sample(), episodes, env_kwargs=kw),
        "scripted": evaluate(scripted_policy, episodes, env_kwargs=kw),
    })  # fmt: skip
    print(json.dumps(result, indent=2))
    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--timesteps", type=int, default=100_000)
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--n-steps", type=int, default=256, help="rollout steps per env per update")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-every", type=int, default=20_000, help="env steps between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--out", default="runs/ppo")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--progress-weight", type=float, default=None,
                    help="env option progress_weight: potential-based shaping toward the dump zone "
                    "(0 = off; default: the env's default); used by the training and every evaluation, "
                    "--evaluate too")
    ap.add_argument("--evaluate", metavar="MODEL", help="skip training: evaluate this saved model against the "
                    "random and scripted baselines on --eval-episodes seeded episodes")  # fmt: skip
    args = ap.parse_args(argv)
    if args.evaluate:
        evaluate_against_baselines(args.evaluate, args.eval_episodes, pathlib.Path(args.out), {"model": args.evaluate},
                                   env_kwargs=env_kwargs(args))  # fmt: skip
        return 0

    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    out = pathlib.Path(args.out)
    (out / "monitor").mkdir(parents=True, exist_ok=True)
    env_id = "gran_env:GranEnv/Excavate-v0"  # imports gran_env in every worker process
    vec_cls = SubprocVecEnv if args.n_envs > 1 else DummyVecEnv
    vec_kwargs = {"start_method": "spawn"} if args.n_envs > 1 else None
    worker_kwargs = {"num_threads": 1, **env_kwargs(args)}
    env = make_vec_env(env_id, n_envs=args.n_envs, seed=args.seed, vec_env_cls=vec_cls, vec_env_kwargs=vec_kwargs,
                       monitor_dir=str(out / "monitor"), env_kwargs=worker_kwargs)  # fmt: skip
    # the same vector-env type as training (stable-baselines3 warns otherwise)
    eval_env = make_vec_env(env_id, n_envs=1, seed=args.seed + 10_000, vec_env_cls=vec_cls, vec_env_kwargs=vec_kwargs,
                            env_kwargs=worker_kwargs)  # fmt: skip
    tensorboard = str(out / "tb") if importlib.util.find_spec("tensorboard") else None
    model = PPO("MultiInputPolicy", env, n_steps=args.n_steps, batch_size=128, n_epochs=5, learning_rate=3e-4,
                gamma=0.99, gae_lambda=0.95, ent_coef=0.005, clip_range=0.2, seed=args.seed, verbose=0,
                tensorboard_log=tensorboard)  # fmt: skip
    every = max(args.eval_every // args.n_envs, 1)
    callbacks = [
        EvalCallback(eval_env, n_eval_episodes=min(args.eval_episodes, 5), eval_freq=every,
                     best_model_save_path=str(out), log_path=str(out / "eval"), deterministic=True, verbose=0),
        CheckpointCallback(save_freq=every, save_path=str(out / "checkpoints"), name_prefix="ppo"),
    ]  # fmt: skip
    model.learn(total_timesteps=args.timesteps, callback=callbacks, progress_bar=not args.no_progress)
    model.save(out / "final")
    env.close()
    eval_env.close()
    learning_curve(out / "monitor", out / "learning_curve.png")

    evaluate_against_baselines(model, args.eval_episodes, out, {"timesteps": args.timesteps},
                               env_kwargs=env_kwargs(args))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
