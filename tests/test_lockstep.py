"""The rows-side-by-side DOP853 period (``owmr_gym._jit_lockstep``) is the scalar kernel,
bit for bit.

Its parts against theirs: eq. (5) for a block of robots (``accel_block``) against
``_jit_plant._accel`` per robot; the generated block sums against the scalar ones per
stage; and the whole period (``step_rows``) against ``_jit_integrate.step_dispatch``
row by row: outputs and statuses, on slow robots' states, on rows whose first step is
rejected (the fall-back to the scalar kernel), on rows that fail (non-finite input,
blow-up), any subset and order of rows, a block count that does not divide, and the
settings that keep the scalar kernel throughout (RK4, a first step shorter than the
period, another wheel count).
"""

from __future__ import annotations

import numpy as np
import pytest

from owmr_gym import RobotParams
from owmr_gym import _jit_dop853 as D
from owmr_gym import _jit_integrate as I
from owmr_gym import _jit_lockstep as L
from owmr_gym._jit_plant import _accel, pack_params
from owmr_gym._spec import Method, Status, step_row_offsets

P, Q = D.LANES, D.SLOPES
PRM = pack_params(RobotParams())
N_W = 3
S = 2 * N_W + 6
W = step_row_offsets(N_W)[-1]
DOP, RK4 = int(Method.DOP853), int(Method.RK4)


def _states(k: int, seed: int, spread: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """k random states (angles up to +-40 rad, the rest ~0.3 spread) and torques (~0.5
    spread N m)."""
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(k, S)) * 0.3 * spread
    s[:, 2] = rng.uniform(-40, 40, k)  # theta
    s[:, 4 : 3 + 2 * N_W : 2] = rng.uniform(-40, 40, (k, N_W))  # eta_i
    return s, rng.normal(size=(k, 2 * N_W)) * 0.5 * spread


def _soa(a: np.ndarray) -> np.ndarray:
    """(k, c) rows -> the block layout (c LANES,), robot l in column l."""
    out = np.zeros((a.shape[1], P))
    out[:, : len(a)] = a.T
    return out.ravel()


@pytest.mark.parametrize("nb", [1, 5, 63, 64])
def test_accel_block_is_accel_per_robot_bit_for_bit(nb):
    s, u = _states(nb, nb)
    K = np.full(S * Q * P, np.nan)
    WK = np.full((6 * N_W + 2) * P, np.nan)
    q = 7  # any slope
    L.accel_block(_soa(s), _soa(u), K[q * P :], WK, nb, PRM)
    K = K.reshape(S, Q, P)
    WK = WK.reshape(6 * N_W + 2, P)
    ds, wk, cw = np.empty(S), np.empty((N_W, 7)), np.empty((2 * N_W, 5 * N_W + 1))
    for l in range(nb):
        _accel(s[l], u[l], PRM, N_W, ds, wk, cw)
        np.testing.assert_array_equal(K[:, q, l], ds)
        np.testing.assert_array_equal(WK[: 6 * N_W, l], wk[:, :6].ravel())
    assert np.isnan(K[:, q, nb:]).all() and np.isnan(np.delete(K, q, axis=1)).all()


