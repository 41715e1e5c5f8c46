# RL Baselines3 Zoo hyperparameters for PPO on the gran-env environments (docs/training.md):
#   python -m rl_zoo3.train --gym-packages gran_env --env GranEnv/Excavate-v0 --algo ppo \
#     --conf-file hyperparams/ppo.yml --vec-env subproc
# The settings of examples/train_ppo.py (tests/test_rl_zoo.py checks that they agree).
GranEnv/Excavate-v0: &ppo
  policy: 'MultiInputPolicy'
  n_envs: 2
  n_timesteps: !!float 1e5
  n_steps: 256
  batch_size: 128
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.005
  clip_range: 0.2
  # one numba thread per env (a runtime setting, not part of the task), as the example's workers
  env_kwargs:
    num_threads: 1
# the other tasks train with the same settings
GranEnv/Excavate-v1: *ppo
GranEnv/Trench-v0: *ppo
GranEnv/Level-v0: *ppo
