"""The residual and wrench action modes through one kernel call per step.

:class:`FusedMap` is what :meth:`EnvCore.fused_step` is for the torque mode: it holds
the fixed arguments of :func:`owmr_gym.envs._mapjit.step_mapped` (``step_mapped_rows``
from ``SIDE_BY_SIDE_MIN`` rows on) and runs one env step of all rows through it, with
the state update. It exists only where the kernel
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

from ..backend import use_threads
from ..fullobs import full_obs_dim
from ._kernels import res_width

__all__ = ["FusedMap", "build"]


class FusedMap:
    """The fixed arguments of the mapped kernel for one core (see :func:`build`)."""

    def __init__(self, core: Any, mode: int, lpar: np.ndarray, lipar: np.ndarray,
                 mpar: np.ndarray, width: int, split: int | None = None) -> None:  # fmt: skip
        from . import _mapjit

        #: a blend: the kernel's integrators are core._ints (this many columns) then
        #: core._ints_b side by side; None: core._ints alone
        self.split = split

        self._jit = _mapjit
        cfg, N, n, p = core.cfg, core.N, core.n, core.p
        self.residual = mode != _mapjit.WRENCH
        D = core.obs_dim if core._default_obs else 0
        self.shapes = ((N, full_obs_dim(p)), (N, 3 * n), (N, res_width(n)), (N, D))
        #: the shape of the integrators after a step, or None: nothing to hand back (the
        #: wrench mode, or a law without integrators: then ``empty`` serves)
        self.new_shape = (N, width) if self.residual and width else None
        prm, fpar, ipar = core._stepper.kernel_args()
        self.fp, self.ip = core._kernel.pack_args(
            fpar, cfg.torque_limit, prm, core._prm, ipar, n, core._flags, mode, lpar, mpar, lipar
        )
        self.empty = np.zeros((N, 0))
        #: the fewest rows stepped side by side (:func:`._mapjit.step_mapped_rows`)
        self.side_by_side = core._kernel.SIDE_BY_SIDE_MIN

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        d["_jit"] = None  # a module does not pickle: reload it
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        from . import _mapjit

        self._jit = _mapjit

    def active(self, core: Any) -> bool:
        """False if a residual controller's ``predict`` was replaced on the object (then
        the general path calls it, as it calls any controller without a law)."""
        if not self.residual:
            return True
        ctrls = (core.ctrl,) if self.split is None else (core.ctrl, core.ctrl_b)
        return not any("predict" in getattr(c, "__dict__", ()) for c in ctrls)

    def _ints(self, core: Any) -> tuple[np.ndarray, np.ndarray]:
        """(the integrators the kernel reads, the array it writes the new ones into: fresh,
        or the same (N, 0) array when there is nothing to write)."""
        if self.split is not None:  # a blend: both laws' integrators side by side
            ints = np.concatenate([core._ints, core._ints_b], axis=1)
            return ints, (np.empty(self.new_shape) if self.new_shape is not None else ints)
        if self.new_shape is not None:
            return core._ints, np.empty(self.new_shape)
        ints = core._ints if self.residual else self.empty
        return ints, ints

    def _keep(self, core: Any, new: np.ndarray) -> None:
        """The integrators after a step back into the core."""
        if self.split is None:
            core._ints = new
        else:
            k = self.split
            core._ints, core._ints_b = new[:, :k], new[:, k:]

    def torques(self, core: Any, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau (N, 2n), action_clipped (N,), saturation_count (N,)) for finite actions
        a (N, A), as :func:`.actions.torques`, by the fused kernel's own map
        (:func:`._mapjit.torques_mapped`); advances the controller's integrators
        (``core._ints``) as the controller's step does. A row whose controller torque is
        not finite gets zero torque and is flagged in ``core._ctrl_bad``."""
        N = core.N
        a = np.ascontiguousarray(a, dtype=np.float64)
        tau = np.empty((N, 2 * core.n))
        cnt = np.zeros((N, 2), np.int64)
        status = np.empty(N, np.int64)
        ints, new = self._ints(core)
        self._jit.torques_mapped(a, core._true_full_obs(), ints, self.fp, self.ip,
                                 core.episode_start, tau, cnt, new, status)  # fmt: skip
        if self.residual:
            self._keep(core, new)
        n_clip, n_sat = cnt[:, 0], cnt[:, 1]
        bad = status != 0
        if bad.any():  # the controller blew up on some robot: zero torque, terminate
            core._ctrl_bad = bad
            tau[bad] = 0.0
            n_sat[bad] = 0
        return tau, n_clip, n_sat

    def step(self, core: Any, a: np.ndarray) -> tuple | None:
        """One step of all rows under actions a (N, A) float64, as :meth:`EnvCore.fused_step`
        (the same tuple); or None, with the state untouched, if a row fails (a non-finite
        action or controller torque, a numerical error, a reference turning non-finite):
        the caller then runs the general path, which raises or terminates the row."""
        if self.residual and (self.split is not None or "predict" in core.ctrl.__dict__):
            if not self.active(core):  # (inlined for one controller)
                return None
        x0 = core._fo  # core._true_full_obs(), inlined: before the reference moves
        if x0 is None:
            x0 = core._true_full_obs()
        if core.tracking and not core._fused_begin():  # (a no-op without a reference)
            return None
        shp = self.shapes
        fo, fcs, res = np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2])
        obs = np.empty(shp[3], np.float32)
        cnt = np.empty((core.N, 2), np.int64)
        if self.split is not None:
            ints, new = self._ints(core)
        elif self.new_shape is not None:  # self._ints(core), inlined
            ints, new = core._ints, np.empty(self.new_shape)
        else:
            ints = new = core._ints if self.residual else self.empty
        kernel = self._jit.step_mapped
        if use_threads(core.N):  # the rows on numba's threads
            kernel = self._jit.step_mapped_parallel
        elif core.N >= self.side_by_side:  # the rows' plant side by side
            kernel = self._jit.step_mapped_rows
        status, ended = kernel(
            a, x0, ints, self.fp, self.ip, core.ref, fo, fcs, obs, res, cnt, new, core.steps,
            core.episode_start,
        )  # fmt: skip
        if not core._fused_end(status, fo, fcs):
            return None
        if self.residual:
            self._keep(core, new)
        return fo, fcs, obs, res, cnt, ended


