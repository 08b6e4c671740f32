"""Friction-limited wheel/floor contacts (issue 14): the ``"friction"`` plant, numpy reference.

The rigid plant (:mod:`owmr_gym.dynamics`, ``plant="full"``) imposes no slip,
zeta' = Jbar xi' (eq. 3), however large the ground force it needs. Here the
ground transmits a force inside each wheel's friction cone instead, and the
wheel rates become states.

State (world frame), shape (..., 4n + 6)::

    s = (xi, zeta, xi', zeta')
      = (x, y, theta, phi_1, eta_1, ..., x', y', theta', phi_1', eta_1', ...)

q = (xi, zeta) are the 3 + 2n coordinates of the full plant and K its kinetic
energy with the constant mass matrix (notes, section 1), written with
beta_i' = eta_i' + theta'::

    K = m0 (x'^2 + y'^2)/2 + I0 theta'^2/2 + sum_i (I_wb phi_i'^2 + I_bw beta_i'^2)/2

Contact kinematics. The wheel centre O_i is d ahead of the steering axis F_i
along the heading e_i = (cos beta_i, sin beta_i) (that is what P_i of eq. 2 says:
v_Fi = P_i chi_i' holds when O_i does not slip), and the wheel touches the floor
right under O_i. The velocity of the wheel's material point at the contact, the
slip velocity, is (Eq. 2 with its residual kept)::

    v_i = (Q_i xi' - P_i chi_i')_(1:2) = v_Fi + r phi_i' e_i + d beta_i' e_i^perp     (C1)
    v_Fi = (x' - D sin(alpha_i + theta) theta', y' + D cos(alpha_i + theta) theta'),
    e_i^perp = (-sin beta_i, cos beta_i)

so v_i = 0 for all i is exactly the rigid plant's no-slip constraint (eq. 3).

Friction law (regularised Coulomb, smooth), the ground force on wheel i::

    F_i = -mu N_i v_i / sqrt(|v_i|^2 + v_slip^2)                                      (C2)

|F_i| < mu N_i always; for |v_i| >> v_slip it is Coulomb sliding friction
mu N_i opposing the slip; for |v_i| << v_slip a stiff viscous law with
c = mu N_i / v_slip (the contact "creeps" at |v_i| = v_slip rho / sqrt(1 - rho^2)
to carry a share rho = |F_i| / (mu N_i) of its cone). ``mu`` and ``v_slip`` are
fields of :class:`~owmr_gym.params.RobotParams`. The rigid plant is the limit
mu / v_slip -> infinity (singular perturbation: the slip modes relax at rate
~ c / m_eff); the trajectory difference is measured to shrink like v_slip / mu
(tests/test_contact.py, README).

Normal loads N_i (:func:`normal_loads`): the static share of the weight m0 g
carried by castor i, from force and moment balance about C with the centre of
mass at C, the loads placed at the steering axes F_i (minimum-norm solution for
n > 3; N_i = m0 g / n for evenly spaced wheels). Table I gives no wheel masses:
m0 stands for all the mass the castors carry (as in M_C). NOT modelled: load
transfer under acceleration (it needs the height of the centre of mass, which the
paper does not give), the shift of the contact point by d cos/sin beta_i in the
moment balance (d / D = 7.5 %), rolling resistance and the spin (scrub) torque of
the contact patch about the vertical.

Dynamics (Lagrange with the ground forces as applied forces: the generalised
force of F_i is (dv_i/dq')^T F_i; M is constant so there are no velocity terms)::

    m0 x'' = sum_i F_ix,  m0 y'' = sum_i F_iy                                          (C3)
    I0 theta'' = sum_i D (-sin(alpha_i + theta) F_ix + cos(alpha_i + theta) F_iy) - sum_i u_is
    I_wb phi_i'' = u_ir + r e_i . F_i
    I_bw beta_i'' = u_is + d e_i^perp . F_i,   eta_i'' = beta_i'' - theta''

u = tau - tau_d (eq. 20, :func:`owmr_gym.dynamics.disturbance_torque`). These are
the rows of eq. (5) with the interactive force f_i = (F_ix, F_iy, -u_is): the wheel
assembly has no translational mass in the model, so the horizontal force it
transmits to the body at F_i equals the ground force at its contact, and the
third component is the reaction of the steering motor. The same holds on the
rigid plant, whose f_i(1:2) is the ground force the no-slip constraint needs;
:func:`friction_utilisation` reads it from there.

Energy: dK/dt = zeta'^T u - P_slip with P_slip = sum_i mu N_i |v_i|^2 /
sqrt(|v_i|^2 + v_slip^2) >= 0 (:func:`slip_power`), so over a period the net motor
work = delta K + slip dissipation, and the commanded motor work tau^T delta zeta
= delta K + slip dissipation + tau_d^T delta zeta (the dead-zone loss).

Every function is batch-first (leading axes are batch axes). Functions with a
leading underscore skip validation (the hot path).
"""

