"""``residual_base`` (residual mode): the residual on the controller's raw torque
(``"raw"``, the default, every trajectory as before) or on that torque clipped to the
limits (``"clipped"``): tau = clip(clip(tau_ref) + u), or clip(tau_ref) + alpha N u with
alpha against the clipped base in the null space.

(1) "raw" is the env without the option, bit for bit (fused and numpy paths, single and
vector env, through autoresets); (2) the fused kernel equals the numpy path for
"clipped" (full and null space) step by step to 1e-12; (3) a zero action gives the raw
trajectory exactly (clip(clip(x)) = clip(x)), saturation counts included; (4) where
tau_ref is beyond (1 + residual_scale) x the limit, no action moves the raw base's
applied torque while the clipped base moves by exactly u (clipped at the limit), and in
the null space by a null-space torque; (5) bad values are ValueErrors that leave
everything unchanged.

Without the fused kernel (``OWMR_BACKEND=numpy``, or no numba) the tests and cases that
compare it with the numpy path skip (:data:`NEEDS_FUSED`); the "fused" cases of (1) and
(3) then run on the numpy path, which is what the env steps on.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from _records import run_record as _run

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym import backend as bk
from owmr_gym.envs import _fusedmap
from owmr_gym.envs.config import RESIDUAL_BASES, EnvConfig
from owmr_gym.kinematics import null_projector

TRK, REG, FIELD = "owmr_gym/Tracking-v2", "owmr_gym/Regulation-v2", "owmr_gym/TrackingField-v0"
RES = {"action_mode": "residual"}
#: a small limit so that the reference torque is often far beyond it
TIGHT = {"torque_limit": (0.3, 0.15)}
RTOL = 1e-12
#: the fused kernel (envs/_fusedmap.py) runs where the env core's get_kernel() does: numba
#: installed and the backend not "numpy" (the CI reruns tests with OWMR_BACKEND=numpy)
HAVE_FUSED = bk.numba_available() and bk.get_backend() != "numpy"
#: a test (or case) that compares the fused kernel with the numpy path: skipped without it
NEEDS_FUSED = pytest.mark.skipif(
    not HAVE_FUSED, reason="the fused kernel is off (OWMR_BACKEND=numpy or no numba)"
)


def _make(env_id, fused=True, **kw):
    env = gym.make(env_id, **kw)
    if not fused:
        env.unwrapped._core._fused_map = None  # the numpy path: actions.ResidualMap
    return env


def _make_vec(env_id, n, fused=True, **kw):
    venv = gym.make_vec(env_id, n, vectorization_mode="vector_entry_point", **kw)
    if not fused:
        venv.unwrapped._core._fused_map = None
    return venv


def _fused(env):
    return env.unwrapped._core._fused_map is not None


def _saturations(record):
    """The motors counted as saturated over a run of :func:`_run`."""
    return sum(int(np.sum(x)) for x in record[1:] if np.asarray(x).dtype == np.int64)


def _equal(x, y):
    assert len(x) == len(y)
    for k, (u, v) in enumerate(zip(x, y, strict=True)):
        np.testing.assert_array_equal(u, v, err_msg=f"entry {k}")


def _actions(shape, k, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1.3, 1.3, shape) for _ in range(k)]


CASES = [
    (TRK, {}),
    (TRK, {"residual_space": "null", "controller": "invdyn+ifc"}),
    (TRK, {"controller": "invdyn@field", **TIGHT}),
    (REG, {"controller": "pdplus+ifc", "residual_space": "null", **TIGHT}),
    (FIELD, {}),
    (FIELD, {"residual_space": "null"}),
]
CIDS = [f"{e.split('/')[1][:5]}-{'-'.join(map(str, kw.values()))}" for e, kw in CASES]


# ----------------------------------------------------------------------------- (1)
@pytest.mark.parametrize(("env_id", "kw"), CASES, ids=CIDS)
@pytest.mark.parametrize("fused", [True, False], ids=["fused", "numpy"])
def test_raw_is_the_env_without_the_option(env_id, kw, fused):
    kw = {**RES, "max_episode_steps": 25, **kw}
    acts = _actions((6,), 60)
    runs = [
        _run(_make(env_id, fused, **kw, **extra), acts, 3)
        for extra in ({}, {"residual_base": "raw"})
    ]
    _equal(*runs)
    vacts = _actions((3, 6), 60, seed=1)
    vruns = [
        _run(_make_vec(env_id, 3, fused, **kw, **extra), vacts, 5)
        for extra in ({}, {"residual_base": "raw"})
    ]
    _equal(*vruns)


def test_the_default_is_raw_and_the_choices_are_declared_once():
    assert RESIDUAL_BASES == ("raw", "clipped")
    assert EnvConfig("tracking", action_mode="residual").residual_base == "raw"
    doc = gym.make(TRK).unwrapped.__doc__
    assert "``residual_base``" in doc and "clipped" in doc  # Arguments table + Action Space
    assert "no version bump" in doc


# ----------------------------------------------------------------------------- (2)
FUSED_CASES = [
    (TRK, {}),
    (TRK, {"controller": "invdyn@field", **TIGHT}),
    (TRK, {"controller": "invdyn+ifc", "residual_space": "null", **TIGHT}),
    (TRK, {"residual_space": "null", "residual_scale": 2.0}),
    (REG, {"controller": "pdplus+ifc", **TIGHT}),
    (REG, {"controller": "pdplus+ifc", "residual_space": "null", **TIGHT}),
]
FIDS = [f"{e.split('/')[1][:3]}-{'-'.join(map(str, kw.values()))}" for e, kw in FUSED_CASES]


def _close(x, y, what):
    np.testing.assert_allclose(x, y, rtol=0, atol=RTOL * max(1.0, np.abs(y).max()), err_msg=what)


@NEEDS_FUSED
@pytest.mark.parametrize(("env_id", "kw"), FUSED_CASES, ids=FIDS)
def test_clipped_fused_step_equals_the_numpy_step(env_id, kw):
    """From the same state (a deep copy on the numpy path), single env and vector env,
    through resets and autoresets: the same step to 1e-12, the same counts and ends."""
    kw = {**RES, "residual_base": "clipped", "max_episode_steps": 30, **kw}
    env = _make(env_id, **kw)
    assert _fused(env)
    saturated = 0
    env.reset(seed=2)
    for k, a in enumerate(_actions((6,), 70, seed=4)):
        ref = copy.deepcopy(env)
        ref.unwrapped._core._fused_map = None
        o1, r1, t1, tr1, i1 = env.step(a)
        o2, r2, t2, tr2, i2 = ref.step(a)
        _close(i1["full_obs"], i2["full_obs"], f"step {k}")
        _close(i1["tau"], i2["tau"], f"step {k}")
        np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-6)  # float32 observation
        assert r1 == pytest.approx(r2, rel=RTOL, abs=RTOL)
        assert (t1, tr1, i1["saturation_count"], i1["action_clipped"]) == (
            t2, tr2, i2["saturation_count"], i2["action_clipped"]
        ), k  # fmt: skip
        saturated += i1["saturation_count"]
        if t1 or tr1:
            env.reset()
    assert saturated > 0  # the clip of the base happened
    venv = _make_vec(env_id, 4, **kw)
    assert _fused(venv)
    venv.reset(seed=6)
    ends = 0
    for k, a in enumerate(_actions((4, 6), 70, seed=5)):
        ref = copy.deepcopy(venv)
        ref.unwrapped._core._fused_map = None
        _, r1, t1, tr1, i1 = venv.step(a)
        _, r2, t2, tr2, i2 = ref.step(a)
        _close(i1["full_obs"], i2["full_obs"], f"vector step {k}")
        _close(r1, r2, f"vector step {k}")
        np.testing.assert_array_equal(t1, t2)
        np.testing.assert_array_equal(tr1, tr2)
        np.testing.assert_array_equal(i1["saturation_count"], i2["saturation_count"])
        ends += int(np.sum(t1 | tr1))
    assert ends >= 4  # autoresets happened


@NEEDS_FUSED
@pytest.mark.parametrize("space", ["full", "null"])
def test_clipped_fused_episodes_equal_numpy_episodes(space):
    """Whole episodes side by side (the vector env, autoresets): 1e-9 (round-off carried)."""
    kw = {**RES, "residual_base": "clipped", "residual_space": space, "max_episode_steps": 40}
    kw.update(controller="invdyn@field", **TIGHT)
    v1, v2 = _make_vec(TRK, 3, **kw), _make_vec(TRK, 3, fused=False, **kw)
    assert _fused(v1) and not _fused(v2)  # else numpy against numpy: nothing compared
    v1.reset(seed=8)
    v2.reset(seed=8)
    for a in _actions((3, 6), 130, seed=9):
        _, r1, t1, tr1, i1 = v1.step(a)
        _, r2, t2, tr2, i2 = v2.step(a)
        np.testing.assert_allclose(i1["full_obs"], i2["full_obs"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(t1 | tr1, t2 | tr2)
        np.testing.assert_array_equal(i1["saturation_count"], i2["saturation_count"])


def test_the_field_task_has_no_fused_map_so_its_one_path_is_the_numpy_one():
    """TrackingField-v0 (friction contact, sensors, randomised parameters) steps on the
    general path: its residual is actions.ResidualMap, tested against the kernel on v2."""
    env = _make(FIELD, **RES, residual_base="clipped")
    assert not _fused(env)


# ----------------------------------------------------------------------------- (3)
@pytest.mark.parametrize(("env_id", "kw"), CASES, ids=CIDS)
@pytest.mark.parametrize("fused", [True, False], ids=["fused", "numpy"])
def test_zero_action_clipped_is_raw(env_id, kw, fused):
    kw = {**RES, "max_episode_steps": 25, **TIGHT, **kw}
    zeros = [np.zeros(6)] * 60
    runs = [_run(_make(env_id, fused, **kw, residual_base=b), zeros, 3) for b in RESIDUAL_BASES]
    _equal(*runs)
    assert _saturations(runs[0]) > 0  # saturated motors were counted, the same
    vz = [np.zeros((3, 6))] * 60
    vruns = [
        _run(_make_vec(env_id, 3, fused, **kw, residual_base=b), vz, 5) for b in RESIDUAL_BASES
    ]
    _equal(*vruns)


# ----------------------------------------------------------------------------- (4)
def _saturated_state(env_id, kw, seed, s, most=6):
    """A seed's first step (under zero actions) where some motor's tau_ref is beyond
    (1 + s) x its limit and at most ``most`` motors beyond the limit: (env at that state,
    tau_ref (2n,), that motor's index)."""
    env = _make(env_id, fused=False, **kw)
    env.reset(seed=seed)
    lim = env.unwrapped._core.cfg.torque_limit
    for _ in range(300):
        probe = copy.deepcopy(env.unwrapped._core)
        tau_ref = probe.action_map.map_counted(probe, np.zeros((1, 6)))[0][0]  # raw, a = 0
        big = np.flatnonzero(np.abs(tau_ref) >= (1.0 + s) * lim)
        if big.size and np.sum(np.abs(tau_ref) > lim) <= most:
            return env, tau_ref, int(big[0])
        _, _, t, tr, _ = env.step(np.zeros(6))
        if t or tr:
            env.reset()
    raise AssertionError("no saturated state found")


@pytest.mark.parametrize(
    ("env_id", "fused"),
    [pytest.param(TRK, True, marks=NEEDS_FUSED), (TRK, False), (FIELD, False)],
    ids=["v2", "v2-numpy", "field"],
)
def test_the_clipped_base_gives_the_residual_authority_where_the_raw_one_has_none(env_id, fused):
    s = 1.0
    kw = {**RES, "residual_scale": s, **TIGHT}
    env, tau_ref, k = _saturated_state(env_id, kw, 1, s)
    lim = env.unwrapped._core.cfg.torque_limit
    base = np.clip(tau_ref, -lim, lim)
    scale = s * lim
    rng = np.random.default_rng(0)
    acts = [np.zeros(6), np.ones(6), -np.ones(6), *(rng.uniform(-1.5, 1.5, 6) for _ in range(6))]
    for b in RESIDUAL_BASES:
        twin = copy.deepcopy(env)
        core = twin.unwrapped._core
        object.__setattr__(core.cfg, "residual_base", b)  # the same state, the other base
        core.action_map = type(core.action_map)(core.cfg)
        core._fused_map = _fusedmap.build(core) if fused else None
        assert _fused(twin) == fused
        applied = []
        for a in acts:
            step = copy.deepcopy(twin)
            applied.append(step.step(a)[4]["tau"])
        applied = np.array(applied)
        if b == "raw":  # motor k cannot be moved: every action gives its limit
            np.testing.assert_array_equal(applied[:, k], np.full(len(acts), base[k]))
        else:  # every motor moves by exactly u, clipped at the limit
            for a, tau in zip(acts, applied, strict=True):
                want = np.clip(base + np.clip(a, -1, 1) * scale, -lim, lim)
                np.testing.assert_allclose(tau, want, rtol=0, atol=RTOL)
            assert np.ptp(applied[:, k]) >= scale[k] - 1e-12  # e.g. 0 .. the limit


@pytest.mark.parametrize(
    "fused", [pytest.param(True, marks=NEEDS_FUSED), False], ids=["fused", "numpy"]
)
def test_the_clipped_base_gives_the_null_residual_authority_in_the_null_space(fused):
    """Null space at a saturated state: the raw base's alpha is 0 (no action changes the
    torque); the clipped base's torques differ from clip(tau_ref) by a null-space torque
    within the limits, and some action moves them where a null direction points inward
    on every saturated motor (a state with one or two saturated motors: measured on
    Tracking-v2 there always is one; with three or more, as a rule none, alpha = 0)."""
    kw = {**RES, "disturbance": "none"}
    env, tau_ref, _ = _saturated_state(TRK, kw, 1, 0.0, most=2)  # raw: alpha = 0 beyond 1x
    core0 = env.unwrapped._core
    lim = core0.cfg.torque_limit
    base = np.clip(tau_ref, -lim, lim)
    S = core0.S
    Np = null_projector(S[:, :3], S[:, 3:9], core0.p)[0]
    rng = np.random.default_rng(1)
    acts = [np.zeros(6), *(rng.uniform(-1, 1, 6) for _ in range(40))]
    moved = 0.0
    for b in RESIDUAL_BASES:
        twin = copy.deepcopy(env)
        core = twin.unwrapped._core
        object.__setattr__(core.cfg, "residual_space", "null")
        object.__setattr__(core.cfg, "residual_base", b)
        core.action_map = type(core.action_map)(core.cfg)
        core._fused_map = _fusedmap.build(core) if fused else None
        assert _fused(twin) == fused
        first = None
        for a in acts:
            tau = copy.deepcopy(twin).step(a)[4]["tau"]
            if b == "raw":  # the same torque for every action (the kernel's tau_ref: 1e-16)
                np.testing.assert_allclose(tau, base, rtol=0, atol=RTOL)
                first = tau if first is None else first
                np.testing.assert_array_equal(tau, first)
            else:
                d = tau - base
                assert np.all(np.abs(tau) <= lim)
                np.testing.assert_allclose(Np @ d, d, rtol=0, atol=1e-12)  # in Ker(Jbar^T)
                moved = max(moved, float(np.abs(d).max()))
    assert moved > 1e-3


# ----------------------------------------------------------------------------- (5)
def test_bad_values_are_value_errors_that_change_nothing():
    kw = {**RES, "max_episode_steps": 20}
    env = gym.make(TRK, residual_base="clipped", **kw)
    twin = gym.make(TRK, residual_base="clipped", **kw)
    env.reset(seed=0)
    twin.reset(seed=0)
    spec_kwargs = dict(gym.spec(TRK).kwargs)
    for bad in ("clip", "RAW", None, 1, True):
        with pytest.raises(ValueError, match=r"residual_base.*'raw', 'clipped'"):
            gym.make(TRK, residual_base=bad, **RES)
        with pytest.raises(ValueError, match=r"residual_base.*'raw', 'clipped'"):
            _make_vec(TRK, 2, residual_base=bad, **RES)
    for mode in ("torque", "wrench"):  # as the other residual-only options
        for opt, val in (("residual_base", "clipped"), ("residual_space", "null")):
            with pytest.raises(ValueError, match=f"{opt}='{val}' applies to action_mode="):
                gym.make(TRK, action_mode=mode, **{opt: val})
        gym.make(TRK, action_mode=mode, residual_base="raw")  # the default, as "full"
    with pytest.raises(ValueError, match="residual_base='clipped' applies to action_mode="):
        _make_vec(FIELD, 2, residual_base="clipped")
    assert dict(gym.spec(TRK).kwargs) == spec_kwargs
    acts = _actions((6,), 40, seed=3)
    _equal(_run(env, acts, 1), _run(twin, acts, 1))
    fresh = gym.make(TRK, residual_base="clipped", **kw)
    _equal(_run(fresh, acts, 1), _run(twin, acts, 1))