def test_block_sums_are_the_scalar_sums_bit_for_bit():
    """Stage inputs (every stage), the 8th-order solution and the error estimate, with a
    lane whose FSAL slope is not finite (NaN error, as the scalar)."""
    nb = 37
    rng = np.random.default_rng(4)
    y = rng.normal(size=(nb, S))
    k = rng.normal(size=(nb, Q, S))
    k[3, 12, 5] = np.inf
    Kb = np.zeros((S, Q, P))
    Kb[:, :, :nb] = k.transpose(2, 1, 0)
    Kb = Kb.ravel()
    yb = _soa(y)
    h, rtol, atol = 0.02, 1e-7, 1e-10
    x, bs, yn = np.empty(S * P), np.empty(S * P), np.empty(S * P)
    err, acc = np.empty(P), np.empty(5 * P)
    D.solution_block(yb, h, Kb, bs, yn, S, nb)
    D.error_block(yb, yn, Kb, h, rtol, atol, S, nb, err, acc)
    tmp, ynr = np.empty(S), np.empty(S)
    for l in range(nb):
        sc = np.zeros((16, S))
        sc[:13] = k[l]
        for st in range(1, 12):
            D.stage_input_block(yb, h, Kb, st, x, S, nb)
            D.dop853_stage_input(y[l], h, sc, st, tmp)
            np.testing.assert_array_equal(x.reshape(S, P)[:, l], tmp)
        D.dop853_solution(y[l], h, sc, tmp, ynr)
        np.testing.assert_array_equal(bs.reshape(S, P)[:, l], tmp)
        np.testing.assert_array_equal(yn.reshape(S, P)[:, l], ynr)
        e = D.dop853_error(y[l], ynr, sc, h, rtol, atol)
        np.testing.assert_array_equal(err[l], e)
    assert np.isnan(err[3]) and np.isfinite(np.delete(err[:nb], 3)).all()


def _scalar(X0, T, rows, args):
    """step_dispatch row by row: (out (N, W) NaN where not stepped, statuses, step counts)."""
    out = np.full((len(X0), W), np.nan)
    st = np.zeros(len(rows), np.int64)
    cnt = np.zeros((len(rows), 2), np.int64)
    _row, sc, wk, cw, nst = I.scratch(S, N_W)
    for t, j in enumerate(rows):
        row = np.full(W, np.nan)
        st[t] = I.step_dispatch(X0[j, :S], T[j], PRM, *args[:3], True, *args[3:], row, sc, wk,
                                cw, nst)  # fmt: skip
        out[j] = row
        cnt[t] = nst
    return out, st, cnt


def _lockstep(X0, T, rows, args):
    out = np.full((len(X0), W), np.nan)
    h, substeps, dist, method, dt, rtol, atol, max_steps = args
    st = L.step_rows(X0, T, 0, np.asarray(rows, np.int64), len(rows), PRM, h, substeps, dist,
                     method, dt, rtol, atol, max_steps, out)  # fmt: skip
    return out, st


def _case(kind: str):
    """(X0, T, rows, args, what to see in the scalar step counts) of one case."""
    dt = 0.02
    args = (dt, 1, 1, DOP, dt, 1e-7, 1e-10, 10000)  # h = dt: the envs' setting
    X0, T = _states(150, 1, spread=0.1)  # slow robots: first steps accepted
    rows = list(range(150))
    if kind == "rejections":  # every third robot fast and pushed hard: its first step rejects
        X1, T1 = _states(150, 2, spread=12.0)
        X0[::3], T[::3] = X1[::3], T1[::3]
    elif kind == "failures":
        X0[3, 5] = np.nan  # BAD_INPUT (state)
        T[70, 1] = np.inf  # BAD_INPUT (torque)
        X0[100, 9:12] = 1e200  # blow-up
        X0[130, 10] = 1e150  # blow-up or a non-finite slope
        X0[50, 0] = 2e12  # a position past the blow-up limit: accepted, then BLOWUP
    elif kind == "subset":
        rows = [149, 3, 77, 64, 65, 0, 128, 12, 13, 140]
    elif kind == "none":
        rows = []
    elif kind == "no-deadzone":
        args = (dt, 1, 0, DOP, dt, 1e-7, 1e-10, 10000)
    elif kind == "short-first-step":  # h0 = dt / 4: the scalar kernel throughout
        args = (dt / 4, 4, 1, DOP, dt, 1e-7, 1e-10, 10000)
    elif kind == "rk4":
        args = (dt / 4, 4, 1, RK4, dt, 1e-7, 1e-10, 10000)
    elif kind == "max-steps":
        args = (dt, 1, 1, DOP, dt, 1e-12, 1e-15, 2)
    return X0, T, rows, args


CASES = ["gentle", "rejections", "failures", "subset", "none", "no-deadzone",
         "short-first-step", "rk4", "max-steps"]  # fmt: skip


