"""Train PPO (stable-baselines3, ``MultiInputPolicy``) on a gran-env task (``--env-id``; ``GranEnv/Excavate-v0``).

Vector envs in worker processes (one numba thread each), a progress bar, periodic evaluation,
checkpoints, TensorBoard logs when tensorboard is installed, and a learning-curve PNG. At the
end the policy is evaluated on seeded episodes and the result is written as JSON.

Usage::

    python examples/train_ppo.py --timesteps 100000 --n-envs 2 --out runs/ppo
    python examples/train_ppo.py --env-id GranEnv/Level-v0 --out runs/level
    python examples/train_ppo.py --resume runs/ppo/final.zip --timesteps 40000 --out runs/ppo  # 40,000 more steps
    python examples/train_ppo.py --clone-episodes 40 --out runs/ppo_cloned  # start from the scripted baseline
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import pathlib

import numpy as np

ENV_ID = "GranEnv/Excavate-v0"

#: PPO settings of a run (``--n-steps`` sets ``n_steps``; ``batch_size`` shrinks to a smaller rollout);
#: ``hyperparams/ppo.yml`` gives RL Zoo the same.
PPO_HYPERPARAMS = {"n_steps": 256, "batch_size": 128, "n_epochs": 5, "learning_rate": 3e-4, "gamma": 0.99,
                   "gae_lambda": 0.95, "ent_coef": 0.005, "clip_range": 0.2}  # fmt: skip

#: First seed of the scripted demonstrations of ``--clone-episodes`` (the evaluations use 1000 on).
DEMO_SEED = 100


def env_kwargs(args: argparse.Namespace) -> dict:
    """The env keyword arguments of a run, the same for its training, periodic and final evaluation envs.

    The training and periodic-evaluation workers add ``num_threads=1`` (a runtime setting, not part
    of the task); the final evaluation runs in the main process with its thread count.
    """
    kwargs = json.loads(args.env_kwargs) if args.env_kwargs else {}
    if not isinstance(kwargs, dict):
        raise SystemExit(f"--env-kwargs must be a JSON object of env options, got {args.env_kwargs!r}")
    return kwargs if args.progress_weight is None else {**kwargs, "progress_weight": args.progress_weight}


class RandomPolicy:
    """Uniform random actions from ``env.action_space`` behind stable-baselines3's ``predict``.

    Seeding that space seeds the policy.
    """

    def __init__(self, env) -> None:
        self.action_space = env.action_space

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        """One sample per env of the batch (``len(episode_start)`` envs); ``deterministic`` is ignored."""
        return np.stack([self.action_space.sample() for _ in episode_start]), state


class ScriptedPolicy:
    """The task's scripted baseline (``gran_env.scripted.policy_for(env)``) behind stable-baselines3's ``predict``.

    For a vector env of that one env: the controller reads the env's state, not ``observation``,
    and starts over where ``episode_start`` is set.
    """

    def __init__(self, env) -> None:
        from gran_env.scripted import policy_for

        self.controller = policy_for(env)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """The controller's next action as a batch of one."""
        if episode_start is not None and episode_start[0]:
            self.controller.reset()
        return self.controller.act()[None], state


def scripted_demonstrations(episodes: int, gamma: float, env_kwargs: dict | None = None, env_id: str = ENV_ID,
                            seed0: int = DEMO_SEED) -> tuple[dict, np.ndarray, np.ndarray]:  # fmt: skip
    """Observations, actions and discounted returns-to-go of the task's scripted baseline on seeded episodes.

    Episode ``k`` starts from ``reset(seed=seed0 + k)``. Returns the observations as a dict of
    stacked arrays (one row per step), the actions (steps, action dims) and the returns (steps,).
    """
    import gymnasium as gym

    import gran_env  # noqa: F401
    from gran_env.scripted import policy_for

    env = gym.make(env_id, **(env_kwargs or {}))
    controller = policy_for(env)
    observations, actions, returns = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed0 + k)
        controller.reset()
        rewards = []
        while True:
            action = controller.act()
            observations.append(obs)
            actions.append(action)
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards.append(reward)
            if terminated or truncated:
                break
        to_go = 0.0
        episode_returns = []
        for reward in reversed(rewards):
            to_go = reward + gamma * to_go
            episode_returns.append(to_go)
        returns.extend(reversed(episode_returns))
    env.close()
    stacked = {key: np.stack([o[key] for o in observations]) for key in observations[0]}
    return stacked, np.asarray(actions, dtype=np.float32), np.asarray(returns, dtype=np.float32)


