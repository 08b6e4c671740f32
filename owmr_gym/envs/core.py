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

from ..checks import NumericalError, check_choice, check_positive
from ..dynamics import DISTURBANCES, PLANTS, _kinetic, forward_dynamics, make_state
from ..fullobs import full_obs_dim
from ..integrate import _check_substeps, plant_step
from ..kinematics import j_pinv, null_space_jbar_t
from ..params import RobotParams
from ..references import SinusoidalReference
from ..scenarios import regulation_goal, regulation_start, tracking_reference, tracking_start
from ._refgen import REFERENCE_KINDS, V_MAX, W_MAX, draw_reference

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
CONTROLLERS = ("pdplus", "inverse_dynamics")
RESET_OPTIONS = ("scenario", "xi", "zeta", "xi_dot", "reference")
SCENARIOS = ("random", "paper")
#: [m, rad, m/s] |state| above this leaves the safe set (keeps the "full" observation finite)
STATE_BOUND = 1.0e6
TERMINATION_REASONS = (
    "numerical_error",
    "position_error",
    "speed",
    "yaw_rate",
    "state_bound",
)


@dataclass(frozen=True)
class EnvConfig:
    """Validated environment configuration (the ``gym.make`` keyword arguments)."""

    task: str  # "regulation" | "tracking"
    params: RobotParams
    plant: str
    disturbance: str
    dt: float
    substeps: int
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
    "substeps": 4,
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
    ctrl = k["controller"]
    if ctrl is None:
        ctrl = "pdplus" if task == "regulation" else "inverse_dynamics"
    check_choice(ctrl, "controller", CONTROLLERS)
    ckw = k["controller_kwargs"] or {}
    if not isinstance(ckw, dict):
        raise ValueError(f"controller_kwargs must be a dict or None, got {type(ckw).__name__}")
    for bad in ("params", "ifc", "dt"):
        if bad in ckw:
            raise ValueError(
                f"controller_kwargs must not contain {bad!r}; the env sets it "
                "(use the env's params=, ifc= and dt= keywords)"
            )
    tl = _vec(
        k["torque_limit"],
        "torque_limit",
        {1: lambda a: np.full(2 * n, a[0]), 2: lambda a: np.tile(a, n), 2 * n: lambda a: a},
        f"a positive number [N m], a pair (rolling, steering) or {2 * n} per-motor limits",
    )
    wl = _vec(k["wrench_limit"], "wrench_limit", {3: lambda a: a}, "three limits (F_x, F_y, M_z)")
    kinds = k["reference_kinds"]
    if isinstance(kinds, str):
        kinds = (kinds,)
    kinds = tuple(kinds)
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
        torque_limit=tl,
        posture_weight=check_positive(k["posture_weight"], "posture_weight", allow_zero=True),
        force_weight=check_positive(k["force_weight"], "force_weight", allow_zero=True),
        energy_weight=check_positive(k["energy_weight"], "energy_weight", allow_zero=True),
        action_mode=k["action_mode"],
        controller=ctrl,
        ifc=k["ifc"] if not isinstance(k["ifc"], bool | np.bool_) else bool(k["ifc"]),
        controller_kwargs=dict(ckw),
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


