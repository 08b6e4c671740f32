# ARS with paired episodes (agents/ars.py, PairedARS; issue 11): a linear policy with bias
# on the normalised observation, acting as a torque residual on the best reference of each
# field task, inverse dynamics with its capped gain set (invdyn@fieldcap: the gains and the
# output cap k searched together, `owmr tune --field --cap`). A zero policy IS that
# reference (tau = tau_ref + 0 x 0.2 x torque_limit), and ARS starts there
# (zero_policy). Why ARS: on the field tasks PPO's residual agents stayed at or below
# their base (docs/benchmark.md) while one episode's return spreads by about +-55; here
# the 2 n_delta candidates of an iteration play the SAME M episodes side by side
# (n_envs = 2 n_delta M), so the direction estimates are paired differences.
# Step sizes, measured on TrackingField-v0 around the zero policy (16 paired episodes, 8
# random directions, /tmp scripts of session 8): delta_std 0.02 costs 7-25 per episode
# whatever the sign (a sharp optimum; a first sweep at 0.02 / learning rate 0.01 drifted
# down, -164 -> -169..-179 on the validation episodes in 30 iterations), 0.005 costs
# 0-3.5 and leaves directional differences of up to 3 standard errors: 0.005 here.
# Per iteration: 12 directions x 2 signs x 16 episodes = 384 envs, one episode each
# (1000 steps on TrackingField-v0, 400 on RegulationField-v0). rl-zoo3 keys;
# sb3-contrib ARS arguments (n_delta, n_top, delta_std, learning_rate, zero_policy).
owmr_gym/RegulationField-v0:
  n_envs: 384
  n_timesteps: !!float 2e7
  policy: 'LinearPolicy'
  policy_kwargs: "dict(with_bias=True)"
  env_kwargs: &ars_env
    action_mode: residual
    controller: invdyn@fieldcap
    residual_scale: 0.2
    observe_force: true
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_delta: 12
  n_top: 6
  delta_std: 0.005
  learning_rate: 0.005
  zero_policy: true
owmr_gym/TrackingField-v0:
  n_envs: 384
  n_timesteps: !!float 2e7
  policy: 'LinearPolicy'
  policy_kwargs: "dict(with_bias=True)"
  env_kwargs: *ars_env
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  n_delta: 12
  n_top: 6
  delta_std: 0.005
  learning_rate: 0.005
  zero_policy: true