@pytest.mark.parametrize("kind", CASES)
def test_step_rows_is_step_dispatch_row_by_row_bit_for_bit(kind):
    X0, T, rows, args = _case(kind)
    out_s, st_s, cnt = _scalar(X0, T, rows, args)
    out_l, st_l = _lockstep(X0, T, rows, args)
    np.testing.assert_array_equal(st_l, st_s)
    np.testing.assert_array_equal(out_l, out_s)  # NaN where either left a row alone
    if kind == "rejections":  # the fall-back ran: some first steps were rejected
        assert (cnt[:, 1] > 0).sum() >= 10 and (cnt[:, 1] == 0).sum() >= 10, cnt[:, 1]
    if kind == "failures":
        codes = dict(zip(rows, st_s.tolist(), strict=True))
        assert codes[3] == codes[70] == int(Status.BAD_INPUT)
        assert codes[100] != 0 and codes[130] != 0
        assert codes[50] == int(Status.BLOWUP)  # the side-by-side lane's own end check
        assert cnt[50].tolist() == [1, 0]  # (its one step was accepted, side by side)
        assert sum(c == 0 for c in codes.values()) == 145
    if kind == "max-steps":
        assert (st_s == int(Status.MAX_STEPS)).any() and (st_s == 0).any()
    if kind in ("gentle", "subset", "no-deadzone"):  # side by side throughout
        assert (st_s == 0).all() and (cnt == [1, 0]).all()


def test_lockstep_ok_names_the_settings_it_takes():
    dt = 0.02
    assert L.lockstep_ok(N_W, DOP, dt, dt, 1)
    assert L.lockstep_ok(N_W, DOP, dt / 1.005, dt, 1)  # LAST_STRETCH: the rest of the period
    assert not L.lockstep_ok(N_W, DOP, dt / 2, dt, 1)
    assert not L.lockstep_ok(N_W, RK4, dt, dt, 1)
    assert not L.lockstep_ok(4, DOP, dt, dt, 1)
    assert not L.lockstep_ok(N_W, DOP, dt, dt, 0)


ENV_MODES = {
    "torque": ("regulation", {}),
    "residual": ("tracking", {"action_mode": "residual", "controller": "invdyn+ifc"}),
    "residual-null": ("regulation", {"action_mode": "residual", "residual_space": "null"}),
    "wrench": ("tracking", {"action_mode": "wrench"}),
}


def _run_vector(task, kw, steps=40):
    from owmr_gym.envs.vector import OWMRVectorEnv

    env = OWMRVectorEnv(task, 8, max_episode_steps=15, **kw)  # autoresets on the way
    env.reset(seed=3)
    rng = np.random.default_rng(5)
    out = []
    for _ in range(steps):
        o, r, term, trunc, _info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out.append((o.copy(), r.copy(), term.copy(), trunc.copy()))
    return out


@pytest.mark.parametrize("mode", sorted(ENV_MODES))
def test_the_vector_env_side_by_side_is_its_row_by_row_step(mode, monkeypatch):
    """The native vector env of 8 robots through the side-by-side kernels (``*_rows``,
    counted) and, with the threshold raised, through the row-by-row ones: the same
    observations, rewards and ends bit for bit, through autoresets."""
    from owmr_gym.envs import _envjit, _mapjit

    task, kw = ENV_MODES[mode]
    calls = {"rows": 0}

    def counted(f):
        def g(*a):
            calls["rows"] += 1
            return f(*a)

        return g

    monkeypatch.setattr(_envjit, "step_torque_rows", counted(_envjit.step_torque_rows))
    monkeypatch.setattr(_mapjit, "step_mapped_rows", counted(_mapjit.step_mapped_rows))
    side = _run_vector(task, kw)
    assert calls["rows"] >= 35, calls  # (a step that fails a check reruns the general path)
    monkeypatch.setattr(_envjit, "SIDE_BY_SIDE_MIN", 10**9)
    calls["rows"] = 0
    row = _run_vector(task, kw)
    assert calls["rows"] == 0
    for t, (a, b) in enumerate(zip(side, row, strict=True)):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {t}")
