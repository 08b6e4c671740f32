"""Backend switch between the numpy reference and the numba fast path.

The public plant functions (:func:`owmr_gym.integrate.control_step`,
:func:`~owmr_gym.integrate.plant_step`, :func:`~owmr_gym.integrate.rk4_step`,
:func:`owmr_gym.dynamics.forward_dynamics`,
:func:`~owmr_gym.dynamics.state_derivative`) take a keyword ``backend=``:

``None`` (default)
    use the module setting (below).
``"auto"``
    the numba kernels of :mod:`owmr_gym._jit` when numba imports and
    ``plant="full"``; the numpy reference otherwise.
``"numpy"``
    always the numpy reference (the documentation of the equations).
``"numba"``
    the kernels, for both plants; ``ImportError`` if numba is missing. The
    compact plant's kernel solves eq. (7) by Cholesky and agrees with the
    reference (LAPACK LU) only to eps * cond(A A^T), about 1e-10 relative
    (cond is 5e4-9e5), which is why ``"auto"`` keeps the compact plant on numpy;
    ask for it explicitly (it is about 50x faster for small batches).

The module setting starts from the environment variable ``OWMR_BACKEND``
(``auto`` if unset), read when this module is first imported, and is changed
with :func:`set_backend`. On the full plant both paths agree to 1e-12
(``tests/test_fast.py``); both validate their inputs the same way (``ValueError``) and raise
:class:`~owmr_gym.checks.NumericalError` on blow-up.

Batches can also run on numba's threads: :func:`set_parallel` or
``OWMR_PARALLEL=1`` (default off).

numba is imported, and the kernels compiled (or loaded from the on-disk
cache), only on the first fast call, so ``import owmr_gym`` stays cheap.

Both integration methods (``method="rk4"`` / ``"dop853"``, see
:mod:`owmr_gym.integrate`) have kernels: ``_jit.step_one`` (RK4, one robot),
``_jit.step_one_dop853`` (DOP853, one robot) and ``_jit.step_batch`` /
``step_batch_parallel`` (either, by a method code).

For the lowest per-call overhead (an env calling the plant once per step),
build a :class:`PlantStepper` once: it resolves options, parameters and the
backend up front and keeps only the finiteness checks per call.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .checks import NumericalError, check_choice

__all__ = [
    "BACKENDS",
    "get_backend",
    "set_backend",
    "get_parallel",
    "set_parallel",
    "resolve",
    "numba_available",
    "PlantStepper",
]

BACKENDS = ("auto", "numpy", "numba")
_DIST_CODE = {"none": 0, "deadzone": 1, "eq20-literal": 2}
_PLANT_CODE = {"full": 0, "compact": 1}
_METHOD_CODE = {"rk4": 0, "dop853": 1}

_setting: str = os.environ.get("OWMR_BACKEND", "auto").strip().lower() or "auto"
_parallel: bool = os.environ.get("OWMR_PARALLEL", "0").strip().lower() in ("1", "true", "yes", "on")
PARALLEL_MIN_BATCH = 256  # below this, threads cost more than they save
_jit = None  # the loaded owmr_gym._jit module, once imported
_jit_failed: BaseException | None = None


def set_backend(name: str) -> None:
    """Set the module-wide default backend: ``"auto"``, ``"numpy"`` or ``"numba"``."""
    global _setting
    check_choice(name, "backend", BACKENDS)
    if name == "numba":
        _load(required=True)
    _setting = name


def set_parallel(enabled: bool) -> None:
    """Run batches of >= PARALLEL_MIN_BATCH robots on numba's threads (default off,
    or ``OWMR_PARALLEL=1``). Off by default: on a small shared machine the RL
    learner needs the other cores, and the serial kernel is already far from
    the bottleneck. Results are identical either way (robots are independent);
    the thread count is numba's (``NUMBA_NUM_THREADS``, numba.set_num_threads)."""
    global _parallel
    if not isinstance(enabled, bool):
        raise ValueError(f"set_parallel expects True or False, got {enabled!r}")
    _parallel = enabled


def get_parallel() -> bool:
    """Whether batches run on numba's threads (see :func:`set_parallel`)."""
    return _parallel


def get_backend() -> str:
    """The module-wide default backend (``OWMR_BACKEND`` or the last :func:`set_backend`)."""
    return _setting


def numba_available() -> bool:
    """True if the numba kernels import (this imports numba)."""
    return _load(required=False) is not None


