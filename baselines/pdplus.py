"""PD+ posture regulator, eq. (13), optionally with the IFC of eq. (19)."""

from __future__ import annotations

import numpy as np

from owmr_gym.control_law import Law
from owmr_gym.fullobs import FullObs
from owmr_gym.kinematics import j_pinv
from owmr_gym.params import RobotParams

from .base import Controller
from .gains import IFCGains, PDPlusGains, expand_gain

__all__ = ["PDPlus"]


class PDPlus(Controller):
    """tau_m = -J^T (Kp xi_e + Kd xi') - G zeta',  xi_e = xi - xi_r  (eq. 13).

    J = (Jbar^T Jbar)^-1 Jbar^T (3 x 2n) from :func:`owmr_gym.kinematics.j_pinv`
    with the controller's parameters; zeta' is the measured wheel rate
    (``FullObs.zeta_dot``). The goal is the observation's ``xi_r`` (xi_r' and
    xi_r'' are ignored: this is a regulator); ``goal`` is only the default
    reference of :meth:`as_law`. Stateless without IFC.

    Args:
        gains: :class:`PDPlusGains` (Section V-A by default).
        goal: default constant goal posture (3,) for :meth:`as_law` (Section V-A: 0).
        Others (``torque_cap`` included): see :class:`~baselines.base.Controller`.
    """

    def __init__(
        self,
        gains: PDPlusGains | None = None,
        params: RobotParams | None = None,
        ifc: IFCGains | None = None,
        force_source: str = "measured",
        goal: object = (0.0, 0.0, 0.0),
        dt: float = 0.01,
        reference: object = None,
        wrap_angle: bool = True,
        torque_cap: object = None,
    ) -> None:
        gains = PDPlusGains() if gains is None else gains
        if not isinstance(gains, PDPlusGains):
            raise ValueError(f"gains must be a PDPlusGains, got {type(gains).__name__}")
        super().__init__(params, ifc, force_source, dt, goal if reference is None else reference,
                         wrap_angle, torque_cap)  # fmt: skip
        self.gains = gains
        n2 = 2 * self.params.n
        self._kp = expand_gain(gains.Kp, "Kp", 3)
        self._kd = expand_gain(gains.Kd, "Kd", 3)
        self._g = expand_gain(gains.G, "G", n2)

    _LAW = Law.PDPLUS

    def _law_gains(self) -> np.ndarray:
        return np.concatenate([self._kp, self._kd, self._g])  # (Kp 3, Kd 3, G 2n)

    def _motion(self, fo: FullObs, dt: float, ints: dict[str, np.ndarray]):
        xi_e = self._wrap_error(fo.xi, fo.xi_r)
        Jt = np.swapaxes(j_pinv(fo.xi, fo.zeta, self.params), -1, -2)  # J^T, (..., 2n, 3)
        v = self._kp * xi_e + self._kd * fo.xi_dot
        tau_m = -np.einsum("...ij,...j->...i", Jt, v) - self._g * fo.zeta_dot  # Eq. (13)
        return tau_m, {}
