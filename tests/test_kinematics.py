"""Kinematics (Section II) and the force projections (Section III-B, eq. 8-11).

The identities are checked over random states with hypothesis, for n = 3, 4, 6
wheels, and against the geometry of eq. (1) (no-slip rolling of each wheel),
not only against the code's own closed forms.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from conftest import WHEEL_COUNTS, random_states, states, valid_params
from hypothesis import given
from hypothesis import strategies as st

from owmr_gym import RobotParams, split_state
from owmr_gym import kinematics as K

NS = pytest.mark.parametrize("n", WHEEL_COUNTS)


def _parts(s, p):
    xi, zeta, xi_dot = split_state(s, p)
    return xi, zeta, xi_dot


def _rates(s, p):
    """zeta' and the largest angular rate (|theta'|, |eta_i'|) along the motion."""
    xi, zeta, xi_dot = _parts(s, p)
    zd = K.zeta_dot(xi, zeta, xi_dot, p)
    w = max(abs(xi_dot[2]), np.max(np.abs(zd[1::2])), np.max(np.abs(zd[0::2])))
    return zd, w


# --------------------------------------------------------------------------- #
# Jbar, J, P_i, Q_i (eq. 2-4)
# --------------------------------------------------------------------------- #
@NS
@given(data=st.data())
def test_jbar_blocks_equal_p_inverse_q(n, data):
    p = RobotParams(n=n)
    s = data.draw(states(n))
    xi, zeta, _ = _parts(s, p)
    P = K.p_matrices(xi, zeta, p)
    Q = K.q_matrices(xi, p)
    blocks = K.jbar_blocks(xi, zeta, p)
    np.testing.assert_allclose(blocks, np.linalg.solve(P, Q), rtol=1e-12, atol=1e-12)
    # rows 1-2 of each block are the wheel's rows of Jbar (eq. 3)
    Jb = K.jbar(xi, zeta, p)
    np.testing.assert_array_equal(Jb, blocks[:, :2, :].reshape(2 * n, 3))
    # det P_i = r d: P_i is always invertible (notes, section 1)
    np.testing.assert_allclose(np.linalg.det(P), p.r * p.d, rtol=1e-10)


@NS
@given(data=st.data())
def test_eq2_velocity_of_bracket_point(n, data):
    """P_i chi_i' = Q_i xi' with chi_i' = (phi_i', eta_i', theta') (eq. 2)."""
    p = RobotParams(n=n)
    s = data.draw(states(n))
    xi, zeta, xi_dot = _parts(s, p)
    zd = K.zeta_dot(xi, zeta, xi_dot, p)
    chi_dot = np.stack([zd[0::2], zd[1::2], np.full(n, xi_dot[2])], axis=-1)  # (n, 3)
    lhs = np.einsum("nij,nj->ni", K.p_matrices(xi, zeta, p), chi_dot)
    rhs = np.einsum("nij,j->ni", K.q_matrices(xi, p), xi_dot)
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10, atol=1e-12)


def _wheel_points(xi, zeta, p):
    """Bracket points F_i = C + D e(alpha_i + theta) and wheel centres O_i = F_i + d e(beta_i)
    from the geometry of Fig. 1 (O_i F_i = -d e(beta_i), eq. 1), shape (n, 2) each."""
    a = p.alpha_arr + xi[2]
    b = K.beta(xi, zeta, p)
    F = xi[:2] + p.D * np.stack([np.cos(a), np.sin(a)], -1)
    O = F + p.d * np.stack([np.cos(b), np.sin(b)], -1)
    return F, O


