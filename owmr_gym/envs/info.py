"""The info dict: one builder for the single env (one robot) and the vector env (N rows).

The keys and their meaning are documented in :data:`owmr_gym.envs._docs.INFO`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..fullobs import FullObsLayout

__all__ = ["INFO_KEYS", "build_info"]

INFO_KEYS = ("posture_error", "f_cs", "f_cs_norm", "tau", "energy_index", "kinetic_energy",
             "saturation_count", "action_clipped", "reward_posture", "reward_force",
             "reward_energy", "xi", "zeta", "xi_dot", "zeta_dot", "full_obs", "t",
             "termination_reason")  # fmt: skip


def build_info(
    make: Callable[..., Any],
    L: FullObsLayout,
    fo: np.ndarray,
    f_cs: np.ndarray,
    res: np.ndarray,
    cols: Sequence[Any],
    saturated: Any,
    clipped: Any,
    reason: Any,
    t: Any,
) -> Any:
    """``make(**info)`` for one robot or a batch, over arrays of any leading shape.

    fo (..., 15+9n) full observation (layout ``L``), f_cs (..., 3n), res (..., 12) the
    measurement record (columns :data:`owmr_gym.envs.measure.RES`) and ``cols`` its
    columns (``res.tolist()`` for one robot: Python floats; ``res.T`` for a batch:
    (N,) views); saturated, clipped, reason and t as the info holds them (int / str /
    float for one robot, (N,) arrays for a batch). The arrays are views of the step's
    fresh arrays (the env core never writes into an array it has handed out).
    """
    return make(
        posture_error=res[..., :3],
        f_cs=f_cs,
        f_cs_norm=cols[4],
        tau=fo[..., L.tau_prev],
        energy_index=cols[5],
        kinetic_energy=cols[6],
        saturation_count=saturated,
        action_clipped=clipped,
        reward_posture=cols[7],
        reward_force=cols[8],
        reward_energy=cols[9],
        xi=fo[..., L.xi],
        zeta=fo[..., L.zeta],
        xi_dot=fo[..., L.xi_dot],
        zeta_dot=fo[..., L.zeta_dot],
        full_obs=fo,
        t=t,
        termination_reason=reason,
    )
