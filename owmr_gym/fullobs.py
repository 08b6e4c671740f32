"""The full-state observation: what a model-based controller needs, as one flat array.

The environments put it in ``info["full_obs"]`` (and, with
``observation_mode="full"``, return it as the observation), and the reference
controllers' ``predict`` reads it, so a classical controller and an RL agent go
through the same evaluation path.

Layout (world frame), shape (..., 15 + 9n); for n = 3, 42 entries::

    xi (3) | zeta (2n) | xi_dot (3) | zeta_dot (2n) | f (3n) | tau_prev (2n)
    | xi_r (3) | xi_r_dot (3) | xi_r_ddot (3)

``f`` is the interactive force measured at the start of the control period,
before the new torque, i.e. f(s_k, tau_{k-1}); ``tau_prev`` = tau_{k-1} is the
torque that produced it (used by the eq. (7) estimate).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import as_array
from .params import RobotParams

__all__ = ["FullObs", "FullObsLayout", "full_obs_dim", "layout", "pack", "unpack"]

_FIELDS = ("xi", "zeta", "xi_dot", "zeta_dot", "f", "tau_prev", "xi_r", "xi_r_dot", "xi_r_ddot")


def _sizes(n: int) -> tuple[int, ...]:
    return (3, 2 * n, 3, 2 * n, 3 * n, 2 * n, 3, 3, 3)


def full_obs_dim(p: RobotParams) -> int:
    """Length 15 + 9n of the full observation."""
    return sum(_sizes(p.n))


@dataclass(frozen=True)
class FullObsLayout:
    """Where each field sits on the last axis of the flat full observation (slices).

    The one definition of the layout: ``fo[..., layout(n).tau_prev]`` is tau_{k-1}.
    ``state`` = xi | zeta | xi_dot (the plant state, 2n + 6) is contiguous.
    """

    xi: slice
    zeta: slice
    xi_dot: slice
    zeta_dot: slice
    f: slice
    tau_prev: slice
    xi_r: slice
    xi_r_dot: slice
    xi_r_ddot: slice
    state: slice  #: xi | zeta | xi_dot, the plant state (2n + 6,)
    size: int  #: 15 + 9n


def layout(n: int) -> FullObsLayout:
    """The :class:`FullObsLayout` for n wheels."""
    idx = np.cumsum((0, *_sizes(n))).tolist()
    sl = [slice(idx[i], idx[i + 1]) for i in range(len(_FIELDS))]
    return FullObsLayout(*sl, state=slice(0, idx[3]), size=idx[-1])


@dataclass(frozen=True)
class FullObs:
    """Unpacked full observation; each field has the batch axes ``...`` of the array."""

    xi: np.ndarray  #: (..., 3) posture [m, m, rad]
    zeta: np.ndarray  #: (..., 2n) wheel angles [rad]
    xi_dot: np.ndarray  #: (..., 3) body velocity [m/s, m/s, rad/s]
    zeta_dot: np.ndarray  #: (..., 2n) wheel rates [rad/s]
    f: np.ndarray  #: (..., 3n) measured interactive force f(s_k, tau_{k-1})
    tau_prev: np.ndarray  #: (..., 2n) torque of the previous period [N m]
    xi_r: np.ndarray  #: (..., 3) reference posture
    xi_r_dot: np.ndarray  #: (..., 3) reference velocity
    xi_r_ddot: np.ndarray  #: (..., 3) reference acceleration


def pack(fo: FullObs) -> np.ndarray:
    """Flatten a :class:`FullObs` into shape (..., 15 + 9n)."""
    parts = [np.asarray(getattr(fo, k), dtype=float) for k in _FIELDS]
    lead = np.broadcast_shapes(*(a.shape[:-1] for a in parts))
    return np.concatenate([np.broadcast_to(a, lead + a.shape[-1:]) for a in parts], axis=-1)


def unpack(obs: object, p: RobotParams) -> FullObs:
    """Split a full observation (..., 15 + 9n) into a :class:`FullObs` (views).

    Raises ``ValueError`` for a wrong trailing size or NaN/inf.
    """
    a = as_array(obs, "full observation", full_obs_dim(p))
    lay = layout(p.n)
    return FullObs(*(a[..., getattr(lay, k)] for k in _FIELDS))