from __future__ import annotations

import math

import numpy as np

from ._spec import CONTACTS, DISTURBANCES, broadcast_batch, check_torque
from .checks import as_array, check_choice
from .dynamics import _internal, _tau_d, kinetic_weights
from .kinematics import _zeta_dot_and_a
from .params import RobotParams

__all__ = [
    "CONTACTS",
    "normal_loads",
    "friction_state_dim",
    "to_friction_state",
    "to_rigid_state",
    "slip_velocity",
    "slip_speed",
    "contact_force",
    "slip_power",
    "friction_derivative",
    "friction_forces",
    "friction_kinetic_energy",
    "friction_utilisation",
    "creep_speed",
]

# CONTACTS ("rigid", "friction") is defined in owmr_gym._spec (PlantSpec.contact)


def normal_loads(p: RobotParams) -> np.ndarray:
    """Static normal load N_i on each castor, shape (n,) [N] (module docstring).

    Minimum-norm N with sum_i N_i = m0 g and sum_i N_i (D cos alpha_i, D sin alpha_i) = 0
    (centre of mass at C, body frame). Raises ``ValueError`` if some N_i < 0 (C outside
    the castors' support polygon: the robot would tip).
    """
    cached = p.__dict__.get("_owmr_normal_loads")
    if cached is not None:
        return cached
    a = p.alpha_arr
    A = np.stack([np.ones(p.n), p.D * np.cos(a), p.D * np.sin(a)])  # (3, n)
    b = np.array([p.m0 * p.g, 0.0, 0.0])
    N = np.linalg.lstsq(A, b, rcond=None)[0]
    if np.any(N < -1e-9 * p.m0 * p.g):
        raise ValueError(
            f"the mount angles alpha = {p.mount_angles} put the centre of mass outside the "
            f"castors' support polygon (static normal loads {N.tolist()} N): the friction "
            "plant needs every N_i >= 0"
        )
    N = np.maximum(N, 0.0)
    N.setflags(write=False)
    p.__dict__["_owmr_normal_loads"] = N  # frozen dataclass: cache like cached_property
    return N


def friction_state_dim(p: RobotParams) -> int:
    """Length of the friction plant's state (xi, zeta, xi', zeta'): 4n + 6."""
    return 4 * p.n + 6


def _check_fstate(s: object, p: RobotParams, name: str = "state") -> np.ndarray:
    return as_array(s, name, friction_state_dim(p))


def to_friction_state(s: object, p: RobotParams) -> np.ndarray:
    """Rigid-plant state (..., 2n + 6) -> friction state (..., 4n + 6) with zeta' = Jbar xi'
    (rolling without slip: v_i = 0, F_i = 0)."""
    s = as_array(s, "state", p.state_dim)
    m = 3 + 2 * p.n
    zd = _zeta_dot_and_a(s[..., 2], s[..., 4:m:2], s[..., m:], p)[0]
    return np.concatenate([s, zd], axis=-1)


def to_rigid_state(s: object, p: RobotParams) -> np.ndarray:
    """Friction state (..., 4n + 6) -> (xi, zeta, xi') (..., 2n + 6), dropping zeta'."""
    s = _check_fstate(s, p)
    return s[..., : p.state_dim].copy()


