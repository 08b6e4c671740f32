"""Dynamics of the OWMR (Section III of the paper): two named plants.

State layout (world frame), shape (..., 2n + 6)::

    s = (x, y, theta, phi_1, eta_1, ..., phi_n, eta_n, x', y', theta')

The wheel rates are not state: zeta' = Jbar(s) xi' holds exactly (no slip,
eq. 3). Torques ``tau`` are (tau_1r, tau_1s, ..., tau_nr, tau_ns), shape
(..., 2n) [N m]. Interactive forces ``f`` are (f_1x, f_1y, f_1tau, ...), shape
(..., 3n) [N, N, N m], in the world frame at F_i (Fig. 1b).

Plants (``plant=``):

``"full"`` (default, the simulated plant)
    Eq. (5) with all three rows per wheel (notes, section 1). The steering
    inertia turns with beta_i = alpha_i + eta_i + theta, so the kinetic energy is
    K = xi'^T M_C xi'/2 + sum_i (I_wb phi_i'^2 + I_bw beta_i'^2)/2. With
    j_phi_i, j_eta_i the rows of Jbar and j_beta_i = j_eta_i + e_3 the reduced
    equation is (Lagrange-d'Alembert)::

        M_red xi'' = sum_i j_phi_i (u_ir - I_wb a_phi_i) + j_eta_i u_is - I_bw j_beta_i a_eta_i
        M_red = M_C + sum_i I_wb j_phi_i j_phi_i^T + I_bw j_beta_i j_beta_i^T

    with u = tau - tau_d and a = Jbar' xi'. The interactive force f is then
    unique, P_i^T f_i = [u_i; 0] - M_chi_i chi_i'', and M_C xi'' = Q^T f holds.
    Energy is conserved: dK/dt = zeta'^T u.

``"compact"``
    Eq. (6)-(7) as printed: M_zeta zeta'' = u - P^T f, M_C xi'' = Q^T f, with f
    the minimum-norm solution f = A^+ (u - M_zeta Jbar' xi'),
    A = M_zeta Jbar M_C^-1 Q^T + P^T (2n x 3n). This is the model the paper's
    controllers assume; it is NOT a physical plant (it does not conserve
    energy, notes section 1). Kept as an option and as the controllers' model.
    Eq. (7) prints ``M_zeta J' zeta'``; we use ``M_zeta Jbar' xi'``, the time
    derivative of eq. (3) (notes, section 2).

Disturbance torque (``disturbance=``), eq. (20) with tau_L of Section V:

``"none"``
    tau_d = 0.
``"deadzone"`` (the reading we recommend)
    tau_d = sign(tau) min(|tau|, tau_L), so the net torque is
    u = tau - tau_d = sign(tau) max(|tau| - tau_L, 0): the motor dead zone the
    text describes (|tau| reduced by tau_L, never past zero).
``"eq20-literal"``
    tau_d = -sign(tau) tau_L exactly as printed; with the plant's tau - tau_d
    this ADDS sign(tau) tau_L, the opposite of a dead zone. Kept so the printed
    equation can be simulated; see notes, section 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import backend as _backend
from ._spec import (
    DISTURBANCES,
    PLANTS,
    broadcast_batch,
    check_state,
    check_torque,
    nonfinite_message,
)
from .checks import NumericalError, as_array, check_choice
from .kinematics import (
    _block_diag,
    _inv3_sym,
    _jbar,
    _p_mats,
    _q_mats,
    _wheel_rows,
    _zeta_dot_and_a,
)
from .params import RobotParams

__all__ = [
    "PLANTS",
    "DISTURBANCES",
    "PlantOutput",
    "split_state",
    "make_state",
    "disturbance_torque",
    "state_derivative",
    "forward_dynamics",
    "internal_force",
    "kinetic_energy",
    "kinetic_weights",
    "motor_power",
]

# PLANTS, DISTURBANCES (the option strings) and check_state, check_torque,
# broadcast_batch are defined in owmr_gym._spec, shared with the kernels' dispatch.


def split_state(s: np.ndarray, p: RobotParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Views (xi, zeta, xi_dot) of a state of shape (..., 2n + 6)."""
    m = 3 + 2 * p.n
    return s[..., :3], s[..., 3:m], s[..., m:]


