"""The numbers behind the claims of Section V for one closed-loop run.

Posture error e = xi - xi_r with the orientation wrapped to (-pi, pi]; ||e|| mixes m
and rad as the paper's xi_e. Per-step series (tau, f_cs) are the values over / at the
end of each control period; integrals are sums times dt.

- ``energy_integral``: int tau^T tau dt, the integral of the index (21) [N^2 m^2 s]
- ``f_cs_peak``, ``f_cs_integral``: max_t ||f_cs|| [N], int ||f_cs|| dt [N s]
  (f_cs of eq. 11, all 3n components)
- ``settling_time``: the earliest t after which ||e|| stays within
  :data:`SETTLE_FRACTION` of ||e(0)|| [s] (``None``: not settled within the run)
- ``f_cs_settling_time``: the earliest t after which ||f_cs|| stays below
  :data:`F_CS_SETTLE_FRACTION` of the run's own peak ||f_cs|| [s] (``None``: never)
- ``initial_error``, ``final_error``: ||e(0)||, ||e(T)||; ``rms_error``: sqrt(mean_t ||e||^2);
  ``max_error_second_half``: max ||e|| over [T/2, T] (the bound after the transient)
- ``f_cs_rms_second_half``: sqrt(mean ||f_cs||^2) over the second half [N];
  ``f_cs_bias_second_half``: max_j |mean f_cs,j| / rms f_cs,j over the second half
  (0: the components fluctuate around zero; 1: they hold a constant value)
- ``peak_speed``: max sqrt(x'^2 + y'^2) [m/s]; ``peak_turn_rate``: max |theta'| [rad/s];
  ``peak_torque``: max_k,t |tau_k| [N m]

:func:`friction_use` (issue 14, added to each run by the runner): how much of the run the
rigid plant spends above the friction cone, |F_i| / (mu N_i) > 1 at mu = :data:`CONE_MU`
(``owmr_gym.contact.friction_utilisation``, ``normal_loads``), read on the interactive
force at the end of each control period.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from owmr_gym.contact import friction_utilisation
from owmr_gym.simulate import Trajectory

from ..base import wrap_angle

__all__ = [
    "SETTLE_FRACTION",
    "F_CS_SETTLE_FRACTION",
    "REPORTED",
    "metrics",
    "posture_error",
    "relative_change",
    "settle",
    "CONE_MU",
    "friction_use",
]

CONE_MU = 0.8  #: [-] friction coefficient of the above-cone share (dry concrete, issue 14)

SETTLE_FRACTION = 0.02  #: posture settling band, fraction of ||e(0)||
F_CS_SETTLE_FRACTION = 0.01  #: internal-force settling band, fraction of the run's peak ||f_cs||

#: the metrics every table and the convergence study report
REPORTED = (
    "energy_integral", "f_cs_peak", "f_cs_integral", "settling_time", "f_cs_settling_time",
    "final_error", "rms_error", "max_error_second_half", "f_cs_rms_second_half",
    "f_cs_bias_second_half", "peak_speed", "peak_turn_rate", "peak_torque",
)  # fmt: skip


def posture_error(traj: Trajectory, reference: Any) -> np.ndarray:
    """e(t_k) = xi - xi_r, orientation wrapped, shape (T+1, 3)."""
    try:  # SinusoidalReference broadcasts over an array of times (T+1, 1, 1)
        xr = np.asarray(reference(traj.t[:, None, None])[0], dtype=float)
        if xr.shape != (len(traj.t), 3):
            raise ValueError
    except (ValueError, TypeError):
        xr = np.array([reference(t)[0] for t in traj.t])
    e = traj.xi - xr
    e[:, 2] = wrap_angle(e[:, 2])
    return e


def settle(t: np.ndarray, x: np.ndarray, band: float) -> float | None:
    """Earliest t_k with x_j <= band for all j >= k; None if x ends above the band."""
    above = np.nonzero(x > band)[0]
    if above.size == 0:
        return float(t[0])
    k = above[-1] + 1
    return None if k >= len(t) else float(t[k])


def metrics(traj: Trajectory, reference: Any) -> dict[str, Any]:
    """The numbers of one run (definitions: module doc); ``traj`` unbatched."""
    dt = float(traj.t[1] - traj.t[0])
    e = posture_error(traj, reference)
    en = np.linalg.norm(e, axis=-1)
    fn = traj.f_cs_norm  # at the end of each step, t_1 ... t_T
    half = len(traj.t) // 2
    late = traj.f_cs[half:]
    rms_j = np.sqrt(np.mean(late**2, axis=0))
    bias = np.abs(np.mean(late, axis=0)) / np.maximum(rms_j, 1e-300)
    peak = float(np.max(fn))
    return {
        "duration": float(traj.t[-1]),
        "energy_integral": float(np.sum(traj.energy_index) * dt),
        "f_cs_peak": peak,
        "f_cs_integral": float(np.sum(fn) * dt),
        "settling_time": settle(traj.t, en, SETTLE_FRACTION * en[0]),
        "f_cs_settling_time": settle(traj.t[1:], fn, F_CS_SETTLE_FRACTION * peak),
        "initial_error": float(en[0]),
        "final_error": float(en[-1]),
        "final_error_xyz": [float(v) for v in e[-1]],
        "rms_error": float(np.sqrt(np.mean(en**2))),
        "max_error_second_half": float(np.max(en[half:])),
        "f_cs_rms_second_half": float(np.sqrt(np.mean(np.sum(late**2, axis=-1)))),
        "f_cs_bias_second_half": float(np.max(bias)),
        "peak_speed": float(np.max(np.linalg.norm(traj.xi_dot[:, :2], axis=-1))),
        "peak_turn_rate": float(np.max(np.abs(traj.xi_dot[:, 2]))),
        "peak_torque": float(np.max(np.abs(traj.tau))),
    }


def relative_change(a: float | None, b: float | None) -> float:
    """|a - b| / |b| (b the reference value); 0 if both are None, inf if one is."""
    if a is None or b is None:
        return 0.0 if a is b else math.inf
    return abs(a - b) / max(abs(b), 1e-12)


def friction_use(traj: Trajectory, mu: float = CONE_MU) -> dict[str, Any]:
    """The friction cone on a rigid-plant run: utilisation u_ki = |F_i| / (mu N_i) of
    wheel i at the end of control period k (``traj.f``).

    ``share_periods``: fraction of the periods with some u_ki > 1; ``share_wheel_periods``:
    fraction of the (period, wheel) pairs with u_ki > 1; ``time_above``: share_periods x
    the run's duration [s]; ``peak``: max u_ki; ``first_above``, ``last_above``: the end
    times of the first and last periods above [s] (None: never); ``mu``: the mu used.
    """
    u = friction_utilisation(traj.f, replace(traj.params, mu=float(mu)))  # (T, n)
    above = u > 1.0
    rows = np.nonzero(above.any(axis=-1))[0]
    t_end = traj.t[1:]
    return {
        "mu": float(mu),
        "share_periods": float(above.any(axis=-1).mean()),
        "share_wheel_periods": float(above.mean()),
        "time_above": float(above.any(axis=-1).mean() * traj.t[-1]),
        "peak": float(np.max(u)),
        "first_above": float(t_end[rows[0]]) if rows.size else None,
        "last_above": float(t_end[rows[-1]]) if rows.size else None,
    }