def _load(required: bool):
    global _jit, _jit_failed
    if _jit is None and _jit_failed is None:
        try:
            from . import _jit as mod
        except ImportError as exc:  # numba missing or broken
            _jit_failed = exc
        else:
            _jit = mod
    if _jit is None and required:
        raise ImportError(
            "backend 'numba' needs numba (pip install 'owmr-gym[fast]'); "
            f"importing it failed: {_jit_failed}"
        )
    return _jit


def resolve(backend: str | None, plant: str) -> str:
    """The backend that runs: ``"numba"`` or ``"numpy"`` for ``backend`` and ``plant``."""
    b = _setting if backend is None else backend
    if b not in BACKENDS:
        where = "OWMR_BACKEND" if backend is None else "backend"
        raise ValueError(f"unknown {where} {b!r}; allowed: {', '.join(map(repr, BACKENDS))}")
    if b == "numpy" or (plant != "full" and b == "auto"):
        return "numpy"
    return "numba" if _load(required=(b == "numba")) is not None else "numpy"


_PRM_KEY = "_owmr_jit_prm"
_F64 = np.dtype(np.float64)


def _params(p) -> np.ndarray:
    """Packed parameter vector, cached on the (frozen) RobotParams instance
    the way functools.cached_property caches (in its __dict__)."""
    prm = p.__dict__.get(_PRM_KEY)
    if prm is None:
        prm = _jit.pack_params(p)
        p.__dict__[_PRM_KEY] = prm
    return prm


def _as_float(x):
    """x as a float64 ndarray without a copy when it already is one."""
    if type(x) is np.ndarray and x.dtype == np.float64:
        return x
    return None


def _prepare(s, tau, p, name_s="state", name_tau="tau"):
    """(s2d, tau2d, lead) C-contiguous (B, S), (B, 2n) arrays and the batch shape.

    Shapes are checked here; finiteness is checked by the kernels (cheaply).
    Anything that is not already a float64 ndarray goes through the reference
    validation (owmr_gym.checks.as_array)."""
    from .dynamics import broadcast_batch, check_state, check_torque

    S, nu = p.state_dim, 2 * p.n
    s_ = _as_float(s)
    if s_ is None or s_.ndim == 0 or s_.shape[-1] != S:
        s_ = check_state(s, p, name_s)
    t_ = _as_float(tau)
    if t_ is None or t_.ndim == 0 or t_.shape[-1] != nu:
        t_ = check_torque(tau, p, name_tau)
    s_, t_ = broadcast_batch(s_, t_)
    lead = s_.shape[:-1]
    return np.ascontiguousarray(s_), np.ascontiguousarray(t_), lead


def _raise_bad_input(s, tau, p, name_s="state", name_tau="tau"):
    from .dynamics import check_state, check_torque

    check_state(s, p, name_s)
    check_torque(tau, p, name_tau)
    raise ValueError(f"{name_s} and {name_tau} must be finite (no NaN or inf)")


def _raise_status(st, s, tau, p, name_s="state", name_tau="tau", ctx=None):
    """Raise the error of kernel status ``st``; ctx = (dt, rtol, atol, max_steps) of a
    "dop853" call (for its step-count / step-size messages)."""
    if st == _jit.BAD_INPUT:
        _raise_bad_input(s, tau, p, name_s, name_tau)
    if st == _jit.BLOWUP:
        raise NumericalError(
            "integration blew up (non-finite or |state| > 1e12); the torque or the "
            "step is too large for this state: use more substeps"
        )
    if st in (_jit.MAX_STEPS, _jit.STEP_UNDERFLOW):
        from .integrate import _max_steps_message, _underflow_message

        dt, rtol, atol, max_steps = ctx
        if st == _jit.MAX_STEPS:
            raise NumericalError(_max_steps_message(max_steps, dt, rtol, atol))
        raise NumericalError(_underflow_message(dt, rtol, atol))
    what = "xi_ddot" if st == _jit.BAD_ACCEL else "interactive force f"
    raise NumericalError(
        f"the plant produced a non-finite {what} (numerical blow-up); "
        "reduce the step or the torque, or check the state"
    )


def _period(dt, substeps, dt_name):
    """(h, substeps) after cheap checks; the reference checkers give the messages."""
    if not (type(dt) is float and 0.0 < dt < math.inf):
        from .checks import check_positive

        dt = check_positive(dt, dt_name)
    if not (type(substeps) is int and substeps >= 1):
        from .integrate import _check_substeps

        substeps = _check_substeps(substeps)
    return dt / substeps, substeps


