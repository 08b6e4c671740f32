# PPO blend of two reference controllers (as agents/hyperparams/ppo_blend_field.yml) with
# gSDE exploration (configuration "blend_field_sde"; issue 11): the exploration noise is a
# function of the policy's features with weights drawn once per rollout (use_sde,
# sde_sample_freq -1), so each env explores one consistent perturbation of the blend for
# n_steps = 256 steps (a quarter episode) instead of independent noise per motor and step.
# Why: ppo_blend_field.yml (independent noise, std exp(-1) = 0.37 in a) drifts below its
# 50/50 start on all 5 TrackingField-v0 seeds (-187 -> -193 on the validation episodes in
# 5e5 steps) and never finds the better constant blend w = 0.75 (measured: its policy's mean
# w stays at 0.49-0.52); a shift of the whole blend changes the return over many steps, a
# signal that per-step noise hides in the episodes' spread. log_std_init -3 (the noise of
# an action is exp(-3) x the norm of the 64 features, about 0.2); otherwise identical to
# ppo_blend_field.yml. rl-zoo3 format.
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
  use_sde: true
  sde_sample_freq: -1
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-3.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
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
  use_sde: true
  sde_sample_freq: -1
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-3.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
