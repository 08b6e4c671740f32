# TQC (sb3-contrib) hyperparameters for the owmr_gym envs, rl-baselines3-zoo format (keyed by
# env id: every registered id, v2 (the latest, the default of `owmr train`), v1 and v0).
# Used by `owmr train --algo tqc` and by
#   python -m rl_zoo3.train --algo tqc --env owmr_gym/Tracking-v1 --gym-packages owmr_gym \
#       --conf-file agents/hyperparams/tqc.yml
# sac.yml's settings (residual on inverse dynamics, no IFC) and TQC's own: 2 critics of 25
# quantiles, the top 2 of each dropped from the target (sb3-contrib's defaults). A TQC
# gradient step costs more than SAC's: with these settings (one per env step) TQC trained
# at ~0.3x SAC's steps/s on this 2-core machine (Tracking-v2, measured under load: 24-31
# vs 60-126 steps/s).
owmr_gym/Regulation-v1: &regulation
  n_timesteps: !!float 4e4
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: inverse_dynamics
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
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(log_std_init=-2, net_arch=[128, 128], n_quantiles=25, n_critics=2)"

owmr_gym/Tracking-v1: &tracking
  n_timesteps: !!float 4e4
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
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(log_std_init=-2, net_arch=[128, 128], n_quantiles=25, n_critics=2)"

# v0 (RK4 x 4; the pretrained agents were trained on it): the same entries
owmr_gym/Regulation-v0: *regulation
owmr_gym/Tracking-v0: *tracking
# v2 (wrench mode's smooth null space; torque and residual mode as v1): the same entries
owmr_gym/Regulation-v2: *regulation
owmr_gym/Tracking-v2: *tracking
# the field-conditions tasks (issue 14): the same settings, on the friction plant
owmr_gym/RegulationField-v0: *regulation
owmr_gym/TrackingField-v0: *tracking