def _slip(s, p):
    """Slip velocity per wheel (vx, vy) (..., n) each, and cos/sin beta_i, cos/sin(alpha_i+theta)
    (Eq. C1)."""
    n = p.n
    m = 3 + 2 * n
    theta, eta = s[..., 2], s[..., 4:m:2]
    xd, yd, td = s[..., m : m + 1], s[..., m + 1 : m + 2], s[..., m + 2 : m + 3]
    phid, etad = s[..., m + 3 :: 2], s[..., m + 4 :: 2]
    ang = p.alpha_arr + theta[..., None]
    ca, sa = np.cos(ang), np.sin(ang)
    b = ang + eta
    cb, sb = np.cos(b), np.sin(b)
    betad = etad + td
    vx = xd - p.D * sa * td + p.r * cb * phid - p.d * sb * betad  # Eq. (C1)
    vy = yd + p.D * ca * td + p.r * sb * phid + p.d * cb * betad
    return vx, vy, cb, sb, ca, sa


def _law(vx, vy, p):
    """(F_x, F_y, g) with F = -g v, g = mu N_i / sqrt(|v|^2 + v_slip^2) (Eq. C2)."""
    g = p.mu * normal_loads(p) / np.sqrt(vx * vx + vy * vy + p.v_slip * p.v_slip)
    return -g * vx, -g * vy, g


def slip_velocity(s: object, p: RobotParams) -> np.ndarray:
    """Slip velocity v_i of each contact (Eq. C1), shape (..., n, 2) [m/s], world frame.

    s: friction state (..., 4n + 6). Zero for all i is the rigid no-slip constraint.
    """
    vx, vy = _slip(_check_fstate(s, p), p)[:2]
    return np.stack([vx, vy], axis=-1)


def slip_speed(s: object, p: RobotParams) -> np.ndarray:
    """|v_i|, shape (..., n) [m/s], of a friction state (..., 4n + 6) (Eq. C1)."""
    vx, vy = _slip(_check_fstate(s, p), p)[:2]
    return np.hypot(vx, vy)


def contact_force(s: object, p: RobotParams) -> np.ndarray:
    """Ground force F_i on each wheel (Eq. C2), shape (..., n, 2) [N], world frame."""
    vx, vy = _slip(_check_fstate(s, p), p)[:2]
    fx, fy, _ = _law(vx, vy, p)
    return np.stack([fx, fy], axis=-1)


def slip_power(s: object, p: RobotParams) -> np.ndarray:
    """Power dissipated by slip, P_slip = -sum_i F_i . v_i >= 0, shape (...) [W]."""
    vx, vy = _slip(_check_fstate(s, p), p)[:2]
    g = _law(vx, vy, p)[2]
    return np.sum(g * (vx * vx + vy * vy), axis=-1)


def _fderiv(s, u, p):
    """ds/dt of the friction plant (..., 4n + 6), the slip power (...) and per-wheel terms
    (F_x, F_y) for net torque u (..., 2n); no validation (Eq. C1-C3)."""
    n = p.n
    m = 3 + 2 * n
    vx, vy, cb, sb, ca, sa = _slip(s, p)
    fx, fy, g = _law(vx, vy, p)
    u_r, u_s = u[..., 0::2], u[..., 1::2]
    xdd = np.sum(fx, axis=-1) / p.m0  # Eq. (C3)
    ydd = np.sum(fy, axis=-1) / p.m0
    tdd = (np.sum(p.D * (ca * fy - sa * fx), axis=-1) - np.sum(u_s, axis=-1)) / p.I0
    phidd = (u_r + p.r * (cb * fx + sb * fy)) / p.I_wb
    betadd = (u_s + p.d * (cb * fy - sb * fx)) / p.I_bw
    etadd = betadd - tdd[..., None]
    zdd = np.stack([phidd, etadd], axis=-1).reshape((*phidd.shape[:-1], 2 * n))
    ds = np.concatenate([s[..., m:], xdd[..., None], ydd[..., None], tdd[..., None], zdd], -1)
    power = np.sum(g * (vx * vx + vy * vy), axis=-1)
    return ds, power, fx, fy


