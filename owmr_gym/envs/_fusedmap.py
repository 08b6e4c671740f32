"""The residual and wrench action modes through one kernel call per step.

:class:`FusedMap` is what :meth:`EnvCore.fused_step` is for the torque mode: it holds
the fixed arguments of :func:`owmr_gym.envs._mapjit.step_mapped` and runs one env step
of all rows through it, with the state update. It exists only where the kernel
computes what the general path (:mod:`.actions`, the numpy controller, the plant
stepper) computes, to 1e-12: the numba plant (full, rigid, no sensor option, no
``randomize``), the wrench mode with the projector (v2), and the residual mode with a
controller whose law is data (``law()`` returns an :class:`owmr_gym.control_law.LawSpec`;
other controllers keep the general path). The controller's integrators are the core's
``_ints`` (N, k), in both paths; the episode-start flags zero them.

Importing this module does not import numba; :func:`build` does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..backend import PARALLEL_MIN_BATCH, get_parallel
from ..fullobs import full_obs_dim
from ._kernels import RES_WIDTH

__all__ = ["FusedMap", "build"]


class FusedMap:
    """The fixed arguments of the mapped kernel for one core (see :func:`build`)."""

    def __init__(self, core: Any, mode: int, lpar: np.ndarray, lipar: np.ndarray,
                 mpar: np.ndarray, width: int) -> None:  # fmt: skip
        from . import _mapjit

        self._jit = _mapjit
        cfg, N, n, p = core.cfg, core.N, core.n, core.p
        self.residual = mode != _mapjit.WRENCH
        D = core.obs_dim if core._default_obs else 0
        self.shapes = ((N, full_obs_dim(p)), (N, 3 * n), (N, RES_WIDTH), (N, D), (N, width))
        prm, fpar, ipar = core._stepper.kernel_args()
        ipar = np.concatenate([ipar, np.array([n, core._flags, mode], dtype=np.int64)])
        self.head = (cfg.torque_limit, prm, fpar, ipar, core.xr, core.xrd, core.xrdd, core._prm,
                     lpar, lipar, mpar)  # fmt: skip
        self._empty = np.zeros((N, 0))

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        d["_jit"] = None  # a module does not pickle: reload it
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        from . import _mapjit

        self._jit = _mapjit

    def active(self, core: Any) -> bool:
        """False if the residual controller's ``predict`` was replaced on the object (then
        the general path calls it, as it calls any controller without a law)."""
        return not (self.residual and "predict" in getattr(core.ctrl, "__dict__", ()))

    def torques(self, core: Any, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau (N, 2n), action_clipped (N,), saturation_count (N,)) for finite actions
        a (N, A), as :func:`.actions.torques`, by the fused kernel's own map
        (:func:`._mapjit.torques_mapped`); advances the controller's integrators
        (``core._ints``) as the controller's step does. A row whose controller torque is
        not finite gets zero torque and is flagged in ``core._ctrl_bad``."""
        N = core.N
        a = np.ascontiguousarray(a, dtype=np.float64)
        tau = np.empty((N, 2 * core.n))
        n_clip, n_sat = np.zeros(N, np.int64), np.zeros(N, np.int64)
        status = np.empty(N, np.int64)
        ints = core._ints if self.residual else self._empty
        new = np.empty(self.shapes[4]) if self.residual else self._empty
        fo0 = core.full_obs() if self.residual else core.S
        lim, prm, _fpar, ipar = self.head[:4]
        lpar, lipar, mpar = self.head[8:]
        self._jit.torques_mapped(a, fo0, ints, core.S, lim, prm, ipar, lpar, lipar, mpar,
                                 core.episode_start, tau, n_clip, n_sat, new, status)  # fmt: skip
        if self.residual:
            core._ints = new
        bad = status != 0
        if bad.any():  # the controller blew up on some robot: zero torque, terminate
            core._ctrl_bad = bad
            tau[bad] = 0.0
            n_sat[bad] = 0
        return tau, n_clip, n_sat

    def step(self, core: Any, a: np.ndarray) -> dict[str, Any] | None:
        """One step of all rows under actions a (N, A) float64, as :meth:`EnvCore.step_rows`'
        dict; or None, with the state untouched, if a row fails (a non-finite action or
        controller torque, a numerical error, a reference turning non-finite): the caller
        then runs the general path, which raises or terminates the row."""
        if not self.active(core):
            return None
        fo0 = core._true_full_obs() if self.residual else core.S  # before the reference moves
        if core.tracking:
            core._eval_ref(ahead=1)  # the reference at the end of the period
            if core._ref_bad is not None:  # not finite: the general path terminates the row
                core._eval_ref()
                return None
        shp = self.shapes
        fo, fcs, res = np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2])
        obs = np.empty(shp[3], np.float32)
        n_clip, n_sat = np.empty(core.N, np.int64), np.empty(core.N, np.int64)
        ints = core._ints if self.residual else self._empty
        new = np.empty(shp[4]) if self.residual else self._empty
        kernel = self._jit.step_mapped
        if core.N >= PARALLEL_MIN_BATCH and get_parallel():  # the rows on numba's threads
            kernel = self._jit.step_mapped_parallel
        status, ended = kernel(
            a, fo0, ints, core.S, *self.head, fo, fcs, obs, res, n_clip, n_sat, new, core.steps,
            core.episode_start,
        )  # fmt: skip
        if status:
            if core.tracking:
                core._eval_ref()
            return None
        L = core.lay.fo  # fo = (state | zeta' | f | tau | reference)
        core.S, core.zd, core.f = fo[:, L.state], fo[:, L.zeta_dot], fo[:, L.f]
        core.f_cs, core.tau_prev = fcs, fo[:, L.tau_prev]
        if self.residual:
            core._ints = new
        return {
            "obs": obs if core._default_obs else None, "full_obs": fo, "res": res,
            "reason": core.reasons(res) if ended else None, "action_clipped": n_clip,
            "saturation_count": n_sat, "f_cs": fcs, "slip": core.slip.copy(), "measured": fo,
        }  # fmt: skip


def build(core: Any) -> FusedMap | None:
    """The :class:`FusedMap` of ``core`` (an EnvCore whose plant the fused kernels can
    step), or None where its mode keeps the general path: the wrench mode's SVD basis
    (v0, v1), a residual controller without a law (or with a per-robot Omega for another
    batch size)."""
    cfg = core.cfg
    if cfg.action_mode == "wrench":
        if cfg.null_space == "svd":
            return None
        n = core.n
        mpar = np.concatenate([cfg.wrench_limit, np.full(2 * n, float(cfg.null_limit))])
        from . import _mapjit

        return FusedMap(core, _mapjit.WRENCH, np.zeros(1), np.zeros(10, np.int64), mpar, 0)
    law = core._law
    if cfg.action_mode != "residual" or law is None or law.rows not in (0, core.N):
        return None
    from . import _mapjit

    mode = _mapjit.RESIDUAL_NULL if cfg.residual_space == "null" else _mapjit.RESIDUAL_FULL
    lpar, lipar = law.kernel_args(core.ctrl.dt)
    scale = np.ascontiguousarray(core.action_map.scale, dtype=np.float64)
    return FusedMap(core, mode, lpar, lipar, scale, law.width)