@NS
@given(data=st.data())
def test_no_slip_geometry_eq1(n, data):
    """Moving along (xi', zeta' = Jbar xi'), each wheel centre O_i moves along the wheel's
    heading at speed -r phi_i' (no slip) and F_i moves with the body (eq. 1)."""
    p = RobotParams(n=n)
    s = data.draw(states(n))
    xi, zeta, xi_dot = _parts(s, p)
    zd, w = _rates(s, p)
    h = 1e-6 / max(1.0, w)
    Fp, Op = _wheel_points(xi + h * xi_dot, zeta + h * zd, p)
    Fm, Om = _wheel_points(xi - h * xi_dot, zeta - h * zd, p)
    vO = (Op - Om) / (2 * h)
    vF = (Fp - Fm) / (2 * h)
    b = K.beta(xi, zeta, p)
    heading = np.stack([np.cos(b), np.sin(b)], -1)
    vmax = 1.0 + np.max(np.abs(xi_dot)) * (1 + p.D)
    np.testing.assert_allclose(vO, -p.r * zd[0::2, None] * heading, atol=1e-7 * vmax)
    a = p.alpha_arr + xi[2]
    vF_body = xi_dot[:2] + xi_dot[2] * p.D * np.stack([-np.sin(a), np.cos(a)], -1)
    np.testing.assert_allclose(vF, vF_body, atol=1e-7 * vmax)


