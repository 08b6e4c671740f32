# PPO hyperparameters for the owmr_gym envs, rl-baselines3-zoo format (keyed by env id: every
# registered id, v2 (the latest, the default of `owmr train`), v1 and v0).
# Used by `owmr train --algo ppo` and, unchanged, by
#   python -m rl_zoo3.train --algo ppo --env owmr_gym/Regulation-v1 --gym-packages owmr_gym \
#       --conf-file agents/hyperparams/ppo.yml
# env_kwargs are gym.make arguments; `owmr train --action-mode` overrides action_mode.
# Residual mode: the agent adds torques to a reference controller (no IFC): inverse
# dynamics (eq. 17) for both tasks (on regulation it reaches the goal much faster
# than PD+ with the paper's gains, measured: return -993 vs -1644 on the validation
# seeds); the policy's initial mean is ~0, so training starts from that controller.
owmr_gym/Regulation-v1: &regulation
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: inverse_dynamics
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-1.5, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

owmr_gym/Tracking-v1: &tracking
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

# v0 (RK4 x 4; the pretrained agents were trained on it): the same entries
owmr_gym/Regulation-v0: *regulation
owmr_gym/Tracking-v0: *tracking
# v2 (wrench mode's smooth null space; torque and residual mode as v1): the same entries
owmr_gym/Regulation-v2: *regulation
owmr_gym/Tracking-v2: *tracking
# the field-conditions tasks (issue 14): the same settings, on the friction plant
owmr_gym/RegulationField-v0: *regulation
owmr_gym/TrackingField-v0: *tracking