def make_state(xi: object, zeta: object, xi_dot: object, p: RobotParams) -> np.ndarray:
    """Concatenate xi (..., 3), zeta (..., 2n), xi_dot (..., 3) into a state (..., 2n + 6)."""
    xi = as_array(xi, "xi", 3)
    zeta = as_array(zeta, "zeta", 2 * p.n)
    xi_dot = as_array(xi_dot, "xi_dot", 3)
    lead = np.broadcast_shapes(xi.shape[:-1], zeta.shape[:-1], xi_dot.shape[:-1])
    parts = [np.broadcast_to(a, lead + a.shape[-1:]) for a in (xi, zeta, xi_dot)]
    return np.concatenate(parts, axis=-1)


def disturbance_torque(tau: object, p: RobotParams, disturbance: str = "none") -> np.ndarray:
    """Disturbance torque tau_d for commanded torques tau, shape (..., 2n) (eq. 20).

    See the module docstring for the sign conventions of each ``disturbance``.
    """
    check_choice(disturbance, "disturbance", DISTURBANCES)
    tau = check_torque(tau, p)
    return _tau_d(tau, p, disturbance)


def _tau_d(tau, p, disturbance):
    if disturbance == "none":
        return np.zeros_like(tau)
    if disturbance == "deadzone":
        return np.sign(tau) * np.minimum(np.abs(tau), p.tau_L)
    return -np.sign(tau) * p.tau_L  # eq20-literal


# --------------------------------------------------------------------------- #
# Hot path (no validation)
# --------------------------------------------------------------------------- #
def _full_terms(theta, eta, xi_dot, p):
    """Per-wheel rows and bias terms shared by the full-plant functions."""
    zd, a, (cb, sb, ce, se) = _zeta_dot_and_a(theta, eta, xi_dot, p)
    j_phi, j_beta = _wheel_rows(cb, sb, ce, se, p)  # (..., n, 3) each; j_beta = j_eta + e_3
    return zd, a, cb, sb, j_phi, j_beta


def _accel_full(theta, eta, xi_dot, u, p):
    """xi'' of the full plant, shape (..., 3), and the terms reused for f."""
    zd, a, cb, sb, j_phi, j_beta = _full_terms(theta, eta, xi_dot, p)
    a_phi, a_eta = a[..., 0::2], a[..., 1::2]
    u_r, u_s = u[..., 0::2], u[..., 1::2]
    M = (
        p.I_wb * np.einsum("...ni,...nj->...ij", j_phi, j_phi)
        + p.I_bw * np.einsum("...ni,...nj->...ij", j_beta, j_beta)
        + p.M_C
    )
    j_eta = j_beta.copy()
    j_eta[..., 2] -= 1.0
    rhs = (
        np.einsum("...ni,...n->...i", j_phi, u_r - p.I_wb * a_phi)
        + np.einsum("...ni,...n->...i", j_eta, u_s)
        - p.I_bw * np.einsum("...ni,...n->...i", j_beta, a_eta)
    )
    xdd = np.einsum("...ij,...j->...i", _inv3_sym(M), rhs)
    return xdd, (zd, a, cb, sb, j_phi, j_beta)


def _force_full(u, xdd, terms, p):
    """Unique interactive force of the full plant, shape (..., 3n) (eq. 5, rows per wheel)."""
    _zd, a, cb, sb, j_phi, j_beta = terms
    phi_dd = np.einsum("...ni,...i->...n", j_phi, xdd) + a[..., 0::2]
    beta_dd = np.einsum("...ni,...i->...n", j_beta, xdd) + a[..., 1::2]
    b1 = u[..., 0::2] - p.I_wb * phi_dd
    b2 = u[..., 1::2] - p.I_bw * beta_dd
    # P_i^T f_i = (b1, b2, -I_bw beta''), solved in closed form (det P_i = r d)
    fx = -cb * b1 / p.r + sb * b2 / p.d
    fy = -sb * b1 / p.r - cb * b2 / p.d
    ft = -u[..., 1::2]
    f = np.stack([fx, fy, ft], axis=-1)
    return f.reshape((*f.shape[:-2], 3 * p.n))


def _compact_matrices(theta, eta, p):
    """A = M_zeta Jbar M_C^-1 Q^T + P^T (..., 2n, 3n), and Q^T (..., 3, 3n) (eq. 7)."""
    Jb = _jbar(theta, eta, p)
    P = _p_mats(theta, eta, p)
    PT = _block_diag(np.swapaxes(P, -1, -2)[..., :2, :])
    QiT = np.swapaxes(_q_mats(theta, p), -1, -2)  # (..., n, 3, 3)
    QT = np.concatenate(np.moveaxis(QiT, -3, 0), axis=-1)
    MCinv = 1.0 / np.array([p.m0, p.m0, p.I0])
    A = (p.M_zeta[:, None] * Jb) @ (MCinv[:, None] * QT) + PT
    return A, QT


