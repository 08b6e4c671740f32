# PPO in torque mode from scratch (the benchmark's configuration "torque", the hard
# reference; issue 11): tau = a * torque_limit, no reference controller; the agent
# observes f_cs. rl-zoo3 format.
owmr_gym/Regulation-v2: &torque
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: torque
    observe_force: true
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 4096
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-0.5, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
owmr_gym/Tracking-v2: *torque
owmr_gym/RegulationField-v0: *torque
owmr_gym/TrackingField-v0: *torque
