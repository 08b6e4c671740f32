# PPO choosing, per motor and step, a point between TWO reference controllers (configuration
# "blend_field"; issue 11): residual_space="blend", tau = tau_A + w (tau_B - tau_A) with
# w = (1 + a) / 2, A = inverse dynamics (eq. 17), B = PD+ (eq. 13), each with the gains
# that are best on the task (RegulationField-v0: @tuned, TrackingField-v0: @field; the
# page's best reference is A on both). Why: on the field tasks the two laws fail on
# different episodes (the page's 50 episodes: the better of the two per episode with
# hindsight is +68 over A on TrackingField-v0 and +44 on RegulationField-v0), and a constant
# blend already does better than either (w = 0.5: +34 / +80; w = 0.75: +47 / +92, measured
# with /tmp scripts on the page's seeds; docs/benchmark/headroom.py reports the constant
# blends chosen on the tuning seeds). The agent starts at a = 0, the 50/50 blend, and must
# beat the best constant blend to show that it learned something. rl-zoo3 format.
owmr_gym/RegulationField-v0:
  n_envs: 64
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    residual_space: blend
    controller: invdyn@tuned
    blend_controller: pdplus@tuned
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
    action_mode: residual
    residual_space: blend
    controller: invdyn@field
    blend_controller: pdplus@field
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
