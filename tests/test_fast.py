"""The numba fast path (owmr_gym._jit via owmr_gym.backend) against the numpy reference.

Both paths implement the same equations; these tests check that they agree to
1e-12 (relative to each quantity's magnitude) on random batches and single
robots, for n = 3, 4, 6 and every disturbance, that they fail the same way on
bad input and blow-up, and that the backend switch does what it says.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import PARAM_VARIANTS

import owmr_gym
from baselines.demo import pd_law
from owmr_gym import (
    DISTURBANCES,
    NumericalError,
    RobotParams,
    control_step,
    forward_dynamics,
    plant_step,
    rk4_step,
    simulate,
    state_derivative,
)
from owmr_gym import backend as bk
from owmr_gym.integrate import PlantStepper
from owmr_gym.scenarios import coasting_start, regulation_start

pytestmark = pytest.mark.skipif(not bk.numba_available(), reason="numba not installed")

RTOL = 1e-12
STEP_FIELDS = ("state", "work", "f", "f_cs", "zeta_dot", "tau_d")


def close(fast, ref, what=""):
    """fast == ref to RTOL relative to the magnitude of ref (elementwise rtol, scaled atol)."""
    fast, ref = np.asarray(fast), np.asarray(ref)
    assert fast.shape == ref.shape, what
    scale = max(float(np.max(np.abs(ref), initial=0.0)), 1e-300)
    np.testing.assert_allclose(fast, ref, rtol=RTOL, atol=RTOL * scale, err_msg=what)


def random_inputs(p, batch, seed, speed=0.6, torque=1.0):
    """Random states (batch + (2n+6,)) and torques (batch + (2n,)), torques include
    exact zeros and values inside the dead zone so every branch of eq. (20) runs."""
    rng = np.random.default_rng(seed)
    n = p.n
    xi = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi], size=(*batch, 3))
    zeta = rng.uniform(-math.pi, math.pi, size=(*batch, 2 * n))
    xi_dot = rng.normal(0.0, speed, size=(*batch, 3))
    s = np.concatenate([xi, zeta, xi_dot], axis=-1)
    tau = rng.normal(0.0, torque, size=(*batch, 2 * n))
    flat = tau.reshape(-1)
    flat[::5] = 0.0
    flat[1::7] = 0.5 * p.tau_Ls * np.sign(flat[1::7])  # inside the dead zone
    return s, tau


@pytest.mark.parametrize("p", PARAM_VARIANTS)
@pytest.mark.parametrize("disturbance", DISTURBANCES)
@pytest.mark.parametrize("batch", [(), (9,), (2, 5)], ids=["single", "B9", "B2x5"])
def test_plant_step_matches_reference(p, disturbance, batch):
    s, tau = random_inputs(p, batch, seed=hash((p.n, disturbance, batch)) % 2**32)
    s0, tau0 = s.copy(), tau.copy()
    ref = plant_step(s, tau, p, 0.01, 4, "full", disturbance, backend="numpy")
    fast = plant_step(s, tau, p, 0.01, 4, "full", disturbance, backend="numba")
    for name in STEP_FIELDS:
        close(getattr(fast, name), getattr(ref, name), name)
    np.testing.assert_array_equal(s, s0)  # inputs never modified
    np.testing.assert_array_equal(tau, tau0)
    # the state really moved, so agreement is not trivial
    assert np.max(np.abs(fast.state - s)) > 1e-4


@pytest.mark.parametrize("p", PARAM_VARIANTS)
@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_forward_dynamics_and_derivative_match_reference(p, disturbance):
    s, tau = random_inputs(p, (13,), seed=7 + p.n)
    ref = forward_dynamics(s, tau, p, "full", disturbance, backend="numpy")
    fast = forward_dynamics(s, tau, p, "full", disturbance, backend="numba")
    for name in ref.__dataclass_fields__:
        close(getattr(fast, name), getattr(ref, name), name)
    close(
        state_derivative(s, tau, p, "full", disturbance, backend="numba"),
        state_derivative(s, tau, p, "full", disturbance, backend="numpy"),
        "state_derivative",
    )
    # single robot
    one = forward_dynamics(s[3], tau[3], p, "full", disturbance, backend="numba")
    for name in ref.__dataclass_fields__:
        close(getattr(one, name), getattr(ref, name)[3], name)


@pytest.mark.parametrize("p", PARAM_VARIANTS[:3])
def test_control_step_and_rk4_step_match_reference(p):
    s, tau = random_inputs(p, (6,), seed=11)
    for disturbance in DISTURBANCES:
        a = control_step(s, tau, p, 0.02, 7, "full", disturbance, return_work=True, backend="numpy")
        b = control_step(s, tau, p, 0.02, 7, "full", disturbance, return_work=True, backend="numba")
        close(b[0], a[0], "state")
        close(b[1], a[1], "work")
        close(
            control_step(s[0], tau[0], p, 0.02, 7, "full", disturbance, backend="numba"),
            a[0][0],
            "single state",
        )
    close(rk4_step(s, tau, p, 1e-3, backend="numba"), rk4_step(s, tau, p, 1e-3, backend="numpy"))


def test_broadcasting_matches_reference():
    """The fast path broadcasts the batch shapes of s and tau; the result equals the
    reference on explicitly broadcast inputs (the reference itself needs equal
    batch shapes in plant_step)."""
    p = RobotParams()
    s, tau = random_inputs(p, (4, 3), seed=3)
    for ss, tt in [(s, tau[0, 0]), (s[0, 0], tau), (s[:, :1], tau[:1, :])]:
        lead = np.broadcast_shapes(ss.shape[:-1], tt.shape[:-1])
        sb = np.broadcast_to(ss, (*lead, ss.shape[-1]))
        tb = np.broadcast_to(tt, (*lead, tt.shape[-1]))
        ref = plant_step(sb, tb, p, 0.01, 2, "full", "deadzone", backend="numpy")
        fast = plant_step(ss, tt, p, 0.01, 2, "full", "deadzone", backend="numba")
        for name in STEP_FIELDS:
            close(getattr(fast, name), getattr(ref, name), name)


def test_non_contiguous_and_list_inputs():
    p = RobotParams()
    s, tau = random_inputs(p, (8,), seed=5)
    big = np.zeros((8, 2 * p.state_dim))
    big[:, ::2] = s  # strided view
    ref = plant_step(s, tau, p, 0.01, 2, backend="numpy")
    fast = plant_step(big[:, ::2], tau.T.copy().T, p, 0.01, 2, backend="numba")
    close(fast.state, ref.state)
    one = plant_step(s[0].tolist(), tau[0].tolist(), p, 0.01, 2, backend="numba")
    close(one.state, ref.state[0])
    f32 = plant_step(s.astype(np.float32), tau, p, 0.01, 2, backend="numba")
    ref32 = plant_step(s.astype(np.float32), tau, p, 0.01, 2, backend="numpy")
    close(f32.state, ref32.state)


def test_empty_batch():
    p = RobotParams()
    out = plant_step(np.zeros((0, p.state_dim)), np.zeros((0, 6)), p, 0.01, backend="numba")
    assert out.state.shape == (0, p.state_dim) and out.f.shape == (0, 9)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_bad_input_same_errors(backend):
    p = RobotParams()
    s, tau = random_inputs(p, (3,), seed=1)
    bad = s.copy()
    bad[1, 4] = np.nan
    msgs = {}
    for args, match in [
        ((bad, tau), "state must be finite"),
        ((s, np.where(tau > 0, np.inf, tau)), "tau must be finite"),
        ((s[:, :5], tau), r"state must have shape \(\.\.\., 12\)"),
        ((s, tau[:, :4]), r"tau must have shape \(\.\.\., 6\)"),
    ]:
        before = [a.copy() for a in args]
        with pytest.raises(ValueError, match=match) as ei:
            plant_step(*args, p, 0.01, 2, backend=backend)
        msgs[match] = str(ei.value)
        for a, b in zip(args, before, strict=True):
            np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="dt"):
        plant_step(s, tau, p, -0.01, backend=backend)
    with pytest.raises(ValueError, match="substeps"):
        plant_step(s, tau, p, 0.01, 0, backend=backend)
    with pytest.raises(ValueError, match="disturbance"):
        plant_step(s, tau, p, 0.01, 1, "full", "friction", backend=backend)
    with pytest.raises(ValueError, match="state must be finite"):
        forward_dynamics(bad, tau, p, backend=backend)


def test_bad_input_messages_identical():
    """The fast path reports bad input with the reference's exact message."""
    p = RobotParams()
    s, tau = random_inputs(p, (3,), seed=1)
    s[2, 7] = -np.inf
    texts = []
    for backend in ("numpy", "numba"):
        with pytest.raises(ValueError) as ei:
            plant_step(s, tau, p, 0.01, backend=backend)
        texts.append(str(ei.value))
    assert texts[0] == texts[1]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_blowup_raises_numerical_error(backend):
    p = RobotParams()
    s = regulation_start(p)
    s[-3:] = (2.0, -1.0, 3.0)  # fast castor swing: one RK4 step of 1 s diverges
    tau = np.full(6, 50.0)
    with pytest.raises(NumericalError):
        plant_step(s, tau, p, 1.0, 1, backend=backend)
    with pytest.raises(NumericalError):
        plant_step(np.stack([regulation_start(p), s]), tau, p, 1.0, 1, backend=backend)