@NS
@given(data=st.data())
def test_j_is_left_inverse_of_jbar(n, data):
    p = RobotParams(n=n)
    s = data.draw(states(n))
    xi, zeta, xi_dot = _parts(s, p)
    Jb = K.jbar(xi, zeta, p)
    J = K.j_pinv(xi, zeta, p)
    assert J.shape == (3, 2 * n)
    np.testing.assert_allclose(J @ Jb, np.eye(3), atol=1e-10)
    # eq. (4): J^T = Jbar (Jbar^T Jbar)^-1, and J zeta' = xi' (eq. 3)
    np.testing.assert_allclose(J.T, Jb @ np.linalg.inv(Jb.T @ Jb), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(J @ K.zeta_dot(xi, zeta, xi_dot, p), xi_dot, atol=1e-10)


@given(p=valid_params(), data=st.data())
def test_jbar_full_rank_under_property_one(p, data):
    """Property 1: d/D <= 1/2 gives rank(Jbar) = 3 (random geometry, n in 2, 3, 4, 6)."""
    s = data.draw(states(p.n))
    xi, zeta, _ = _parts(s, p)
    sv = np.linalg.svd(K.jbar(xi, zeta, p), compute_uv=False)
    assert sv[-1] > 1e-6 * sv[0], sv


def _unvalidated(p: RobotParams, **changes) -> RobotParams:
    """A copy of p with fields changed WITHOUT validation (to probe beyond Property 1)."""
    q = copy.copy(p)
    for k, v in changes.items():
        object.__setattr__(q, k, v)
    return q


def test_beyond_property_one(rng):
    """Property 1 is sufficient, not necessary. Jbar xi' = 0 means every wheel neither rolls
    nor steers, i.e. the body rotates rigidly about every wheel centre O_i at once, which
    needs all O_i to coincide. With 3 evenly spaced wheels that needs d = D: for
    1/2 < d/D < 1 random states stay full rank, and at d = D with every castor turned
    towards C (eta_i = pi) Jbar loses rank and theta' spans its kernel."""
    base = RobotParams()
    for ratio in (0.7, 0.9):
        p = _unvalidated(base, d=ratio * base.D)
        s = random_states(rng, p, 2000)
        xi, zeta, _ = _parts(s, p)
        sv = np.linalg.svd(K.jbar(xi, zeta, p), compute_uv=False)
        assert np.min(sv[:, -1] / sv[:, 0]) > 1e-3
    p = _unvalidated(base, d=base.D)
    zeta = np.array([0.3, math.pi, -1.0, math.pi, 2.0, math.pi])
    Jb = K.jbar(np.array([1.0, -2.0, 0.7]), zeta, p)
    assert np.linalg.matrix_rank(Jb) == 2
    np.testing.assert_allclose(Jb @ [0.0, 0.0, 1.0], 0.0, atol=1e-12)
    _, O = _wheel_points(np.array([1.0, -2.0, 0.7]), zeta, p)
    np.testing.assert_allclose(O, [[1.0, -2.0]] * 3, atol=1e-12)  # all at C


@NS
@given(data=st.data())
def test_jbar_dot_is_derivative_along_motion(n, data):
    """Jbar' equals a central finite difference of Jbar along (xi', zeta' = Jbar xi')."""
    p = RobotParams(n=n)
    s = data.draw(states(n, speed=2.0, turn=3.0))
    xi, zeta, xi_dot = _parts(s, p)
    zd, w = _rates(s, p)
    h = 1e-6 / max(1.0, w)
    fd = (K.jbar(xi + h * xi_dot, zeta + h * zd, p) - K.jbar(xi - h * xi_dot, zeta - h * zd, p)) / (
        2 * h
    )
    Jd = K.jbar_dot(xi, zeta, xi_dot, p)
    scale = np.linalg.norm(K.jbar(xi, zeta, p)) * max(w, 1.0)
    assert np.linalg.norm(fd - Jd) <= 1e-7 * scale


# --------------------------------------------------------------------------- #
# P^T, Q^T, Q_hat^T, Q_c^T and the projections (eq. 6, 9, 10)
# --------------------------------------------------------------------------- #
@NS
@given(data=st.data())
def test_stacked_matrices(n, data):
    p = RobotParams(n=n)
    s = data.draw(states(n))
    xi, zeta, _ = _parts(s, p)
    P, Q = K.p_matrices(xi, zeta, p), K.q_matrices(xi, p)
    PT, QT, QhT = K.pt_matrix(xi, zeta, p), K.qt_matrix(xi, p), K.qhat_t(xi, p)
    assert PT.shape == (2 * n, 3 * n) and QT.shape == (3, 3 * n) and QhT.shape == (3 * n, 3 * n)
    for i in range(n):
        blk = slice(3 * i, 3 * i + 3)
        np.testing.assert_array_equal(PT[2 * i : 2 * i + 2, blk], P[i].T[:2])
        np.testing.assert_array_equal(QT[:, blk], Q[i].T)
        np.testing.assert_array_equal(QhT[blk, blk], Q[i].T)
        off = np.ones(n, bool)
        off[i] = False
        assert np.all(PT[2 * i : 2 * i + 2][:, np.repeat(off, 3)] == 0)
        assert np.all(QhT[blk][:, np.repeat(off, 3)] == 0)
    # eq. (9): Q^T = Q_c^T Q_hat^T, Q_hat^T invertible (unit upper-triangular blocks)
    np.testing.assert_allclose(QT, K.qc_t(p) @ QhT, atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(QhT), 1.0, rtol=1e-12)
    assert np.linalg.matrix_rank(QT) == 3


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_projections(n):
    p = RobotParams(n=n)
    Pm, Ps, QcT = K.pr_m(p), K.pr_s(p), K.qc_t(p)
    I = np.eye(3 * n)
    np.testing.assert_array_equal(QcT, np.tile(np.eye(3), (1, n)))
    for Pr in (Pm, Ps):
        np.testing.assert_allclose(Pr, Pr.T, atol=1e-15)  # symmetric
        np.testing.assert_allclose(Pr @ Pr, Pr, atol=1e-14)  # idempotent
    np.testing.assert_allclose(Pm + Ps, I, atol=1e-15)
    np.testing.assert_allclose(Pm @ Ps, 0.0, atol=1e-14)
    np.testing.assert_allclose(QcT @ Ps, 0.0, atol=1e-14)  # Pr_s projects on Ker(Q_c^T)
    np.testing.assert_allclose(Pm @ QcT.T, QcT.T, atol=1e-14)  # Pr_m fixes Im(Q_c)
    # eq. (10): Pr_m = Q_c (Q_c^T Q_c)^-1 Q_c^T
    np.testing.assert_allclose(Pm, QcT.T @ np.linalg.inv(QcT @ QcT.T) @ QcT, atol=1e-14)
    assert np.linalg.matrix_rank(Ps) == 3 * n - 3  # rank 6 for n = 3
    assert np.linalg.matrix_rank(Pm) == 3


@NS
@given(data=st.data())
def test_force_decomposition(n, data):
    """Eq. (8)-(11): f_c = Q_hat^T f = f_cm + f_cs with f_cm orthogonal to f_cs
    (the orthogonality holds in the corrected coordinates); back in f's coordinates
    f = f_m + f_s with f_s = Q_hat^-T f_cs in Ker(Q^T) and Q^T f_m = Q^T f."""
    from owmr_gym import internal_force

    p = RobotParams(n=n)
    s = data.draw(states(n))
    f = data.draw(st.lists(st.floats(-100, 100), min_size=3 * n, max_size=3 * n))
    f = np.array(f)
    xi = s[:3]
    fc, fcm, fcs = internal_force(f, xi, p)
    QhT, QT = K.qhat_t(xi, p), K.qt_matrix(xi, p)
    scale = 1.0 + np.linalg.norm(f) * (1 + p.D)
    np.testing.assert_allclose(fc, QhT @ f, atol=1e-12 * scale)
    np.testing.assert_allclose(fcm, K.pr_m(p) @ fc, atol=1e-12 * scale)
    np.testing.assert_allclose(fcs, K.pr_s(p) @ fc, atol=1e-12 * scale)
    np.testing.assert_allclose(fcm + fcs, fc, atol=1e-12 * scale)
    assert abs(fcm @ fcs) <= 1e-12 * scale**2
    np.testing.assert_allclose(K.qc_t(p) @ fcs, 0.0, atol=1e-12 * scale)
    f_s = np.linalg.solve(QhT, fcs)
    f_m = np.linalg.solve(QhT, fcm)
    np.testing.assert_allclose(f_m + f_s, f, atol=1e-11 * scale)
    np.testing.assert_allclose(QT @ f_s, 0.0, atol=1e-11 * scale)  # f_s in Ker(Q^T)
    np.testing.assert_allclose(QT @ f_m, QT @ f, atol=1e-11 * scale)


def test_orthogonality_is_in_corrected_coordinates():
    """Records that f_m and f_s (in f's own coordinates) are NOT Euclidean-orthogonal in
    general: Q_hat^T is not orthogonal, so only f_cm, f_cs are (eq. 10-11)."""
    from owmr_gym import internal_force

    p = RobotParams()
    xi = np.array([0.0, 0.0, 0.4])
    f = np.array([1.0, -2.0, 0.5, 3.0, 0.2, -0.1, -1.0, 1.5, 0.3])
    _, fcm, fcs = internal_force(f, xi, p)
    QhT = K.qhat_t(xi, p)
    f_m, f_s = np.linalg.solve(QhT, fcm), np.linalg.solve(QhT, fcs)
    assert abs(fcm @ fcs) < 1e-12
    # cos(angle) is about 5e-3 here (D = 0.2 keeps Q_hat^T near a shear): small, far above 1e-15
    assert abs(f_m @ f_s) > 1e-4 * np.linalg.norm(f_m) * np.linalg.norm(f_s)


@NS
@given(data=st.data())
def test_null_space_of_jbar_t(n, data):
    p = RobotParams(n=n)
    s = data.draw(states(n))
    xi, zeta, _ = _parts(s, p)
    N = K.null_space_jbar_t(xi, zeta, p)
    assert N.shape == (2 * n, 2 * n - 3)
    np.testing.assert_allclose(N.T @ N, np.eye(2 * n - 3), atol=1e-12)
    Jb = K.jbar(xi, zeta, p)
    np.testing.assert_allclose(Jb.T @ N, 0.0, atol=1e-10 * np.linalg.norm(Jb))
    # together with Im(Jbar) it spans everything: N N^T + Jbar J = I (orthogonal complement)
    J = K.j_pinv(xi, zeta, p)
    np.testing.assert_allclose(N @ N.T + Jb @ J, np.eye(2 * n), atol=1e-9)


# --------------------------------------------------------------------------- #
# Batch-first: batched calls equal a loop of single calls; bad input
# --------------------------------------------------------------------------- #
@NS
def test_batched_equals_loop(n, rng):
    p = RobotParams(n=n)
    s = random_states(rng, p, (4, 5))
    xi, zeta, xi_dot = _parts(s, p)
    funcs = {
        "beta": lambda a, b, c: K.beta(a, b, p),
        "jbar": lambda a, b, c: K.jbar(a, b, p),
        "jbar_dot": lambda a, b, c: K.jbar_dot(a, b, c, p),
        "j_pinv": lambda a, b, c: K.j_pinv(a, b, p),
        "zeta_dot": lambda a, b, c: K.zeta_dot(a, b, c, p),
        "p_matrices": lambda a, b, c: K.p_matrices(a, b, p),
        "q_matrices": lambda a, b, c: K.q_matrices(a, p),
        "jbar_blocks": lambda a, b, c: K.jbar_blocks(a, b, p),
        "pt_matrix": lambda a, b, c: K.pt_matrix(a, b, p),
        "qt_matrix": lambda a, b, c: K.qt_matrix(a, p),
        "qhat_t": lambda a, b, c: K.qhat_t(a, p),
        "null_space_jbar_t": lambda a, b, c: K.null_space_jbar_t(a, b, p),
    }
    for name, fn in funcs.items():
        batched = fn(xi, zeta, xi_dot)
        single = np.stack(
            [np.stack([fn(xi[i, j], zeta[i, j], xi_dot[i, j]) for j in range(5)]) for i in range(4)]
        )
        assert batched.shape == single.shape, name
        if name == "null_space_jbar_t":  # a basis is unique only up to rotation: compare spans
            np.testing.assert_allclose(
                batched @ np.swapaxes(batched, -1, -2),
                single @ np.swapaxes(single, -1, -2),
                atol=1e-10,
            )
        else:
            np.testing.assert_allclose(batched, single, rtol=1e-13, atol=1e-13, err_msg=name)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_rejected(bad, params):
    xi = np.array([0.0, 1.0, 0.5])
    zeta = np.zeros(6)
    for arr, call in [
        (xi, lambda x: K.jbar(x, zeta, params)),
        (zeta, lambda z: K.jbar(xi, z, params)),
        (xi, lambda x: K.q_matrices(x, params)),
        (zeta, lambda z: K.zeta_dot(xi, z, np.ones(3), params)),
    ]:
        a = arr.copy()
        a[1] = bad
        keep = a.copy()
        with pytest.raises(ValueError, match="must be finite"):
            call(a)
        np.testing.assert_array_equal(a, keep)


def test_wrong_shapes_rejected(params):
    with pytest.raises(ValueError, match=r"xi must have shape \(\.\.\., 3\), got shape \(4,\)"):
        K.jbar(np.zeros(4), np.zeros(6), params)
    with pytest.raises(ValueError, match=r"zeta must have shape \(\.\.\., 6\), got shape \(8,\)"):
        K.jbar(np.zeros(3), np.zeros(8), params)
    with pytest.raises(ValueError, match=r"xi_dot must have shape"):
        K.jbar_dot(np.zeros(3), np.zeros(6), np.zeros((2, 2)), params)
    with pytest.raises(ValueError, match="numeric array"):
        K.q_matrices("abc", params)


def test_allocation_equals_j_pinv_and_null_space():
    p = RobotParams()
    rng = np.random.default_rng(11)
    xi, zeta = rng.normal(size=(5, 3)), rng.normal(size=(5, 6))
    Jt, N = K.allocation(xi, zeta, p)
    np.testing.assert_array_equal(Jt, np.swapaxes(K.j_pinv(xi, zeta, p), -1, -2))
    np.testing.assert_array_equal(N, K.null_space_jbar_t(xi, zeta, p))
