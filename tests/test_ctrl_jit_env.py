"""The fused residual and wrench steps (owmr_gym.envs._fusedmap, _mapjit) against the
numpy path (actions.ResidualMap / WrenchMap with the numpy controller): step by step
from the same state to 1e-12, over whole episodes, through the vector env's autoresets,
with the controller's integrators restarting exactly at episode starts."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym import controllers
from owmr_gym.envs.vector import OWMRVectorEnv

pytest.importorskip("numba")

REG, TRK = "owmr_gym/Regulation-v2", "owmr_gym/Tracking-v2"
MODES = [
    (REG, {"action_mode": "residual"}),
    (REG, {"action_mode": "residual", "controller": "pdplus+ifc", "residual_space": "null"}),
    (REG, {"action_mode": "residual", "controller": "pdplus+ifc-dec"}),
    (REG, {"action_mode": "residual", "controller": "pdplus+ifc@tuned"}),
    (TRK, {"action_mode": "residual"}),
    (TRK, {"action_mode": "residual", "controller": "invdyn+ifc", "residual_space": "null"}),
    (TRK, {"action_mode": "residual", "controller": "invdyn+ifc-est"}),
    (TRK, {"action_mode": "residual", "controller": "pdplus+ifc-dec", "residual_space": "null"}),
    (REG, {"action_mode": "wrench"}),
    (TRK, {"action_mode": "wrench", "null_limit": 2.0}),
    (REG, {"action_mode": "residual", "controller": "invdyn+ifc", "residual_space": "blend",
           "blend_controller": "pdplus+ifc"}),
    (TRK, {"action_mode": "residual", "controller": "invdyn@tuned", "residual_space": "blend",
           "blend_controller": "pdplus+ifc-est", "residual_base": "clipped"}),
]  # fmt: skip
IDS = [f"{e.split('/')[1][:3]}-{'-'.join(map(str, kw.values()))}" for e, kw in MODES]
RTOL = 1e-12  # one step from the same state
RTOL_EST = 1e-9  # the eq. (7) estimate: eps * cond(A A^T) (tests/test_ctrl_jit.py)
RTOL_EPISODE = 1e-9  # whole episodes: the 1e-16 differences of a step, carried by the loop


def _make(env_id, fused=True, **kw):
    env = gym.make(env_id, **kw)
    core = env.unwrapped._core
    if core._fused_map is None:
        pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
    if not fused:
        core._fused_map = None  # the numpy path: actions.*Map, the numpy controller
    return env


def _close(x, y, rtol, what):
    np.testing.assert_allclose(x, y, rtol=0, atol=rtol * max(1.0, np.abs(y).max()), err_msg=what)


def _actions(rng, env, k):
    return [rng.uniform(-1.2, 1.2, env.action_space.shape) for _ in range(k)]


@pytest.mark.parametrize(("env_id", "kw"), MODES, ids=IDS)
def test_one_fused_step_equals_the_numpy_step_from_the_same_state(env_id, kw):
    """Along a fused trajectory (with resets), a copy of the env stepped by the numpy
    path gives the same step to 1e-12: full observation, reward, counts, termination."""
    env = _make(env_id, max_episode_steps=40, **kw)
    laws = kw.get("controller", "") + kw.get("blend_controller", "")
    tol = RTOL_EST if "est" in laws else RTOL
    rng = np.random.default_rng(0)
    env.reset(seed=1)
    for k, a in enumerate(_actions(rng, env, 90)):
        ref = copy.deepcopy(env)
        ref.unwrapped._core._fused_map = None
        o1, r1, t1, tr1, i1 = env.step(a)
        o2, r2, t2, tr2, i2 = ref.step(a)
        where = f"step {k}"
        _close(i1["full_obs"], i2["full_obs"], tol, where)
        _close(o1, o2, 1e-6, where)  # float32 observation
        assert r1 == pytest.approx(r2, rel=tol, abs=tol), where
        assert (t1, tr1, i1["termination_reason"]) == (t2, tr2, i2["termination_reason"]), where
        assert i1["saturation_count"] == i2["saturation_count"], where
        assert i1["action_clipped"] == i2["action_clipped"], where
        core1, core2 = env.unwrapped._core, ref.unwrapped._core
        for name in ("_ints", "_ints_b"):  # (a blend's second controller: _ints_b)
            x, y = getattr(core1, name, None), getattr(core2, name, None)
            if x is not None and x.size:
                _close(x, y, tol, f"{where}: integrators {name}")
        if t1 or tr1:
            env.reset()


@pytest.mark.parametrize(("env_id", "kw"), MODES, ids=IDS)
def test_fused_episodes_equal_numpy_episodes(env_id, kw):
    """Two envs, one fused and one on the numpy path, same seeds and actions, over whole
    episodes (reset after each end): the same trajectories and the same discrete events."""
    kw = {"max_episode_steps": 120, **kw}
    e1, e2 = _make(env_id, **kw), _make(env_id, fused=False, **kw)
    rng = np.random.default_rng(2)
    e1.reset(seed=4)
    e2.reset(seed=4)
    ends = 0
    for k, a in enumerate(_actions(rng, e1, 300)):
        _, r1, t1, tr1, i1 = e1.step(a)
        _, r2, t2, tr2, i2 = e2.step(a)
        _close(i1["full_obs"], i2["full_obs"], RTOL_EPISODE, f"step {k}")
        assert r1 == pytest.approx(r2, rel=RTOL_EPISODE, abs=RTOL_EPISODE)
        assert (t1, tr1, i1["saturation_count"]) == (t2, tr2, i2["saturation_count"])
        if t1 or tr1:
            ends += 1
            e1.reset()
            e2.reset()
    assert ends >= 2


def test_same_seed_same_trajectory_and_the_fused_path_runs():
    kw = {"action_mode": "residual", "controller": "invdyn+ifc", "residual_space": "null"}
    runs = []
    for _ in range(2):
        env = _make(TRK, **kw)
        core = env.unwrapped._core
        calls = []
        step = core._fused_map.step
        core._fused_map.step = lambda c, a, _s=step, _n=calls: _n.append(1) or _s(c, a)
        rng = np.random.default_rng(9)
        env.reset(seed=3)
        runs.append([env.step(a)[4]["full_obs"] for a in _actions(rng, env, 50)])
        assert len(calls) == 50  # every step went through the fused kernel
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))


VEC = [
    ("tracking", {"action_mode": "residual", "controller": "invdyn+ifc"}),
    ("regulation", {"action_mode": "residual", "controller": "pdplus+ifc-est",
                    "residual_space": "null"}),
    ("regulation", {"action_mode": "wrench", "max_speed": 0.3}),
    ("tracking", {"action_mode": "residual", "controller": "invdyn+ifc", "residual_space": "blend",
                  "blend_controller": "pdplus+ifc"}),
]  # fmt: skip


@pytest.mark.parametrize(("task", "kw"), VEC, ids=["trk-ifc", "reg-est-null", "reg-wrench",
                                                   "trk-blend"])  # fmt: skip
def test_vector_env_fused_equals_numpy_through_autoresets(task, kw):
    """N robots, short episodes: the fused vector env against the numpy one, step by step
    through autoresets (the autoreset steps run the general path: a step of some rows)."""
    N = 6
    v1 = OWMRVectorEnv(task, N, max_episode_steps=17, **kw)
    v2 = OWMRVectorEnv(task, N, max_episode_steps=17, **kw)
    if v1._core._fused_map is None:
        pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
    v2._core._fused_map = None
    v1.reset(seed=11)
    v2.reset(seed=11)
    rng = np.random.default_rng(5)
    ended = 0
    for k in range(60):
        a = rng.uniform(-1, 1, (N, v1._core.act_dim))
        r1, r2 = v1.step(a), v2.step(a)
        _close(r1[4]["full_obs"], r2[4]["full_obs"], RTOL_EPISODE, f"step {k}")
        for x, y in zip(r1[2:4], r2[2:4], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        np.testing.assert_array_equal(r1[4]["saturation_count"], r2[4]["saturation_count"])
        _close(r1[1], r2[1], RTOL_EPISODE, f"step {k}: reward")
        ended += int(np.sum(r1[2] | r1[3]))
    assert ended >= N


@pytest.mark.parametrize("kw", [{}, {"residual_space": "null"}])
def test_integrators_restart_exactly_at_episode_starts(kw):
    """Zero residuals, short episodes: each stepped robot's torque is the numpy
    controller's on the robot's last observation with integrators that restarted from
    zero at the robot's own last (auto)reset and were carried since."""
    N = 4
    v = OWMRVectorEnv(
        "tracking", N, max_episode_steps=7, action_mode="residual", controller="invdyn+ifc",
        torque_limit=1e3, **kw,
    )  # fmt: skip
    if v._core._fused_map is None:
        pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
    ref = controllers.make("invdyn+ifc", task="tracking", dt=v._core.cfg.dt)
    _, info = v.reset(seed=0)
    fo, state = info["full_obs"], np.zeros((N, ref.state_size))
    start = np.ones(N, bool)  # the rows whose next step is their first
    resetting = np.zeros(N, bool)  # NEXT_STEP: rows that this call resets instead of steps
    checked = 0
    for k in range(40):
        _, _, term, trunc, info = v.step(np.zeros((N, 6)))
        tau_ref, new = ref.predict(fo, state=state, episode_start=start)
        stepped = ~resetting
        tau = info["tau"][stepped]
        np.testing.assert_allclose(tau, tau_ref[stepped], rtol=0, atol=1e-12, err_msg=f"{k}")
        checked += int(stepped.sum())
        state = np.where(stepped[:, None], new, state)
        start = np.where(stepped, False, True)  # a reset row's next step is its first
        fo = info["full_obs"]
        resetting = term | trunc
    assert checked > 30 and v._core._ints.shape == (N, ref.state_size)


