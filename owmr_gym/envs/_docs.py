# ruff: noqa: E501  (Markdown tables)
"""Shared pieces of the env docstrings (kept in one place so both envs say the same)."""

ACTIONS = """
    ## Action Space

    ``Box(-1, 1, (A,), float32)``: A = 2n (6 for n = 3 wheels), except in v2's
    ``"wrench"`` mode, A = 3 + 2n (9). Out-of-range entries are clipped to [-1, 1] and
    counted in ``info["action_clipped"]``; NaN/inf or a wrong shape raise ``ValueError``
    (the state is unchanged). ``action_mode=``:

    | mode | entries | meaning | unit after scaling |
    |---|---|---|---|
    | ``"torque"`` (default) | 0..2n-1 | motor torques (tau_1r, tau_1s, ..., tau_nr, tau_ns) = a * torque_limit | N m |
    | ``"wrench"`` | 0, 1, 2 | body wrench (F_x, F_y, M_z) in the BODY frame = a * wrench_limit, rotated to the world frame and mapped by the min-norm allocation J^T = Jbar (Jbar^T Jbar)^-1 (eq. 4) | N, N, N m |
    | | 3..2n+2 (v2) | null-space command u = a * null_limit in torque space (same order as the torques): tau += N(s) u, N = 1 - Jbar (Jbar^T Jbar)^-1 Jbar^T the orthogonal projector onto Ker(Jbar^T) (``kinematics.null_projector``, ``null_space="projector"``): changes the internal force, not the motion | N m |
    | | 3..2n-1 (v0, v1) | ``null_space="svd"``: nu: tau += B(s) (nu * null_limit), B an orthonormal SVD basis of Ker(Jbar^T) (``kinematics.null_space_jbar_t``) | N m |
    | ``"residual"`` | 0..2n-1 | tau = tau_ref + u, u = a * residual_scale * torque_limit, tau_ref from the reference controller (``controller=``, ``ifc=``) acting on ``info["full_obs"]`` | N m |
    | ``"residual"``, ``residual_space="null"`` | 0..2n-1 | tau = tau_ref + alpha N(s) u: the residual acts only in Ker(Jbar^T), reshaping the internal force and the energy but not the motion (exactly in the full plant without the dead zone; see below); alpha in [0, 1] is the largest with abs(tau_ref + alpha N u) <= torque_limit on every motor (alpha = 1 when it fits; alpha = 0 when tau_ref itself saturates) | N m |
    | ``"residual"``, ``residual_space="cap"`` | 0..2n-1 | tau = clip(tau_ref, -c, c): the agent lowers each motor's saturation below its limit, c = max(0, torque_limit + min(0, u)), u = a * residual_scale * torque_limit (a >= 0: the limit; a = -1: (1 - residual_scale) torque_limit); a zero action is the reference controller; ``saturation_count`` counts the motors the cap cuts (abs(tau_ref) > c) | N m |
    | ``"residual"``, ``residual_space="blend"`` | 0..2n-1 | tau = tau_ref + w (tau_B - tau_ref), w = (1 + a) / 2 per motor: a point between the reference controller (a = -1) and a second one, ``blend_controller=`` (a = 1; its own integrators); a = 0 is their mean | N m |
    | ``"residual"``, ``residual_base="clipped"`` | 0..2n-1 | the residual's base is clip(tau_ref) to +-torque_limit instead of tau_ref: tau = clip(tau_ref) + u (full) or clip(tau_ref) + alpha N(s) u with alpha taken against the clipped base (null); see below | N m |

    In every mode the applied torque is then clipped to +-torque_limit per motor;
    ``info["saturation_count"]`` counts the motors that hit their limit this step
    (in ``"torque"`` mode it equals the number of clipped action entries; with
    ``residual_base="clipped"`` a motor whose tau_ref is beyond its limit and whose
    torque stays at it counts too, so a zero action counts as with ``"raw"``).

    The residual's base (``residual_base=``): the reference controller's raw torque
    can lie far beyond the limits (measured on TrackingField-v0 with
    ``invdyn@field``: abs(tau_ref) > 2 torque_limit on 1-16 % of the motor-steps, up
    to 112x). With ``"raw"`` (the default, every trajectory as before) the applied
    torque is clip(tau_ref + u), so wherever abs(tau_ref) >= (1 + residual_scale)
    torque_limit no action changes it: the residual is powerless exactly when the
    wheels slip. With ``"clipped"`` it is clip(clip(tau_ref) + u): a zero action
    gives the same torque as ``"raw"`` (clip(clip(x)) = clip(x)), and with
    residual_scale >= 2 every torque within the limits is reachable on every step.
    In the null space the base is clip(tau_ref) too: alpha is the largest in [0, 1]
    with abs(clip(tau_ref) + alpha N u) <= torque_limit, so the null part is never
    clipped and (in the full plant without the dead zone) the motion is that of the
    clipped base, i.e. of the zero action; alpha = 0 where N u pushes a motor that
    sits at its limit further out (with ``"raw"``: wherever tau_ref saturates). So
    the null-space residual gains authority where a null direction points inward on
    every saturated motor: measured on Tracking-v2 (default limits, zero residual),
    always with one or two saturated motors, as a rule not with three or more (the
    null space has 2n - 3 = 3 dimensions).

    Wrench-mode scale: with the default ``wrench_limit`` (30 N, 30 N, 6 N m) a
    full-scale wrench on ONE axis needs up to ~0.7 N m rolling and ~0.5 N m
    steering (95th percentile over random wheel angles), so it mostly fits the
    default torque limits; full scale on all three axes saturates.

    The null-space parametrisations: the projector N (v2) is a smooth function of the
    state, so a constant action gives torques that change only as much as the state
    does (measured along random smooth paths of (theta, eta): a jump of N u per step of
    at most 3.2 ||u|| per rad of state change; the SVD basis: up to 1.9e3). It has 2n entries for
    the 2n - 3 null directions (N u ignores the part of u in Im(Jbar)). The SVD basis
    of v0/v1 is orthonormal at every state but not continuous: along random smooth
    paths one of its columns flips sign about once per 400 small steps, which
    changes the meaning of nu there.

    Purity of the null space: without the dead zone (``disturbance="none"``) and
    below the torque limits, null-space torques leave xi'' unchanged to round-off
    (1e-12) at the state they were computed for; held over the control period while
    Jbar turns (zero-order hold) they leak a little (measured: position within ~3e-5 m
    over 10 s). The compact plant (``plant="compact"``) does not have this property.
    The dead zone (the default ``disturbance="deadzone"``, eq. 20) subtracts
    sign(tau) tau_L per motor, which is not in Ker(Jbar^T): null torques that change
    a motor's sign or move it in or out of the dead band move the body (measured in
    the CHANGELOG, v2).
"""