def test_stepper_matches_plant_step_and_validates():
    p = RobotParams(n=4)
    s, tau = random_inputs(p, (5,), seed=9)
    for backend in ("numpy", "numba"):
        st = PlantStepper(p, 0.01, 3, "full", "deadzone", backend=backend)
        ref = plant_step(s, tau, p, 0.01, 3, "full", "deadzone", backend="numpy")
        for x, t, idx in [(s, tau, slice(None)), (s[2], tau[2], 2)]:
            out = st(x, t)
            for name in STEP_FIELDS:
                close(getattr(out, name), getattr(ref, name)[idx], name)
        with pytest.raises(ValueError, match="state must be finite"):
            st(np.full(p.state_dim, np.nan), tau[0])
        with pytest.raises(ValueError, match="shape"):
            st(s[0, :5], tau[0])
    with pytest.raises(ValueError, match="disturbance"):
        PlantStepper(p, 0.01, 1, "full", "bogus")
    with pytest.raises(ValueError, match="backend"):
        PlantStepper(p, 0.01, 1, backend="fortran")


def test_closed_loop_trajectories_agree():
    """A whole closed loop (PD law from the paper's regulation start, dead zone)
    gives the same trajectory on both paths."""
    p = RobotParams()
    trs = [_simulate_with(b, p) for b in ("numpy", "numba")]
    for name in ("state", "f", "f_cs", "work", "kinetic_energy"):
        a, b = getattr(trs[0], name), getattr(trs[1], name)
        scale = np.max(np.abs(a))
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-10 * scale, err_msg=name)


