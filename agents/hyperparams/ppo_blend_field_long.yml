# PPO blend of two reference controllers (as agents/hyperparams/ppo_blend_field.yml) with a
# long horizon (configuration "blend_field_long"; issue 11): gamma 0.999 (a 50 s = 2.5-episode
# horizon instead of 2 s) and gae_lambda 0.98. Why: ppo_blend_field.yml starts at the 50/50
# blend and stays there or drifts below it (RegulationField-v0 -388.6 on the page's episodes
# against the constant w = 0.625's -381.1, chosen on the tuning seeds; TrackingField-v0 drifts
# on every seed, with per-step or per-rollout (gSDE) noise alike), although a constant shift
# of the blend is worth +7 to +25 per episode; how much PD+ to mix in changes how the posture
# converges over the whole episode, which a 2 s discount hides. Otherwise identical.
# rl-zoo3 format.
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
  gamma: 0.999
  gae_lambda: 0.98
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
  gamma: 0.999
  gae_lambda: 0.98
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
