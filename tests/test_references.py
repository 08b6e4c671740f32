"""Posture references (eq. 22 and sums of sinusoids) and the paper's scenarios (Section V)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from owmr_gym import RobotParams
from owmr_gym.references import SinusoidalReference, constant_reference, paper_trajectory
from owmr_gym.scenarios import (
    PAPER_ZETA0,
    regulation_goal,
    regulation_start,
    tracking_reference,
    tracking_start,
)


def _fd_check(ref, t, h=1e-4):
    xr, xrd, xrdd = ref(t)
    xp, xpd, _ = ref(t + h)
    xm, xmd, _ = ref(t - h)
    scale = 1.0 + np.max(np.abs(ref.amp) * (1 + np.abs(ref.freq)) ** 3)
    np.testing.assert_allclose((xp - xm) / (2 * h), xrd, atol=1e-6 * scale)
    np.testing.assert_allclose((xpd - xmd) / (2 * h), xrdd, atol=1e-6 * scale)
    np.testing.assert_allclose((xp - 2 * xr + xm) / h**2, xrdd, atol=1e-4 * scale)


@st.composite
def references(draw):
    K = draw(st.integers(1, 3))

    def mat(lo, hi):
        return np.array(
            [[draw(st.floats(lo, hi)) for _ in range(K)] for _ in range(3)], dtype=float
        )

    off = np.array([draw(st.floats(-10, 10)) for _ in range(3)])
    return SinusoidalReference(off, mat(-5, 5), mat(-2, 2), mat(-math.pi, math.pi))


@given(ref=references(), t=st.floats(0.0, 300.0))
def test_derivatives_match_finite_differences(ref, t):
    _fd_check(ref, t)


@pytest.mark.parametrize("t", [0.0, 3.7, 50.0, 200.0])
def test_paper_trajectory_derivatives(t):
    _fd_check(paper_trajectory(), t, h=1e-3)


@pytest.mark.parametrize(
    "t, expect",
    [
        (0.0, (4.0, 3.0, math.pi)),
        (10 * math.pi, (4 + 4 * math.sin(math.pi / 4), 6.0, math.pi + math.pi * math.sqrt(0.5))),
        (20 * math.pi, (8.0, 3.0, 2 * math.pi)),
        (60 * math.pi, (0.0, 3.0, 0.0)),
        (17.0, (4 + 4 * math.sin(17 / 40), 3 + 3 * math.sin(17 / 20),
                math.pi * (1 + math.sin(17 / 40)))),
    ],
)  # fmt: skip
def test_eq22_values(t, expect):
    """x = 4 + 4 sin(t/40), y = 3 + 3 sin(t/20), theta = pi + pi sin(t/40) (eq. 22)."""
    xr, xrd, xrdd = paper_trajectory()(t)
    np.testing.assert_allclose(xr, expect, atol=1e-12)
    np.testing.assert_allclose(
        xrd, [0.1 * math.cos(t / 40), 0.15 * math.cos(t / 20), math.pi / 40 * math.cos(t / 40)],
        atol=1e-15,
    )  # fmt: skip
    np.testing.assert_allclose(
        xrdd,
        [-4 / 1600 * math.sin(t / 40), -3 / 400 * math.sin(t / 20),
         -math.pi / 1600 * math.sin(t / 40)],
        atol=1e-15,
    )  # fmt: skip
    assert xr.shape == xrd.shape == xrdd.shape == (3,)


def test_period_of_eq22():
    """Period 2 pi 40 s (about 251 s, notes section 3)."""
    ref = paper_trajectory()
    for t in (0.0, 12.3):
        for a, b in zip(ref(t), ref(t + 80 * math.pi), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)


def test_constant_reference():
    ref = constant_reference([1.0, -2.0, 0.5])
    for t in (0.0, 7.0, 1e4):
        xr, xrd, xrdd = ref(t)
        np.testing.assert_array_equal(xr, [1.0, -2.0, 0.5])
        np.testing.assert_array_equal(xrd, 0.0)
        np.testing.assert_array_equal(xrdd, 0.0)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"offset": np.zeros(2)}, r"offset must have shape \(\.\.\., 3\)"),
        ({"offset": np.zeros((2, 3))}, r"offset must have shape \(3,\)"),
        ({"amp": np.zeros((2, 1))}, r"amp must have shape \(3, K\)"),
        ({"freq": np.zeros((3, 2))}, r"amp, freq and phase must have the same shape"),
        ({"phase": np.zeros((3, 1, 1))}, r"phase must have shape \(3, K\)"),
        ({"amp": np.full((3, 1), math.nan)}, r"amp must be finite"),
        ({"offset": [0.0, math.inf, 0.0]}, r"offset must be finite"),
    ],
)
def test_bad_reference(kwargs, msg):
    base = {"offset": np.zeros(3), "amp": np.ones((3, 1)), "freq": np.ones((3, 1)),
            "phase": np.zeros((3, 1))}  # fmt: skip
    with pytest.raises(ValueError, match=msg):
        SinusoidalReference(**{**base, **kwargs})
    with pytest.raises(ValueError, match=r"xi_r must have shape"):
        constant_reference([1.0, 2.0])


# --------------------------------------------------------------------------- #
# Scenarios (Section V)
# --------------------------------------------------------------------------- #
def test_paper_scenarios():
    p = RobotParams()
    reg, trk = regulation_start(p), tracking_start(p)
    np.testing.assert_array_equal(reg, [5.0, 4.0, math.pi, 0, 1, 0, 2, 0, 3, 0, 0, 0])
    np.testing.assert_array_equal(trk, [2.0, 2.0, 0.0, 0, 1, 0, 2, 0, 3, 0, 0, 0])
    assert PAPER_ZETA0 == (0.0, 1.0, 0.0, 2.0, 0.0, 3.0)
    xr, xrd, _ = regulation_goal()(12.0)
    np.testing.assert_array_equal(xr, 0.0)
    np.testing.assert_array_equal(xrd, 0.0)
    for t in (0.0, 5.0):
        for a, b in zip(tracking_reference()(t), paper_trajectory()(t), strict=True):
            np.testing.assert_array_equal(a, b)
    # the start is far from the reference start (4, 3, pi): a transient comes first
    assert np.linalg.norm(trk[:3] - tracking_reference()(0.0)[0]) > 3.0


def test_scenarios_need_three_wheels():
    with pytest.raises(ValueError, match=r"defined for n = 3 wheels, got n = 4"):
        regulation_start(RobotParams(n=4))
    with pytest.raises(ValueError, match=r"defined for n = 3 wheels"):
        tracking_start(RobotParams(n=6))
