"""Imperfect sensors (issue 14, item 4): noise on the observed state, noise and a delay on
the measured interactive force. All off by default (the env is then bit-equal to the
ideal one and draws no random numbers).

What a controller or agent measures at step k (the full observation ``fo`` (15+9n,) of
:mod:`owmr_gym.fullobs`, the default observation derived from it, and the f_cs that
``observe_force`` appends):

- the state blocks xi, zeta, xi', zeta' (4n+6 values) plus Gaussian noise of std
  ``obs_noise`` in each block's units [m, m, rad | rad | m/s, m/s, rad/s | rad/s]
  (one number for every entry, or a dict {"xi", "zeta", "xi_dot", "zeta_dot"} -> std);
- the interactive force f of step k - ``force_delay`` (the reset's f before that)
  plus Gaussian noise of std ``force_noise`` per component [N; the third component
  of each wheel, the steering reaction, in N m]; f_cs the delayed f_cs plus the
  internal part (eq. 9-11, linear in f) of the same noise at the true heading;
- the reference blocks and tau_{k-1} exactly.

Reward, termination and every info key but ``full_obs`` use the true values. The noise
is drawn per robot from its own generator (``env.np_random``; per row in the vector
env) at every reset and step, state noise first, in that order, so the same seed
gives the same noise and the vector env equals N single envs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..dynamics import _internal
from ..fullobs import layout

__all__ = ["OBS_NOISE_FIELDS", "Sensors"]

#: the per-field keys of ``obs_noise`` (full-observation blocks)
OBS_NOISE_FIELDS = ("xi", "zeta", "xi_dot", "zeta_dot")


def state_std(obs_noise: float | dict[str, float], n: int) -> np.ndarray | None:
    """The std of every state entry of the full observation, (4n+6,) in the order
    xi, zeta, xi', zeta', or None when all are zero."""
    sizes = {"xi": 3, "zeta": 2 * n, "xi_dot": 3, "zeta_dot": 2 * n}
    if isinstance(obs_noise, dict):
        v = np.concatenate([np.full(sizes[k], obs_noise.get(k, 0.0)) for k in OBS_NOISE_FIELDS])
    else:
        v = np.full(4 * n + 6, float(obs_noise))
    return v if v.any() else None


class Sensors:
    """The measurement of N robots: the force delay line and the noise draws.

    ``active`` is False with the defaults (then nothing here runs). The delay line is a
    (N, k+1, 3n) array per quantity (f and f_cs), newest first, shifted per robot;
    :meth:`measure` returns its oldest entry, the force of k steps back.
    """

    def __init__(self, cfg: Any, N: int) -> None:
        p = cfg.params
        self.n = n = p.n
        self.p = p
        self.std = state_std(cfg.obs_noise, n)
        self.force_std = float(cfg.force_noise)
        self.k = int(cfg.force_delay)
        self.active = self.std is not None or self.force_std > 0.0 or self.k > 0
        L = self.L = layout(n)
        m = 2 * n + 6
        self._state_idx = np.r_[np.arange(m), np.arange(L.zeta_dot.start, L.zeta_dot.stop)]
        self._f = np.zeros((N, self.k + 1, 3 * n))
        self._fcs = np.zeros((N, self.k + 1, 3 * n))

    def measure(
        self,
        rows: np.ndarray | None,
        fo: np.ndarray,
        fcs: np.ndarray,
        rngs: list[np.random.Generator],
        reset: bool,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(measured fo (k, 15+9n), measured f_cs (k, 3n)) of ``rows`` (all if None) from
        their true fo, f_cs; ``reset``: fill the delay line with the current force
        (a reset), else push it. ``rngs``: one generator per robot of the core."""
        rows = np.arange(len(fo)) if rows is None else np.asarray(rows)
        L = self.L
        f = fo[:, L.f]
        if reset:
            self._f[rows] = f[:, None, :]
            self._fcs[rows] = fcs[:, None, :]
        elif self.k:
            self._f[rows, 1:] = self._f[rows, :-1]
            self._fcs[rows, 1:] = self._fcs[rows, :-1]
            self._f[rows, 0], self._fcs[rows, 0] = f, fcs
        else:
            self._f[rows, 0], self._fcs[rows, 0] = f, fcs
        fo_m = fo.copy()
        fo_m[:, L.f] = self._f[rows, self.k]
        fcs_m = self._fcs[rows, self.k].copy()
        n3 = 3 * self.n
        e = np.empty((len(rows), n3)) if self.force_std > 0.0 else None
        for j, i in enumerate(rows.tolist()):  # per robot: its own generator, state noise first
            rng = rngs[i]
            if self.std is not None:
                fo_m[j, self._state_idx] += rng.normal(size=self.std.size) * self.std
            if e is not None:
                e[j] = rng.normal(size=n3)
        if e is not None:
            e *= self.force_std
            fo_m[:, L.f] += e
            fcs_m += _internal(e, fo[:, 2], self.p)[2]  # eq. (9-11), linear in f; all rows at once
        return fo_m, fcs_m
