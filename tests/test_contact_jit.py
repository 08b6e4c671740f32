"""The friction plant's numba kernels (owmr_gym._contact_jit) against the numpy reference
(owmr_gym.contact, owmr_gym.contact_step): equal to 1e-12 (relative to each quantity's
magnitude), same step counts, same errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import WHEEL_COUNTS

from owmr_gym import DISTURBANCES, NumericalError, RobotParams
from owmr_gym import backend as bk
from owmr_gym.contact import _fderiv, to_friction_state
from owmr_gym.contact_step import FrictionStepResult, friction_step

pytestmark = pytest.mark.skipif(not bk.numba_available(), reason="numba not installed")

RTOL = 1e-12
DT = 0.02


def close(fast, ref, what=""):
    fast, ref = np.asarray(fast), np.asarray(ref)
    assert fast.shape == ref.shape, what
    scale = max(float(np.max(np.abs(ref), initial=0.0)), 1e-300)
    np.testing.assert_allclose(fast, ref, rtol=RTOL, atol=RTOL * scale, err_msg=what)


def inputs(p, batch, seed, speed=0.5, torque=2.0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-3.0, 3.0, size=(*batch, 3 + 2 * p.n))
    qd = rng.normal(0.0, speed, size=(*batch, 3 + 2 * p.n))
    tau = rng.normal(0.0, torque, size=(*batch, 2 * p.n))
    tau.reshape(-1)[::5] = 0.0  # exact zeros and values inside the dead zone
    tau.reshape(-1)[1::7] = 0.005
    return np.concatenate([q, qd], axis=-1), tau


@pytest.mark.parametrize("n", WHEEL_COUNTS)
def test_derivative(n):
    from owmr_gym import _contact_jit as cj

    p = RobotParams(n=n)
    s, u = inputs(p, (11,), seed=n)
    ds, power = np.empty_like(s), np.empty(11)
    cj.eval_batch(s, u, cj.pack(p), 0, ds, power)
    ref_ds, ref_p = _fderiv(s, u, p)[:2]
    close(ds, ref_ds, "ds")
    close(power, ref_p, "slip power")


@pytest.mark.parametrize("n", WHEEL_COUNTS)
@pytest.mark.parametrize("method", ["rk4", "dop853"])
@pytest.mark.parametrize("disturbance", DISTURBANCES)
def test_step(n, method, disturbance):
    p = RobotParams(n=n)
    s, tau = inputs(p, (4,), seed=10 * n + len(disturbance))
    sub = 25 if method == "rk4" else 4
    ref = friction_step(s, tau, p, DT, sub, disturbance, backend="numpy", method=method)
    fast = friction_step(s, tau, p, DT, sub, disturbance, backend="numba", method=method)
    for k in FrictionStepResult.__dataclass_fields__:
        if k == "steps":
            np.testing.assert_array_equal(fast.steps, ref.steps)
        else:
            close(getattr(fast, k), getattr(ref, k), k)


def test_single_robot_and_batch_shapes():
    p = RobotParams()
    s, tau = inputs(p, (2, 3), seed=5)
    batch = friction_step(s, tau, p, DT, 4, backend="numba")
    assert batch.state.shape == (2, 3, 18) and batch.steps.shape == (2, 3, 2)
    one = friction_step(s[1, 2], tau[1, 2], p, DT, 4, backend="numba")
    assert one.state.shape == (18,) and one.work.shape == ()
    close(one.state, batch.state[1, 2])
    ref = friction_step(s[1, 2], tau[1, 2], p, DT, 4, backend="numpy")
    close(one.slip_work, ref.slip_work)


def test_a_sequence_stays_equal():
    """20 periods of the paper-sized robot from a rigid state: the adaptive step
    sequences stay identical and the states equal to 1e-12."""
    p = RobotParams()
    rng = np.random.default_rng(0)
    s0 = np.zeros(p.state_dim)
    s0[4:9:2] = (0.2, -0.4, 1.0)
    s0[9:] = (0.5, -0.2, 0.3)
    a = b = to_friction_state(s0, p)
    for _ in range(20):
        tau = rng.uniform(-2.0, 2.0, size=6)
        ra = friction_step(a, tau, p, DT, 4, "deadzone", backend="numpy")
        rb = friction_step(b, tau, p, DT, 4, "deadzone", backend="numba")
        np.testing.assert_array_equal(rb.steps, ra.steps)
        a, b = ra.state, rb.state
    close(b, a)


def test_same_errors():
    p = RobotParams()
    s = np.zeros(18)
    for backend in ("numpy", "numba"):
        with pytest.raises(ValueError, match="state must be finite"):
            friction_step(np.full(18, np.nan), np.zeros(6), p, DT, backend=backend)
        with pytest.raises(ValueError, match=r"tau must have shape \(\.\.\., 6\)"):
            friction_step(s, np.zeros(5), p, DT, backend=backend)
        with pytest.raises(NumericalError, match="max_steps = 3"):
            friction_step(s, np.full(6, 5.0), p, DT, 1, max_steps=3, backend=backend)