OBS_COMMON = """
    | idx | observation | frame | unit | bound |
    |---|---|---|---|---|
    | 0, 1 | posture error (x - x_r, y - y_r) | body | m | +-max_position_error |
    | 2, 3 | sin, cos of theta - theta_r | - | - | 1 |
    | 4, 5 | velocity (x', y') | body | m/s | +-max_speed |
    | 6 | yaw rate theta' | - | rad/s | +-max_yaw_rate |
    | 7 .. 6+n | sin eta_i (steering angle relative to the body) | - | - | 1 |
    | 7+n .. 6+2n | cos eta_i | - | - | 1 |
    | 7+2n .. 6+4n | wheel rates (phi_1', eta_1', ..., phi_n', eta_n') | - | rad/s | (v+D w)/r, (v+D w)/d + w |
"""

OBS_FORCE = """
    With ``observe_force=True`` the 3n entries of the corrected internal force
    f_cs (eq. 11, at the end of the step; per wheel (f_x, f_y, f_tau) with the
    planar part rotated into the body frame) are appended [N, N, N m], saturating
    at +-force_obs_limit like a real sensor. Every entry is clipped to its bound
    (the safe set below keeps the state itself inside them).

    With ``observation_mode="full"`` the observation is instead the
    :mod:`owmr_gym.fullobs` layout, shape (15 + 9n,), float64, world frame:
    xi | zeta | xi' | zeta' | f | tau_prev | xi_r | xi_r' | xi_r'' (f = f(s_k, tau_{k-1})
    measured before the next torque), so a reference controller's ``predict``
    works directly on the env.
"""

REWARD = """
    ## Rewards

    r = reward_posture + reward_force + reward_energy, evaluated at the end of the step:

    - ``reward_posture`` = -posture_weight * ||(x - x_r, y - y_r, wrap(theta - theta_r))||  (m and rad)
    - ``reward_force`` = -force_weight * ||f_cs||  (corrected internal force, eq. 11) [N]
    - ``reward_energy`` = -energy_weight * tau^T tau  (energy index, eq. 21) [N^2 m^2]

    Defaults 1.0, 0.01, 0.1: near the start the posture term dominates; once the
    posture is reached, internal force and energy decide the return (the paper's
    question). Each term is in ``info`` under its name.
"""

