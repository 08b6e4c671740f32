"""Inverse-dynamics tracking controller, eq. (17), optionally with the IFC of eq. (19)."""

from __future__ import annotations

import numpy as np

from owmr_gym.control_law import Law
from owmr_gym.fullobs import FullObs
from owmr_gym.kinematics import jbar, jbar_dot
from owmr_gym.params import RobotParams
from owmr_gym.references import paper_trajectory

from .base import Controller
from .gains import IFCGains, InverseDynamicsGains, expand_gain

__all__ = ["InverseDynamics"]


class InverseDynamics(Controller):
    """Inverse dynamics: tau_m = M_zeta zeta0'' with a PID outer loop (eq. 17).

    zeta0'' = Jbar (xi_r'' - Kd xi_e' - Kp xi_e - Ki int xi_e) + Jbar' xi'.

    Eq. (17), with xi_e = xi - xi_r (theta part wrapped if ``wrap_angle``) and
    xi_e' = xi' - xi_r'. The model is eq. (15), M_zeta zeta'' = tau - tau_d: it
    ignores the body mass M_C (notes, section 2), so the PID outer loop does
    the work. The integral of xi_e is the controller state ``"xi_e"`` (..., 3),
    updated by the backward rectangle rule (I_k = I_{k-1} + xi_e,k dt, used in tau_k).
    Jbar, Jbar' and M_zeta use the controller's parameters.

    Args:
        gains: :class:`InverseDynamicsGains` (Section V-B by default).
        reference: default reference of :meth:`as_law` (eq. 22 by default).
        Others (``torque_cap`` included): see :class:`~baselines.base.Controller`.
    """

    def __init__(
        self,
        gains: InverseDynamicsGains | None = None,
        params: RobotParams | None = None,
        ifc: IFCGains | None = None,
        force_source: str = "measured",
        dt: float = 0.01,
        reference: object = None,
        wrap_angle: bool = True,
        torque_cap: object = None,
    ) -> None:
        gains = InverseDynamicsGains() if gains is None else gains
        if not isinstance(gains, InverseDynamicsGains):
            raise ValueError(f"gains must be an InverseDynamicsGains, got {type(gains).__name__}")
        ref = paper_trajectory() if reference is None else reference
        super().__init__(params, ifc, force_source, dt, ref, wrap_angle, torque_cap)
        self.gains = gains
        self._kp = expand_gain(gains.Kp, "Kp", 3)
        self._kd = expand_gain(gains.Kd, "Kd", 3)
        self._ki = expand_gain(gains.Ki, "Ki", 3)

    _LAW = Law.INVDYN

    def _law_gains(self) -> np.ndarray:
        return np.concatenate([self._kp, self._kd, self._ki])  # (Kp, Kd, Ki), 3 each

    def _motion_integrators(self) -> dict[str, int]:
        return {"xi_e": 3}

    def _motion(self, fo: FullObs, dt: float, ints: dict[str, np.ndarray]):
        p = self.params
        xi_e = self._wrap_error(fo.xi, fo.xi_r)
        xi_e_dot = fo.xi_dot - fo.xi_r_dot
        integral = ints["xi_e"] + xi_e * dt
        acc = fo.xi_r_ddot - self._kd * xi_e_dot - self._kp * xi_e - self._ki * integral
        Jb = jbar(fo.xi, fo.zeta, p)
        Jbd_xd = np.einsum("...ij,...j->...i", jbar_dot(fo.xi, fo.zeta, fo.xi_dot, p), fo.xi_dot)
        zeta0_dd = np.einsum("...ij,...j->...i", Jb, acc) + Jbd_xd  # Eq. (17)
        tau_m = p.M_zeta * zeta0_dd  # Eq. (17): tau_m = M_zeta zeta0''
        return tau_m, {"xi_e": integral}
