# TQC (sb3-contrib), full residual on inverse dynamics with the FIELD-tuned gains: the same
# settings as agents/hyperparams/sac_residual_field.yml plus TQC's quantile critics (2 critics x
# 25 quantiles, the top 2 per critic dropped, as tqc_null.yml). rl-zoo3 format.
owmr_gym/Regulation-v2: &tqc_residual_field
  n_envs: 16
  n_timesteps: !!float 2.5e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@field
    residual_scale: 0.2
    observe_force: true
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 16384
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto_0.01'
  target_entropy: -10.0
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(log_std_init=-3, net_arch=[128, 128], n_quantiles=25, n_critics=2)"
owmr_gym/Tracking-v2: *tqc_residual_field
owmr_gym/RegulationField-v0: *tqc_residual_field
owmr_gym/TrackingField-v0: *tqc_residual_field