def _simulate_with(backend, p):
    old = bk.get_backend()
    bk.set_backend(backend)
    try:
        return simulate(
            pd_law(p), regulation_start(p), 2.0, p, dt=0.01, substeps=2, disturbance="deadzone"
        )
    finally:
        bk.set_backend(old)


def test_zero_torque_energy_conserved_on_fast_path():
    """Full plant, zero torque, h = 1e-3 s: K stays put (the reference's property)."""
    p = RobotParams()
    s = coasting_start(p)
    k0 = owmr_gym.kinetic_energy(s, p)
    sf = sr = s
    for _ in range(100):  # 1 s
        sf = control_step(sf, np.zeros(6), p, 0.01, 10, backend="numba")
        sr = control_step(sr, np.zeros(6), p, 0.01, 10, backend="numpy")
    drift_fast = abs(owmr_gym.kinetic_energy(sf, p) - k0) / k0
    drift_ref = abs(owmr_gym.kinetic_energy(sr, p) - k0) / k0
    assert drift_fast < 1e-6  # notes, section 6: 1.5e-7 over 10 s at this step
    assert abs(drift_fast - drift_ref) < 1e-12
    assert np.max(np.abs(sf - s)) > 0.1  # it moved


def test_backend_switch_and_resolution(monkeypatch):
    assert bk.resolve("numpy", "full") == "numpy"
    assert bk.resolve("numba", "full") == "numba"
    assert bk.resolve("auto", "full") == "numba"  # numba is installed here
    with pytest.raises(ValueError, match="unknown backend 'fortran'"):
        plant_step(np.zeros(12), np.zeros(6), RobotParams(), 0.01, backend="fortran")
    with pytest.raises(ValueError, match="backend"):
        bk.set_backend("fortran")
    old = bk.get_backend()
    try:
        bk.set_backend("numpy")
        assert bk.resolve(None, "full") == "numpy"
        # the fast path is really bypassed: break it and the reference still runs
        monkeypatch.setattr(bk, "step", None)
        plant_step(np.zeros(12), np.zeros(6), RobotParams(), 0.01)
    finally:
        bk.set_backend(old)
    # "auto" keeps the compact plant on numpy (its kernel agrees only to cond * eps)
    assert bk.resolve("auto", "compact") == "numpy"
    assert bk.resolve("numba", "compact") == "numba"
    p = RobotParams()
    s, tau = random_inputs(p, (4,), seed=2)
    a = plant_step(s, tau, p, 0.01, 2, "compact", backend="auto")
    b = plant_step(s, tau, p, 0.01, 2, "compact", backend="numpy")
    np.testing.assert_array_equal(a.state, b.state)


