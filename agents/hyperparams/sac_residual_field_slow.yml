# SAC, full residual on inverse dynamics with the FIELD-tuned gains (invdyn@field), slower and
# quieter (configuration "sac_residual_field_slow"; issue 11): sac_residual_field.yml's agents
# got worse as they trained (best validation score early, then a steady fall), so this one
# differs only in a third of the learning rate (1e-4, not 3e-4) and a lower entropy target
# (-20, not -10: less exploration noise on a near-optimal base). rl-zoo3 format.
owmr_gym/Regulation-v2: &sac_residual_field_slow
  n_envs: 16
  n_timesteps: !!float 2.5e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@field
    residual_scale: 0.2
    observe_force: true
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  learning_rate: !!float 1e-4
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 16384
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto_0.01'
  target_entropy: -20.0
  policy_kwargs: "dict(log_std_init=-3, net_arch=[128, 128])"
owmr_gym/Tracking-v2: *sac_residual_field_slow
owmr_gym/RegulationField-v0: *sac_residual_field_slow
owmr_gym/TrackingField-v0: *sac_residual_field_slow