BLEND = {"residual_space": "blend", "blend_controller": "pdplus+ifc"}


@pytest.mark.parametrize("kw", [{}, BLEND], ids=["residual", "blend"])
def test_a_non_finite_controller_torque_terminates_the_row_on_both_paths(kw):
    """Integrators made infinite (a blend: the second controller's): the fused step hands
    over to the general path, which gives the row zero torque and terminates it with
    numerical_error, as the numpy path."""
    out = []
    for fused in (True, False):
        env = _make(TRK, fused=fused, action_mode="residual", controller="invdyn+ifc", **kw)
        env.reset(seed=0)
        env.step(np.zeros(6))
        core = env.unwrapped._core
        (core._ints_b if kw else core._ints)[:] = np.inf
        _, r, term, _, info = env.step(np.zeros(6))
        assert term and info["termination_reason"] == "numerical_error"
        np.testing.assert_array_equal(info["tau"], 0.0)
        assert np.isfinite(r)
        out.append(info["full_obs"])
    _close(out[0], out[1], RTOL, "the step after the blow-up")


def test_where_the_fused_map_runs():
    """Residual mode with a law, and v2's wrench mode: fused; the SVD wrench mode (v1),
    the null-space allocation, controller objects and the compact plant: not."""
    core = lambda env_id, **kw: gym.make(env_id, **kw).unwrapped._core  # noqa: E731
    if core(REG, action_mode="wrench")._fused_map is None:
        pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
    assert core(TRK, action_mode="residual", controller="invdyn+ifc-est")._fused_map is not None
    assert core(REG, action_mode="wrench", plant="compact")._fused_map is None
    with pytest.warns(DeprecationWarning):
        assert core("owmr_gym/Regulation-v1", action_mode="wrench")._fused_map is None
    assert core(REG, action_mode="residual", controller="+nsa")._fused_map is None
    obj = controllers.make("pdplus", task="regulation", dt=core(REG).cfg.dt)
    c = core(REG, action_mode="residual", controller=obj)
    assert c._fused_map is not None and c._law.width == 0  # a reference object: its law
    assert core(REG)._fused_map is None and core(REG)._fused  # torque mode: its own kernel
    blend = {"action_mode": "residual", "residual_space": "blend", "controller": "invdyn"}
    assert core(TRK, **blend, blend_controller="pdplus+ifc")._fused_map.split == 3  # two laws
    assert core(TRK, **blend, blend_controller="pdplus+nsa")._fused_map is None  # B: no law


@pytest.mark.parametrize(("env_id", "kw"), MODES[::3], ids=IDS[::3])
def test_single_env_fast_path_equals_the_step_rows_path(env_id, kw):
    """The single env's fast path (an ndarray action straight into the fused map) gives
    bit for bit what step() gives for the same action as a list (check_action, step_rows):
    observations, rewards, every info entry; float32 actions as their float64 values."""
    a_env, b_env = _make(env_id, **kw), _make(env_id, **kw)
    rng = np.random.default_rng(4)
    a_env.reset(seed=8)
    b_env.reset(seed=8)
    for k, act in enumerate(_actions(rng, a_env, 40)):
        act = act.astype(np.float32) if k % 2 else act
        ra, rb = a_env.step(act), b_env.step(act.tolist())
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
        for key, v in ra[4].items():
            np.testing.assert_array_equal(v, rb[4][key], err_msg=f"step {k}: {key}")
