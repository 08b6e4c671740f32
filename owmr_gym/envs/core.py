"""Batched engine shared by the single environments and the native vector environment.

One :class:`EnvCore` holds N robots (N = 1 for ``gym.make``): the state arrays, the
plant step of all rows (:meth:`EnvCore.step_rows`, :meth:`EnvCore.fused_step`) and the
bookkeeping between them. The single env and the vector env therefore run literally
the same code. The rooms around it, one job each:

- :mod:`.config` the options (one declaration each: default, check, doc, signature),
- :mod:`.layout` observation bounds, index plan, the measure kernel's parameters,
- :mod:`.reset` reset options, initial-state and reference draws, reference cache,
- :mod:`.actions` action -> torque in the torque / wrench / residual modes,
- :mod:`.measure` observation, reward and safe set (numpy reference of the kernel),
- :mod:`.info` the info dict of the single and the vector env.

Shapes: N robots, n wheels, A = 2n actions (3 + 2n in v2's wrench mode), state
(N, 2n+6), torques (N, 2n), forces (N, 3n). World frame unless a name says ``body``.

``contact="friction"`` (issue 14): the plant state is (xi, zeta, xi', zeta')
(N, 4n+6); the core keeps it as ``S`` (N, 2n+6) plus the wheel rates ``zd``
(N, 2n), which on the rigid plant are Jbar xi' (eq. 3) and on the friction plant
the state's own zeta' (so the full observation's layout is the same on both
plants; its zeta' block is the true wheel rates). ``slip`` (N, n) [m/s] is the
slip speed |v_i| at the end of the step (zeros on the rigid plant). The fused
kernel steps the rigid plant only: the friction plant runs the general path.

Sensor options (``obs_noise``, ``force_noise``, ``force_delay``; :mod:`.sensors`):
:meth:`full_obs` (what the residual controller reads, ``info["full_obs"]``) and
the observation are the measurement; reward, termination and the other info
keys the true values. With any of them on, the general path runs.

``randomize`` (:func:`._fieldchecks.draw_params`): each reset draws the robot's
``RobotParams`` (``row_params[i]``, read through :meth:`EnvCore.episode_params`; the
single env's ``episode_params``) from its generator, after the initial state and
reference (so the starts are those of the ideal env with the same seed); the plant
of row i then steps with them: all rows in ONE batched plant call with a parameter
row per robot (:class:`~owmr_gym.params.RowParams`; the same numbers as a stepper per
robot), and friction_utilisation and kinetic_energy use them too. The residual
controller keeps the nominal ``cfg.params``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..backend import use_threads
from ..checks import NumericalError
from ..contact import friction_forces, normal_loads
from ..dynamics import forward_dynamics, kinetic_weights
from ..fullobs import full_obs_dim
from ..integrate import PlantStepper
from ..params import RobotParams, RowParams
from ..references import SinusoidalReference
from ..scenarios import regulation_goal
from . import _fusedmap, actions, reset
from ._fieldchecks import draw_params
from ._kernels import RES_FRICTION, RES_REWARDS, RES_TERMINATION, get_kernel, res_width
from .config import ACTION_MODES, OBSERVATION_MODES, EnvConfig, make_config, valid_kwargs
from .controller import CONTROLLERS, controller_law, make_blend_controller, make_controller
from .layout import obs_layout
from .measure import REFERENCE_ERROR, RES, TERMINATION_REASONS, measure_numpy, reasons
from .reset import RESET_OPTIONS, SCENARIOS
from .sensors import Sensors

__all__ = [
    "ACTION_MODES",
    "CONTROLLERS",
    "OBSERVATION_MODES",
    "RESET_OPTIONS",
    "SCENARIOS",
    "TERMINATION_REASONS",
    "EnvConfig",
    "EnvCore",
    "make_config",
    "valid_kwargs",
]


class _FoView:
    """A state array of :class:`EnvCore` (S, zd, f, tau_prev): assigned as any attribute,
    except that a fused step leaves it None, to be made on first read as the view of the
    step's full observation (``core._fo``, which the fused steps read instead); so a run
    of fused steps slices nothing. Invariant: whenever ``core._fo`` is None, none is."""

    def __init__(self, field: str) -> None:
        self.field = field  #: the FullObsLayout slice it views

    def __set_name__(self, owner: type, name: str) -> None:
        self.key = "_" + name

    def __get__(self, core: Any, owner: type | None = None) -> Any:
        if core is None:
            return self
        d = core.__dict__
        v = d[self.key]
        if v is None:
            v = d[self.key] = core._fo[:, getattr(core.lay.fo, self.field)]
        return v

    def __set__(self, core: Any, v: np.ndarray) -> None:
        core.__dict__[self.key] = v


class EnvCore:
    """N robots, one batched plant call per step. Not a Gymnasium object itself."""

    #: the state arrays (N, 2n+6), (N, 2n), (N, 3n), (N, 2n) (see _FoView)
    S = _FoView("state")
    zd = _FoView("zeta_dot")
    f = _FoView("f")
    tau_prev = _FoView("tau_prev")

    def __init__(self, cfg: EnvConfig, num_envs: int) -> None:
        self.cfg = cfg
        self.N = int(num_envs)
        p = self.p = cfg.params
        n = p.n
        self.n = n
        self.nq = 2 * n
        self.m = 3 + 2 * n
        self.tracking = cfg.task == "tracking"
        self.ctrl = make_controller(cfg) if cfg.action_mode == "residual" else None
        lay = self.lay = obs_layout(cfg)  # ValueError before anything else is built
        self.obs_dim, self.obs_dtype = lay.obs_dim, lay.obs_dtype
        self.obs_low, self.obs_high = lay.obs_low, lay.obs_high
        self._prm, self._flags = lay.prm, lay.flags
        self.action_map = actions.ACTION_MAPS[cfg.action_mode](cfg)
        self.act_dim = self.action_map.dim  # 2n; 3 + 2n in v2's wrench mode
        self._kernel = get_kernel()
        self._ctrl_bad: np.ndarray | None = None  # rows whose controller torque was not finite
        self._stepper = PlantStepper(
            p, cfg.dt, cfg.substeps, cfg.plant, cfg.disturbance, method=cfg.integrator,
            rtol=cfg.rtol, contact=cfg.contact,
        )  # fmt: skip
        self._friction = cfg.contact == "friction"
        #: 1 / (mu N_i), (N, n) [1/N]: friction_utilisation = |(f_ix, f_iy)| / (mu N_i)
        self._cone_inv = np.tile(1.0 / (p.mu * normal_loads(p)), (self.N, 1))
        #: each robot's physical parameters (nominal unless ``randomize``)
        self.row_params: list = [p] * self.N
        #: the rows' parameters for the batched plant call (``randomize``), else None
        self._rowp = RowParams(self.row_params) if cfg.randomize else None
        self._kw = np.tile(kinetic_weights(p), (self.N, 1)) if cfg.randomize else None
        #: the residual controller's law as data (None: it keeps its own integrators) and
        #: its integrators (N, k), zeroed by the episode-start flags (actions.ResidualMap)
        self._law = controller_law(self.ctrl) if self.ctrl is not None else None
        self._ints = None if self._law is None else np.zeros((self.N, self._law.width))
        #: residual_space="blend": the second controller, its law and integrators (as above)
        self.ctrl_b = make_blend_controller(cfg)
        self._law_b = controller_law(self.ctrl_b) if self.ctrl_b is not None else None
        self._ints_b = None if self._law_b is None else np.zeros((self.N, self._law_b.width))
        #: one kernel call per step (see fused_step): torque mode on the numba plant
        fusable = (
            self._stepper.backend == "numba"
            and self._kernel is not None
            and cfg.plant == "full"  # the fused kernel steps the full plant only
            and cfg.contact == "rigid"  # ... and the rigid contact only
        )
        self.sensors = Sensors(cfg, self.N)
        fusable = fusable and not self.sensors.active and not cfg.randomize
        self._fused = fusable and cfg.action_mode == "torque"
        self._default_obs = cfg.observation_mode == "default"
        N = self.N
        self._rngs: list[np.random.Generator | None] = [None] * N  # the rows' noise sources
        self._fo_meas = np.zeros((N, full_obs_dim(p)))  # the measured full obs (sensors on)
        self.S = np.zeros((N, p.state_dim))
        self.steps = np.zeros(N, dtype=np.int64)
        self.tau_prev = np.zeros((N, 2 * n))
        self.f = np.zeros((N, 3 * n))
        self.f_cs = np.zeros((N, 3 * n))
        self.zd = np.zeros((N, 2 * n))
        self.slip = np.zeros((N, n))
        self.refs: list[SinusoidalReference] = [regulation_goal()] * N
        self._refcache = reset.ReferenceCache(N, cfg.dt, self._kernel is not None)
        self._rows = range(N)
        self._ref_bad: list[int] | None = None  # rows whose reference just turned non-finite
        #: (xi_r, xi_r', xi_r'') (N, 9) at the current step (only ever written in place)
        self.ref = np.zeros((N, 9))
        #: the true full observation at the current step (N, 15+9n), or None: kept while
        #: nothing changes the state (see _true_full_obs), never written into
        self._fo: np.ndarray | None = None
        self.episode_start = np.ones(N, dtype=bool)
        if self._fused:  # arrays the fused step allocates, and its fixed arguments
            D = self.obs_dim if self._default_obs else 0
            self._fused_shapes = ((N, full_obs_dim(p)), (N, 3 * n), (N, res_width(n)), (N, D))
            prm, fpar, ipar = self._stepper.kernel_args()
            self._fused_args = self._kernel.pack_args(
                fpar, cfg.torque_limit, prm, self._prm, ipar, n, self._flags
            )
        #: the residual / wrench modes' one kernel call per step (None: the general path)
        self._fused_map = _fusedmap.build(self) if fusable and not self._fused else None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_kernel"] = self._kernel is not None  # a module does not pickle: reload it
        return d

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        self._kernel = get_kernel() if d["_kernel"] else None

    # ------------------------------------------------------------------ reset
    def check_options(self, options: object) -> dict:
        """The reset options, checked (:func:`owmr_gym.envs.reset.check_options`)."""
        return reset.check_options(options, self.cfg)

    def reset_rows(self, rows: np.ndarray, rngs: list[np.random.Generator], opts: dict) -> None:
        """Reset the robots ``rows`` (index array), drawing from ``rngs`` (one per row).

        ``opts``: reset options as returned by :meth:`check_options` (callers validate
        them first, before touching any RNG or state). ValueError if the plant cannot
        evaluate a start state (e.g. an option's speed of 1e200): the rows are then half
        reset and the caller must require a new reset."""
        p = self.p
        self._own()  # copy on write: earlier infos hold views of these arrays
        for i, rng in zip(rows, rngs, strict=True):
            self._rngs[i] = rng
            s0, ref = reset.draw(rng, opts, self.cfg, self._refcache.start)
            self.S[i] = s0
            self.refs[i] = ref
            self._refcache.clear(i)
            if self._rowp is not None:
                self._draw_params(i, rng)
        self.steps[rows] = 0
        self.tau_prev[rows] = 0.0
        self.episode_start[rows] = True
        self.slip[rows] = 0.0
        try:
            if self._rowp is None:
                self._reset_forces(rows, p)
            else:
                self._rowp = self._rowp.with_rows(rows, [self.row_params[i] for i in rows])
                for i in rows:
                    self._reset_forces(np.array([i]), self.row_params[i])
        except NumericalError as e:  # a start state the plant cannot evaluate
            given = ", ".join(k for k in ("xi", "zeta", "xi_dot") if k in opts) or "none"
            raise ValueError(
                f"reset: the plant cannot evaluate the start state ({e}); the state options "
                f"given: {given} (xi_dot in m/s and rad/s, zeta in rad: give physical "
                "values); the env needs a new reset"
            ) from e
        self._eval_ref(rows)

    def _draw_params(self, i: int, rng: np.random.Generator) -> None:
        """Row i's parameters for the new episode (``randomize``) and what derives from them."""
        cfg = self.cfg
        q = self.row_params[i] = draw_params(cfg.params, cfg.randomize, rng)
        self._cone_inv[i] = 1.0 / (q.mu * normal_loads(q))
        self._kw[i] = kinetic_weights(q)

    def _reset_forces(self, rows: np.ndarray, p) -> None:
        """f, f_cs, zeta' of freshly reset ``rows`` (parameters p, no torque yet)."""
        S = self.S[rows]
        out = forward_dynamics(S, self.tau_prev[rows], p, self.cfg.plant, self.cfg.disturbance)
        self.f[rows], self.f_cs[rows], self.zd[rows] = out.f, out.f_cs, out.zeta_dot
        if self._friction:  # rolling without slip at the start: zeta' = Jbar xi', F_i = 0
            s = np.concatenate([S, out.zeta_dot], axis=-1)
            self.f[rows], self.f_cs[rows] = friction_forces(
                s, self.tau_prev[rows], p, self.cfg.disturbance
            )

    def _own(self) -> None:
        """Copy on write: fresh state arrays (earlier infos hold views of the old ones),
        about to be written in place (so the cached full observation goes too)."""
        self.S, self.f, self.f_cs = self.S.copy(), self.f.copy(), self.f_cs.copy()
        self.zd, self.tau_prev, self.steps = self.zd.copy(), self.tau_prev.copy(), self.steps.copy()
        self.slip = self.slip.copy()
        self._fo = None  # after the copies: a state array may still be a view to make

    def _eval_ref(self, rows: np.ndarray | None = None, ahead: int = 0) -> None:
        """ref = (xi_r, xi_r', xi_r'') at t = (steps + ahead) * dt for ``rows`` (from the cache).
        Rows whose reference is not finite there keep their last values and are listed
        in ``self._ref_bad`` (the step terminates them: ``reference_error``)."""
        self._ref_bad = None
        if not self.tracking:
            return  # constant goal: xr = goal (0), derivatives 0
        rows = self._rows if rows is None else rows
        self._ref_bad = self._refcache.write(self.refs, self.steps, rows, ahead, self.ref)

    @property
    def xr(self) -> np.ndarray:
        """xi_r (N, 3) at the current step (a view of ``ref``)."""
        return self.ref[:, 0:3]

    @property
    def xrd(self) -> np.ndarray:
        """xi_r' (N, 3) at the current step (a view of ``ref``)."""
        return self.ref[:, 3:6]

    @property
    def xrdd(self) -> np.ndarray:
        """xi_r'' (N, 3) at the current step (a view of ``ref``)."""
        return self.ref[:, 6:9]

    def episode_params(self, row: int = 0) -> RobotParams:
        """The physical parameters robot ``row`` steps with in its current episode: the
        ``RobotParams`` that ``randomize`` drew at its last reset (its ``mu``, ``m0``,
        ``I0``, ...), else the nominal ``cfg.params``. Before the first reset, the
        nominal ones. A frozen dataclass: reading it changes nothing (the residual
        controller keeps ``cfg.params`` whatever was drawn). TypeError for a row that
        is not an integer, IndexError for one outside 0..N-1."""
        if isinstance(row, bool) or not isinstance(row, int | np.integer):
            raise TypeError(f"row must be an integer, got {type(row).__name__}")
        if not 0 <= row < self.N:
            raise IndexError(f"row {row} out of range 0..{self.N - 1}")
        return self.row_params[int(row)]

    # ------------------------------------------------------------------ step
    def check_action(self, a: object, shape: tuple[int, ...], finite: bool = True) -> np.ndarray:
        """``a`` as float64 of exactly ``shape``; ValueError for a wrong shape or NaN/inf."""
        return actions.check_action(a, shape, finite)

    @property
    def checks_finite_in_torques(self) -> bool:
        """True when :meth:`torques` itself rejects NaN/inf (the torque-mode kernel)."""
        return self._kernel is not None and self.cfg.action_mode == "torque"

    def torques(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(tau (N, 2n), action_clipped (N,), saturation_count (N,)) for actions a (N, A)
        (:func:`owmr_gym.envs.actions.torques`). Writes no state."""
        return actions.torques(self, a)

    def full_obs(self) -> np.ndarray:
        """The owmr_gym.fullobs layout (N, 15+9n) at the current step as measured (what
        controllers read; the true one unless a sensor option is on, :mod:`.sensors`)."""
        if self.sensors.active:
            return self._fo_meas.copy()
        return self._true_full_obs().copy()

    def _true_full_obs(self) -> np.ndarray:
        """The true full observation (N, 15+9n) at the current step: (S, zd, f, tau_prev,
        ref). Kept in ``self._fo`` until the state changes (a fused step hands over the
        array its kernel wrote, whose views the state arrays then are; every other state
        write drops it: ``_own``, the general step). Read it, never write into it: it is
        handed out as the step's ``info["full_obs"]``."""
        fo = self._fo
        if fo is None:
            fo = np.concatenate([self.S, self.zd, self.f, self.tau_prev, self.ref], axis=-1)
            self._fo = fo
        return fo

    # ------------------------------------------------------------------ plant
    def plant_state(self) -> np.ndarray:
        """The plant's state of every robot: (N, 2n+6) rigid, (N, 4n+6) = (S, zd) friction."""
        return np.concatenate([self.S, self.zd], axis=-1) if self._friction else self.S.copy()

    def contact_use(self, f: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """friction_utilisation |(f_ix, f_iy)| / (mu N_i), (k, n) [-], of the forces f
        (k, 3n) of ``rows`` (all if None) (:func:`owmr_gym.contact.friction_utilisation`,
        each robot's mu, N_i). The measure writes it into ``res`` with the nominal mu N_i;
        under ``randomize`` :meth:`_measure` overwrites it with this."""
        fw = f.reshape(*f.shape[:-1], self.n, 3)
        cone = self._cone_inv if rows is None else self._cone_inv[rows]
        return np.hypot(fw[..., 0], fw[..., 1]) * cone

    def _plant(self, S, tau, zd, rows=None):
        """(state, f, f_cs, zeta_dot, slip speed or None) of one plant period from S (k, 2n+6),
        zd (k, 2n), tau (k, 2n) of ``rows`` (all if None): one batched stepper call, with
        each robot's own parameters under ``randomize`` (``self._rowp``)."""
        prm = self._rowp
        if prm is not None and rows is not None:
            prm = prm.take(rows)
        return self._plant_with(S, tau, zd, prm)

    def _plant_with(self, S, tau, zd, prm=None):
        """:meth:`_plant` of the rows S, tau, zd with parameters prm (RowParams or None)."""
        if self._friction:
            r = self._stepper(np.concatenate([S, zd], axis=-1), tau, prm)
            sd = self.p.state_dim
            return r.state[:, :sd], r.f, r.f_cs, r.state[:, sd:], r.slip_speed
        r = self._stepper(S, tau, prm)
        return r.state, r.f, r.f_cs, r.zeta_dot, None

    def step_rows(self, a: np.ndarray, rows: np.ndarray | None = None) -> dict[str, Any]:
        """Advance ``rows`` (all if None) by one control period under actions a (len(rows), A).

        Returns :meth:`_measure`'s dict for those rows plus "action_clipped" and
        "saturation_count" (N,) int arrays. State arrays are replaced, never written
        into once handed out (copy on write).
        """
        all_rows = rows is None
        if all_rows and (self._fused or self._fused_map is not None):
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
        zd0 = self.zd if all_rows else self.zd[rows]
        try:
            S1, f1, fcs1, zd1, sl1 = self._plant(S0, tau, zd0, rows)
        except NumericalError:
            bad = np.zeros(len(S0), dtype=bool) if bad is None else bad.copy()
            # one robot blew up: step the rows one by one to find which (rare path)
            S1, f1 = S0.copy(), (self.f if all_rows else self.f[rows]).copy()
            fcs1 = (self.f_cs if all_rows else self.f_cs[rows]).copy()
            zd1 = zd0.copy()
            sl1 = (self.slip if all_rows else self.slip[rows]).copy()
            for j in range(len(S0)):
                try:
                    r = self._plant(
                        S0[j : j + 1], tau[j : j + 1], zd0[j : j + 1],
                        [j if all_rows else rows[j]],
                    )  # fmt: skip
                except NumericalError:
                    bad[j] = True
                    continue
                S1[j], f1[j], fcs1[j], zd1[j] = r[0][0], r[1][0], r[2][0], r[3][0]
                if r[4] is not None:
                    sl1[j] = r[4][0]
        if all_rows:
            self._fo = None
            self.S, self.f, self.f_cs, self.zd, self.tau_prev = S1, f1, fcs1, zd1, tau
            if sl1 is not None:
                self.slip = sl1
            self.steps += 1
            self.episode_start[:] = False
        else:  # copy on write: earlier infos hold views of these arrays
            self._own()
            self.S[rows], self.f[rows], self.f_cs[rows], self.zd[rows] = S1, f1, fcs1, zd1
            if sl1 is not None:
                self.slip[rows] = sl1
            self.tau_prev[rows] = tau
            self.steps[rows] += 1
            self.episode_start[rows] = False
        self._eval_ref(rows)
        out = self._measure(rows, tau)
        out["action_clipped"], out["saturation_count"] = n_clip, sat
        if self._ref_bad is not None:  # the reference turned non-finite: terminate the row
            rb = self._ref_bad if all_rows else np.flatnonzero(np.isin(rows, self._ref_bad))
            out["res"][rb, 11] = REFERENCE_ERROR
            if out["reason"] is None:
                out["reason"] = np.full(len(S0), "", dtype=object)
            out["reason"][rb] = "reference_error"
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
        obs (N, D) float32, res (N, 12 + n) as :meth:`_measure`, counts (N, 2): clipped
        entries and saturated motors (the same here), number of rows that left the safe
        set), all fresh arrays; or None, with the state untouched, if any row fails (a
        non-finite action or a numerical error: the caller reruns the general path,
        which raises or terminates the row)."""
        x0 = self._true_full_obs()  # before the reference moves
        if not self._fused_begin():
            return None
        shp = self._fused_shapes
        fo, fcs, res = np.empty(shp[0]), np.empty(shp[1]), np.empty(shp[2])
        obs = np.empty(shp[3], np.float32)
        cnt = np.empty((self.N, 2), np.int64)
        kernel = self._kernel.step_torque
        if use_threads(self.N):  # the rows on numba's threads
            kernel = self._kernel.step_torque_parallel
        elif self.N >= self._kernel.SIDE_BY_SIDE_MIN:  # the rows' plant side by side
            kernel = self._kernel.step_torque_rows
        fp, ip = self._fused_args
        status, ended = kernel(
            a, x0, fp, ip, self.ref, fo, fcs, obs, res, cnt, self.steps, self.episode_start
        )
        if not self._fused_end(status, fo, fcs):
            return None
        return fo, fcs, obs, res, cnt, ended

    def _fused_begin(self) -> bool:
        """Before a fused kernel call (torque, residual, wrench): the reference at the end
        of the period into ``ref``. False, with ``ref`` back at the current step, if a
        row's reference is not finite there (the general path then terminates the row)."""
        if self.tracking:  # _eval_ref(ahead=1), one call less
            bad = self._ref_bad = self._refcache.write(
                self.refs, self.steps, self._rows, 1, self.ref
            )
            if bad is not None:
                self._eval_ref()
                return False
        return True

    def _fused_end(self, status: int, fo: np.ndarray, fcs: np.ndarray) -> bool:
        """After a fused kernel call with ``status``: on success (0) the new state is the
        kernel's fo (S, zeta', f, tau_prev become views of it, and it is the full
        observation now) and fcs; True. Else ``ref`` goes back to the current step (the
        kernel wrote no state) and False."""
        if status:
            self._eval_ref()
            return False
        fo.setflags(write=False)  # handed out (info, state views): read-only from here on
        fcs.setflags(write=False)
        d = self.__dict__  # S, zeta', f, tau_prev: views of fo, made when read (_FoView)
        d["_S"] = d["_zd"] = d["_f"] = d["_tau_prev"] = None
        self.f_cs = fcs
        self._fo = fo
        return True

    #: (N,) object array of termination reasons ("" for none) from res (measure.reasons)
    reasons = staticmethod(reasons)
    #: the scalar columns of the per-row result array ``res`` (measure.RES)
    RES = RES

    def _step_fused(self, a: np.ndarray) -> dict[str, Any] | None:
        """:meth:`fused_step` (the residual and wrench modes: ``_fused_map.step``) as a
        :meth:`step_rows` dict (None if a row failed)."""
        fm = self._fused_map
        r = self.fused_step(a) if fm is None else fm.step(self, a)
        if r is None:
            return None
        fo, fcs, obs, res, cnt, ended = r
        return {
            "obs": obs if self._default_obs else None, "full_obs": fo, "res": res,
            "reason": self.reasons(res) if ended else None, "action_clipped": cnt[:, 0],
            "saturation_count": cnt[:, 1], "f_cs": fcs, "slip": self.slip.copy(),
            "measured": fo,
        }  # fmt: skip

    def _measure(self, rows: np.ndarray | None, tau: np.ndarray | None = None) -> dict[str, Any]:
        """Observation, posture error, forces, energy, rewards and safe-set check at the
        current state of ``rows`` (all if None). The step's torques are the full
        observation's tau_prev; ``tau is None`` marks a reset (rewards 0).

        Returns {"obs": (N, D) float32 or None (full mode), "full_obs": (N, 15+9n),
        "f_cs": (N, 3n), "res": (N, 12 + n) with columns :attr:`RES` (code: 0 safe,
        1 position_error, 2 speed, 3 yaw_rate, -1 numerical_error, -2 reference_error;
        nonzero = terminated) and the friction utilisations from ``RES_FRICTION`` on,
        "reason": None (nobody terminated) or an (N,) object
        array of strings}. One numba call when available (see
        :mod:`owmr_gym.envs._kernels`), else :func:`~owmr_gym.envs.measure.measure_numpy`.
        """
        fo = self._true_full_obs() if rows is None else self._true_full_obs()[rows]
        fcs = self.f_cs if rows is None else self.f_cs[rows]
        default = self.cfg.observation_mode == "default"
        obs, res = self._measure_kernel(fo, fcs)
        if self._kw is not None:  # each robot's own inertias (randomize)
            m = 3 + 2 * self.n
            w = np.concatenate([fo[:, m : m + 3], fo[:, self.lay.fo.zeta_dot]], axis=-1)
            w[:, 4::2] += fo[:, m + 2 : m + 3]  # eta_i' -> beta_i' = eta_i' + theta'
            kw = self._kw if rows is None else self._kw[rows]
            res[:, 6] = np.add.reduce(w * w * kw, axis=-1)
            res[:, RES_FRICTION : RES_FRICTION + self.n] = self.contact_use(
                fo[:, self.lay.fo.f], rows
            )
        fo_m = fo
        if self.sensors.active:  # the observation from the measurement, the rest true
            fo_m, fcs_m = self.sensors.measure(rows, fo, fcs, self._rngs, tau is None)
            self._fo_meas[slice(None) if rows is None else rows] = fo_m  # never handed out
            obs = self._measure_kernel(fo_m, fcs_m)[0]
        if tau is None:
            res[:, RES_REWARDS] = 0.0  # no step yet: no reward
        reason = self.reasons(res) if res[:, RES_TERMINATION].max() > 0 else None
        return {
            "obs": obs if default else None, "full_obs": fo, "f_cs": fcs, "res": res,
            "reason": reason, "slip": (self.slip if rows is None else self.slip[rows]).copy(),
            "measured": fo_m,
        }  # fmt: skip

    def _measure_kernel(self, fo: np.ndarray, fcs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(obs (k, D) float32, res (k, 12)) of full observations fo and f_cs (k rows)."""
        if self._kernel is None:
            return measure_numpy(fo, fcs, self.lay)
        obs = np.empty((len(fo), self.obs_dim if self._default_obs else 0), dtype=np.float32)
        res = np.empty((len(fo), res_width(self.n)))
        self._kernel.measure(fo, fcs, self.n, self._flags, self._prm, obs, res)
        return obs, res

    def reset_measure(self, rows: np.ndarray | None = None) -> dict[str, Any]:
        """Like :meth:`step_rows`' output, for a freshly reset state (no torque yet, rewards 0)."""
        out = self._measure(rows)
        out["res"][:, 11] = 0.0  # a reset terminates nothing (the next step may)
        out["reason"] = None
        k = len(out["res"])
        out["action_clipped"] = np.zeros(k, dtype=np.int64)
        out["saturation_count"] = np.zeros(k, dtype=np.int64)
        return out