def make_controller(cfg: EnvConfig):
    """The residual mode's reference controller (baselines imported lazily)."""
    try:
        import baselines
    except ImportError as exc:  # pragma: no cover - baselines ship with the package
        raise ValueError(
            "action_mode='residual' needs the reference controllers (package 'baselines')"
        ) from exc
    ifc = cfg.ifc
    if ifc is True:  # the paper's Omega for the task (Section V-A or V-B)
        ifc = (
            baselines.IFCGains.regulation()
            if cfg.task == "regulation"
            else baselines.IFCGains.tracking()
        )
    elif ifc is False:
        ifc = None
    elif not isinstance(ifc, baselines.IFCGains):
        raise ValueError(f"ifc must be True, False or a baselines.IFCGains, got {ifc!r}")
    cls = baselines.PDPlus if cfg.controller == "pdplus" else baselines.InverseDynamics
    return cls(params=cfg.params, ifc=ifc, dt=cfg.dt, **cfg.controller_kwargs)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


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
        N = self.N
        self.S = np.zeros((N, p.state_dim))
        self.steps = np.zeros(N, dtype=np.int64)
        self.tau_prev = np.zeros((N, 2 * n))
        self.f = np.zeros((N, 3 * n))
        self.f_cs = np.zeros((N, 3 * n))
        self.zd = np.zeros((N, 2 * n))
        self.refs: list[SinusoidalReference] = [regulation_goal()] * N
        self.xr = np.zeros((N, 3))
        self.xrd = np.zeros((N, 3))
        self.xrdd = np.zeros((N, 3))
        self.episode_start = np.ones(N, dtype=bool)
        self.obs = np.zeros((N, self.obs_dim), dtype=self.obs_dtype)

    # ------------------------------------------------------------------ spaces
    def _build_obs_bounds(self) -> None:
        cfg, p, n = self.cfg, self.p, self.n
        if cfg.observation_mode == "full":
            self.obs_dim = full_obs_dim(p)
            self.obs_dtype = np.float64
            # finite bounds: the safe set keeps |state| <= STATE_BOUND; forces and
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
    def reset_rows(
        self, rows: np.ndarray, rngs: list[np.random.Generator], options: dict | None
    ) -> None:
        """Reset the robots ``rows`` (index array), drawing from ``rngs`` (one per row)."""
        opts = self.check_options(options)
        p = self.p
        for i, rng in zip(rows, rngs, strict=True):
            s0, ref = self._draw(rng, opts)
            self.S[i] = s0
            self.refs[i] = ref
        self.steps[rows] = 0
        self.tau_prev[rows] = 0.0
        self.episode_start[rows] = True
        S = self.S[rows]
        out = forward_dynamics(S, self.tau_prev[rows], p, self.cfg.plant, self.cfg.disturbance)
        self.f[rows], self.f_cs[rows], self.zd[rows] = out.f, out.f_cs, out.zeta_dot
        self._eval_ref(rows)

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

    def _eval_ref(self, rows: np.ndarray | None = None) -> None:
        if not self.tracking:
            return  # constant goal: xr = goal (0), derivatives 0
        rows = range(self.N) if rows is None else rows
        dt = self.cfg.dt
        for i in rows:
            self.xr[i], self.xrd[i], self.xrdd[i] = self.refs[i](self.steps[i] * dt)

    # ------------------------------------------------------------------ step
    def check_action(self, a: object, shape: tuple[int, ...]) -> np.ndarray:
        try:
            arr = np.asarray(a, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(
                f"action must be a numeric array of shape {shape}, got {type(a).__name__}"
            ) from exc
        if arr.shape != shape:
            raise ValueError(f"action must have shape {shape}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            bad = np.argwhere(~np.isfinite(arr))[0].tolist()
            raise ValueError(
                f"action must be finite (no NaN or inf); found {arr[tuple(bad)]} at index {bad}"
            )
        return arr

    def torques(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau (N, 2n), action_clipped (N,), saturation_count (N,)) for actions a (N, A)."""
        cfg = self.cfg
        ac = np.clip(a, -1.0, 1.0)
        n_clip = np.count_nonzero(ac != a, axis=-1)
        lim = cfg.torque_limit
        mode = cfg.action_mode
        if mode == "torque":
            return ac * lim, n_clip, n_clip
        if mode == "wrench":
            S = self.S
            xi, zeta = S[:, :3], S[:, 3 : self.m]
            c, s = np.cos(S[:, 2]), np.sin(S[:, 2])
            wb = ac[:, :3] * cfg.wrench_limit  # body-frame wrench (F_x, F_y, M_z)
            w = np.stack([c * wb[:, 0] - s * wb[:, 1], s * wb[:, 0] + c * wb[:, 1], wb[:, 2]], -1)
            Jt = np.swapaxes(j_pinv(xi, zeta, self.p), -1, -2)  # J^T = Jbar (Jbar^T Jbar)^-1
            Nb = null_space_jbar_t(xi, zeta, self.p)  # (N, 2n, 2n-3), Ker(Jbar^T)
            tau = np.einsum("nij,nj->ni", Jt, w) + np.einsum(
                "nij,nj->ni", Nb, ac[:, 3:] * cfg.null_limit
            )
        else:  # residual
            fo = self.full_obs()
            tau0 = np.asarray(
                self.ctrl.predict(fo, episode_start=self.episode_start.copy())[0], dtype=float
            )
            tau = tau0 + ac * (cfg.residual_scale * lim)
        sat = np.count_nonzero(np.abs(tau) > lim, axis=-1)
        return np.clip(tau, -lim, lim), n_clip, sat

    def full_obs(self) -> np.ndarray:
        """The owmr_gym.fullobs layout (N, 15+9n) at the current step."""
        return np.concatenate(
            [self.S, self.zd, self.f, self.tau_prev, self.xr, self.xrd, self.xrdd], axis=-1
        )

    def _plant(self, S, tau):
        cfg = self.cfg
        return plant_step(S, tau, self.p, cfg.dt, cfg.substeps, cfg.plant, cfg.disturbance)

    def step_rows(self, a: np.ndarray, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Advance ``rows`` (all if None) by one control period under actions a (len(rows), A).

        Returns per-row arrays: reward terms, termination flags/reasons and the
        quantities that go into ``info``. State is updated in place.
        """
        cfg, p = self.cfg, self.p
        all_rows = rows is None
        if all_rows:
            tau, n_clip, sat = self.torques(a)
            S0 = self.S
        else:
            a_full = np.zeros((self.N, self.act_dim))
            a_full[rows] = a
            tau_all, n_clip, sat = self.torques(a_full)
            tau, n_clip, sat = tau_all[rows], n_clip[rows], sat[rows]
            S0 = self.S[rows]
        bad = np.zeros(len(S0), dtype=bool)
        try:
            res = self._plant(S0, tau)
            S1, f1, fcs1, zd1 = res.state, res.f, res.f_cs, res.zeta_dot
        except NumericalError:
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
                S1[j], f1[j], fcs1[j], zd1[j] = r.state[0], r.f[0], r.f_cs[0], r.zeta_dot[0]
        if all_rows:
            self.S, self.f, self.f_cs, self.zd, self.tau_prev = S1, f1, fcs1, zd1, tau
            self.steps += 1
            self.episode_start[:] = False
        else:
            self.S[rows], self.f[rows], self.f_cs[rows], self.zd[rows] = S1, f1, fcs1, zd1
            self.tau_prev[rows] = tau
            self.steps[rows] += 1
            self.episode_start[rows] = False
        self._eval_ref(rows)
        out = self._measure(rows)
        out["tau"], out["action_clipped"], out["saturation_count"] = tau, n_clip, sat
        energy = np.einsum("ni,ni->n", tau, tau)  # eq. (21): tau^T tau
        out["energy_index"] = energy
        out["reward_posture"] = -cfg.posture_weight * out["posture_error_norm"]
        out["reward_force"] = -cfg.force_weight * out["f_cs_norm"]
        out["reward_energy"] = -cfg.energy_weight * energy
        out["reward"] = out["reward_posture"] + out["reward_force"] + out["reward_energy"]
        term = out["terminated"]
        if bad.any():
            term |= bad
            out["termination_reason"][bad] = "numerical_error"
        del p
        return out

    def _measure(self, rows: np.ndarray | None) -> dict[str, np.ndarray]:
        """Observation, posture error, forces, safe-set check at the current state of ``rows``."""
        cfg, m = self.cfg, self.m
        if rows is None:
            S, xr, xrd, xrdd, zd, fcs = self.S, self.xr, self.xrd, self.xrdd, self.zd, self.f_cs
        else:
            S, xr, xrd, xrdd = self.S[rows], self.xr[rows], self.xrd[rows], self.xrdd[rows]
            zd, fcs = self.zd[rows], self.f_cs[rows]
        th = S[:, 2]
        c, s = np.cos(th), np.sin(th)
        e = S[:, :3] - xr
        eth = _wrap(e[:, 2])
        perr = np.stack([e[:, 0], e[:, 1], eth], axis=-1)
        xd = S[:, m:]
        # world vectors to rotate into the body frame: position error, velocity (, ref vel, ref acc)
        vx = [e[:, 0], xd[:, 0]]
        vy = [e[:, 1], xd[:, 1]]
        if self.tracking:
            vx += [xrd[:, 0], xrdd[:, 0]]
            vy += [xrd[:, 1], xrdd[:, 1]]
        X, Y = np.stack(vx, -1), np.stack(vy, -1)
        bx, by = c[:, None] * X + s[:, None] * Y, c[:, None] * Y - s[:, None] * X
        fcs_norm = np.sqrt(np.einsum("ni,ni->n", fcs, fcs))
        dist = np.hypot(e[:, 0], e[:, 1])
        speed = np.hypot(xd[:, 0], xd[:, 1])
        if cfg.observation_mode == "default":
            eta = S[:, 4:m:2]
            parts = [
                bx[:, 0:1], by[:, 0:1], np.sin(eth)[:, None], np.cos(eth)[:, None],
                bx[:, 1:2], by[:, 1:2], xd[:, 2:3], np.sin(eta), np.cos(eta), zd,
            ]  # fmt: skip
            if self.tracking:
                parts += [bx[:, 2:3], by[:, 2:3], xrd[:, 2:3], bx[:, 3:4], by[:, 3:4], xrdd[:, 2:3]]
            if cfg.observe_force:
                fw = fcs.reshape(len(S), self.n, 3)
                fb = np.stack(
                    [
                        c[:, None] * fw[..., 0] + s[:, None] * fw[..., 1],
                        c[:, None] * fw[..., 1] - s[:, None] * fw[..., 0],
                        fw[..., 2],
                    ],
                    -1,
                )
                parts.append(fb.reshape(len(S), 3 * self.n))
            obs = np.concatenate(parts, axis=-1)
            np.clip(obs, self.obs_low, self.obs_high, out=obs)
            obs = obs.astype(np.float32)
        else:
            obs = None  # filled from full_obs by the caller
        term = (
            (dist > cfg.max_position_error)
            | (speed > cfg.max_speed)
            | (np.abs(xd[:, 2]) > cfg.max_yaw_rate)
            | (np.max(np.abs(S), axis=-1) > STATE_BOUND)
        )
        reason = np.full(len(S), "", dtype=object)
        if term.any():
            for j in np.flatnonzero(term):
                if dist[j] > cfg.max_position_error:
                    reason[j] = "position_error"
                elif speed[j] > cfg.max_speed:
                    reason[j] = "speed"
                elif abs(xd[j, 2]) > cfg.max_yaw_rate:
                    reason[j] = "yaw_rate"
                else:
                    reason[j] = "state_bound"
        return {
            "obs": obs,
            "posture_error": perr,
            "posture_error_norm": np.sqrt(np.einsum("ni,ni->n", perr, perr)),
            "f_cs_norm": fcs_norm,
            "terminated": term,
            "termination_reason": reason,
        }

    def reset_measure(self, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Like :meth:`step_rows`' output, for a freshly reset state (no torque yet, rewards 0)."""
        out = self._measure(rows)
        k = len(out["f_cs_norm"])
        z = np.zeros(k)
        out["tau"] = np.zeros((k, self.nq))
        out["action_clipped"] = np.zeros(k, dtype=np.int64)
        out["saturation_count"] = np.zeros(k, dtype=np.int64)
        out["energy_index"] = z
        out["reward_posture"] = z.copy()
        out["reward_force"] = z.copy()
        out["reward_energy"] = z.copy()
        out["reward"] = z.copy()
        return out

    def kinetic(self, rows: np.ndarray | None = None) -> np.ndarray:
        return _kinetic(self.S if rows is None else self.S[rows], self.p)
