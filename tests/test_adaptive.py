"""method="dop853": the adaptive, error-controlled DOP853 integration of each control
period (owmr_gym.integrate._dop853, the numpy reference, and owmr_gym._jit._step1_dop853).

Conservation (energy drift, work = change of K), agreement with solve_ivp in closed
loop, error control that really tracks rtol, numba == numpy, batch == single robot,
the step cap and bad options."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PARAM_VARIANTS, pd_law
from scipy.integrate import solve_ivp

from owmr_gym import (
    DISTURBANCES,
    NumericalError,
    RobotParams,
    control_step,
    forward_dynamics,
    kinetic_energy,
    plant_step,
    simulate,
    state_derivative,
)
from owmr_gym import backend as bk
from owmr_gym.integrate import (
    ATOL_PER_RTOL,
    DEFAULT_RTOL,
    MAX_STEPS_PER_PERIOD,
    METHODS,
    PlantStepper,
    _dop853,
    _dop853_tableau,
)
from owmr_gym.references import constant_reference
from owmr_gym.scenarios import coasting_start, regulation_start, tracking_reference, tracking_start

HAVE_NUMBA = bk.numba_available()
BACKENDS = [
    "numpy",
    pytest.param("numba", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba")),
]
FIELDS = ("state", "work", "f", "f_cs", "zeta_dot", "tau_d")
DOP = {"method": "dop853"}


def _notes_start(p: RobotParams) -> np.ndarray:
    """Notes, section 6 (as bench.energy_drift): misaligned castors swinging at about v/d."""
    return coasting_start(p)


def _random(p, batch, seed, speed=0.6, torque=1.0):
    rng = np.random.default_rng(seed)
    xi = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi], size=(*batch, 3))
    zeta = rng.uniform(-math.pi, math.pi, size=(*batch, 2 * p.n))
    s = np.concatenate([xi, zeta, rng.normal(0.0, speed, size=(*batch, 3))], axis=-1)
    tau = rng.normal(0.0, torque, size=(*batch, 2 * p.n))
    tau.reshape(-1)[::5] = 0.0  # exact zeros and values inside the dead zone: every branch
    tau.reshape(-1)[1::7] = 0.5 * p.tau_Ls
    return s, tau


def _drift(p, backend, method, dt=0.02, substeps=4, T=10.0):
    """max over the periods of |K(t) - K(0)| / K(0), zero torque, full plant."""
    s = _notes_start(p)
    k0 = kinetic_energy(s, p)
    drift = 0.0
    for _ in range(round(T / dt)):
        s = control_step(s, np.zeros(6), p, dt, substeps, backend=backend, method=method)
        drift = max(drift, abs(kinetic_energy(s, p) - k0) / k0)
    return drift, s


@pytest.mark.parametrize("substeps", [1, 4])
@pytest.mark.parametrize("backend", BACKENDS)
def test_zero_torque_energy_drift_at_the_env_period(params, backend, substeps):
    """Issue 6: dt = 0.02 s, first trial step dt / substeps (4: the env's 5 ms), default
    rtol: K drifts < 1e-6 over 10 s (measured max 6.3e-8 at 4 substeps, 2.3e-7 at 1),
    where RK4 at the env's 4 substeps drifts 2.4e-4. The max is over every period,
    stricter than the end value of bench."""
    drift, s = _drift(params, backend, "dop853", substeps=substeps)
    assert drift < 1e-6, drift
    eta0 = _notes_start(params)[4:9:2]
    assert np.max(np.abs(s[4:9:2] - eta0)) > 0.1  # the castors did swing
    if backend == "numba" and substeps == 4:  # the fixed step at the same h misses the goal
        assert _drift(params, backend, "rk4")[0] > 1e-5


@pytest.mark.parametrize("dt", [0.01, 0.02])
@pytest.mark.parametrize(
    "start, ref, disturbance",
    [
        (regulation_start, lambda: constant_reference([0.0, 0.0, 0.0]), "deadzone"),
        (tracking_start, tracking_reference, "none"),
    ],
    ids=["regulation", "tracking"],
)
def test_closed_loops_agree_with_solve_ivp(params, start, ref, disturbance, dt):
    """The closed loops of test_integrate.test_agrees_with_solve_ivp, integrated by
    dop853 (first trial step dt/2, default rtol), vs solve_ivp (DOP853, rtol 1e-10)
    period by period over 10 s: the state agrees to 1e-6 relative."""
    p, T = params, 10.0
    s0 = start(p)
    law = pd_law(p, ref())
    tr = simulate(lambda m: law(m.state, m.t), s0, T, p, dt=dt, substeps=2, disturbance=disturbance,
                  method="dop853")  # fmt: skip
    s = s0.copy()
    err, scale = 0.0, float(np.max(np.abs(s)))
    for k in range(round(T / dt)):
        tau = law(s, k * dt)
        sol = solve_ivp(
            lambda _t, y, tau=tau: state_derivative(y, tau, p, "full", disturbance),
            (0.0, dt), s, method="DOP853", rtol=1e-10, atol=1e-12,
        )  # fmt: skip
        s = sol.y[:, -1]
        err = max(err, float(np.max(np.abs(tr.state[k + 1] - s))))
        scale = max(scale, float(np.max(np.abs(s))))
    assert err / scale < 1e-6, err / scale
    assert np.linalg.norm(tr.xi[-1] - tr.xi[0]) > 0.05  # the robot really moved


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("disturbance", ["none", "deadzone"])
def test_work_equals_energy_change(params, backend, disturbance):
    """Full plant under random torques held per period: the B-weighted quadrature of
    zeta'^T (tau - tau_d) equals K(T) - K(0) to integration accuracy (~rtol), both at the
    default rtol and at a tighter one (the gap shrinks with it: same quadrature as the state)."""
    p = params
    rng = np.random.default_rng(4)
    s0, _ = _random(p, (6,), seed=3, speed=0.5)
    taus = rng.uniform(-2, 2, (50, 6, 6))
    gaps = []
    for rtol in (DEFAULT_RTOL, 1e-10):
        s, work = s0, np.zeros(6)
        for tau in taus:
            s, w = control_step(s, tau, p, 0.02, 4, disturbance=disturbance, return_work=True,
                                backend=backend, method="dop853", rtol=rtol)  # fmt: skip
            work += w
        k0, k1 = kinetic_energy(s0, p), kinetic_energy(s, p)
        gaps.append(np.max(np.abs(k1 - k0 - work) / np.maximum(k0, k1)))
        assert np.min(np.abs(k1 - k0)) > 1e-3  # the torques did change K
    assert gaps[0] < 10 * DEFAULT_RTOL, gaps
    assert gaps[1] < 1e-9 and gaps[1] < gaps[0] / 10, gaps


def test_error_follows_rtol_with_eighth_order_steps(params):
    """One long period (0.5 s, torque held, the fast castor start) against solve_ivp at
    rtol 1e-13: the error stays within a small multiple of rtol over six decades, and the
    step count grows like rtol^(-1/8) (8th order: about 5.6x over 1e-4 -> 1e-10; a 5th-order
    stepper would need about 16x). A wrong tableau entry or stage breaks either."""
    p = params
    s0 = _notes_start(p)
    tau = np.array([0.3, -0.1, 0.2, 0.05, -0.4, 0.1])
    T = 0.5
    sol = solve_ivp(lambda _t, y: state_derivative(y, tau, p), (0, T), s0, method="DOP853",
                    rtol=1e-13, atol=1e-14)  # fmt: skip
    exact = sol.y[:, -1]
    scale = np.max(np.abs(exact))
    steps = {}
    for rtol in (1e-4, 1e-6, 1e-8, 1e-10):
        y, _w, acc, _rej = _dop853(s0, tau, p, "full", T, T / 4, rtol, ATOL_PER_RTOL * rtol, 10_000)
        err = np.max(np.abs(y - exact)) / scale
        assert err < 30 * rtol, (rtol, err)
        steps[rtol] = int(acc)
    assert steps[1e-4] >= 5  # really adaptive, not one clipped step
    assert steps[1e-10] / steps[1e-4] < 9, steps
    assert steps[1e-10] > steps[1e-6] > steps[1e-4], steps


def test_tableau_order_conditions():
    """The tableau read from scipy satisfies the quadrature conditions of order 8
    (sum b_i c_i^k = 1/(k+1), k < 8) and the row-sum condition sum_j a_ij = c_i."""
    A, B, C, E3, E5 = _dop853_tableau()
    for k in range(8):
        assert abs(B @ C**k - 1.0 / (k + 1)) < 1e-14, k
    np.testing.assert_allclose(A.sum(axis=1), C, atol=1e-14)
    assert abs(E3.sum()) < 1e-13 and abs(E5.sum()) < 1e-13  # differences of consistent weights


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("p", PARAM_VARIANTS)
@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_numba_matches_numpy(p, disturbance):
    """numba kernel == numpy reference to 1e-12 (relative to each quantity's magnitude) on
    random batches, every field of the step result; inputs never modified."""
    s, tau = _random(p, (9,), seed=17 * p.n + len(disturbance))
    keep = s.copy(), tau.copy()
    ref = plant_step(s, tau, p, 0.02, 4, "full", disturbance, backend="numpy", **DOP)
    fast = plant_step(s, tau, p, 0.02, 4, "full", disturbance, backend="numba", **DOP)
    for name in FIELDS:
        a, b = getattr(ref, name), getattr(fast, name)
        sc = max(float(np.max(np.abs(a))), 1e-300)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * sc, err_msg=name)
    np.testing.assert_array_equal(s, keep[0])
    np.testing.assert_array_equal(tau, keep[1])
    assert np.max(np.abs(fast.state - s)) > 1e-3


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not installed")
def test_compact_plant_numba_matches_numpy_to_conditioning():
    """The compact plant's kernel agrees with the reference only to eps * cond(A A^T)
    (test_fast); through the adaptive step the results still agree to 1e-8."""
    p = RobotParams()
    s, tau = _random(p, (6,), seed=5)
    ref = plant_step(s, tau, p, 0.02, 4, "compact", "deadzone", backend="numpy", **DOP)
    fast = plant_step(s, tau, p, 0.02, 4, "compact", "deadzone", backend="numba", **DOP)
    for name in FIELDS:
        a = getattr(ref, name)
        np.testing.assert_allclose(getattr(fast, name), a, rtol=1e-8,
                                   atol=1e-8 * np.max(np.abs(a)), err_msg=name)  # fmt: skip


@pytest.mark.parametrize("backend", BACKENDS)
def test_batch_equals_each_robot_alone(params, backend):
    """Every robot has its own step sequence: in a batch mixing a robot at rest with fast
    castor swings, each row equals that robot integrated alone (numba: bit for bit; numpy
    (vectorised, per-row step sizes and accept masks): to 1e-13)."""
    p = params
    s, tau = _random(p, (5,), seed=8, speed=1.0, torque=2.0)
    s[0, -3:] = 0.0
    tau[0] = 0.0  # at rest: one step per period
    s[1] = _notes_start(p)
    _y, _w, acc, rej = _dop853(s, tau, p, "full", 0.05, 0.0125, DEFAULT_RTOL,
                               ATOL_PER_RTOL * DEFAULT_RTOL, 10_000)  # fmt: skip
    assert len(set((acc + rej).tolist())) >= 3  # the rows really take different steps
    batch = plant_step(s, tau, p, 0.05, 4, disturbance="deadzone", backend=backend, **DOP)
    for i in range(5):
        one = plant_step(s[i], tau[i], p, 0.05, 4, disturbance="deadzone", backend=backend, **DOP)
        for name in FIELDS:
            if backend == "numba":
                np.testing.assert_array_equal(getattr(batch, name)[i], getattr(one, name), name)
            else:
                np.testing.assert_allclose(getattr(batch, name)[i], getattr(one, name),
                                           rtol=1e-13, atol=1e-13, err_msg=name)  # fmt: skip
    if backend == "numba":
        old = bk.get_parallel()
        try:
            bk.set_parallel(True)
            big = np.concatenate([s] * 60), np.concatenate([tau] * 60)  # >= PARALLEL_MIN_BATCH
            par = plant_step(*big, p, 0.05, 4, disturbance="deadzone", backend="numba", **DOP)
            np.testing.assert_array_equal(par.state[:5], batch.state)
            np.testing.assert_array_equal(par.state[-5:], batch.state)
        finally:
            bk.set_parallel(old)


@pytest.mark.parametrize("backend", BACKENDS)
def test_end_of_period_forces_and_stepper(params, backend):
    """f, f_cs, zeta' at the end (numba: from the FSAL evaluation) are those of
    forward_dynamics at the new state under the held torque; PlantStepper(method=...)
    gives plant_step's result."""
    p = params
    s, tau = _random(p, (4,), seed=12)
    res = plant_step(s, tau, p, 0.02, 4, disturbance="deadzone", backend=backend, **DOP)
    out = forward_dynamics(res.state, tau, p, disturbance="deadzone", backend="numpy")
    for name in ("f", "f_cs", "zeta_dot", "tau_d"):
        a = getattr(out, name)
        np.testing.assert_allclose(getattr(res, name), a, rtol=1e-12,
                                   atol=1e-12 * np.max(np.abs(a)), err_msg=name)  # fmt: skip
    st = PlantStepper(p, 0.02, 4, "full", "deadzone", backend=backend, method="dop853")
    for x, t, idx in [(s, tau, slice(None)), (s[2], tau[2], 2)]:
        got = st(x, t)
        for name in FIELDS:
            np.testing.assert_array_equal(getattr(got, name), getattr(res, name)[idx], name)
    assert st.rtol == DEFAULT_RTOL and st.atol == ATOL_PER_RTOL * DEFAULT_RTOL


@pytest.mark.parametrize("backend", BACKENDS)
def test_step_cap_and_blow_up_are_numerical_errors(params, backend):
    p = params
    s = _notes_start(p)
    keep = s.copy()
    with pytest.raises(NumericalError, match=r"needed more than max_steps = 3 steps"):
        control_step(s, np.zeros(6), p, 0.5, 1, backend=backend, max_steps=3, **DOP)
    ok = control_step(s, np.zeros(6), p, 0.5, 1, backend=backend, **DOP)  # default cap: fine
    assert np.all(np.isfinite(ok))
    with pytest.raises(NumericalError):
        plant_step(s, np.full(6, 1e200), p, 1.0, 1, backend=backend, **DOP)
    np.testing.assert_array_equal(s, keep)
    assert MAX_STEPS_PER_PERIOD >= 1000


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"method": "rk45"}, r"unknown method 'rk45'; allowed: 'rk4', 'dop853'"),
        ({"rtol": 0.0}, r"rtol .* must be a finite number in \(0, 1\), got 0.0"),
        ({"rtol": -1e-6}, r"rtol .* in \(0, 1\)"),
        ({"rtol": 1.0}, r"rtol .* in \(0, 1\), got 1.0"),
        ({"rtol": math.nan}, r"rtol .* got nan"),
        ({"rtol": math.inf}, r"rtol .* got inf"),
        ({"rtol": "tight"}, r"rtol .* got 'tight'"),
        ({"rtol": True}, r"rtol .* got True"),
        ({"atol": 0.0}, r"atol .* must be a finite number > 0 or None"),
        ({"atol": -1.0}, r"atol .* > 0"),
        ({"atol": math.inf}, r"atol .* got inf"),
        ({"atol": math.nan}, r"atol .* got nan"),
        ({"max_steps": 0}, r"max_steps must be an integer >= 1, got 0"),
        ({"max_steps": 2.5}, r"max_steps must be an integer >= 1, got 2.5"),
    ],
)
@pytest.mark.parametrize("method", METHODS)
def test_bad_options_name_the_argument(params, kwargs, msg, method):
    """Bad method / tolerances raise ValueError naming them, for every entry point, with
    either method (a bad tolerance never passes silently); the input is untouched."""
    p = params
    s = _notes_start(p)
    keep = s.copy()
    kw = {"method": method, **kwargs}
    calls = [
        lambda: control_step(s, np.zeros(6), p, 0.02, 4, **kw),
        lambda: plant_step(s, np.zeros(6), p, 0.02, 4, **kw),
        lambda: PlantStepper(p, 0.02, 4, **kw),
    ]
    if "max_steps" not in kwargs:
        calls.append(lambda: simulate(lambda m: np.zeros(6), s, 0.02, p, dt=0.02, **kw))
    for call in calls:
        with pytest.raises(ValueError, match=msg):
            call()
    np.testing.assert_array_equal(s, keep)


