# SAC, full residual on tuned inverse dynamics with "do no harm" settings (the benchmark's
# configuration "residual", as agents/hyperparams/ppo_residual.yml; issue 11):
# tau = tau_ref + u, u = a * 0.2 * torque_limit; the agent observes f_cs. A fixed low
# entropy target (-10: a squashed Gaussian of std about 0.05 of the action range in each of
# the 6 dimensions, 1 % of the torque limit) keeps SAC's exploration from growing its std
# (with ent_coef 'auto' and the default target -6 the null-space SAC run got worse as it
# trained: sweeps/sac_null_field). rl-zoo3 format, keyed by every env id it is used on.
# 16 native envs (owmr_gym.sb3), one gradient step per vector step (per 16 transitions).
owmr_gym/Regulation-v2: &sac_residual
  n_envs: 16
  n_timesteps: !!float 2.5e5
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@tuned
    residual_scale: 0.2
    observe_force: true
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 256
  learning_starts: 16384
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto_0.01'
  target_entropy: -10.0
  policy_kwargs: "dict(log_std_init=-3, net_arch=[128, 128])"
owmr_gym/Tracking-v2: *sac_residual
owmr_gym/RegulationField-v0: *sac_residual
owmr_gym/TrackingField-v0: *sac_residual
