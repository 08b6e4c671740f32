"""The smooth null space (v2): the projector onto Ker(Jbar^T), the wrench mode's 3 + 2n
actions, the null-space residual mode (``residual_space="null"``) and its torque-limit
scaling alpha, v1 / v0 kept as they were, and the version bump (ids, LATEST, YAML)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401  (registers the ids)
import owmr_gym.kinematics as K
from owmr_gym import RobotParams, forward_dynamics
from owmr_gym.envs.actions import ResidualMap, WrenchMap, null_alpha
from owmr_gym.envs.config import EnvConfig

P = RobotParams()
V2 = ("owmr_gym/Regulation-v2", "owmr_gym/Tracking-v2")
V1 = ("owmr_gym/Regulation-v1", "owmr_gym/Tracking-v1")
V0 = ("owmr_gym/Regulation-v0", "owmr_gym/Tracking-v0")
OLD = pytest.mark.filterwarnings("ignore:.*is out of date:DeprecationWarning")


def _states(rng, k):
    xi = rng.uniform(-3, 3, (k, 3))
    zeta = rng.uniform(-math.pi, math.pi, (k, 2 * P.n))
    return xi, zeta


# ----------------------------------------------------------------------------- kinematics
def test_null_projector_is_the_orthogonal_projector_onto_ker_jbar_t():
    xi, zeta = _states(np.random.default_rng(0), 50)
    N = K.null_projector(xi, zeta, P)
    Jb = K.jbar(xi, zeta, P)
    assert N.shape == (50, 6, 6)
    np.testing.assert_allclose(np.swapaxes(Jb, -1, -2) @ N, 0, atol=1e-12)
    np.testing.assert_allclose(N @ N, N, atol=1e-13)
    np.testing.assert_allclose(N, np.swapaxes(N, -1, -2), atol=1e-14)
    assert np.allclose(np.trace(N, axis1=-2, axis2=-1), 2 * P.n - 3)  # rank 2n - 3
    B = K.null_space_jbar_t(xi, zeta, P)  # the same subspace as the SVD basis
    np.testing.assert_allclose(B @ np.swapaxes(B, -1, -2), N, atol=1e-13)
    Jt, N2 = K.smooth_allocation(xi, zeta, P)
    np.testing.assert_array_equal(N2, N)
    np.testing.assert_allclose(Jt, np.swapaxes(K.j_pinv(xi, zeta, P), -1, -2), atol=1e-15)
    # unbatched call
    np.testing.assert_allclose(K.null_projector(xi[3], zeta[3], P), N[3], atol=1e-15)


def test_null_torques_change_f_cs_and_not_xi_ddot_in_the_plant():
    """(a) without disturbance and below the limits: xi'' unchanged to 1e-12, f_cs changed,
    in the full plant (eq. 5, the env default). The compact plant (eq. 6-7) is no such
    model: there null torques do move the body (measured: |dxi''| ~ 0.1-1)."""
    rng = np.random.default_rng(1)
    xi, zeta = _states(rng, 40)
    s = np.concatenate([xi, zeta, rng.uniform(-0.5, 0.5, (40, 3))], -1)
    tau = rng.uniform(-0.5, 0.5, (40, 6))
    u = rng.uniform(-0.5, 0.5, (40, 6))
    v = np.einsum("kij,kj->ki", K.null_projector(xi, zeta, P), u)
    a = forward_dynamics(s, tau, P, "full", "none")
    b = forward_dynamics(s, tau + v, P, "full", "none")
    np.testing.assert_allclose(b.xi_ddot, a.xi_ddot, rtol=0, atol=1e-12)
    assert np.linalg.norm(b.f_cs - a.f_cs, axis=-1).min() > 1e-3
    c = forward_dynamics(s, tau + v, P, "compact", "none")
    assert np.abs(c.xi_ddot - forward_dynamics(s, tau, P, "compact", "none").xi_ddot).max() > 1e-3


# ----------------------------------------------------------------------------- continuity
def _smooth_path(rng, T=3000):
    t = np.linspace(0.0, 6.0, T)
    amp, fr, ph = rng.uniform(0.5, 3, 4), rng.uniform(0.3, 1, 4), rng.uniform(0, 6.3, 4)
    xi = np.stack([np.sin(t), np.cos(t), amp[0] * np.sin(fr[0] * t + ph[0])], -1)
    zeta = np.zeros((T, 6))
    zeta[:, 1::2] = np.stack(
        [amp[i] * np.sin(fr[i] * t + ph[i]) + rng.uniform(-3, 3) for i in (1, 2, 3)], -1
    )
    zeta[:, 0::2] = 3 * t[:, None]
    return np.concatenate([xi, zeta, np.zeros((T, 3))], -1)


#: [N m / rad per N m of command]: bound on ||dtau|| / (||d(theta, eta)|| ||u||) along paths
#: (measured: the projector's worst ratio is ~3.2; the SVD basis reaches the hundreds)
LIPSCHITZ = 10.0


def _jump_ratio(S, tau, cmd_norm):
    """Largest ||tau_{k+1} - tau_k|| / (||(theta, eta)_{k+1} - (theta, eta)_k|| ||cmd||)."""
    q = np.concatenate([S[:, 2:3], S[:, 4:9:2]], -1)
    ds = np.linalg.norm(np.diff(q, axis=0), axis=-1)
    return (np.linalg.norm(np.diff(tau, axis=0), axis=-1) / (ds * cmd_norm)).max()


def test_wrench_action_to_torque_map_is_continuous_and_the_svd_basis_is_not():
    """(b) one constant action along smooth paths: the v2 map's jumps are bounded by a
    constant times the state change; the v1 (SVD) map fails the same bound."""
    rng = np.random.default_rng(2)
    v2 = WrenchMap(EnvConfig("regulation", action_mode="wrench"))
    v1 = WrenchMap(EnvConfig("regulation", action_mode="wrench", null_space="svd"))
    assert (v2.dim, v1.dim) == (9, 6)
    worst2 = worst1 = 0.0
    for _ in range(3):
        S = _smooth_path(rng)
        core = SimpleNamespace(S=S)
        a2 = np.zeros(9)
        a2[3:] = rng.uniform(-1, 1, 6)  # null part only: the wrench part is smooth in both
        a1 = np.zeros(6)
        a1[3:] = rng.uniform(-1, 1, 3)
        t2 = v2(core, np.broadcast_to(a2, (len(S), 9)))
        t1 = v1(core, np.broadcast_to(a1, (len(S), 6)))
        worst2 = max(worst2, _jump_ratio(S, t2, 0.5 * np.linalg.norm(a2[3:])))
        worst1 = max(worst1, _jump_ratio(S, t1, 0.5 * np.linalg.norm(a1[3:])))
    assert worst2 < LIPSCHITZ
    assert worst1 > 10 * LIPSCHITZ  # a sign flip of a basis column: a jump of ~2 |nu|


def test_null_residual_map_is_continuous_along_a_path():
    rng = np.random.default_rng(3)
    cfg = EnvConfig("tracking", action_mode="residual", residual_space="null", torque_limit=100.0)
    m = ResidualMap(cfg)
    S = _smooth_path(rng)
    zero = SimpleNamespace(predict=lambda fo, episode_start=None: (np.zeros((len(S), 6)), None))
    core = SimpleNamespace(S=S, ctrl=zero, full_obs=lambda: S, episode_start=np.zeros(len(S)))
    u = rng.uniform(-1, 1, 6) * 0.005  # residual_scale 1, limit 100: |u| <= 0.5 N m
    tau = m(core, np.broadcast_to(u, (len(S), 6)))
    assert _jump_ratio(S, tau, np.linalg.norm(u * 100.0)) < LIPSCHITZ


# ----------------------------------------------------------------------------- the envs
@pytest.mark.parametrize("env_id", V2)
def test_v2_wrench_null_part_changes_force_not_acceleration(env_id):
    env = gym.make(env_id, action_mode="wrench", disturbance="none", torque_limit=100.0)
    assert env.action_space.shape == (9,)
    wrench = np.array([0.3, -0.2, 0.1], np.float32)
    res = []
    for u in (np.zeros(6), np.array([0.8, -0.5, 0.3, 0.9, -1.0, 0.2])):
        _, info0 = env.reset(seed=6)
        s0 = np.concatenate([info0["xi"], info0["zeta"], info0["xi_dot"]])
        _, _, _, _, info = env.step(np.concatenate([wrench, u.astype(np.float32)]))
        out = forward_dynamics(s0, info["tau"], P, "full", "none")
        res.append((info["tau"], out.xi_ddot, info["f_cs"], s0, u))
    (t0, a0, f0, s0, _), (t1, a1, f1, _, u) = res
    np.testing.assert_allclose(a1, a0, rtol=0, atol=1e-12)
    assert np.linalg.norm(f1 - f0) > 1.0
    N = K.null_projector(s0[:3], s0[3:9], P)
    np.testing.assert_allclose(t1 - t0, N @ (u.astype(np.float32) * 0.5), atol=1e-14)


class _Recorder:
    """A reference controller object that records its torques (wraps a real one)."""

    def __init__(self, inner):
        self.inner, self.out = inner, []

    def reset(self):
        self.inner.reset()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        tau = self.inner.predict(obs, state, episode_start, deterministic)
        self.out.append(np.array(tau[0], dtype=float))
        return tau


def _recorded(task, **kw):
    from owmr_gym.controllers import make

    ctrl = _Recorder(make("pdplus" if task == "regulation" else "invdyn", task=task, dt=0.02))
    env = gym.make(
        V2[task == "tracking"], action_mode="residual", residual_space="null", controller=ctrl,
        **kw,
    )  # fmt: skip
    return env, ctrl


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_null_residual_moves_only_in_ker_jbar_t_and_within_the_limits(task):
    """(e) in the env: every applied torque minus the (clipped) reference torque lies in
    Ker(Jbar^T), every torque is within the limits, and saturation_count counts only
    motors where tau_ref itself is beyond a limit."""
    env, ctrl = _recorded(task, torque_limit=(2.0, 1.0))
    lim = np.tile([2.0, 1.0], 3)
    rng = np.random.default_rng(4)
    env.reset(seed=1)
    core = env.unwrapped._core
    n_scaled = n_full = 0
    for _ in range(60):
        s = core.S[0].copy()
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        tref = ctrl.out[-1][0]
        tau = info["tau"]
        assert np.all(np.abs(tau) <= lim)
        if np.all(np.abs(tref) <= lim):
            assert info["saturation_count"] == 0
            d = tau - tref
            np.testing.assert_allclose(K.jbar(s[:3], s[3:9], P).T @ d, 0, atol=1e-12)
            n_scaled += np.any(np.isclose(np.abs(tau), lim, rtol=0, atol=1e-12))
            n_full += np.linalg.norm(d) > 0
        else:  # tau_ref saturates: alpha = 0, the step is tau_ref clipped
            np.testing.assert_array_equal(tau, np.clip(tref, -lim, lim))
            assert info["saturation_count"] == np.sum(np.abs(tref) > lim)
        if term or trunc:
            break
    assert n_full > 0 and n_scaled > 0, (n_full, n_scaled)  # both cases happened


@pytest.mark.parametrize("env_id", V2)
def test_null_residual_with_zero_action_equals_residual_with_zero_action(env_id):
    """(d) bit for bit, with the dead zone, through an autoreset of the vector env."""
    kw = {"action_mode": "residual", "max_episode_steps": 30}
    a = np.zeros(6, np.float32)
    outs = []
    for space in ("full", "null"):
        env = gym.make(env_id, residual_space=space, **kw)
        o, _ = env.reset(seed=3)
        tr = [(o, 0.0)]
        for _ in range(25):
            o, r, *_, info = env.step(a)
            tr.append((o, r, info["tau"], info["f_cs"]))
        outs.append(tr)
    for x, y in zip(*outs, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)
    vec = [
        gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", residual_space=s, **kw)
        for s in ("full", "null")
    ]
    res = [[v.reset(seed=5)[0]] + [v.step(np.zeros((2, 6)))[0] for _ in range(35)] for v in vec]
    np.testing.assert_array_equal(np.array(res[0]), np.array(res[1]))


def test_null_alpha_is_the_largest_scale_within_the_limits():
    """(e) the formula: within the limits always, maximal, 1 when there is room, 0 when
    tau_ref saturates or is not finite."""
    rng = np.random.default_rng(5)
    lim = np.tile([1.0, 0.5], 3)
    tref = rng.uniform(-1, 1, (4000, 6)) * lim * 1.05
    v = rng.normal(size=(4000, 6)) * rng.choice([0.01, 0.3, 3.0], (4000, 1))
    v[::7, 2] = 0.0
    al = null_alpha(tref, v, lim)
    assert np.all((al >= 0) & (al <= 1))
    inside = np.all(np.abs(tref) <= lim, axis=-1)
    assert np.all(al[~inside] == 0) and (~inside).any()
    tau = tref + al[:, None] * v
    assert np.all(np.abs(tau[inside]) <= lim * (1 + 1e-15))
    fits = inside & np.all(np.abs(tref + v) <= lim, axis=-1)
    assert fits.any() and np.all(al[fits] == 1.0)
    part = inside & ~fits & (al > 0)  # maximal: a bit more breaks a limit
    assert part.any()
    more = tref[part] + (al[part] * (1 + 1e-9))[:, None] * v[part]
    assert np.all(np.any(np.abs(more) > lim, axis=-1))
    nan = tref.copy()
    nan[0, 0] = np.nan
    assert null_alpha(nan[:2], v[:2], lim)[0] == 0.0
    assert null_alpha(np.zeros((1, 6)), np.zeros((1, 6)), lim)[0] == 1.0  # nothing to scale


# ----------------------------------------------------------------------------- v1 / v0
def _old_wrench_tau(S, ac, cfg):
    """The pre-v2 ``WrenchMap.__call__`` and clip, copied: J^T w + B (nu * null_limit),
    B the SVD basis. S (1, 12), ac (1, 6) the clipped action."""
    xi, zeta = S[:, :3], S[:, 3:9]
    c, s = np.cos(S[:, 2]), np.sin(S[:, 2])
    wb = ac[:, :3] * cfg.wrench_limit
    w = np.stack([c * wb[:, 0] - s * wb[:, 1], s * wb[:, 0] + c * wb[:, 1], wb[:, 2]], -1)
    Jt, Nb = K.allocation(xi, zeta, cfg.params)
    tau = np.einsum("nij,nj->ni", Jt, w) + np.einsum("nij,nj->ni", Nb, ac[:, 3:] * cfg.null_limit)
    lim = cfg.torque_limit
    return np.maximum(np.minimum(tau, lim), -lim)[0]


@OLD
@pytest.mark.parametrize("env_id", V1 + V0)
def test_v1_and_v0_wrench_mode_is_the_svd_basis_as_before(env_id):
    """(c) v1 / v0 keep 2n wrench actions on the SVD basis: the applied torque is the old
    formula's, bit for bit, along a trajectory."""
    env = gym.make(env_id, action_mode="wrench")
    assert env.action_space.shape == (6,)
    assert env.spec.kwargs["null_space"] == "svd"
    cfg = env.unwrapped.cfg
    rng = np.random.default_rng(7)
    env.reset(seed=2)
    for _ in range(20):
        S = env.unwrapped._core.S.copy()
        a = rng.uniform(-1.2, 1.2, 6).astype(np.float32)
        info = env.step(a)[4]
        ac = np.clip(a.astype(np.float64), -1, 1)[None]
        np.testing.assert_array_equal(info["tau"], _old_wrench_tau(S, ac, cfg))