@pytest.mark.parametrize("backend", BACKENDS)
def test_input_never_modified_and_not_aliased(params, backend):
    s, tau = _random(params, (3,), seed=2)
    keep_s, keep_t = s.copy(), tau.copy()
    out = control_step(s, tau, params, 0.02, 4, "full", "deadzone", backend=backend, **DOP)
    res = plant_step(s[0], tau[0], params, 0.02, 4, "full", "deadzone", backend=backend, **DOP)
    np.testing.assert_array_equal(s, keep_s)
    np.testing.assert_array_equal(tau, keep_t)
    out[...] = 0.0
    res.state[...] = 0.0
    np.testing.assert_array_equal(s, keep_s)


def test_simulate_defaults_to_dop853_which_conserves_where_rk4_does_not(params):
    """simulate()'s default (dop853) keeps K(T) - K(0) = sum of work and equals an explicit
    method="dop853", substeps=1; RK4 at 4 substeps gives a coarser result on the fast
    castor start."""
    p = params
    law = pd_law(p, constant_reference([0.0, 0.0, 0.0]), kp=0.5, kd=0.1, g=0.0)
    run = lambda **kw: simulate(lambda m: law(m.state, m.t), _notes_start(p), 2.0, p, dt=0.02, **kw)  # noqa: E731
    tr = run()
    np.testing.assert_array_equal(tr.state, run(method="dop853", substeps=1).state)
    assert tr.energy_balance() < 10 * DEFAULT_RTOL
    rk = run(method="rk4", substeps=4)
    assert rk.energy_balance() > 100 * tr.energy_balance()