def clone_behaviour(model, demonstrations, epochs: int, batch_size: int = 128, seed: int = 0) -> list[float]:
    """Fit ``model``'s policy to demonstrations (:func:`scripted_demonstrations`) before PPO trains it.

    Minimizes the negative log-likelihood of the demonstrated actions plus half the squared error
    of the value head against the returns-to-go, with the model's own optimizer, over ``epochs``
    shuffled passes in minibatches of ``batch_size``. Returns the mean loss of each pass.
    """
    import torch
    import torch.nn.functional as F
    from stable_baselines3.common.utils import obs_as_tensor

    observations, actions, returns = demonstrations
    policy = model.policy
    policy.set_training_mode(True)
    obs = obs_as_tensor(observations, policy.device)
    acts = torch.as_tensor(actions, device=policy.device)
    rets = torch.as_tensor(returns, device=policy.device)
    rng = np.random.default_rng(seed)
    losses = []
    for _ in range(epochs):
        order = rng.permutation(len(acts))
        total = 0.0
        for start in range(0, len(order), batch_size):
            rows = torch.as_tensor(order[start : start + batch_size], device=policy.device)
            values, log_prob, _ = policy.evaluate_actions({k: v[rows] for k, v in obs.items()}, acts[rows])
            loss = -log_prob.mean() + 0.5 * F.mse_loss(values.flatten(), rets[rows])
            policy.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), model.max_grad_norm)
            policy.optimizer.step()
            total += loss.item() * len(rows)
        losses.append(total / len(order))
    policy.set_training_mode(False)
    return losses


def evaluate(make_policy, episodes: int, seed0: int = 1000, env_kwargs: dict | None = None,
             deterministic: bool = True, env_id: str = ENV_ID) -> dict:  # fmt: skip
    """Success rate, mean return and length, and the task's mean episode measures of a policy on seeded episodes.

    ``make_policy(env)`` returns the policy (anything with stable-baselines3's ``predict``) for the
    evaluation env, ``env_id`` made with ``env_kwargs`` inside a ``Monitor`` keeping the task's
    ``episode_keys`` (``mean_<key>`` in the result; the dump task's: ``mean_mass_dumped``,
    ``mean_mass_spilled`` [kg]) and a ``DummyVecEnv``. Episode ``k`` is one
    ``evaluate_policy`` run after ``VecEnv.seed(seed0 + k)``: its reset draws the episode from seed
    ``seed0 + k``, and the action space is seeded with it too. The returns and lengths are the
    Monitor's, the masses (kg) and success its episode record. ``deterministic`` goes to ``predict``.
    """
    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    import gran_env  # noqa: F401

    env = gym.make(env_id, **(env_kwargs or {}))
    keys = env.unwrapped.task.episode_keys
    monitor = Monitor(env, info_keywords=keys)
    vec_env = DummyVecEnv([lambda: monitor])
    policy = make_policy(monitor)
    records = []

    def keep_record(local_vars: dict, global_vars: dict) -> None:
        if local_vars["done"]:
            records.append(local_vars["info"]["episode"])

    for k in range(episodes):
        vec_env.seed(seed0 + k)
        monitor.action_space.seed(seed0 + k)
        evaluate_policy(policy, vec_env, n_eval_episodes=1, deterministic=deterministic, callback=keep_record)
    vec_env.close()

    def mean(values) -> float:
        return float(np.mean(values))

    result = {"episodes": episodes, "success_rate": mean([r["success"] for r in records]),
              "mean_return": mean(monitor.get_episode_rewards()),
              "mean_steps": mean(monitor.get_episode_lengths())}  # fmt: skip
    result.update({f"mean_{k}": mean([r[k] for r in records]) for k in keys if k != "success"})
    return result


