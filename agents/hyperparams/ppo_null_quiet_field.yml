# PPO, null-space residual on inverse dynamics with the FIELD-tuned gains (invdyn@field, the
# best reference on TrackingField-v0; configuration "null_quiet_field"; issue 11):
# tau = tau_ref + alpha N u, N the projector onto Ker(Jbar^T), so the agent can reshape the
# internal force and the energy but not the motion (the dead zone and slip aside); it observes
# f_cs (observe_force). Otherwise identical to agents/hyperparams/ppo_null_quiet.yml (initial
# std exp(-2.5) = 0.08 of the action range, learning rate 1e-4). rl-zoo3 format.
# 64 native envs (owmr_gym.sb3), rollouts of 64 x 256 = 16384 steps.
owmr_gym/Regulation-v2: &null_quiet_field
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@field
    residual_space: 'null'  # quoted: a bare null is YAML's None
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
  policy_kwargs: "dict(log_std_init=-2.5, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
owmr_gym/Tracking-v2: *null_quiet_field
owmr_gym/RegulationField-v0: *null_quiet_field
owmr_gym/TrackingField-v0: *null_quiet_field