def friction_derivative(
    s: object, tau: object, p: RobotParams, disturbance: str = "none"
) -> np.ndarray:
    """ds/dt = (xi', zeta', xi'', zeta'') of the friction plant, shape (..., 4n + 6) (Eq. C3).

    s: (..., 4n + 6) friction state; tau: (..., 2n) commanded torques [N m]; the
    disturbance tau_d of eq. (20) as in :func:`owmr_gym.dynamics.disturbance_torque`.
    """
    check_choice(disturbance, "disturbance", DISTURBANCES)
    s, tau = _inputs(s, tau, p)
    return _fderiv(s, tau - _tau_d(tau, p, disturbance), p)[0]


def _inputs(s: object, tau: object, p: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """Validated friction state (..., 4n + 6) and torque (..., 2n), batch axes broadcast."""
    return broadcast_batch(_check_fstate(s, p), check_torque(tau, p))


def _interactive(fx, fy, u):
    """f = (F_ix, F_iy, -u_is) per wheel (..., 3n): the friction plant's interactive force."""
    f = np.stack([fx, fy, -u[..., 1::2]], axis=-1)
    return f.reshape((*f.shape[:-2], 3 * fx.shape[-1]))


def friction_forces(
    s: object, tau: object, p: RobotParams, disturbance: str = "none"
) -> tuple[np.ndarray, np.ndarray]:
    """(f, f_cs) of the friction plant at (s, tau), each (..., 3n), in the layout of
    :class:`owmr_gym.dynamics.PlantOutput`: f_i = (F_ix, F_iy, -u_is) at F_i, world frame,
    and its corrected internal part (eq. 9-11)."""
    check_choice(disturbance, "disturbance", DISTURBANCES)
    s, tau = _inputs(s, tau, p)
    u = tau - _tau_d(tau, p, disturbance)
    vx, vy = _slip(s, p)[:2]
    fx, fy, _ = _law(vx, vy, p)
    f = _interactive(fx, fy, u)
    return f, _internal(f, s[..., 2], p)[2]


def friction_kinetic_energy(s: object, p: RobotParams) -> np.ndarray:
    """K of a friction state (..., 4n + 6), shape (...) [J] (module docstring; the same
    weights as :func:`owmr_gym.dynamics.kinetic_weights`)."""
    s = _check_fstate(s, p)
    m = 3 + 2 * p.n
    w = s[..., m:].copy()
    w[..., 4::2] += w[..., 2:3]  # eta_i' -> beta_i' = eta_i' + theta'
    return np.sum(kinetic_weights(p) * w**2, axis=-1)


def friction_utilisation(f: object, p: RobotParams) -> np.ndarray:
    """|F_i| / (mu N_i), shape (..., n) [-], from an interactive force f (..., 3n).

    The horizontal ground force on wheel i is (f_ix, f_iy), the first two components
    of f_i on either plant (module docstring: the wheel has no translational mass, so
    the force it passes to the body at F_i is the force the floor puts on it; f_itau is
    the steering motor's reaction, not a ground force). Above 1 on the rigid plant
    means the no-slip constraint needs more than the floor can give there; below 1
    always on the friction plant (Eq. C2).
    """
    f = as_array(f, "f", 3 * p.n)
    fw = f.reshape((*f.shape[:-1], p.n, 3))
    return np.hypot(fw[..., 0], fw[..., 1]) / (p.mu * normal_loads(p))


def creep_speed(rho: float, p: RobotParams) -> float:
    """Slip speed [m/s] at which the law (C2) carries a share rho in [0, 1) of its cone:
    v_slip rho / sqrt(1 - rho^2)."""
    if not (0.0 <= rho < 1.0):
        raise ValueError(f"rho (share of the friction cone) must be in [0, 1), got {rho!r}")
    return p.v_slip * rho / math.sqrt(1.0 - rho * rho)
