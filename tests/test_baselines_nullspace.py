"""Null-space allocation (beyond the paper; notes, section 5)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_states, states, torques
from hypothesis import given
from hypothesis import strategies as st

from baselines import NullSpaceAllocation, PDPlus, allocate
from baselines.ifc import null_space_force_map
from owmr_gym import RobotParams, forward_dynamics, simulate
from owmr_gym.kinematics import jbar, null_space_jbar_t
from owmr_gym.scenarios import regulation_start

P = RobotParams()


def _fcs_norm(s, tau, p=P):
    return np.linalg.norm(forward_dynamics(s, tau, p).f_cs, axis=-1)


@given(states(), torques(lim=2.0), st.sampled_from([0.0, 1e-3, 1.0, 100.0]))
def test_allocation_keeps_the_motion_exactly(s, tau_m, lam):
    tau = allocate(s, tau_m, P, lam)
    a_m = forward_dynamics(s, tau_m, P).xi_ddot
    a = forward_dynamics(s, tau, P).xi_ddot
    np.testing.assert_allclose(a, a_m, rtol=0, atol=1e-9 * max(1.0, np.abs(a_m).max()))
    Jb = jbar(s[:3], s[3:9], P)
    np.testing.assert_allclose(Jb.T @ tau, Jb.T @ tau_m, atol=1e-9)


@given(states(), torques(lim=2.0))
def test_lower_internal_force_than_min_norm_allocation(s, tau_m):
    N = null_space_jbar_t(s[:3], s[3:9], P)
    tau_min = tau_m - N @ (N.T @ tau_m)  # min-norm torque with the same Jbar^T tau
    for lam in (0.0, 1e-2):
        assert _fcs_norm(s, allocate(s, tau_m, P, lam)) <= _fcs_norm(s, tau_min) + 1e-9
    # lam -> infinity is the min-norm allocation
    np.testing.assert_allclose(allocate(s, tau_m, P, 1e14), tau_min, atol=1e-8)


def test_allocation_is_the_least_squares_minimiser(rng):
    """n* solves min ||c + B n||^2 + lam ||tau_m + N n||^2 (stacked least squares)."""
    s = random_states(rng, P, (6,))
    tau_m = rng.normal(size=(6, 6))
    lam = 0.7
    tau = allocate(s, tau_m, P, lam)
    c, B, N = null_space_force_map(s, tau_m, P)
    for i in range(6):
        A = np.vstack([B[i], np.sqrt(lam) * N[i]])
        b = -np.concatenate([c[i], np.sqrt(lam) * tau_m[i]])
        n = np.linalg.lstsq(A, b, rcond=None)[0]
        np.testing.assert_allclose(tau[i], tau_m[i] + N[i] @ n, atol=1e-10)
    # f_cs really is affine in tau: the predicted f_cs(tau) is the plant's
    nstar = np.einsum("...ji,...j->...i", N, tau - tau_m)
    pred = c + np.einsum("...ij,...j->...i", B, nstar)
    np.testing.assert_allclose(pred, forward_dynamics(s, tau, P).f_cs, atol=1e-9)


def test_front_across_lambda_is_monotone(rng):
    s = random_states(rng, P, (8,))
    tau_m = rng.normal(size=(8, 6))
    lams = [0.0, 1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0, 1e4]
    f = np.array([_fcs_norm(s, allocate(s, tau_m, P, lam)) for lam in lams])
    e = np.array([np.sum(allocate(s, tau_m, P, lam) ** 2, -1) for lam in lams])
    assert np.all(np.diff(f, axis=0) >= -1e-9)  # ||f_cs|| non-decreasing in lam
    assert np.all(np.diff(e, axis=0) <= 1e-9)  # tau^T tau non-increasing in lam
    assert np.all(f[-1] > f[0])  # and the front is not degenerate


def test_per_row_lambda_equals_scalar_runs(rng):
    s = random_states(rng, P, (3,))
    tau_m = rng.normal(size=(3, 6))
    lams = np.array([0.0, 1.0, 50.0])
    both = allocate(s, tau_m, P, lams)
    for i, lam in enumerate(lams):
        np.testing.assert_allclose(both[i], allocate(s[i], tau_m[i], P, lam), atol=1e-12)


def test_closed_loop_motion_is_that_of_the_motion_controller():
    """Without disturbance the allocation changes only f_cs, so PD+'s posture trajectory is
    kept up to the zero-order hold (N(s_k) n is in Ker(Jbar^T) only at the sample): the
    difference is first order in dt, while the internal force is much lower."""
    s0 = regulation_start(P)
    diffs = []
    for dt in (0.01, 0.005):
        a = simulate(PDPlus(params=P).as_law(), s0, 10.0, P, dt=dt, plant="full")
        b = simulate(NullSpaceAllocation(PDPlus(params=P), lam=0.1).as_law(), s0, 10.0, P, dt=dt)
        diffs.append(np.max(np.abs(b.xi - a.xi)))
        assert np.sum(b.f_cs_norm) < 0.5 * np.sum(a.f_cs_norm)
    assert diffs[0] < 1e-2
    assert 0.35 < diffs[1] / diffs[0] < 0.65  # O(dt): a hold effect, not a modelling error


def test_bad_lambda_and_plant_raise():
    for bad in (-1.0, np.nan, [[1.0]], "x"):
        with pytest.raises(ValueError, match="lam"):
            NullSpaceAllocation(PDPlus(), lam=bad)
    with pytest.raises(ValueError, match="model_plant"):
        NullSpaceAllocation(PDPlus(), model_plant="rigid")
