# SAC hyperparameters for the owmr_gym envs, rl-baselines3-zoo format (keyed by env id).
# Used by `owmr train --algo sac` and by
#   python -m rl_zoo3.train --algo sac --env owmr_gym/Tracking-v0 --gym-packages owmr_gym \
#       --conf-file agents/hyperparams/sac.yml
owmr_gym/Regulation-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.99
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(log_std_init=-2, net_arch=[128, 128])"

owmr_gym/Tracking-v0:
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  learning_rate: !!float 3e-4
  buffer_size: 200000
  batch_size: 256
  learning_starts: 2000
  gamma: 0.99
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(log_std_init=-2, net_arch=[128, 128])"
