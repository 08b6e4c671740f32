# PPO acting on the SATURATION of the best reference controller (configuration "cap_field";
# issue 11): residual_space="cap", tau = clip(tau_ref, -c, c) per motor with the cap
# c = max(0, torque_limit + min(0, a * 0.7 * torque_limit)): a >= 0 leaves the motor's limit,
# a = -1 lowers it to 0.3 x the limit. Why: on the field tasks the wheels slip, and the
# measured headroom is there (docs/benchmark/*-field/headroom.json: rigid wheels +98 on
# TrackingField-v0; a torque cap chosen per episode with hindsight +56); a constant cap of
# 0.6-0.7 x the limit already gains about +39 on TrackingField-v0 (50 page episodes), so the
# agent must do better than a constant: lower the cap where and when the wheels slip (the
# observation holds the body velocity and the wheel rates). Six actions, and a zero action is
# the base controller exactly; exploration only ever lowers a cap. Base: the best reference
# of each field task (RegulationField-v0: inverse-dynamics-tuned, TrackingField-v0:
# inverse-dynamics-field-tuned). rl-zoo3 format.
owmr_gym/RegulationField-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  env_kwargs: &cap_env
    action_mode: residual
    residual_space: cap
    controller: invdyn@tuned
    residual_scale: 0.7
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
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
owmr_gym/TrackingField-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  env_kwargs:
    <<: *cap_env
    controller: invdyn@field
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
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