def _env(**extra):
    """Environment for a subprocess that imports this checkout of owmr_gym."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(owmr_gym.__file__)))
    env = {k: v for k, v in os.environ.items() if k != "OWMR_BACKEND"}
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")])
    return {**env, **extra}


@pytest.mark.parametrize(
    ("value", "expect"), [("numpy", "numpy"), ("numba", "numba"), ("", "numba")]
)
def test_environment_variable(value, expect):
    code = (
        "import numpy as np, owmr_gym; from owmr_gym import backend as b;"
        "print(b.get_backend(), b.resolve(None, 'full'))"
    )
    env = _env(OWMR_BACKEND=value)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[1] == expect


def test_environment_variable_invalid():
    code = (
        "import numpy as np, owmr_gym\n"
        "try:\n"
        "    owmr_gym.plant_step(np.zeros(12), np.zeros(6), owmr_gym.RobotParams(), 0.01)\n"
        "except ValueError as e:\n"
        "    print(e)\n"
    )
    env = _env(OWMR_BACKEND="cuda")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout
    assert "OWMR_BACKEND" in out and "'cuda'" in out


def test_import_does_not_load_numba():
    code = "import sys, owmr_gym; print('numba' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], env=_env(), capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "False"


def test_params_cache_is_per_instance():
    """Packed parameters follow the instance: a variant gets its own vector."""
    p = RobotParams()
    q = replace(p, d=0.02)
    s, tau = random_inputs(p, (3,), seed=4)
    for pp in (p, q, p):
        close(
            plant_step(s, tau, pp, 0.01, 2, backend="numba").state,
            plant_step(s, tau, pp, 0.01, 2, backend="numpy").state,
        )
    assert p == RobotParams()  # the cache does not change equality


def test_parallel_batches_equal_serial():
    """With set_parallel(True) big batches run on numba threads with identical results,
    and a blow-up in one row is still reported."""
    p = RobotParams()
    B = bk.PARALLEL_MIN_BATCH + 3
    s, tau = random_inputs(p, (B,), seed=21)
    serial = plant_step(s, tau, p, 0.01, 2, "full", "deadzone", backend="numba")
    old = bk.get_parallel()
    try:
        bk.set_parallel(True)
        par = plant_step(s, tau, p, 0.01, 2, "full", "deadzone", backend="numba")
        for name in STEP_FIELDS:
            np.testing.assert_array_equal(getattr(par, name), getattr(serial, name), name)
        s[B - 2, -3:] = (2.0, -1.0, 3.0)
        with pytest.raises(NumericalError):
            plant_step(s, np.full_like(tau, 50.0), p, 1.0, 1, backend="numba")
        s[B - 1, 0] = np.nan
        with pytest.raises(ValueError, match="state must be finite"):
            plant_step(s, tau, p, 0.01, 1, backend="numba")
        with pytest.raises(ValueError, match="True or False"):
            bk.set_parallel("yes")
    finally:
        bk.set_parallel(old)


@pytest.mark.parametrize("p", PARAM_VARIANTS)
@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_compact_kernel_matches_reference_to_conditioning(p, disturbance):
    """The compact plant's kernel (backend="numba" only) solves the same min-norm
    problem, eq. (7), by Cholesky; LAPACK's LU in the reference and it agree to
    eps * cond(A A^T) (cond is 5e4-9e5 here), so the tolerance scales with cond."""
    from owmr_gym.dynamics import _compact_matrices

    s, tau = random_inputs(p, (12,), seed=31 + p.n)
    A, _ = _compact_matrices(s[:, 2], s[:, 4 : 3 + 2 * p.n : 2], p)
    cond = float(np.max(np.linalg.cond(A @ np.swapaxes(A, -1, -2))))
    tol = 10 * np.finfo(float).eps * cond
    assert tol < 1e-8
    ref = forward_dynamics(s, tau, p, "compact", disturbance, backend="numpy")
    fast = forward_dynamics(s, tau, p, "compact", disturbance, backend="numba")
    for name in ref.__dataclass_fields__:
        a, b = getattr(ref, name), getattr(fast, name)
        scale = max(float(np.max(np.abs(a))), 1e-300)
        np.testing.assert_allclose(b, a, rtol=tol, atol=tol * scale, err_msg=name)
    # the kernel's f solves A f = b = u - M_zeta Jbar' xi' and is in Im(A^T) (min norm)
    from owmr_gym.kinematics import _zeta_dot_and_a

    a_ = _zeta_dot_and_a(s[:, 2], s[:, 4 : 3 + 2 * p.n : 2], s[:, -3:], p)[1]
    b_ = (tau - fast.tau_d) - p.M_zeta * a_
    res = np.einsum("bij,bj->bi", A, fast.f) - b_
    assert np.max(np.abs(res)) <= 1e-10 * np.max(np.abs(b_))
    y = np.linalg.lstsq(np.swapaxes(A, -1, -2)[0], fast.f[0], rcond=None)[0]
    np.testing.assert_allclose(A[0].T @ y, fast.f[0], rtol=0, atol=1e-9 * np.max(np.abs(fast.f)))
    ref_s = plant_step(s, tau, p, 0.01, 3, "compact", disturbance, backend="numpy")
    fast_s = plant_step(s, tau, p, 0.01, 3, "compact", disturbance, backend="numba")
    for name in STEP_FIELDS:
        a, b = getattr(ref_s, name), getattr(fast_s, name)
        scale = max(float(np.max(np.abs(a))), 1e-300)
        np.testing.assert_allclose(b, a, rtol=tol, atol=tol * scale, err_msg=name)