def _compact(theta, eta, xi_dot, u, p):
    """Compact plant: (xi'', f, zeta', a), f the min-norm solution of eq. (7)."""
    zd, a, _ = _zeta_dot_and_a(theta, eta, xi_dot, p)
    A, QT = _compact_matrices(theta, eta, p)
    b = u - p.M_zeta * a
    AAt = A @ np.swapaxes(A, -1, -2)
    y = np.linalg.solve(AAt, b[..., None])[..., 0]
    f = np.einsum("...ji,...j->...i", A, y)  # f = A^T (A A^T)^-1 b
    MCinv = 1.0 / np.array([p.m0, p.m0, p.I0])
    xdd = MCinv * np.einsum("...ij,...j->...i", QT, f)
    return xdd, f, zd, a


def _derivative(s, u, p, plant):
    """ds/dt = (xi', zeta', xi'') for net torque u; no validation (hot path)."""
    m = 3 + 2 * p.n
    theta, eta, xi_dot = s[..., 2], s[..., 4:m:2], s[..., m:]
    if plant == "full":
        xdd, terms = _accel_full(theta, eta, xi_dot, u, p)
        zd = terms[0]
    else:
        xdd, _, zd, _ = _compact(theta, eta, xi_dot, u, p)
    return np.concatenate([xi_dot, zd, xdd], axis=-1), zd


# --------------------------------------------------------------------------- #
# Public, validated API
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class PlantOutput:
    """Everything the plant returns at one (state, torque).

    Attributes (batch axes ``...`` as in the input):
        xi_ddot:   (..., 3)  body acceleration (x'', y'', theta'') [m/s^2, rad/s^2], world frame
        zeta_dot:  (..., 2n) wheel rates Jbar xi' [rad/s]
        zeta_ddot: (..., 2n) wheel accelerations Jbar xi'' + Jbar' xi' [rad/s^2]
        f:         (..., 3n) interactive forces (f_ix, f_iy, f_itau) at F_i, world frame
        f_c:       (..., 3n) corrected interactive force Q_hat^T f (eq. 11)
        f_cm:      (..., 3n) its motion part Pr_m f_c
        f_cs:      (..., 3n) its internal part Pr_s f_c
        tau_d:     (..., 2n) disturbance torque (eq. 20)
    """

    xi_ddot: np.ndarray
    zeta_dot: np.ndarray
    zeta_ddot: np.ndarray
    f: np.ndarray
    f_c: np.ndarray
    f_cm: np.ndarray
    f_cs: np.ndarray
    tau_d: np.ndarray


def state_derivative(
    s: object,
    tau: object,
    p: RobotParams,
    plant: str = "full",
    disturbance: str = "none",
    *,
    backend: str | None = None,
) -> np.ndarray:
    """ds/dt = (xi', zeta', xi'') at state ``s`` (..., 2n+6) under torque ``tau`` (..., 2n).

    ``backend``: see :mod:`owmr_gym.backend` (numba kernels or the numpy reference).
    """
    check_choice(plant, "plant", PLANTS)
    check_choice(disturbance, "disturbance", DISTURBANCES)
    if _backend.resolve(backend, plant) == "numba":
        return _backend.evaluate(s, tau, p, disturbance, False, plant)[0]
    s, tau = broadcast_batch(check_state(s, p), check_torque(tau, p))
    u = tau - _tau_d(tau, p, disturbance)
    with np.errstate(all="ignore"):
        ds = _derivative(s, u, p, plant)[0]
    _check_finite(ds, "state derivative")
    return ds


def forward_dynamics(
    s: object,
    tau: object,
    p: RobotParams,
    plant: str = "full",
    disturbance: str = "none",
    *,
    backend: str | None = None,
) -> PlantOutput:
    """Accelerations and interactive forces of ``plant`` at (s, tau); see :class:`PlantOutput`.

    ``backend``: see :mod:`owmr_gym.backend` (numba kernels or the numpy reference).
    """
    check_choice(plant, "plant", PLANTS)
    check_choice(disturbance, "disturbance", DISTURBANCES)
    if _backend.resolve(backend, plant) == "numba":
        ds, zdd, f, f_c, f_cs, f_cm, tau_d = _backend.evaluate(s, tau, p, disturbance, True, plant)
        m = 3 + 2 * p.n
        return PlantOutput(ds[..., m:], ds[..., 3:m], zdd, f, f_c, f_cm, f_cs, tau_d)
    s, tau = broadcast_batch(check_state(s, p), check_torque(tau, p))
    tau_d = _tau_d(tau, p, disturbance)
    u = tau - tau_d
    m = 3 + 2 * p.n
    theta, eta, xi_dot = s[..., 2], s[..., 4:m:2], s[..., m:]
    with np.errstate(all="ignore"):
        if plant == "full":
            xdd, terms = _accel_full(theta, eta, xi_dot, u, p)
            f = _force_full(u, xdd, terms, p)
            zd, a = terms[0], terms[1]
        else:
            xdd, f, zd, a = _compact(theta, eta, xi_dot, u, p)
        zdd = np.einsum("...ij,...j->...i", _jbar(theta, eta, p), xdd) + a
        f_c, f_cm, f_cs = _internal(f, theta, p)
    _check_finite(xdd, "xi_ddot")
    _check_finite(f, "interactive force f")
    return PlantOutput(xdd, zd, zdd, f, f_c, f_cm, f_cs, tau_d)


