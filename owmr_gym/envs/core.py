"""Batched engine shared by the single environments and the native vector environment.

One :class:`EnvCore` holds N robots (N = 1 for ``gym.make``) and does everything
except the Gymnasium bookkeeping: configuration checks, spaces, reset draws,
action -> torque, the plant step (:func:`owmr_gym.integrate.plant_step`, the one
implementation of the physics), observation, reward, info and the safe set.
The single env and the vector env therefore run literally the same code.

Shapes: N robots, n wheels, A = 2n actions, state (N, 2n+6), torques (N, 2n),
forces (N, 3n). World frame unless a name says ``body``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..backend import PARALLEL_MIN_BATCH, get_parallel
from ..checks import NumericalError, check_choice, check_positive
from ..dynamics import DISTURBANCES, PLANTS, forward_dynamics, kinetic_weights, make_state
from ..fullobs import full_obs_dim
from ..integrate import (
    DEFAULT_RTOL,
    MAX_STEPS_PER_PERIOD,
    METHODS,
    PlantStepper,
    _check_integration,
    _check_substeps,
)
from ..kinematics import allocation
from ..params import RobotParams
from ..references import SinusoidalReference
from ..scenarios import regulation_goal, regulation_start, tracking_reference, tracking_start
from ._kernels import (
    RES_ENERGY_INDEX,
    RES_F_CS_NORM,
    RES_KINETIC_ENERGY,
    RES_POSTURE_ERROR,
    RES_POSTURE_ERROR_NORM,
    RES_REWARD,
    RES_REWARD_ENERGY,
    RES_REWARD_FORCE,
    RES_REWARD_POSTURE,
    RES_REWARDS,
    RES_TERMINATION,
    RES_WIDTH,
    get_kernel,
)
from ._refgen import REFERENCE_KINDS, V_MAX, W_MAX, draw_reference
from .controller import (
    CONTROLLERS,
    check_controller,
    check_controller_kwargs,
    check_ifc,
    make_controller,
)

__all__ = [
    "ACTION_MODES",
    "OBSERVATION_MODES",
    "CONTROLLERS",
    "RESET_OPTIONS",
    "EnvConfig",
    "EnvCore",
    "make_config",
]

ACTION_MODES = ("torque", "wrench", "residual")
OBSERVATION_MODES = ("default", "full")
RESET_OPTIONS = ("scenario", "xi", "zeta", "xi_dot", "reference")
SCENARIOS = ("random", "paper")
#: termination reasons; the index of the safe-set ones is the kernel's code
TERMINATION_REASONS = ("", "position_error", "speed", "yaw_rate")  # + "numerical_error"


@dataclass(frozen=True)
class EnvConfig:
    """Validated environment configuration (the ``gym.make`` keyword arguments)."""

    task: str  # "regulation" | "tracking"
    params: RobotParams
    plant: str
    disturbance: str
    dt: float
    substeps: int
    integrator: str  # "rk4" | "dop853" (owmr_gym.integrate.METHODS)
    rtol: float  # dop853 relative tolerance (atol = ATOL_PER_RTOL * rtol)
    torque_limit: np.ndarray  # (2n,) [N m]
    posture_weight: float
    force_weight: float
    energy_weight: float
    action_mode: str
    controller: str
    ifc: object  # bool or baselines.IFCGains
    controller_kwargs: dict
    residual_scale: float
    wrench_limit: np.ndarray  # (3,) [N, N, N m]
    null_limit: float
    observation_mode: str
    observe_force: bool
    force_obs_limit: float
    max_position_error: float
    max_speed: float
    max_yaw_rate: float
    start_radius: float
    start_offset: float
    reference_kinds: tuple[str, ...]


# Defaults (measured; see the README "Environments" section for the numbers behind them).
DEFAULTS: dict[str, Any] = {
    "params": None,
    "plant": "full",
    "disturbance": "deadzone",
    "dt": 0.02,
    "substeps": 1,  # dop853: first trial step = dt (the step then adapts within the period)
    "integrator": "dop853",
    "rtol": DEFAULT_RTOL,
    "torque_limit": (1.0, 0.5),
    "posture_weight": 1.0,
    "force_weight": 0.01,
    "energy_weight": 0.1,
    "action_mode": "torque",
    "controller": None,
    "ifc": False,
    "controller_kwargs": None,
    "residual_scale": 1.0,
    "wrench_limit": (30.0, 30.0, 6.0),
    "null_limit": 0.5,
    "observation_mode": "default",
    "observe_force": False,
    "force_obs_limit": 500.0,
    "max_position_error": 10.0,
    "max_speed": 3.0,
    "max_yaw_rate": 2.0 * math.pi,
    "start_radius": 2.0,
    "start_offset": 0.5,
    "reference_kinds": REFERENCE_KINDS,
}
_TASK_ONLY = {"regulation": ("reference_kinds", "start_offset"), "tracking": ("start_radius",)}


def valid_kwargs(task: str) -> tuple[str, ...]:
    """Keyword arguments accepted by the env of ``task`` (besides ``render_mode``)."""
    return tuple(k for k in DEFAULTS if k not in _TASK_ONLY[task])


def _bool(v: object, name: str) -> bool:
    if not isinstance(v, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {v!r}")
    return bool(v)


def _vec(v: object, name: str, sizes: dict[int, Any], what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be {what}, got {v!r}") from exc
    if a.size not in sizes:
        raise ValueError(f"{name} must be {what}, got {a.size} values")
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{name} must be finite and > 0, got {a.tolist()}")
    return sizes[a.size](a)


def make_config(task: str, kwargs: dict[str, Any]) -> EnvConfig:
    """Check the env keyword arguments, fill in the defaults; ``ValueError`` says what is wrong."""
    allowed = valid_kwargs(task)
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(
            f"unknown keyword argument(s) {', '.join(map(repr, unknown))} for the {task} env; "
            f"valid ones: render_mode, {', '.join(allowed)}"
        )
    k = {**DEFAULTS, **kwargs}
    p = k["params"] if k["params"] is not None else RobotParams()
    if not isinstance(p, RobotParams):
        raise ValueError(f"params must be an owmr_gym.RobotParams, got {type(p).__name__}")
    n = p.n
    check_choice(k["plant"], "plant", PLANTS)
    check_choice(k["disturbance"], "disturbance", DISTURBANCES)
    check_choice(k["action_mode"], "action_mode", ACTION_MODES)
    check_choice(k["observation_mode"], "observation_mode", OBSERVATION_MODES)
    ctrl = check_controller(k["controller"], task)
    ckw = check_controller_kwargs(k["controller_kwargs"])
    tl = _vec(
        k["torque_limit"],
        "torque_limit",
        {1: lambda a: np.full(2 * n, a[0]), 2: lambda a: np.tile(a, n), 2 * n: lambda a: a},
        f"a positive number [N m], a pair (rolling, steering) or {2 * n} per-motor limits",
    )
    check_choice(k["integrator"], "integrator", METHODS)
    integrator, rtol, _atol, _ = _check_integration(
        k["integrator"], k["rtol"], None, MAX_STEPS_PER_PERIOD
    )
    wl = _vec(k["wrench_limit"], "wrench_limit", {3: lambda a: a}, "three limits (F_x, F_y, M_z)")
    kinds = k["reference_kinds"]
    if isinstance(kinds, str):
        kinds = (kinds,)
    try:
        kinds = tuple(kinds)
    except TypeError:
        raise ValueError(
            f"reference_kinds must be a kind or a sequence of kinds from {REFERENCE_KINDS}, "
            f"got {kinds!r}"
        ) from None
    if not kinds:
        raise ValueError(f"reference_kinds must not be empty; allowed: {REFERENCE_KINDS}")
    for kd in kinds:
        check_choice(kd, "reference kind", REFERENCE_KINDS)
    return EnvConfig(
        task=task,
        params=p,
        plant=k["plant"],
        disturbance=k["disturbance"],
        dt=check_positive(k["dt"], "dt (control period)"),
        substeps=_check_substeps(k["substeps"]),
        integrator=integrator,
        rtol=rtol,
        torque_limit=tl,
        posture_weight=check_positive(k["posture_weight"], "posture_weight", allow_zero=True),
        force_weight=check_positive(k["force_weight"], "force_weight", allow_zero=True),
        energy_weight=check_positive(k["energy_weight"], "energy_weight", allow_zero=True),
        action_mode=k["action_mode"],
        controller=ctrl,
        ifc=check_ifc(k["ifc"]),
        controller_kwargs=ckw,
        residual_scale=check_positive(k["residual_scale"], "residual_scale"),
        wrench_limit=wl,
        null_limit=check_positive(k["null_limit"], "null_limit"),
        observation_mode=k["observation_mode"],
        observe_force=_bool(k["observe_force"], "observe_force"),
        force_obs_limit=check_positive(k["force_obs_limit"], "force_obs_limit"),
        max_position_error=check_positive(k["max_position_error"], "max_position_error"),
        max_speed=check_positive(k["max_speed"], "max_speed"),
        max_yaw_rate=check_positive(k["max_yaw_rate"], "max_yaw_rate"),
        start_radius=check_positive(k["start_radius"], "start_radius", allow_zero=True),
        start_offset=check_positive(k["start_offset"], "start_offset", allow_zero=True),
        reference_kinds=kinds,
    )


class EnvCore:
    """N robots, one batched plant call per step. Not a Gymnasium object itself."""

    def __init__(self, cfg: EnvConfig, num_envs: int) -> None:
        self.cfg = cfg
        self.N = int(num_envs)
        p = self.p = cfg.params
        n = p.n
        self.n = n
        self.nq = 2 * n
        self.m = 3 + 2 * n
        self.tracking = cfg.task == "tracking"
        self.act_dim = 2 * n
        self.ctrl = make_controller(cfg) if cfg.action_mode == "residual" else None
        self._build_obs_bounds()
        self._build_layout()
        self._kernel = get_kernel()
        self._ctrl_bad: np.ndarray | None = None  # rows whose controller torque was not finite
        self._stepper = PlantStepper(
            p, cfg.dt, cfg.substeps, cfg.plant, cfg.disturbance, method=cfg.integrator,
            rtol=cfg.rtol,
        )  # fmt: skip
        #: one kernel call per step (see fused_step): torque mode on the numba plant
        self._fused = (
            self._stepper.backend == "numba"
            and self._kernel is not None
            and cfg.action_mode == "torque"
            and cfg.plant == "full"  # the fused kernel steps the full plant only
        )
        self._default_obs = cfg.observation_mode == "default"
        N = self.N
        self.S = np.zeros((N, p.state_dim))
        self.steps = np.zeros(N, dtype=np.int64)
        self.tau_prev = np.zeros((N, 2 * n))
        self.f = np.zeros((N, 3 * n))
        self.f_cs = np.zeros((N, 3 * n))
        self.zd = np.zeros((N, 2 * n))
        self.refs: list[SinusoidalReference] = [regulation_goal()] * N
        self._ref_cache: list = [None] * N
        self.xr = np.zeros((N, 3))
        self.xrd = np.zeros((N, 3))
        self.xrdd = np.zeros((N, 3))
        self.episode_start = np.ones(N, dtype=bool)
        if self._fused:  # arrays the fused step allocates, and its fixed arguments
            D = self.obs_dim if self._default_obs else 0
            self._fused_shapes = ((N, full_obs_dim(p)), (N, 3 * n), (N, RES_WIDTH), (N, D))
            self._of = slice(self.m + 3 + 2 * n, self.m + 3 + 5 * n)  # f in the fullobs layout
            # xr, xrd, xrdd are only ever written in place, so the tuple stays valid
            prm, fpar, ipar = self._stepper.kernel_args()
            ipar = np.concatenate([ipar, np.array([n, self._flags], dtype=np.int64)])
            self._fused_args = (
                cfg.torque_limit, prm, fpar, ipar, self.xr, self.xrd, self.xrdd, self._prm
            )  # fmt: skip

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_kernel"] = self._kernel is not None  # a module does not pickle: reload it
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        self._kernel = get_kernel() if d["_kernel"] else None

    # ------------------------------------------------------------------ spaces
    def _build_obs_bounds(self) -> None:
        cfg, p, n = self.cfg, self.p, self.n
        if cfg.observation_mode == "full":
            self.obs_dim = full_obs_dim(p)
            self.obs_dtype = np.float64
            # finite bounds: the plant raises NumericalError above |state| = 1e12; forces and
            # torques are finite (a non-finite value terminates the episode)
            big = np.finfo(np.float64).max / 4
            lo = np.full(self.obs_dim, -big)
            self.obs_low, self.obs_high = lo, -lo
            return
        v, w = cfg.max_speed, cfg.max_yaw_rate
        e = cfg.max_position_error
        phi_d = (v + p.D * w) / p.r  # |phi_i'| <= (|v| + D |theta'|)/r inside the safe set
        eta_d = (v + p.D * w) / p.d + w  # |eta_i'| <= (|v| + D |theta'|)/d + |theta'|
        hi = [e, e, 1, 1, v, v, w] + [1.0] * (2 * n) + [phi_d, eta_d] * n
        if self.tracking:
            hi += [2 * V_MAX, 2 * V_MAX, 2 * W_MAX, 2 * V_MAX, 2 * V_MAX, 2 * W_MAX]
        if cfg.observe_force:
            hi += [cfg.force_obs_limit] * (3 * n)
        self.obs_dtype = np.float32
        self.obs_high = np.asarray(hi, dtype=np.float32)
        self.obs_low = -self.obs_high
        self.obs_dim = self.obs_high.size

    # ------------------------------------------------------------------ reset
    def reset_rows(self, rows: np.ndarray, rngs: list[np.random.Generator], opts: dict) -> None:
        """Reset the robots ``rows`` (index array), drawing from ``rngs`` (one per row).

        ``opts``: reset options as returned by :meth:`check_options` (callers validate
        them first, before touching any RNG or state)."""
        p = self.p
        self._own()  # copy on write: earlier infos hold views of these arrays
        for i, rng in zip(rows, rngs, strict=True):
            s0, ref = self._draw(rng, opts)
            self.S[i] = s0
            self.refs[i] = ref
            self._ref_cache[i] = None
        self.steps[rows] = 0
        self.tau_prev[rows] = 0.0
        self.episode_start[rows] = True
        S = self.S[rows]
        out = forward_dynamics(S, self.tau_prev[rows], p, self.cfg.plant, self.cfg.disturbance)
        self.f[rows], self.f_cs[rows], self.zd[rows] = out.f, out.f_cs, out.zeta_dot
        self._eval_ref(rows)

    def _own(self) -> None:
        self.S, self.f, self.f_cs = self.S.copy(), self.f.copy(), self.f_cs.copy()
        self.zd, self.tau_prev, self.steps = self.zd.copy(), self.tau_prev.copy(), self.steps.copy()

    def check_options(self, options: dict | None) -> dict:
        if options is None:
            return {}
        if not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict or None, got {type(options).__name__}")
        allowed = RESET_OPTIONS if self.tracking else RESET_OPTIONS[:-1]
        unknown = sorted(set(options) - set(allowed), key=str)
        if unknown:
            raise ValueError(
                f"unknown reset option(s) {', '.join(map(repr, unknown))}; "
                f"valid ones: {', '.join(allowed)}"
            )
        o = dict(options)
        if "scenario" in o:
            check_choice(o["scenario"], "scenario", SCENARIOS)
        p = self.p
        for key, size in (("xi", 3), ("zeta", 2 * p.n), ("xi_dot", 3)):
            if key in o:
                a = np.asarray(o[key], dtype=float)
                if a.shape != (size,) or not np.all(np.isfinite(a)):
                    raise ValueError(
                        f"reset option {key!r} must be {size} finite numbers, got {o[key]!r}"
                    )
                o[key] = a
        if "reference" in o and not isinstance(o["reference"], SinusoidalReference):
            raise ValueError(
                "reset option 'reference' must be an owmr_gym.references.SinusoidalReference"
            )
        return o

    def _draw(self, rng: np.random.Generator, o: dict) -> tuple[np.ndarray, SinusoidalReference]:
        """Initial state (2n+6,) and reference; every random draw happens, then options override."""
        p, cfg, n = self.p, self.cfg, self.n
        if self.tracking:
            ref = draw_reference(rng, cfg.reference_kinds)
            xr0 = ref(0.0)[0]
            rad = cfg.start_offset * math.sqrt(rng.random())
            ang = rng.uniform(-math.pi, math.pi)
            xi = xr0 + np.array([rad * math.cos(ang), rad * math.sin(ang), 0.0])
            xi[2] += rng.uniform(-cfg.start_offset, cfg.start_offset)
        else:
            ref = regulation_goal()
            rad = cfg.start_radius * math.sqrt(rng.random())
            ang = rng.uniform(-math.pi, math.pi)
            th = rng.uniform(-math.pi, math.pi)
            xi = np.array([rad * math.cos(ang), rad * math.sin(ang), th])
        zeta = rng.uniform(-math.pi, math.pi, 2 * n)
        xi_dot = np.zeros(3)
        if o.get("scenario") == "paper":
            s = regulation_start(p) if not self.tracking else tracking_start(p)
            xi, zeta, xi_dot = s[:3], s[3 : self.m], s[self.m :]
            ref = tracking_reference() if self.tracking else regulation_goal()
        if "reference" in o:
            ref = o["reference"]
        xi = o.get("xi", xi)
        zeta = o.get("zeta", zeta)
        xi_dot = o.get("xi_dot", xi_dot)
        return make_state(xi, zeta, xi_dot, p), ref

    _REF_CHUNK = 256  # reference samples evaluated per call (one vectorised call per chunk)

    def _eval_ref(self, rows: np.ndarray | None = None, ahead: int = 0) -> None:
        """xi_r, xi_r', xi_r'' at t = (steps + ahead) * dt for ``rows``.

        The reference is evaluated a chunk of control periods at a time
        (``ref(t)`` with t of shape (C, 1, 1): the same elementwise arithmetic as
        a scalar call, so the values are identical) and read from the cache.
        """
        if not self.tracking:
            return  # constant goal: xr = goal (0), derivatives 0
        rows = range(self.N) if rows is None else rows
        dt, C = self.cfg.dt, self._REF_CHUNK
        for i in rows:
            k = int(self.steps[i]) + ahead
            c = self._ref_cache[i]
            if c is None or not (c[0] <= k < c[0] + C):
                ts = (np.arange(k, k + C) * dt)[:, None, None]
                c = (k, *self.refs[i](ts))
                self._ref_cache[i] = c
            j = k - c[0]
            self.xr[i], self.xrd[i], self.xrdd[i] = c[1][j], c[2][j], c[3][j]

    # ------------------------------------------------------------------ step
    def check_action(self, a: object, shape: tuple[int, ...], finite: bool = True) -> np.ndarray:
        """``a`` as float64 of exactly ``shape``; ValueError for a wrong shape or NaN/inf."""
        try:
            arr = np.asarray(a, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"action must be a numeric array of shape {shape}, got {type(a).__name__}"
            ) from exc
        if arr.shape != shape:
            raise ValueError(f"action must have shape {shape}, got shape {arr.shape}")
        if finite and not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise ValueError(
                f"action must be finite (no NaN or inf); found {arr[tuple(bad)]} at index {bad}"
            )
        return arr

    @property
    def checks_finite_in_torques(self) -> bool:
        """True when :meth:`torques` itself rejects NaN/inf (the torque-mode kernel)."""
        return self._kernel is not None and self.cfg.action_mode == "torque"

    def torques(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau (N, 2n), action_clipped (N,), saturation_count (N,)) for actions a (N, A).

        Writes no state (a ValueError here leaves the env unchanged)."""
        cfg = self.cfg
        lim = cfg.torque_limit
        mode = cfg.action_mode
        if mode == "torque" and self._kernel is not None:
            tau, n_clip, finite = self._kernel.clip_actions(a, lim)
            if not finite:  # raise naming the entry in the caller's shape (one robot: 1-D)
                self.check_action(*((a[0], a.shape[1:]) if a.shape[0] == 1 else (a, a.shape)))
            return tau, n_clip, n_clip
        ac = np.maximum(np.minimum(a, 1.0), -1.0)  # ufuncs: cheaper than np.clip
        n_clip = np.add.reduce(ac != a, axis=-1, dtype=np.int64)
        if mode == "torque":
            return ac * lim, n_clip, n_clip
        if mode == "wrench":
            S = self.S
            xi, zeta = S[:, :3], S[:, 3 : self.m]
            c, s = np.cos(S[:, 2]), np.sin(S[:, 2])
            wb = ac[:, :3] * cfg.wrench_limit  # body-frame wrench (F_x, F_y, M_z)
            w = np.stack([c * wb[:, 0] - s * wb[:, 1], s * wb[:, 0] + c * wb[:, 1], wb[:, 2]], -1)
            Jt, Nb = allocation(xi, zeta, self.p)  # J^T (N, 2n, 3), Ker(Jbar^T) (N, 2n, 2n-3)
            tau = np.einsum("nij,nj->ni", Jt, w) + np.einsum(
                "nij,nj->ni", Nb, ac[:, 3:] * cfg.null_limit
            )
        else:  # residual
            fo = self.full_obs()
            tau0 = np.asarray(
                self.ctrl.predict(fo, episode_start=self.episode_start.copy())[0], dtype=float
            )
            tau = tau0 + ac * (cfg.residual_scale * lim)
            ok = np.isfinite(tau).all(axis=-1)
            if not ok.all():  # the controller blew up on some robot: zero torque, terminate
                self._ctrl_bad = ~ok
                tau = np.where(ok[:, None], tau, 0.0)
        sat = np.add.reduce(np.abs(tau) > lim, axis=-1, dtype=np.int64)
        return np.maximum(np.minimum(tau, lim), -lim), n_clip, sat

    def full_obs(self) -> np.ndarray:
        """The owmr_gym.fullobs layout (N, 15+9n) at the current step."""
        return np.concatenate(
            [self.S, self.zd, self.f, self.tau_prev, self.xr, self.xrd, self.xrdd], axis=-1
        )

    def _plant(self, S, tau):
        """(state, f, f_cs, zeta_dot) of plant_step(S, tau, p, dt, substeps, plant, disturbance)."""
        r = self._stepper(S, tau)
        return r.state, r.f, r.f_cs, r.zeta_dot

    def step_rows(self, a: np.ndarray, rows: np.ndarray | None = None) -> dict[str, Any]:
        """Advance ``rows`` (all if None) by one control period under actions a (len(rows), A).

        Returns :meth:`_measure`'s dict for those rows plus "action_clipped" and
        "saturation_count" (N,) int arrays. State arrays are replaced, never written
        into once handed out (copy on write).
        """
        all_rows = rows is None
        if all_rows and self._fused:
            out = self._step_fused(a)
            if out is not None:
                return out
            # a bad action or a numerical error: the general path below raises the
            # same ValueError / finds and terminates the failing rows
        if all_rows:
            tau, n_clip, sat = self.torques(a)
            S0 = self.S
        else:
            a_full = np.zeros((self.N, self.act_dim))
            a_full[rows] = a
            tau_all, n_clip, sat = self.torques(a_full)
            tau, n_clip, sat = tau_all[rows], n_clip[rows], sat[rows]
            S0 = self.S[rows]
        bad = None
        if self._ctrl_bad is not None:
            bad = self._ctrl_bad if all_rows else self._ctrl_bad[rows]
            self._ctrl_bad = None
            if not bad.any():
                bad = None
        try:
            S1, f1, fcs1, zd1 = self._plant(S0, tau)
        except NumericalError:
            bad = np.zeros(len(S0), dtype=bool) if bad is None else bad.copy()
            # one robot blew up: step the rows one by one to find which (rare path)
            S1, f1 = S0.copy(), (self.f if all_rows else self.f[rows]).copy()
            fcs1 = (self.f_cs if all_rows else self.f_cs[rows]).copy()
            zd1 = (self.zd if all_rows else self.zd[rows]).copy()
            for j in range(len(S0)):
                try:
                    r = self._plant(S0[j : j + 1], tau[j : j + 1])
                except NumericalError:
                    bad[j] = True
                    continue
                S1[j], f1[j], fcs1[j], zd1[j] = r[0][0], r[1][0], r[2][0], r[3][0]
        if all_rows:
            self.S, self.f, self.f_cs, self.zd, self.tau_prev = S1, f1, fcs1, zd1, tau
            self.steps += 1
            self.episode_start[:] = False
        else:  # copy on write: earlier infos hold views of these arrays
            self._own()
            self.S[rows], self.f[rows], self.f_cs[rows], self.zd[rows] = S1, f1, fcs1, zd1
            self.tau_prev[rows] = tau
            self.steps[rows] += 1
            self.episode_start[rows] = False
        self._eval_ref(rows)
        out = self._measure(rows, tau)
        out["action_clipped"], out["saturation_count"] = n_clip, sat
        if bad is not None:
            out["res"][bad, 11] = -1.0  # numerical error
            if out["reason"] is None:
                out["reason"] = np.full(len(S0), "", dtype=object)
            out["reason"][bad] = "numerical_error"
        return out

    def fused_step(self, a: np.ndarray) -> tuple | None:
        """All rows through ONE kernel call (torque mode, numba plant), with the state
        update: the same numbers as the general path (tests check bit for bit).

        a: (N, 2n) float32 or float64 actions. Returns (fo (N, 15+9n), f_cs (N, 3n),
        obs (N, D) float32, res (N, 12) as :meth:`_measure`, clipped entries (N,),
        number of rows that left the safe set), all fresh arrays; or None, with the
        state untouched, if any row fails (a non-finite action or a numerical error:
        the caller reruns the general path, which raises or terminates the row)."""
        if self.tracking:
            self._eval_ref(ahead=1)  # the reference at the end of the period
        shp = self._fused_shapes
        fo, fcs, res = np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2])
        obs = np.empty(shp[3], np.float32)
        n_clip = np.empty(self.N, np.int64)
        kernel = self._kernel.step_torque
        if self.N >= PARALLEL_MIN_BATCH and get_parallel():  # the rows on numba's threads
            kernel = self._kernel.step_torque_parallel
        status, ended = kernel(
            a, self.S, *self._fused_args, fo, fcs, obs, res, n_clip, self.steps, self.episode_start
        )
        if status:
            if self.tracking:
                self._eval_ref()
            return None
        m, nq = self.m, self.nq  # fo = (state | zeta' | f | tau | reference)
        self.S, self.zd, self.f = fo[:, : m + 3], fo[:, m + 3 : m + 3 + nq], fo[:, self._of]
        self.f_cs, self.tau_prev = fcs, fo[:, self._otau : self._otau + nq]
        return fo, fcs, obs, res, n_clip, ended

    @staticmethod
    def reasons(res: np.ndarray) -> np.ndarray:
        """(N,) object array of termination reasons ("" for none) from the termination
        column of res."""
        reason = np.full(len(res), "", dtype=object)
        code = res[:, RES_TERMINATION]
        for j in np.flatnonzero(code):
            reason[j] = TERMINATION_REASONS[int(code[j])]
        return reason

    def _step_fused(self, a: np.ndarray) -> dict[str, Any] | None:
        """:meth:`fused_step` as a :meth:`step_rows` dict (None if a row failed)."""
        r = self.fused_step(a)
        if r is None:
            return None
        fo, _fcs, obs, res, n_clip, ended = r  # f_cs: the core's (self.f_cs), as step_rows
        return {
            "obs": obs if self._default_obs else None, "full_obs": fo, "res": res,
            "reason": self.reasons(res) if ended else None, "action_clipped": n_clip,
            "saturation_count": n_clip,
        }  # fmt: skip

    def _build_layout(self) -> None:
        """Index plan: the default observation is ONE gather from a pool of computed columns."""
        n, k = self.n, 2 + (2 if self.tracking else 0) + (self.n if self.cfg.observe_force else 0)
        self._nvec = k  # planar world vectors rotated into the body frame
        # pool = [bx (k) | by (k) | sin (2+n) | cos (2+n) | zeta' (2n) | theta', theta_r', theta_r''
        #         | f_cs (3n)]; sin/cos of (theta, theta - theta_r, eta_1..eta_n)
        bx, by = 0, k
        sn, cn = 2 * k, 2 * k + 2 + n
        zd = 2 * k + 4 + 2 * n
        sc = zd + 2 * n  # theta', theta_r', theta_r''
        fc = sc + 3
        idx = [bx, by, sn + 1, cn + 1, bx + 1, by + 1, sc]
        idx += [sn + 2 + i for i in range(n)] + [cn + 2 + i for i in range(n)]
        idx += [zd + i for i in range(2 * n)]
        if self.tracking:
            idx += [bx + 2, by + 2, sc + 1, bx + 3, by + 3, sc + 2]
        if self.cfg.observe_force:
            v0 = 4 if self.tracking else 2
            for i in range(n):  # per wheel: planar part in the body frame, then the moment
                idx += [bx + v0 + i, by + v0 + i, fc + 3 * i + 2]
        self._obs_idx = np.asarray(idx)
        p = self.p
        # kinetic energy weights on w = (x', y', theta', phi_1', beta_1', ..., phi_n', beta_n')
        self._k_w = kinetic_weights(p)
        cfg = self.cfg
        self._lims = np.array([cfg.max_position_error, cfg.max_speed, cfg.max_yaw_rate])
        self._wts = np.array([cfg.posture_weight, cfg.force_weight, cfg.energy_weight])
        # for the kernel: limits, weights, kinetic weights, obs bounds, pool indices
        hi = self.obs_high if cfg.observation_mode == "default" else np.zeros(0)
        idx = self._obs_idx if cfg.observation_mode == "default" else np.zeros(0)
        self._prm = np.concatenate([self._lims, self._wts, self._k_w, hi, idx]).astype(float)
        self._flags = (
            (1 if self.tracking else 0)
            | (2 if cfg.observe_force else 0)
            | (4 if cfg.observation_mode == "default" else 0)
        )
        self._otau = 3 + 2 * n + 3 + 2 * n + 3 * n  # tau_prev in the full observation

    #: columns of the per-row result array ``res`` of :meth:`_measure`
    RES = ("posture_error x", "y", "theta", "posture_error_norm", "f_cs_norm", "energy_index",
           "kinetic_energy", "reward_posture", "reward_force", "reward_energy", "reward",
           "code")  # fmt: skip

    def _measure(self, rows: np.ndarray | None, tau: np.ndarray | None = None) -> dict[str, Any]:
        """Observation, posture error, forces, energy, rewards and safe-set check at the
        current state of ``rows`` (all if None). The step's torques are the full
        observation's tau_prev; ``tau is None`` marks a reset (rewards 0).

        Returns {"obs": (N, D) float32 or None (full mode), "full_obs": (N, 15+9n),
        "res": (N, 12) with columns :attr:`RES` (code: 0 safe, 1 position_error,
        2 speed, 3 yaw_rate, -1 numerical_error; nonzero = terminated),
        "reason": None (nobody terminated) or an (N,) object array of strings}.
        One numba call when available (see :mod:`owmr_gym.envs._kernels`), else numpy.
        """
        fo = self.full_obs() if rows is None else self.full_obs()[rows]
        fcs = self.f_cs if rows is None else self.f_cs[rows]
        N = len(fo)
        default = self.cfg.observation_mode == "default"
        if self._kernel is None:
            obs, res = self._measure_numpy(fo, fcs)
        else:
            obs = np.empty((N, self.obs_dim if default else 0), dtype=np.float32)
            res = np.empty((N, RES_WIDTH))
            self._kernel.measure(fo, fcs, self.n, self._flags, self._prm, obs, res)
        if tau is None:
            res[:, RES_REWARDS] = 0.0  # no step yet: no reward
        reason = self.reasons(res) if res[:, RES_TERMINATION].max() > 0 else None
        return {"obs": obs if default else None, "full_obs": fo, "res": res, "reason": reason}

    def _measure_numpy(self, fo: np.ndarray, fcs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The numpy reference of the numba kernel: (obs (N, D) float32, res (N, 12))."""
        m, n, cfg = self.m, self.n, self.cfg
        N = len(fo)
        S = fo[:, : self.p.state_dim]
        ozd = self.p.state_dim
        zd = fo[:, ozd : ozd + 2 * n]
        tau = fo[:, self._otau : self._otau + 2 * n]
        oxr = self._otau + 2 * n
        xr, xrd, xrdd = fo[:, oxr : oxr + 3], fo[:, oxr + 3 : oxr + 6], fo[:, oxr + 6 : oxr + 9]
        ang = np.empty((N, 2 + n))
        ang[:, 0] = S[:, 2]
        ang[:, 1] = S[:, 2] - xr[:, 2]
        ang[:, 2:] = S[:, 4:m:2]
        sn, cn = np.sin(ang), np.cos(ang)
        V = np.empty((N, self._nvec, 2))  # world-frame planar vectors
        V[:, 0] = S[:, :2] - xr[:, :2]  # position error
        V[:, 1] = S[:, m : m + 2]  # velocity
        if self.tracking:
            V[:, 2] = xrd[:, :2]
            V[:, 3] = xrdd[:, :2]
        if self.cfg.observe_force:
            V[:, self._nvec - n :] = fcs.reshape(N, n, 3)[:, :, :2]
        c, s = cn[:, 0:1], sn[:, 0:1]
        bx = c * V[..., 0] + s * V[..., 1]  # rotated by -theta: body frame
        by = c * V[..., 1] - s * V[..., 0]
        perr = np.empty((N, 3))
        perr[:, :2] = V[:, 0]
        perr[:, 2] = np.arctan2(sn[:, 1], cn[:, 1])  # wrapped to (-pi, pi]
        if cfg.observation_mode == "default":
            pool = np.concatenate(
                [bx, by, sn, cn, zd, S[:, m + 2 :], xrd[:, 2:], xrdd[:, 2:], fcs], axis=-1
            )
            obs = pool[:, self._obs_idx]
            np.minimum(obs, self.obs_high, out=obs)  # ufuncs: cheaper than np.clip
            np.maximum(obs, self.obs_low, out=obs)
            obs = obs.astype(np.float32)
        else:
            obs = np.empty((N, 0), dtype=np.float32)
        res = np.empty((N, RES_WIDTH))
        res[:, RES_POSTURE_ERROR] = perr
        g = np.empty((N, 3))  # safe set: ||position error||, ||(x', y')||, |theta'|
        g[:, 0] = np.hypot(V[:, 0, 0], V[:, 0, 1])
        g[:, 1] = np.hypot(V[:, 1, 0], V[:, 1, 1])
        g[:, 2] = np.abs(S[:, m + 2])
        viol = g > self._lims
        res[:, RES_TERMINATION] = np.where(viol.any(axis=-1), 1 + np.argmax(viol, axis=-1), 0)
        res[:, RES_POSTURE_ERROR_NORM] = np.sqrt(np.add.reduce(perr * perr, axis=-1))
        res[:, RES_F_CS_NORM] = np.sqrt(np.add.reduce(fcs * fcs, axis=-1))
        res[:, RES_ENERGY_INDEX] = np.add.reduce(tau * tau, axis=-1)  # eq. (21): tau^T tau
        w = np.concatenate([S[:, m:], zd], axis=-1)
        w[:, 4::2] += S[:, m + 2 : m + 3]  # eta_i' -> beta_i' = eta_i' + theta'
        # not @: BLAS rounding depends on N
        res[:, RES_KINETIC_ENERGY] = np.add.reduce(w * w * self._k_w, axis=-1)
        res[:, RES_REWARD_POSTURE] = -cfg.posture_weight * res[:, RES_POSTURE_ERROR_NORM]
        res[:, RES_REWARD_FORCE] = -cfg.force_weight * res[:, RES_F_CS_NORM]
        res[:, RES_REWARD_ENERGY] = -cfg.energy_weight * res[:, RES_ENERGY_INDEX]
        res[:, RES_REWARD] = (
            res[:, RES_REWARD_POSTURE] + res[:, RES_REWARD_FORCE] + res[:, RES_REWARD_ENERGY]
        )
        return obs, res

    def reset_measure(self, rows: np.ndarray | None = None) -> dict[str, Any]:
        """Like :meth:`step_rows`' output, for a freshly reset state (no torque yet, rewards 0)."""
        out = self._measure(rows)
        out["res"][:, RES_TERMINATION] = 0.0  # a reset terminates nothing (the next step may)
        out["reason"] = None
        k = len(out["res"])
        out["action_clipped"] = np.zeros(k, dtype=np.int64)
        out["saturation_count"] = np.zeros(k, dtype=np.int64)
        return out