@OLD
@pytest.mark.parametrize("task", [0, 1])
@pytest.mark.parametrize("mode", ["torque", "residual"])
def test_v1_equals_v2_outside_wrench_mode(task, mode):
    """(c) the bump changes the wrench mode only: torque and residual mode of v1 are v2's,
    bit for bit (and v0 is v1 with the RK4 integration, as before)."""
    rng = np.random.default_rng(8)
    acts = rng.uniform(-1, 1, (20, 6)).astype(np.float32)
    runs = []
    for env_id in (V2[task], V1[task]):
        env = gym.make(env_id, action_mode=mode)
        o, _ = env.reset(seed=4)
        runs.append([o] + [env.step(a)[0] for a in acts])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    v0 = gym.make(V0[task], action_mode=mode).unwrapped.cfg
    assert (v0.integrator, v0.substeps, v0.null_space) == ("rk4", 4, "svd")


# ----------------------------------------------------------------------------- ids, errors
def test_v2_is_the_latest_everywhere():
    from agents.policies import ENV_IDS
    from agents.train import load_hyperparams
    from owmr_gym.envs._registration import LATEST
    from owmr_gym.tasks import TASKS

    assert LATEST == {"regulation": V2[0], "tracking": V2[1]} == ENV_IDS
    for i, task in enumerate(("regulation", "tracking")):
        assert TASKS[task].env_id == V2[i]
        assert TASKS[task].env_ids == (V0[i], V1[i], V2[i])
        for algo in ("ppo", "sac"):
            assert load_hyperparams(algo, V2[i]) == load_hyperparams(algo, V1[i])
    doc = gym.make(V2[0]).unwrapped.__doc__
    assert "residual_space" in doc and "null_space" in doc and "- v2:" in doc


