"""Measurements of the places where the paper leaves a choice open (computed per run).

- **f_cs, eq. (8) or eq. (11).** Eq. (8) splits f = f_m + f_s orthogonally with respect
  to Q^T (f_s the projection of f onto Ker(Q^T)), and eq. (11) calls
  f_cs = Qhat^T f_s "the corrected internal force"; the same sentence then computes
  f_cs = Pr_s f_c = Pr_s Qhat^T f with the constant projector of Q_c^T (eq. 10). The two
  agree only when Qhat^T maps Ker(Q^T) orthogonally, which it does not (Q_i^T has the
  moment arm D); the code uses eq. (11) everywhere (``owmr_gym.dynamics.internal_force``).
  :func:`fcs_eq8` is the other reading; :func:`eq8_vs_eq11` measures the difference.
- **The third component of f_i.** The paper labels it tau_is; with all three rows of
  eq. (5) it comes out as minus the net steering torque, -(tau_is - tau_dis)
  (:func:`steering_reaction` measures the identity on a run).
- **Omega's moment entries.** tau_s = P^T Qhat^-T F_cs uses only the x, y parts of each
  F_cs,i (the third column of P_i^T(1:2, :) is zero and Q_i^-T keeps x, y), so the moment
  entries of Omega (2 in V-A, 10 in V-B) have no effect (:func:`omega_moment_effect`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from owmr_gym.dynamics import disturbance_torque, internal_force
from owmr_gym.kinematics import qhat_t, qt_matrix
from owmr_gym.params import RobotParams
from owmr_gym.simulate import Trajectory

from ..gains import IFCGains
from ..ifc import InternalForceFeedback

__all__ = [
    "fcs_eq8",
    "eq8_vs_eq11",
    "steering_reaction",
    "omega_moment_effect",
    "row_checks",
    "jbar_min_singular",
]


def fcs_eq8(f: np.ndarray, xi: np.ndarray, p: RobotParams) -> np.ndarray:
    """f_cs by eq. (8): Qhat^T f_s, f_s = (1 - Q (Q^T Q)^-1 Q^T) f; f (..., 3n), xi (..., 3)."""
    QT = qt_matrix(xi, p)  # (..., 3, 3n)
    Q = np.swapaxes(QT, -1, -2)
    g = np.linalg.solve(QT @ Q, (QT @ f[..., None]))  # (Q^T Q)^-1 Q^T f
    f_s = f - (Q @ g)[..., 0]  # Eq. (8): the part of f in Ker(Q^T)
    return np.einsum("...ij,...j->...i", qhat_t(xi, p), f_s)


def eq8_vs_eq11(traj: Trajectory, floor: float = 1e-6) -> dict[str, float]:
    """The difference of the two readings of f_cs over a run, d = ||f_cs(8) - f_cs(11)||:
    median and max of d / ||f_cs(11)|| (``median``, ``max``) and of d / ||f_c|| (the whole
    corrected force, ``median_fc``, ``max_fc``) over the samples with ||f_cs(11)|| >
    ``floor`` [N], and their number."""
    xi = traj.xi[1:]  # f, f_cs are at the end of each step
    fc, _, a = internal_force(traj.f, xi, traj.params)
    b = fcs_eq8(traj.f, xi, traj.params)
    na = np.linalg.norm(a, axis=-1)
    keep = na > floor
    d = np.linalg.norm(b - a, axis=-1)[keep]
    if d.size == 0:
        return {"median": 0.0, "max": 0.0, "median_fc": 0.0, "max_fc": 0.0, "samples": 0}
    rel, rel_fc = d / na[keep], d / np.linalg.norm(fc, axis=-1)[keep]
    return {
        "median": float(np.median(rel)), "max": float(np.max(rel)),
        "median_fc": float(np.median(rel_fc)), "max_fc": float(np.max(rel_fc)),
        "samples": int(d.size),
    }  # fmt: skip


def steering_reaction(traj: Trajectory, disturbance: str) -> float:
    """max |f_i3 + (tau_is - tau_dis)| / max |f_i3| over the run (0: f_i3 is exactly minus
    the net steering torque)."""
    net = traj.tau - disturbance_torque(traj.tau, traj.params, disturbance)
    f3 = traj.f[..., 2::3]
    return float(np.max(np.abs(f3 + net[..., 1::2])) / max(np.max(np.abs(f3)), 1e-300))


def omega_moment_effect(traj: Trajectory, gains: IFCGains, samples: int = 64) -> float:
    """max |tau_s(Omega) - tau_s(Omega, moment entries x0 and x100)| / max |tau_s| at
    ``samples`` states of the run, with the run's own running integral of f_cs."""
    p = traj.params
    k = np.unique(np.linspace(1, len(traj.t) - 2, samples).astype(int))
    dt = float(traj.t[1] - traj.t[0])
    integral = np.cumsum(traj.f_cs, axis=0)[k - 1] * dt
    xi, zeta, xd = traj.xi[k], traj.zeta[k], traj.xi_dot[k]
    om = np.asarray(gains.Omega if isinstance(gains.Omega, tuple) else (gains.Omega,) * 3 * p.n)
    om = np.resize(om, 3 * p.n)
    out = []
    for scale in (1.0, 0.0, 100.0):
        o = om.copy()
        o[2::3] *= scale
        ifc = InternalForceFeedback(IFCGains(Omega=tuple(o)), p)
        out.append(ifc.torque(xi, zeta, xd, traj.f[k - 1], traj.tau[k - 1], integral, dt)[0])
    ref = max(float(np.max(np.abs(out[0]))), 1e-300)
    return float(max(np.max(np.abs(o - out[0])) for o in out[1:]) / ref)


def row_checks(plant: str, task: str, controller: str, traj: Trajectory) -> dict[str, Any]:
    """The loose-end numbers of one run and its friction use (:func:`.metrics.friction_use`),
    added to its metrics by the runner."""
    from .metrics import friction_use
    from .runner import TASKS

    out: dict[str, Any] = {
        "friction_use": friction_use(traj),
        "eq8_vs_eq11": eq8_vs_eq11(traj),
        "steering_reaction": steering_reaction(traj, TASKS[task].disturbance),
    }
    if controller.endswith("+ifc"):
        out["omega_moment_effect"] = omega_moment_effect(traj, TASKS[task].ifc())
    return out


def jbar_min_singular(
    ratios: tuple[float, ...] = (0.5, 0.6, 2.0), samples: int = 20000, seed: int = 0
) -> dict[str, float]:
    """Smallest singular value of Jbar over ``samples`` random configurations (heading and
    steering angles uniform) for each castor ratio d/D (Table I otherwise): Property 1
    (d/D <= 1/2) is sufficient, not necessary; ``RobotParams`` rejects only d = D."""
    from dataclasses import replace

    from owmr_gym.kinematics import jbar

    base = RobotParams()
    rng = np.random.default_rng(seed)
    xi = np.zeros((samples, 3))
    xi[:, 2] = rng.uniform(-np.pi, np.pi, samples)
    zeta = np.zeros((samples, 2 * base.n))
    zeta[:, 1::2] = rng.uniform(-np.pi, np.pi, (samples, base.n))
    out = {}
    for r in ratios:
        p = replace(base, d=r * base.D)
        out[f"{r:g}"] = float(np.min(np.linalg.svd(jbar(xi, zeta, p), compute_uv=False)[:, -1]))
    return out