def build(core: Any) -> FusedMap | None:
    """The :class:`FusedMap` of ``core`` (an EnvCore whose plant the fused kernels can
    step), or None where its mode keeps the general path: the wrench mode's SVD basis
    (v0, v1), a residual controller without a law (or with a per-robot Omega for another
    batch size; a blend: either controller)."""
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

    if cfg.residual_space == "blend":  # two laws per row, one packed block (see _mapjit)
        law_b = core._law_b
        if law_b is None or law_b.rows not in (0, core.N) or core.ctrl_b.dt != core.ctrl.dt:
            return None
        lpar_a, lipar_a = law.kernel_args(core.ctrl.dt)
        lpar_b, lipar_b = law_b.kernel_args(core.ctrl_b.dt)
        lipar_b = lipar_b.copy()
        lipar_b[6:10] += len(lpar_a)  # control_law.LIPAR: o_gain, o_mz, o_omega, o_prm
        mode = _mapjit.RESIDUAL_BLEND
        if cfg.residual_base == "clipped":
            mode += _mapjit.CLIPPED_BASE
        return FusedMap(core, mode, np.concatenate([lpar_a, lpar_b]),
                        np.concatenate([lipar_a, lipar_b]), np.ones(2 * core.n),
                        law.width + law_b.width, split=law.width)  # fmt: skip

    codes = {"full": _mapjit.RESIDUAL_FULL, "null": _mapjit.RESIDUAL_NULL,
             "cap": _mapjit.RESIDUAL_CAP}  # fmt: skip
    mode = codes[cfg.residual_space]
    if cfg.residual_base == "clipped" and mode != _mapjit.RESIDUAL_CAP:  # (no effect on a cap)
        mode += _mapjit.CLIPPED_BASE
    lpar, lipar = law.kernel_args(core.ctrl.dt)
    scale = np.ascontiguousarray(core.action_map.scale, dtype=np.float64)
    return FusedMap(core, mode, lpar, lipar, scale, law.width)
