# SAC, null-space residual on tuned inverse dynamics (the benchmark's configuration "null",
# as agents/hyperparams/ppo_null.yml; issue 11): tau = tau_ref + alpha N u, N the projector
# onto Ker(Jbar^T), so the agent reshapes the internal force and the energy but not the
# motion; it observes f_cs. rl-zoo3 format, keyed by every env id it is used on.
# 16 native envs (owmr_gym.sb3) and 1 gradient step per vector step (one gradient step per
# 16 transitions): one gradient step per env step, as sac.yml, runs at ~100-200 steps/s on
# these cores, which would allow 1e5 steps per seed where PPO had 2e6.
owmr_gym/Regulation-v2: &sac_null
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    controller: invdyn@tuned
    residual_space: 'null'  # quoted: a bare null is YAML's None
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
  ent_coef: 'auto'
  policy_kwargs: "dict(log_std_init=-2, net_arch=[128, 128])"
owmr_gym/Tracking-v2: *sac_null
owmr_gym/RegulationField-v0: *sac_null
owmr_gym/TrackingField-v0: *sac_null
