# PPO blend of two reference controllers on the IDEAL tasks (configuration "blend"; issue 11):
# residual_space="blend", tau = tau_A + w (tau_B - tau_A), w = (1 + a) / 2 per motor, A =
# inverse dynamics (eq. 17) and B = PD+ (eq. 13), both with the tuned gains (@tuned). Why:
# on Regulation-v2 a constant blend beats both tuned laws (50 page episodes: w = 0.5 -385.3,
# w = 0.75 -366.2 against inverse-dynamics-tuned -419.3 and pd-plus-tuned -497.8; on
# Tracking-v2 it does not: w = 0.5 -168.1 against -107.4), so "inverse dynamics is
# near-optimal on the ideal tasks" holds for tracking only. The same settings as
# ppo_blend_field.yml. rl-zoo3 format.
owmr_gym/Regulation-v2:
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
owmr_gym/Tracking-v2:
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
