"""Kinematics of the OWMR (Section II and III-B of the paper).

Conventions (all world frame OXY unless stated):

- ``xi``   posture (x, y, theta), shape (..., 3) [m, m, rad]
- ``zeta`` wheel coordinates (phi_1, eta_1, ..., phi_n, eta_n), shape (..., 2n) [rad]
  (phi_i rolling angle, eta_i steering angle relative to the body)
- ``beta_i = alpha_i + eta_i + theta`` wheel heading in the world frame (Section II)

Every function is closed-form and batch-first: any leading axes are batch axes,
an unbatched call (shape (3,), (2n,)) works too. No Python loop runs over wheels
or robots. Functions starting with an underscore skip input validation; they are
the hot path used by :mod:`owmr_gym.dynamics`.
"""

from __future__ import annotations

import numpy as np

from .checks import as_array
from .params import RobotParams

__all__ = [
    "beta",
    "jbar",
    "jbar_dot",
    "j_pinv",
    "zeta_dot",
    "p_matrices",
    "q_matrices",
    "jbar_blocks",
    "pt_matrix",
    "qt_matrix",
    "qhat_t",
    "qc_t",
    "pr_m",
    "pr_s",
    "null_space_jbar_t",
    "allocation",
    "null_projector",
    "smooth_allocation",
    "wrap_angle",
]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi] [rad] (orientation errors such as theta - theta_r)."""
    return np.arctan2(np.sin(a), np.cos(a))


def _check(xi: object, zeta: object, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    xi = as_array(xi, "xi", 3)
    zeta = as_array(zeta, "zeta", 2 * p.n)
    return xi, zeta


def _trig(theta: np.ndarray, eta: np.ndarray, p: RobotParams):
    """cos/sin of beta_i and eta_i, each shape (..., n)."""
    b = p.alpha_arr + eta + theta[..., None]
    return np.cos(b), np.sin(b), np.cos(eta), np.sin(eta)


def beta(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """Wheel headings beta_i = alpha_i + eta_i + theta, shape (..., n) [rad] (Section II)."""
    xi, zeta = _check(xi, zeta, p)
    return p.alpha_arr + zeta[..., 1::2] + xi[..., 2:3]


def _wheel_rows(cb, sb, ce, se, p):
    """(j_phi, j_beta), each shape (..., n, 3), from cos/sin of beta_i and eta_i (..., n):
    the rows of Jbar for phi_i and for beta_i = alpha_i + eta_i + theta (eq. 2-3);
    the row of eta_i is j_eta = j_beta - e_3. The one numpy definition of these rows
    (the numba one is owmr_gym._jit._wheel)."""
    r, d, D = p.r, p.d, p.D
    j_phi = np.stack([-cb / r, -sb / r, -D / r * se], axis=-1)
    j_beta = np.stack([sb / d, -cb / d, -D / d * ce], axis=-1)
    return j_phi, j_beta


def _jbar_rows(theta, eta, p):
    """Rows of Jbar per wheel: (j_phi, j_eta), each shape (..., n, 3) (eq. 2-3)."""
    j_phi, j_eta = _wheel_rows(*_trig(theta, eta, p), p)
    j_eta[..., 2] -= 1.0  # j_eta = j_beta - e_3
    return j_phi, j_eta


def _jbar(theta, eta, p):
    j_phi, j_eta = _jbar_rows(theta, eta, p)
    J = np.stack([j_phi, j_eta], axis=-2)  # (..., n, 2, 3)
    return J.reshape((*J.shape[:-3], 2 * p.n, 3))


def jbar(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """Jacobian Jbar with zeta' = Jbar xi', shape (..., 2n, 3) (eq. 2-3)."""
    xi, zeta = _check(xi, zeta, p)
    return _jbar(xi[..., 2], zeta[..., 1::2], p)


def _zeta_dot_and_a(theta, eta, xi_dot, p):
    """zeta' = Jbar xi' and a = Jbar' xi', each shape (..., 2n), plus trig terms.

    With u_par = cos(beta) x' + sin(beta) y' and u_perp = sin(beta) x' - cos(beta) y':
    phi' = -(u_par + D sin(eta) theta')/r, eta' = (u_perp - D cos(eta) theta')/d - theta',
    beta' = eta' + theta';  a_phi = (u_perp beta' - D cos(eta) eta' theta')/r,
    a_eta = (u_par beta' + D sin(eta) eta' theta')/d  (time derivative of eq. 3).
    """
    cb, sb, ce, se = _trig(theta, eta, p)
    xd, yd, td = xi_dot[..., 0:1], xi_dot[..., 1:2], xi_dot[..., 2:3]
    u_par = cb * xd + sb * yd
    u_perp = sb * xd - cb * yd
    phi_d = -(u_par + p.D * se * td) / p.r
    beta_d = (u_perp - p.D * ce * td) / p.d
    eta_d = beta_d - td
    a_phi = (u_perp * beta_d - p.D * ce * eta_d * td) / p.r
    a_eta = (u_par * beta_d + p.D * se * eta_d * td) / p.d
    zd = np.stack([phi_d, eta_d], axis=-1).reshape((*phi_d.shape[:-1], 2 * p.n))
    a = np.stack([a_phi, a_eta], axis=-1).reshape((*phi_d.shape[:-1], 2 * p.n))
    return zd, a, (cb, sb, ce, se)


def zeta_dot(xi: object, zeta: object, xi_dot: object, p: RobotParams) -> np.ndarray:
    """Wheel rates zeta' = Jbar xi', shape (..., 2n) [rad/s] (eq. 3)."""
    xi, zeta = _check(xi, zeta, p)
    xi_dot = as_array(xi_dot, "xi_dot", 3)
    return _zeta_dot_and_a(xi[..., 2], zeta[..., 1::2], xi_dot, p)[0]


def jbar_dot(xi: object, zeta: object, xi_dot: object, p: RobotParams) -> np.ndarray:
    """Time derivative Jbar' along zeta' = Jbar xi', shape (..., 2n, 3).

    Row phi_i: (sin b beta'/r, -cos b beta'/r, -D/r cos eta eta'),
    row eta_i: (cos b beta'/d,  sin b beta'/d,  D/d sin eta eta'), b = beta_i.
    """
    xi, zeta = _check(xi, zeta, p)
    xi_dot = as_array(xi_dot, "xi_dot", 3)
    theta, eta = xi[..., 2], zeta[..., 1::2]
    zd, _, (cb, sb, ce, se) = _zeta_dot_and_a(theta, eta, xi_dot, p)
    eta_d = zd[..., 1::2]
    beta_d = eta_d + xi_dot[..., 2:3]
    r, d, D = p.r, p.d, p.D
    row_phi = np.stack([sb * beta_d / r, -cb * beta_d / r, -D / r * ce * eta_d], axis=-1)
    row_eta = np.stack([cb * beta_d / d, sb * beta_d / d, D / d * se * eta_d], axis=-1)
    Jd = np.stack([row_phi, row_eta], axis=-2)
    return Jd.reshape((*Jd.shape[:-3], 2 * p.n, 3))


def _inv3_sym(A: np.ndarray) -> np.ndarray:
    """Closed-form inverse of symmetric 3x3 matrices, shape (..., 3, 3)."""
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    e, f, i = A[..., 1, 1], A[..., 1, 2], A[..., 2, 2]
    c00 = e * i - f * f
    c01 = c * f - b * i
    c02 = b * f - c * e
    c11 = a * i - c * c
    c12 = b * c - a * f
    c22 = a * e - b * b
    det = a * c00 + b * c01 + c * c02
    inv = np.stack(
        [
            np.stack([c00, c01, c02], -1),
            np.stack([c01, c11, c12], -1),
            np.stack([c02, c12, c22], -1),
        ],
        -2,
    )
    return inv / det[..., None, None]


def j_pinv(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """J = (Jbar^T Jbar)^-1 Jbar^T with J zeta' = xi', shape (..., 3, 2n) (eq. 3-4)."""
    return _j_of(jbar(xi, zeta, p))


def _j_of(Jb: np.ndarray) -> np.ndarray:
    JtJ = np.swapaxes(Jb, -1, -2) @ Jb
    return _inv3_sym(JtJ) @ np.swapaxes(Jb, -1, -2)


def p_matrices(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """P_i, the Jacobian from chi_i' = (phi_i', eta_i', theta') to (v_Fi, theta'),
    shape (..., n, 3, 3) (eq. 2)."""
    xi, zeta = _check(xi, zeta, p)
    return _p_mats(xi[..., 2], zeta[..., 1::2], p)


def _p_mats(theta, eta, p):
    cb, sb, _, _ = _trig(theta, eta, p)
    z = np.zeros_like(cb)
    o = np.ones_like(cb)
    r, d = p.r, p.d
    rows = [
        np.stack([-r * cb, d * sb, d * sb], -1),
        np.stack([-r * sb, -d * cb, -d * cb], -1),
        np.stack([z, z, o], -1),
    ]
    return np.stack(rows, -2)


def q_matrices(xi: object, p: RobotParams) -> np.ndarray:
    """Q_i, the Jacobian from xi' to (v_Fi, theta'), shape (..., n, 3, 3) (eq. 2)."""
    xi = as_array(xi, "xi", 3)
    return _q_mats(xi[..., 2], p)


def _q_mats(theta, p):
    ang = p.alpha_arr + theta[..., None]
    s, c = np.sin(ang), np.cos(ang)
    z = np.zeros_like(s)
    o = np.ones_like(s)
    rows = [
        np.stack([o, z, -p.D * s], -1),
        np.stack([z, o, p.D * c], -1),
        np.stack([z, z, o], -1),
    ]
    return np.stack(rows, -2)


def jbar_blocks(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """Per-wheel Jbar_i = P_i^-1 Q_i in closed form, shape (..., n, 3, 3) (eq. 2).

    Rows 1-2 are the rows of Jbar for wheel i, row 3 is (0, 0, 1).
    """
    xi, zeta = _check(xi, zeta, p)
    j_phi, j_eta = _jbar_rows(xi[..., 2], zeta[..., 1::2], p)
    e3 = np.broadcast_to(np.array([0.0, 0.0, 1.0]), j_phi.shape)
    return np.stack([j_phi, j_eta, e3], axis=-2)


def _block_diag(blocks: np.ndarray) -> np.ndarray:
    """Block-diagonal matrix from blocks of shape (..., n, a, b) -> (..., n a, n b)."""
    *lead, n, a, b = blocks.shape
    out = np.zeros((*lead, n, a, n, b))
    idx = np.arange(n)
    out[..., idx, :, idx, :] = np.moveaxis(blocks, -3, 0)  # advanced axes go first
    return out.reshape(*lead, n * a, n * b)


def pt_matrix(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """P^T = blockdiag(P_i^T(1:2, :)), shape (..., 2n, 3n) (eq. 6)."""
    P = p_matrices(xi, zeta, p)
    PiT = np.swapaxes(P, -1, -2)[..., :2, :]
    return _block_diag(PiT)


def qt_matrix(xi: object, p: RobotParams) -> np.ndarray:
    """Q^T = [Q_1^T, ..., Q_n^T], shape (..., 3, 3n) (eq. 6)."""
    Q = q_matrices(xi, p)
    QiT = np.swapaxes(Q, -1, -2)  # (..., n, 3, 3)
    return np.concatenate(np.moveaxis(QiT, -3, 0), axis=-1)


def qhat_t(xi: object, p: RobotParams) -> np.ndarray:
    """Q_hat^T = blockdiag(Q_i^T), invertible, shape (..., 3n, 3n) (eq. 9)."""
    Q = q_matrices(xi, p)
    return _block_diag(np.swapaxes(Q, -1, -2))


def qc_t(p: RobotParams) -> np.ndarray:
    """Q_c^T = [1_3, ..., 1_3], constant, shape (3, 3n) (eq. 9)."""
    return np.tile(np.eye(3), (1, p.n))


def pr_m(p: RobotParams) -> np.ndarray:
    """Projection on Im(Q_c) (motion subspace), Q_c (Q_c^T Q_c)^-1 Q_c^T, shape (3n, 3n) (eq. 10).

    Q_c^T Q_c = n 1_3, so this is (1/n) Q_c Q_c^T: the mean over wheels.
    """
    Qc = qc_t(p).T
    return Qc @ Qc.T / p.n


def pr_s(p: RobotParams) -> np.ndarray:
    """Projection on Ker(Q_c^T) (internal-force subspace), 1 - Pr_m, shape (3n, 3n) (eq. 10)."""
    return np.eye(3 * p.n) - pr_m(p)


def null_space_jbar_t(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """Orthonormal basis N of Ker(Jbar^T), shape (..., 2n, 2n - 3).

    Torques N n do not move the body (Jbar^T N = 0); they change only the
    internal force (notes, section 5). Computed by SVD; not a hot-path function.
    """
    return _null_of(jbar(xi, zeta, p))


def _null_of(Jb: np.ndarray) -> np.ndarray:
    U, _, _ = np.linalg.svd(Jb, full_matrices=True)
    return U[..., :, 3:]


def allocation(xi: object, zeta: object, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """(J^T, N) from one Jbar: the min-norm allocation J^T = Jbar (Jbar^T Jbar)^-1
    (..., 2n, 3) (eq. 4) and an orthonormal basis N of Ker(Jbar^T) (..., 2n, 2n - 3);
    equal to ``j_pinv(...)^T`` and :func:`null_space_jbar_t`."""
    Jb = jbar(xi, zeta, p)
    return np.swapaxes(_j_of(Jb), -1, -2), _null_of(Jb)


def _projector_of(Jb: np.ndarray, Jt: np.ndarray) -> np.ndarray:
    """N = 1 - J^T Jbar^T from Jbar (..., 2n, 3) and J^T = Jbar (Jbar^T Jbar)^-1 (..., 2n, 3)."""
    eye = np.eye(Jb.shape[-2])
    return eye - Jt @ np.swapaxes(Jb, -1, -2)


def null_projector(xi: object, zeta: object, p: RobotParams) -> np.ndarray:
    """Orthogonal projector onto Ker(Jbar^T), shape (..., 2n, 2n) (eq. 2-3).

    N = 1 - Jbar (Jbar^T Jbar)^-1 Jbar^T: symmetric, N N = N, Jbar^T N = 0, rank 2n - 3.
    Unlike the SVD basis of :func:`null_space_jbar_t` it is a smooth function of the
    state (Jbar has full column rank everywhere), so a torque-space command u (2n,)
    [N m] gives null-space torques N u that change continuously along a trajectory:
    the parametrisation of the wrench mode (v2) and of the null-space residual mode.
    """
    Jb = jbar(xi, zeta, p)
    return _projector_of(Jb, np.swapaxes(_j_of(Jb), -1, -2))


def smooth_allocation(xi: object, zeta: object, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """(J^T, N) from one Jbar: the min-norm allocation J^T = Jbar (Jbar^T Jbar)^-1
    (..., 2n, 3) (eq. 4) and the projector N onto Ker(Jbar^T) (..., 2n, 2n) of
    :func:`null_projector`. Torques J^T w + N u apply the world-frame wrench w (3,)
    [N, N, N m] to the body and, through N u (u (2n,) [N m]), only internal force."""
    Jb = jbar(xi, zeta, p)
    Jt = np.swapaxes(_j_of(Jb), -1, -2)
    return Jt, _projector_of(Jb, Jt)