INFO = """
    ## Info

    | key | shape | meaning |
    |---|---|---|
    | ``posture_error`` | (3,) | (x - x_r, y - y_r, wrap(theta - theta_r)), world frame [m, m, rad] |
    | ``f_cs`` | (3n,) | corrected internal force at the end of the step, f_cs(s_{k+1}, tau_k) (eq. 11) |
    | ``f_cs_norm`` | float | ||f_cs|| |
    | ``tau`` | (2n,) | torques applied during the step (after clipping) [N m] |
    | ``energy_index`` | float | tau^T tau of the step (eq. 21) |
    | ``kinetic_energy`` | float | kinetic energy at the end of the step [J] |
    | ``saturation_count`` | int | motors at their torque limit this step |
    | ``action_clipped`` | int | action entries outside [-1, 1] that were clipped |
    | ``reward_posture``, ``reward_force``, ``reward_energy`` | float | the reward terms |
    | ``xi``, ``zeta``, ``xi_dot``, ``zeta_dot`` | (3,), (2n,), (3,), (2n,) | full state, world frame |
    | ``full_obs`` | (15+9n,) | the :mod:`owmr_gym.fullobs` observation (what controllers read); with ``obs_noise`` / ``force_noise`` / ``force_delay`` the measurement (:mod:`owmr_gym.envs.sensors`), every other key true |
    | ``t`` | float | time [s] |
    | ``termination_reason`` | str | "" or one of numerical_error, reference_error, position_error, speed, yaw_rate |
    | ``friction_utilisation`` | (n,) | |(f_ix, f_iy)| / (mu N_i) per wheel at the end of the step, nominal mu and N_i (``owmr_gym.contact.friction_utilisation``); above 1 on ``contact="rigid"`` means the no-slip constraint needs more than the floor gives; below 1 on ``"friction"`` |
    | ``slip_speed`` | (n,) | slip speed |v_i| [m/s] at the end of the step on ``contact="friction"``; zeros on ``"rigid"`` (no slip by construction) |

    After ``reset`` the same keys are present (tau = 0, rewards 0). The arrays are
    read-only views of the env's state and of the step's record (a write raises
    ``ValueError: assignment destination is read-only``; ``np.array(info[k])`` gives a
    writeable copy). The observation is always the caller's to write.
"""

END = """
    ## Episode End

    Termination when the state leaves the safe set (checked at the end of every
    step, ``info["termination_reason"]`` says which bound):
    ``position_error``: ||(x - x_r, y - y_r)|| > max_position_error (default 10 m);
    ``speed``: ||(x', y')|| > max_speed (3 m/s); ``yaw_rate``: |theta'| > max_yaw_rate
    (2 pi rad/s); ``numerical_error``: the
    integration blew up (:class:`owmr_gym.NumericalError`; the state is kept at its
    last finite value); ``reference_error``: the reference xi_r(t) or a derivative
    turned non-finite (the observation keeps the last finite reference). The speed bounds also bound the castor mode (~v/d), which
    the adaptive integrator resolves (its step shrinks when the castors swing fast).
    Truncation: only by the time limit (``max_episode_steps`` of the registration,
    a ``gym.make`` argument).
"""

# ARGS: generated from the options' one declaration (owmr_gym.envs.signature.args_table)

VERSIONS = """
    ## Version History

    - v2: the wrench mode's null-space command is a torque-space command u (2n
      entries, action 3 + 2n) through the projector N onto Ker(Jbar^T), continuous
      in the state (was 2n - 3 coefficients on an SVD basis that flips sign along
      trajectories). New: ``residual_space="null"`` in residual mode (also accepted
      by v0/v1, which never had it). Torque and residual mode are v1, bit for bit.
    - v1: the default integration is adaptive: ``integrator="dop853"``,
      ``substeps=1``, ``rtol=1e-7`` (was 4 fixed RK4 steps, h = 5 ms). The
      zero-torque energy drift over 10 s drops from 2.4e-4 to 2.3e-7 (the plant
      tests' 1e-6), at about the same cost per step. The info dict is a
      ``StepInfo`` (a ``dict`` with a cheap deepcopy). ``gym.make("owmr_gym/...-v1")``
      is v2 with ``null_space="svd"``.
    - v0: initial version (``gym.make("owmr_gym/...-v0")`` is v1 with
      ``integrator="rk4", substeps=4``; the pretrained agents and the agent
      benchmark use it).
"""
