"""Posture references xi_r(t) with closed-form derivatives.

Every reference here is a sum of sinusoids per axis,
``xi_r(t) = c + sum_k a_k sin(w_k t + phi_k)``, which covers the paper's
trajectory (22), circles and figure-eights. The derivatives are exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .checks import as_array

__all__ = ["KERNEL_MAX_TERMS", "SinusoidalReference", "paper_trajectory", "constant_reference"]

#: the most sinusoids per axis whose samples the compiled twin of ``__call__``
#: (:mod:`owmr_gym._jit_reference`) gives bit for bit: ``numpy.sum`` adds fewer than 8
#: terms in order from +0.0, 8 or more pairwise
KERNEL_MAX_TERMS = 7


@dataclass(frozen=True)
class SinusoidalReference:
    """xi_r(t) = offset + sum_k amp[:, k] sin(freq[:, k] t + phase[:, k]), world frame.

    offset: (3,) [m, m, rad]; amp, freq, phase: (3, K) [m or rad, rad/s, rad].
    """

    offset: np.ndarray
    amp: np.ndarray
    freq: np.ndarray
    phase: np.ndarray

    def __post_init__(self) -> None:
        off = as_array(self.offset, "offset", 3)
        if off.shape != (3,):
            raise ValueError(f"offset must have shape (3,), got {off.shape}")
        amp = np.atleast_2d(as_array(self.amp, "amp", ()))
        freq = np.atleast_2d(as_array(self.freq, "freq", ()))
        phase = np.atleast_2d(as_array(self.phase, "phase", ()))
        for name, a in (("amp", amp), ("freq", freq), ("phase", phase)):
            if a.ndim != 2 or a.shape[0] != 3:
                raise ValueError(f"{name} must have shape (3, K), got {a.shape}")
        if not (amp.shape == freq.shape == phase.shape):
            raise ValueError(
                f"amp, freq and phase must have the same shape (3, K), got "
                f"{amp.shape}, {freq.shape}, {phase.shape}"
            )
        object.__setattr__(self, "offset", off)
        object.__setattr__(self, "amp", amp)
        object.__setattr__(self, "freq", freq)
        object.__setattr__(self, "phase", phase)

    @classmethod
    def _unchecked(cls, offset: np.ndarray, amp: np.ndarray, freq: np.ndarray,
                   phase: np.ndarray) -> SinusoidalReference:  # fmt: skip
        """The reference of float64 arrays offset (3,), amp, freq, phase (3, K) that the
        caller made (the envs' random draws), without the checks of ``__init__``."""
        r = object.__new__(cls)
        for name, a in (("offset", offset), ("amp", amp), ("freq", freq), ("phase", phase)):
            object.__setattr__(r, name, a)
        return r

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xi_r, xi_r', xi_r'') at time t [s], each shape (3,)."""
        arg = self.freq * t + self.phase
        s, c = np.sin(arg), np.cos(arg)
        xr = self.offset + np.sum(self.amp * s, axis=-1)
        xr_d = np.sum(self.amp * self.freq * c, axis=-1)
        xr_dd = -np.sum(self.amp * self.freq**2 * s, axis=-1)
        return xr, xr_d, xr_dd


def paper_trajectory() -> SinusoidalReference:
    """Eq. (22): x = 4 + 4 sin(t/40), y = 3 + 3 sin(t/20), theta = pi + pi sin(t/40)."""
    return SinusoidalReference(
        offset=np.array([4.0, 3.0, math.pi]),
        amp=np.array([[4.0], [3.0], [math.pi]]),
        freq=np.array([[1 / 40], [1 / 20], [1 / 40]]),
        phase=np.zeros((3, 1)),
    )


def constant_reference(xi_r: object) -> SinusoidalReference:
    """A constant posture xi_r (3,) as a reference (regulation)."""
    return SinusoidalReference(
        offset=as_array(xi_r, "xi_r", 3),
        amp=np.zeros((3, 1)),
        freq=np.zeros((3, 1)),
        phase=np.zeros((3, 1)),
    )
