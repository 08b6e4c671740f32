# PPO residual on the field-tuned inverse dynamics with an observation history: a copy of
# agents/hyperparams/ppo_residual_field.yml with rl_zoo3's `frame_stack: 4`. Why: on the
# field tasks the payload mass, inertia and floor friction are drawn per episode
# (owmr_gym/envs/field.py) while the reference controller keeps the nominal model, so a
# memoryless policy cannot tell which plant it is driving and the residual agents only
# tie with the reference. With the last 4 (normalised) observations side by side the
# policy can in principle infer the episode's parameters from how the robot responded (the
# standard remedy; whether it pays here is what training with this file measures). The agent's
# interface changes with it: a model trained here is evaluated with the same 4-frame
# stack (recorded in its config.json as frame_stack). Otherwise identical (see that
# file's header). rl-zoo3 format.
owmr_gym/Regulation-v2: &residual_field_stack
  n_envs: 64
  frame_stack: 4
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
owmr_gym/Tracking-v2: *residual_field_stack
owmr_gym/RegulationField-v0: *residual_field_stack
owmr_gym/TrackingField-v0: *residual_field_stack
