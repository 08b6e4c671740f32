# PPO, full residual on tuned inverse dynamics with "do no harm" settings (the benchmark's
# configuration "residual"; issue 11): tau = tau_ref + u, u = a * 0.2 * torque_limit, a small
# initial std (exp(-2) x 0.2 = 2.7 % of the limit) and a low learning rate, so exploring
# costs little next to the reference; the agent observes f_cs. rl-zoo3 format.
owmr_gym/Regulation-v2: &residual
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@tuned
    residual_scale: 0.2
    observe_force: true
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 4096
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
owmr_gym/Tracking-v2: *residual
owmr_gym/RegulationField-v0: *residual
owmr_gym/TrackingField-v0: *residual
