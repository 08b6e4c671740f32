# PPO, full residual on inverse dynamics with the FIELD-tuned gains (invdyn@field) with the
# whole torque range (configuration "residual_field_wide"; issue 11): u = a * 1.0 *
# torque_limit instead of 0.2, with the same absolute exploration noise as
# ppo_residual_field.yml (initial std exp(-3.6) x 1.0 = 2.7 % of the limit, as exp(-2) x
# 0.2). Why: on TrackingField-v0 slip costs the best reference about 98 per episode
# (docs/benchmark/headroom.py: rigid wheels +98.2 [+46.7, +149.7]), and the wheels slip
# when the motors push harder than the floor allows; a residual of +-20 % of the limit may
# be too narrow to take a saturated torque back inside the friction cone. Otherwise
# identical to ppo_residual_field.yml. rl-zoo3 format.
owmr_gym/Regulation-v2: &residual_field_wide
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@field
    residual_scale: 1.0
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
  policy_kwargs: "dict(log_std_init=-3.6, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
owmr_gym/Tracking-v2: *residual_field_wide
owmr_gym/RegulationField-v0: *residual_field_wide
owmr_gym/TrackingField-v0: *residual_field_wide
