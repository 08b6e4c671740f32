"""The info dict: one builder for the single env (one robot) and the vector env (N rows).

The keys and their meaning are documented in :data:`owmr_gym.envs._docs.INFO`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from ..fullobs import FullObsLayout
from ._kernels import (
    RES_ENERGY_INDEX,
    RES_F_CS_NORM,
    RES_FRICTION,
    RES_KINETIC_ENERGY,
    RES_POSTURE_ERROR,
    RES_REWARD_ENERGY,
    RES_REWARD_FORCE,
    RES_REWARD_POSTURE,
)

__all__ = ["INFO_KEYS", "InfoIndex", "build_info", "freeze", "info_index"]

INFO_KEYS = ("posture_error", "f_cs", "f_cs_norm", "tau", "energy_index", "kinetic_energy",
             "saturation_count", "action_clipped", "reward_posture", "reward_force",
             "reward_energy", "xi", "zeta", "xi_dot", "zeta_dot", "full_obs", "t",
             "termination_reason", "friction_utilisation", "slip_speed")  # fmt: skip


class InfoIndex(NamedTuple):
    """Index keys into fo / res for one robot (1-D rows) or a batch (leading robot axis):
    precomputed once, so the builder does plain indexing (no ``...``) on the hot path."""

    perr: Any  #: res columns RES_POSTURE_ERROR
    tau: Any
    xi: Any
    zeta: Any
    xi_dot: Any
    zeta_dot: Any
    fu: Any  #: res columns RES_FRICTION... (friction_utilisation)


def info_index(L: FullObsLayout, batch: bool) -> InfoIndex:
    """The :class:`InfoIndex` of full-observation layout ``L``, for a batch or one row."""
    fu = slice(RES_FRICTION, RES_FRICTION + (L.f.stop - L.f.start) // 3)  # n columns
    keys = (RES_POSTURE_ERROR, L.tau_prev, L.xi, L.zeta, L.xi_dot, L.zeta_dot, fu)
    return InfoIndex(*((slice(None), k) if batch else k for k in keys))


def freeze(*arrays: np.ndarray) -> None:
    """Make each array and the array owning its memory read-only, before views of them
    are handed out: the step's full observation, f_cs and measurement record are the env's
    state (or views of it), so a write into an info entry or a full-mode observation would
    change the next step. A write into them now raises ``ValueError: assignment
    destination is read-only``; the env itself never writes into an array it has handed
    out (it copies first), so nothing of its own is affected."""
    for a in arrays:
        a.setflags(write=False)  # (setflags: a fifth of the cost of flags.writeable = )
        b = a.base
        if type(b) is np.ndarray:
            b.setflags(write=False)


def build_info(
    make: Callable[..., Any],
    ix: InfoIndex,
    fo: np.ndarray,
    f_cs: np.ndarray,
    res: np.ndarray,
    cols: Sequence[Any],
    saturated: Any,
    clipped: Any,
    reason: Any,
    t: Any,
    slip_speed: Any,
    measured: Any,
) -> Any:
    """``make(**info)`` for one robot or a batch, over arrays of any leading shape.

    fo (..., 15+9n) full observation (indexed by ``ix``, :func:`info_index`),
    f_cs (..., 3n), res (..., 12 + n) the measurement record (columns ``RES_*`` of
    :mod:`owmr_gym.envs._kernels`, with the friction utilisations) and ``cols`` its
    columns (``res.tolist()`` for one robot: Python floats; ``res.T`` for a batch: (N,)
    views); saturated, clipped, reason and t as the info holds them (int / str / float
    for one robot, (N,) arrays for a batch); slip_speed (..., n) a fresh copy of
    ``EnvCore.slip``; ``measured``
    the measured full observation (``info["full_obs"]``: fo itself unless a sensor
    option is on, :mod:`owmr_gym.envs.sensors`). The arrays
    are views of the step's fresh arrays (the env core never
    writes into an array it has handed out).
    """
    perr, tau, xi, zeta, xi_dot, zeta_dot, fu = ix  # a NamedTuple: one unpack
    return make(
        posture_error=res[perr],
        f_cs=f_cs,
        f_cs_norm=cols[RES_F_CS_NORM],
        tau=fo[tau],
        energy_index=cols[RES_ENERGY_INDEX],
        kinetic_energy=cols[RES_KINETIC_ENERGY],
        saturation_count=saturated,
        action_clipped=clipped,
        reward_posture=cols[RES_REWARD_POSTURE],
        reward_force=cols[RES_REWARD_FORCE],
        reward_energy=cols[RES_REWARD_ENERGY],
        xi=fo[xi],
        zeta=fo[zeta],
        xi_dot=fo[xi_dot],
        zeta_dot=fo[zeta_dot],
        full_obs=measured,
        t=t,
        termination_reason=reason,
        friction_utilisation=res[fu],
        slip_speed=slip_speed,
    )