def learning_curve(monitor_dir: pathlib.Path, png: pathlib.Path, window: int = 100, env_id: str = ENV_ID) -> None:
    """Plot episode return against environment steps from the Monitor logs in ``monitor_dir``.

    stable-baselines3's ``results_plotter`` reads the logs (``load_results``, ``ts2xy``) and gives the
    mean return of the last ``window`` episodes (``window_func``; all of them in a shorter run).
    No PNG is written when no episode has ended.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from stable_baselines3.common.results_plotter import X_TIMESTEPS, load_results, ts2xy, window_func

    logs = load_results(str(monitor_dir))
    if logs.empty:
        return
    steps, returns = ts2xy(logs, X_TIMESTEPS)
    window = min(window, len(returns))
    mean_steps, mean_returns = window_func(steps, returns, window, np.mean)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.plot(steps, returns, ".", alpha=0.3, label="episode return")
    ax.plot(mean_steps, mean_returns, "-", label=f"mean of the last {window} episodes")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title(f"PPO on {env_id}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


def evaluate_against_baselines(model, episodes: int, out: pathlib.Path, extra: dict | None = None,
                               env_kwargs: dict | None = None, env_id: str = ENV_ID) -> dict:  # fmt: skip
    """Evaluate a PPO model (or a saved one's path), the random policy and the task's scripted baseline.

    All run on the same seeded episodes (:func:`evaluate`) of ``env_id`` made with ``env_kwargs``; the PPO
    policy both deterministic and sampled. The result (with ``env_kwargs``) is printed and written
    to ``out/evaluation.json``.
    """
    from stable_baselines3 import PPO

    if not isinstance(model, PPO):
        model = PPO.load(model, device="cpu")
    kw = dict(env_kwargs or {})
    result = {**(extra or {}), "env_id": env_id, "env_kwargs": kw}
    result.update({
        "ppo_deterministic": evaluate(lambda env: model, episodes, env_kwargs=kw, deterministic=True, env_id=env_id),
        "ppo_stochastic": evaluate(lambda env: model, episodes, env_kwargs=kw, deterministic=False, env_id=env_id),
        "random": evaluate(RandomPolicy, episodes, env_kwargs=kw, env_id=env_id),
        "scripted": evaluate(ScriptedPolicy, episodes, env_kwargs=kw, env_id=env_id),
    })  # fmt: skip
    print(json.dumps(result, indent=2))
    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env-id", default=ENV_ID, help="a registered gran-env id (gran_env.ENV_IDS)")
    ap.add_argument("--timesteps", type=int, default=100_000)
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--n-steps", type=int, default=PPO_HYPERPARAMS["n_steps"], help="rollout steps per env per update")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-every", type=int, default=20_000, help="env steps between evaluations")
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--out", default="runs/ppo")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--progress-weight", type=float, default=None,
                    help="env option progress_weight: potential-based shaping toward the dump zone "
                    "(0 = off; default: the env's default); used by the training and every evaluation, "
                    "--evaluate too")
    ap.add_argument("--env-kwargs", default=None, metavar="JSON",
                    help='env options as a JSON object, e.g. \'{"spill_weight": 0.5}\'; used by the training '
                    "and every evaluation, --evaluate too")
    ap.add_argument("--evaluate", metavar="MODEL", help="skip training: evaluate this saved model against the "
                    "random and scripted baselines on --eval-episodes seeded episodes")  # fmt: skip
    ap.add_argument("--resume", metavar="MODEL", help="continue training this saved model (its hyperparameters) for "
                    "--timesteps more env steps; its workers add Monitor logs to those in --out, so the "
                    "learning curve covers the whole run")  # fmt: skip
    ap.add_argument("--clone-episodes", type=int, default=0, metavar="N",
                    help="start PPO from a policy cloned from the task's scripted baseline on N episodes (seeds "
                    f"{DEMO_SEED} on; 0 = from scratch); the cloned model is saved as cloned.zip in --out")
    ap.add_argument("--clone-epochs", type=int, default=80, help="passes over the demonstrations when cloning")
    args = ap.parse_args(argv)
    if args.clone_episodes < 0 or args.clone_epochs < 1:
        ap.error("--clone-episodes must be >= 0 and --clone-epochs >= 1")
    if args.clone_episodes and args.resume:
        ap.error("--clone-episodes starts a new model; it cannot be combined with --resume")
    if args.evaluate:
        evaluate_against_baselines(args.evaluate, args.eval_episodes, pathlib.Path(args.out), {"model": args.evaluate},
                                   env_kwargs=env_kwargs(args), env_id=args.env_id)  # fmt: skip
        return 0

    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    out = pathlib.Path(args.out)
    (out / "monitor").mkdir(parents=True, exist_ok=True)
    env_id = f"gran_env:{args.env_id}"  # imports gran_env in every worker process
    vec_cls = SubprocVecEnv if args.n_envs > 1 else DummyVecEnv
    vec_kwargs = {"start_method": "spawn"} if args.n_envs > 1 else None
    worker_kwargs = {"num_threads": 1, **env_kwargs(args)}
    # a resumed run's workers log to new Monitor files (the next ranks, with their own seeds) beside the
    # earlier ones, so that the learning curve reads the whole run in order
    first_rank = len(list((out / "monitor").glob("*.monitor.csv"))) if args.resume else 0
    env = make_vec_env(env_id, n_envs=args.n_envs, seed=args.seed, start_index=first_rank, vec_env_cls=vec_cls,
                       vec_env_kwargs=vec_kwargs, monitor_dir=str(out / "monitor"),
                       env_kwargs=worker_kwargs)  # fmt: skip
    # the same vector-env type as training (stable-baselines3 warns otherwise)
    eval_env = make_vec_env(env_id, n_envs=1, seed=args.seed + 10_000, vec_env_cls=vec_cls, vec_env_kwargs=vec_kwargs,
                            env_kwargs=worker_kwargs)  # fmt: skip
    tensorboard = str(out / "tb") if importlib.util.find_spec("tensorboard") else None
    # a minibatch no larger than the rollout (n_steps x n_envs), which SB3 otherwise truncates with a warning
    rollout = args.n_steps * args.n_envs
    hyperparams = {**PPO_HYPERPARAMS, "n_steps": args.n_steps,
                   "batch_size": min(PPO_HYPERPARAMS["batch_size"], rollout)}  # fmt: skip
    if args.resume:
        model = PPO.load(args.resume, env=env, tensorboard_log=tensorboard)
    else:
        model = PPO("MultiInputPolicy", env, **hyperparams, seed=args.seed, verbose=0, tensorboard_log=tensorboard)
        if args.clone_episodes:
            demonstrations = scripted_demonstrations(args.clone_episodes, model.gamma, env_kwargs(args), args.env_id)
            losses = clone_behaviour(model, demonstrations, args.clone_epochs, seed=args.seed)
            print(f"cloned the scripted baseline: {len(demonstrations[1])} steps of {args.clone_episodes} episodes, "
                  f"loss {losses[0]:.3f} -> {losses[-1]:.3f} over {args.clone_epochs} epochs")
            model.save(out / "cloned")
    every = max(args.eval_every // args.n_envs, 1)
    callbacks = [
        EvalCallback(eval_env, n_eval_episodes=min(args.eval_episodes, 5), eval_freq=every,
                     best_model_save_path=str(out), log_path=str(out / "eval"), deterministic=True, verbose=0),
        CheckpointCallback(save_freq=every, save_path=str(out / "checkpoints"), name_prefix="ppo"),
    ]  # fmt: skip
    model.learn(total_timesteps=args.timesteps, callback=callbacks, progress_bar=not args.no_progress,
                reset_num_timesteps=not args.resume)  # fmt: skip
    model.save(out / "final")
    env.close()
    eval_env.close()
    learning_curve(out / "monitor", out / "learning_curve.png", env_id=args.env_id)

    record = {"timesteps": args.timesteps}
    if args.resume:
        record = {"timesteps": model.num_timesteps, "resumed_from": args.resume}
    evaluate_against_baselines(model, args.eval_episodes, out, record, env_kwargs=env_kwargs(args), env_id=args.env_id)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
