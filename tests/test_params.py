"""RobotParams: Table I defaults, mount angles, validation (Section II, V, Property 1)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from owmr_gym import RobotParams
from owmr_gym.params import default_alpha


def test_table_one_defaults():
    p = RobotParams()
    # Table I and Section V of the paper
    assert (p.r, p.d, p.D, p.m0, p.I0, p.I_wb, p.I_bw) == (0.1, 0.015, 0.2, 60.0, 0.3, 0.15, 0.05)
    assert p.n == 3
    np.testing.assert_array_equal(p.tau_L, [0.02, 0.01, 0.02, 0.01, 0.02, 0.01])
    np.testing.assert_array_equal(p.M_C, np.diag([60.0, 60.0, 0.3]))
    np.testing.assert_array_equal(p.M_zeta, [0.15, 0.05, 0.15, 0.05, 0.15, 0.05])
    assert p.nq == 6 and p.state_dim == 12


def test_paper_alpha_for_three_wheels():
    np.testing.assert_allclose(
        RobotParams().mount_angles, (0.0, -2 * math.pi / 3, 2 * math.pi / 3), atol=1e-15
    )


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 8])
def test_alpha_evenly_spaced_clockwise(n):
    a = np.asarray(RobotParams(n=n).alpha_arr)
    assert a.shape == (n,) and a[0] == 0.0
    assert np.all(a > -math.pi - 1e-12) and np.all(a <= math.pi + 1e-12)
    # consecutive wheels are 2 pi / n apart, numbered clockwise (decreasing angle)
    step = np.exp(1j * np.diff(np.append(a, a[0])))
    np.testing.assert_allclose(step, np.exp(-2j * math.pi / n), atol=1e-12)
    assert default_alpha(n) == RobotParams(n=n).mount_angles


def test_frozen_and_replace_is_validated():
    p = RobotParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.d = 0.02  # type: ignore[misc]
    q = dataclasses.replace(p, d=0.02)
    assert q.d == 0.02 and p.d == 0.015
    with pytest.raises(ValueError, match=r"Jbar is singular"):
        dataclasses.replace(p, d=p.D)
    with pytest.raises(ValueError, match=r"RobotParams\.m0"):
        dataclasses.replace(p, m0=-1.0)
    # alpha=None (the default) means evenly spaced for whatever n is, so changing n
    # with replace gives evenly spaced wheels; an explicit alpha must match n
    q4 = dataclasses.replace(p, n=4)
    assert q4.alpha is None and q4.mount_angles == default_alpha(4) and q4.tau_L.shape == (8,)
    with pytest.raises(ValueError, match=r"alpha must have n = 4 entries, got 3"):
        dataclasses.replace(RobotParams(alpha=default_alpha(3)), n=4)


def test_explicit_alpha_and_ints_are_converted():
    p = RobotParams(alpha=(0, 2, 4), m0=50, n=np.int64(3))
    assert p.alpha == (0.0, 2.0, 4.0) and isinstance(p.m0, float) and type(p.n) is int
    np.testing.assert_array_equal(p.alpha_arr, [0.0, 2.0, 4.0])


@pytest.mark.parametrize("name", ["r", "d", "D", "m0", "I0", "I_wb", "I_bw"])
@pytest.mark.parametrize("value", [0.0, -0.1, math.nan, math.inf, -math.inf])
def test_non_positive_or_non_finite_lengths_and_inertias(name, value):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} must be finite and > 0"):
        RobotParams(**{name: value})


@pytest.mark.parametrize("name", ["r", "m0", "I_bw"])
@pytest.mark.parametrize("value", ["0.1", None, True, [0.1]])
def test_non_numeric_fields(name, value):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} must be a real number"):
        RobotParams(**{name: value})


@pytest.mark.parametrize("name", ["tau_Lr", "tau_Ls"])
@pytest.mark.parametrize("value", [-0.01, math.nan, math.inf])
def test_dead_zone_bounds(name, value):
    with pytest.raises(ValueError, match=rf"RobotParams\.{name} must be finite and >= 0"):
        RobotParams(**{name: value})
    assert getattr(RobotParams(**{name: 0.0}), name) == 0.0  # zero dead zone is allowed


def test_property_one_is_sufficient_not_necessary():
    """Property 1 (d/D <= 1/2) is not enforced: Jbar stays full rank beyond it (smallest
    singular value over random configurations as params.py states), so those geometries
    are accepted; only d = D is singular (every O_i at C with eta_i = pi)."""
    from owmr_gym.kinematics import jbar

    rng = np.random.default_rng(0)
    N = 20000
    xi = np.zeros((N, 3))
    xi[:, 2] = rng.uniform(-math.pi, math.pi, N)
    zeta = np.zeros((N, 6))
    zeta[:, 1::2] = rng.uniform(-math.pi, math.pi, (N, 3))
    for ratio, lo in ((0.5, 1.7), (0.6, 1.15), (2.0, 0.45)):
        p = RobotParams(d=ratio * 0.2, D=0.2)
        smin = np.linalg.svd(jbar(xi, zeta, p), compute_uv=False)[:, -1].min()
        assert lo < smin < lo * 1.1, (ratio, smin)
    RobotParams(d=0.1000001, D=0.2)  # just beyond d/D = 1/2: accepted now


def test_singular_geometry_is_rejected_with_the_reason():
    with pytest.raises(ValueError, match=r"d = 0\.2 m equals the mount radius D = 0\.2 m") as e:
        RobotParams(d=0.2, D=0.2)
    assert "eta_i = pi" in str(e.value) and "allowed: any d != D" in str(e.value)
    # the reason holds: at d = D with every castor towards C, Jbar loses rank
    from owmr_gym.kinematics import jbar

    q = RobotParams(d=0.2 * (1 + 1e-6), D=0.2)  # near d = D: accepted, nearly singular
    Jb = jbar(np.array([0.0, 0.0, 0.4]), np.array([0, math.pi, 0, math.pi, 0, math.pi]), q)
    assert np.linalg.svd(Jb, compute_uv=False)[-1] < 1e-5
    # two distinct steering axes: singular once d reaches half their distance
    RobotParams(n=2, d=0.19, D=0.2)
    with pytest.raises(ValueError, match=r"two distinct steering axes 0\.4 m apart"):
        RobotParams(n=2, d=0.2, D=0.2)
    with pytest.raises(ValueError, match=r"all steering axes F_i coincide"):
        RobotParams(alpha=(0.5, 0.5, 0.5))


@pytest.mark.parametrize("n", [1, 0, -3])
def test_too_few_wheels(n):
    with pytest.raises(ValueError, match=r"RobotParams\.n must be >= 2"):
        RobotParams(n=n)


@pytest.mark.parametrize("n", [2.5, 3.0, "3", True, None])
def test_non_integer_wheel_count(n):
    with pytest.raises(ValueError, match=r"RobotParams\.n must be an integer >= 2"):
        RobotParams(n=n)


@pytest.mark.parametrize(
    "alpha, msg",
    [
        ((0.0, 1.0), r"alpha must have n = 3 entries, got 2"),
        ((0.0, 1.0, 2.0, 3.0), r"alpha must have n = 3 entries, got 4"),
        ((0.0, math.nan, 1.0), r"alpha must be finite"),
        ((0.0, math.inf, 1.0), r"alpha must be finite"),
        (("a", "b", "c"), r"alpha must be a sequence of n = 3 angles"),
        (1.0, r"alpha must be a sequence of n = 3 angles"),
    ],
)
def test_bad_alpha(alpha, msg):
    with pytest.raises(ValueError, match=msg):
        RobotParams(alpha=alpha)
