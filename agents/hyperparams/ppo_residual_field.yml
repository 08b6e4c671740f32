# PPO, full residual with "do no harm" settings on inverse dynamics with the FIELD-tuned
# gains (invdyn@field: `owmr tune --field`), the best reference on TrackingField-v0; otherwise
# identical to agents/hyperparams/ppo_residual.yml (tau = tau_ref + u, u = a * 0.2 *
# torque_limit, initial std exp(-2), lr 1e-4; the agent observes f_cs). Meant for the field
# tasks (on the ideal ones the base is simply another gain set). rl-zoo3 format.
owmr_gym/Regulation-v2: &residual_field
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@field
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
owmr_gym/Tracking-v2: *residual_field
owmr_gym/RegulationField-v0: *residual_field
owmr_gym/TrackingField-v0: *residual_field