@pytest.mark.parametrize("env_id", V2)
def test_bad_input_raises_clear_errors(env_id):
    """(f) wrong shapes, values and modes: a ValueError naming what is wrong and allowed."""
    env = gym.make(env_id, action_mode="wrench")
    env.reset(seed=0)
    S = env.unwrapped._core.S.copy()
    with pytest.raises(ValueError, match=r"action must have shape \(9,\), got shape \(6,\)"):
        env.step(np.zeros(6, np.float32))
    np.testing.assert_array_equal(env.unwrapped._core.S, S)  # state unchanged
    bad = np.zeros(9)
    bad[5] = np.nan
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(bad)
    venv = gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", action_mode="wrench")
    venv.reset(seed=0)
    assert venv.single_action_space.shape == (9,)
    with pytest.raises(ValueError, match=r"shape \(2, 9\)"):
        venv.step(np.zeros((2, 6)))
    with pytest.raises(ValueError, match=r"null_space.*'projector', 'svd'"):
        gym.make(env_id, action_mode="wrench", null_space="qr")
    with pytest.raises(ValueError, match=r"residual_space.*'full', 'null'"):
        gym.make(env_id, action_mode="residual", residual_space="kernel")
    for mode in ("torque", "wrench"):
        with pytest.raises(ValueError, match="residual_space='null' applies to action_mode="):
            gym.make(env_id, action_mode=mode, residual_space="null")
    gym.make(env_id, action_mode="torque", residual_space="full")  # the default: accepted


@pytest.mark.parametrize("env_id", V2)
def test_env_checkers_pass_in_null_residual_mode(env_id):
    import warnings

    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id, action_mode="residual", residual_space="null").unwrapped)
        sb3_check_env(gym.make(env_id, action_mode="residual", residual_space="null"))
