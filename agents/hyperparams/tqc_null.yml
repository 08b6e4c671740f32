# TQC (sb3-contrib; Kuznetsov et al. 2020, truncated mixture of quantile critics), null-space
# residual on tuned inverse dynamics (the benchmark's configuration "null", as
# agents/hyperparams/sac_null.yml and ppo_null.yml; issue 11): tau = tau_ref + alpha N u, N the
# projector onto Ker(Jbar^T), so the agent reshapes the internal force and the energy but not
# the motion; it observes f_cs. rl-zoo3 format, keyed by every env id it is used on
#   owmr train --algo tqc --hyperparams agents/hyperparams/tqc_null.yml --task tracking
#   python -m rl_zoo3.train --algo tqc --env owmr_gym/Tracking-v2 --gym-packages owmr_gym \
#       --conf-file agents/hyperparams/tqc_null.yml
# The same settings as sac_null.yml (16 native envs, 1 gradient step per vector step) and
# TQC's own: 2 critics of 25 quantiles each, the top 2 quantiles of each dropped from the
# target (sb3-contrib's and the paper's defaults for continuous control). One gradient step
# per 16 transitions, as sac_null.yml; a TQC gradient step costs about 3x SAC's here
# (tqc.yml's note).
owmr_gym/Regulation-v2: &tqc_null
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
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(log_std_init=-2, net_arch=[128, 128], n_quantiles=25, n_critics=2)"
owmr_gym/Tracking-v2: *tqc_null
owmr_gym/RegulationField-v0: *tqc_null
owmr_gym/TrackingField-v0: *tqc_null