def step(
    s,
    tau,
    p,
    dt,
    substeps,
    disturbance,
    forces,
    *,
    plant="full",
    name_tau="tau",
    dt_name="dt (control period)",
    method="rk4",
    rtol=math.nan,
    atol=math.nan,
    max_steps=0,
):
    """Fast control period: (state, work, f, f_cs, zeta_dot, tau_d) with batch shape.

    Validates dt, substeps, shapes and finiteness (``ValueError``) and raises
    ``NumericalError`` on blow-up, like the reference. Called by
    integrate.control_step / plant_step / rk4_step after the option checks
    (method, rtol, atol, max_steps come validated from there; the last three are
    used by method "dop853" only, which must be given them);
    ``forces`` False leaves f, f_cs, zeta_dot as None."""
    h, substeps = _period(dt, substeps, dt_name)
    dt = float(dt)  # validated by _period (as check_positive does it: float(dt))
    prm = p.__dict__.get(_PRM_KEY)
    if prm is None:
        prm = _params(p)
    n = p.n
    S = 2 * n + 6
    dist = _DIST_CODE[disturbance]
    pc = _PLANT_CODE[plant]
    mc = _METHOD_CODE[method]
    ctx = (dt, rtol, atol, max_steps)
    if _one_robot(s, tau, S, 2 * n):  # the common case of an env: no reshaping at all
        s2, t2 = s, tau
    else:
        s2, t2, lead = _prepare(s, tau, p, "state", name_tau)
    if s2.ndim == 1:
        out, st = _step_one(s2, t2, prm, h, substeps, dist, forces, pc, mc, dt, rtol, atol,
                            max_steps)  # fmt: skip
        if st:
            _raise_status(st, s, tau, p, "state", name_tau, ctx)
    else:
        B = math.prod(lead)
        out = np.empty((B, S + 10 * n + 1))
        cnt = np.zeros((B, 2), dtype=np.int64)
        args = (
            s2.reshape(B, S), t2.reshape(B, 2 * n), prm, h, substeps, dist, forces, pc, mc, dt,
            rtol, atol, max_steps, out, cnt,
        )  # fmt: skip
        if _parallel and B >= PARALLEL_MIN_BATCH:
            status = np.zeros(B, dtype=np.int64)
            _jit.step_batch_parallel(*args, status)
            bad = np.flatnonzero(status)
            st = int(status[bad[0]]) if bad.size else 0
        else:
            st, _row = _jit.step_batch(*args)
        if st:
            _raise_status(st, s, tau, p, "state", name_tau, ctx)
        out = out.reshape((*lead, S + 10 * n + 1))
    return _split_step(out, S, n, forces)


def _step_one(s, tau, prm, h, substeps, dist, forces, pc, mc, dt, rtol, atol, max_steps):
    """One robot's control period by method code ``mc`` (0 RK4, 1 DOP853): (out row, status).
    Two kernels, not one with a method argument: RK4's is the lighter call (_jit.step_one)."""
    if mc == 0:
        return _jit.step_one(s, tau, prm, h, substeps, dist, forces, pc)
    out, st, _cnt = _jit.step_one_dop853(s, tau, prm, dt, h, rtol, atol, max_steps, dist,
                                         forces, pc)  # fmt: skip
    return out, st


def _one_robot(s: object, tau: object, S: int, nu: int) -> bool:
    """True for one robot given as 1-D float64 arrays of the right sizes (any strides):
    the kernel can take them as they are (finiteness is checked inside it)."""
    return (
        type(s) is np.ndarray
        and type(tau) is np.ndarray
        and s.ndim == 1
        and tau.ndim == 1
        and s.dtype == _F64
        and tau.dtype == _F64
        and s.shape[0] == S
        and tau.shape[0] == nu
    )


def _split_step(out, S, n, forces):
    a = S + 3 * n
    b = a + 3 * n
    c = b + 2 * n
    e = c + 2 * n
    state = out[..., :S]
    work = out[..., e]
    tau_d = out[..., c:e]
    if not forces:
        return state, work, None, None, None, tau_d
    return state, work, out[..., S:a], out[..., a:b], out[..., b:c], tau_d