def _internal(f, theta, p):
    """(f_c, f_cm, f_cs) from f (..., 3n) and theta (...) (eq. 9-11), closed form."""
    n = p.n
    fw = f.reshape((*f.shape[:-1], n, 3))
    ang = p.alpha_arr + theta[..., None]
    # Q_i^T f_i: the wheel's force as a wrench about C
    tz = fw[..., 2] - p.D * np.sin(ang) * fw[..., 0] + p.D * np.cos(ang) * fw[..., 1]
    fc = np.stack([fw[..., 0], fw[..., 1], tz], axis=-1)
    fcm = np.broadcast_to(fc.mean(axis=-2, keepdims=True), fc.shape)  # Pr_m = Q_c Q_c^T / n
    fcs = fc - fcm
    shape = f.shape
    return fc.reshape(shape), np.ascontiguousarray(fcm).reshape(shape), fcs.reshape(shape)


def internal_force(
    f: object, xi: object, p: RobotParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decompose f (..., 3n) into (f_c, f_cm, f_cs), each (..., 3n) (eq. 9-11).

    f_c = Q_hat^T f, f_cm = Pr_m f_c in Im(Q_c), f_cs = Pr_s f_c in Ker(Q_c^T).
    """
    f = as_array(f, "f", 3 * p.n)
    xi = as_array(xi, "xi", 3)
    return _internal(f, xi[..., 2], p)


def kinetic_energy(s: object, p: RobotParams) -> np.ndarray:
    """K = xi'^T M_C xi'/2 + sum_i (I_wb phi_i'^2 + I_bw beta_i'^2)/2, shape (...) [J].

    beta_i' = eta_i' + theta' (the steering inertia turns with the body too).
    """
    s = check_state(s, p)
    return _kinetic(s, p)


def kinetic_weights(p: RobotParams) -> np.ndarray:
    """Weights k, shape (3 + 2n,), of the kinetic energy K = sum_j k_j w_j^2.

    w = (x', y', theta', phi_1', beta_1', ..., phi_n', beta_n') with
    beta_i' = eta_i' + theta', and k = (m0, m0, I0, I_wb, I_bw, ...) / 2.

    The one definition of the kinetic energy (eq. 5, K_C + sum_i K_chi_i); code that
    has zeta' already (the envs' compiled bookkeeping) uses these weights.
    """
    return np.concatenate([[p.m0, p.m0, p.I0], p.M_zeta]) / 2.0


def _kinetic(s, p):
    m = 3 + 2 * p.n
    xi_dot = s[..., m:]
    zd = _zeta_dot_and_a(s[..., 2], s[..., 4:m:2], xi_dot, p)[0]
    w = np.concatenate([xi_dot, zd], axis=-1)
    w[..., 4::2] += xi_dot[..., 2:3]  # eta_i' -> beta_i' = eta_i' + theta'
    return np.sum(kinetic_weights(p) * w**2, axis=-1)


def motor_power(s: object, tau: object, p: RobotParams, disturbance: str = "none") -> np.ndarray:
    """Net motor power zeta'^T (tau - tau_d), shape (...) [W]; equals dK/dt on the full plant."""
    s, tau = broadcast_batch(check_state(s, p), check_torque(tau, p))
    check_choice(disturbance, "disturbance", DISTURBANCES)
    m = 3 + 2 * p.n
    zd = _zeta_dot_and_a(s[..., 2], s[..., 4:m:2], s[..., m:], p)[0]
    return np.sum(zd * (tau - _tau_d(tau, p, disturbance)), axis=-1)


def _check_finite(x: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(x)):
        raise NumericalError(nonfinite_message(what))
