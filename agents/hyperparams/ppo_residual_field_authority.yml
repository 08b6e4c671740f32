# PPO, full residual on inverse dynamics with the FIELD-tuned gains (invdyn@field) on the
# CLIPPED base torque with twice the torque range (configuration "residual_field_authority";
# issue 11): tau = clip(clip(tau_ref) + u), u = a * 2.0 * torque_limit (env option
# residual_base="clipped"). Why: on TrackingField-v0 with inverse-dynamics-field-tuned the
# controller's raw torque is beyond 2x the limit on 1-16 % of the motor-steps (up to 112x),
# and wherever |tau_ref| >= (1 + residual_scale) x the limit no residual in range changes
# the applied torque clip(tau_ref + u): the residual agents of ppo_residual_field*.yml are
# powerless exactly when the wheels slip. On the clipped base with residual_scale 2 every
# applied torque within the limits is reachable on every motor-step, and a zero action is
# still the reference controller (clip(clip(x)) = clip(x)). The same absolute initial
# exploration noise as ppo_residual_field.yml / _wide.yml: exp(-4.3) x 2.0 = 2.7 % of the
# limit. Otherwise identical to ppo_residual_field_wide.yml. Not trained yet. rl-zoo3 format.
owmr_gym/Regulation-v2: &residual_field_authority
  n_envs: 64
  n_timesteps: !!float 3e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@field
    residual_base: clipped
    residual_scale: 2.0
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
  policy_kwargs: "dict(log_std_init=-4.3, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
owmr_gym/Tracking-v2: *residual_field_authority
owmr_gym/RegulationField-v0: *residual_field_authority
owmr_gym/TrackingField-v0: *residual_field_authority