def evaluate(s, tau, p, disturbance, forces, plant="full"):
    """Fast plant evaluation: (ds, zeta_ddot, f, f_c, f_cs, f_cm, tau_d) with batch shape
    (forces False: only ds and tau_d, the rest None)."""
    s2, t2, lead = _prepare(s, tau, p)
    prm = p.__dict__.get(_PRM_KEY)
    if prm is None:
        prm = _params(p)
    n = p.n
    S = 2 * n + 6
    B = math.prod(lead)
    K = S + 16 * n
    out = np.empty((B, K))
    st, _row = _jit.eval_batch(
        s2.reshape(B, S), t2.reshape(B, 2 * n), prm, _DIST_CODE[disturbance], forces,
        _PLANT_CODE[plant], out,
    )  # fmt: skip
    if st:
        _raise_status(st, s, tau, p)
    out = out.reshape((*lead, K))
    a, b, c, d, e = S + 2 * n, S + 5 * n, S + 8 * n, S + 11 * n, S + 14 * n
    ds, tau_d = out[..., :S], out[..., e:]
    if not forces:
        return ds, None, None, None, None, None, tau_d
    return ds, out[..., S:a], out[..., a:b], out[..., b:c], out[..., c:d], out[..., d:e], tau_d


class PlantStepper:
    """``plant_step`` with its options bound once: the lowest-overhead entry point.

    ``stepper = PlantStepper(p, dt, substeps, plant, disturbance, backend=None,
    method="rk4", rtol=DEFAULT_RTOL, atol=None, max_steps=MAX_STEPS_PER_PERIOD)``;
    ``stepper(s, tau)`` returns the same :class:`~owmr_gym.integrate.StepResult`
    as ``plant_step(s, tau, p, dt, substeps, plant, disturbance, method=..., ...)``
    (same errors: ``ValueError`` for a wrong shape or NaN/inf input, ``NumericalError``
    on blow-up). s: (..., 2n+6), tau: (..., 2n) [N m]. See
    :func:`owmr_gym.integrate.control_step` for ``method``, ``rtol``, ``atol``,
    ``max_steps``.
    """

    def __init__(
        self,
        p,
        dt: float,
        substeps: int = 1,
        plant: str = "full",
        disturbance: str = "none",
        *,
        backend: str | None = None,
        method: str = "rk4",
        rtol: float | None = None,
        atol: float | None = None,
        max_steps: int | None = None,
    ) -> None:
        from .dynamics import DISTURBANCES, PLANTS
        from .integrate import (
            DEFAULT_RTOL,
            MAX_STEPS_PER_PERIOD,
            StepResult,
            _check_integration,
            _check_substeps,
            check_positive,
            plant_step,
        )

        self._result, self._plant_step = StepResult, plant_step

        check_choice(plant, "plant", PLANTS)
        check_choice(disturbance, "disturbance", DISTURBANCES)
        self.p = p
        self.dt = check_positive(dt, "dt (control period)")
        self.substeps = _check_substeps(substeps)
        self.plant = plant
        self.disturbance = disturbance
        self.method, self.rtol, self.atol, self.max_steps = _check_integration(
            method,
            DEFAULT_RTOL if rtol is None else rtol,
            atol,
            MAX_STEPS_PER_PERIOD if max_steps is None else max_steps,
        )
        self._opts = {
            "method": self.method,
            "rtol": self.rtol,
            "atol": self.atol,
            "max_steps": self.max_steps,
        }
        self.backend = resolve(backend, plant)
        if self.backend == "numba":
            self._prm = _params(p)
            self._h = self.dt / self.substeps
            self._dist = _DIST_CODE[disturbance]
            self._pc = _PLANT_CODE[plant]
            self._mc = _METHOD_CODE[self.method]
            self._S = p.state_dim
            self._nu = 2 * p.n
            self._ctx = (self.dt, self.rtol, self.atol, self.max_steps)

    def __call__(self, s, tau):
        if self.backend != "numba":
            return self._plant_step(
                s, tau, self.p, self.dt, self.substeps, self.plant, self.disturbance,
                backend="numpy", **self._opts,
            )  # fmt: skip
        if _one_robot(s, tau, self._S, self._nu):  # straight to the kernel, options checked
            out, st = _step_one(
                s, tau, self._prm, self._h, self.substeps, self._dist, True, self._pc, self._mc,
                self.dt, self.rtol, self.atol, self.max_steps,
            )  # fmt: skip
            if st:
                _raise_status(st, s, tau, self.p, ctx=self._ctx)
            return self._result(*_split_step(out, self._S, self.p.n, True))
        return self._result(
            *step(
                s, tau, self.p, self.dt, self.substeps, self.disturbance, True, plant=self.plant,
                **self._opts,
            )
        )  # fmt: skip
