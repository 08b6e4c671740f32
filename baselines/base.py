"""The controller interface shared by every reference policy in :mod:`baselines`.

A controller maps a full observation (:class:`owmr_gym.fullobs.FullObs`: state,
measured interactive force, previous torque, reference) and the control period
``dt`` to the 2n motor torques. It carries its own robot model
(:class:`~owmr_gym.RobotParams`), so a model-mismatch study is one argument,
and its own integrators, which :meth:`Controller.reset` clears.

Batches: every field of the observation may have leading batch axes ``...``;
the integrators then have the same batch shape (one per row). The first call
after :meth:`reset` fixes that shape; a call with another batch shape while the
integrators hold non-zero values raises ``ValueError`` (call ``reset()``).

Bad input (wrong shapes, NaN/inf, non-positive dt) raises ``ValueError`` before
any integrator is touched.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from owmr_gym.checks import as_array, check_choice, check_positive
from owmr_gym.control_law import Law, LawSpec, compiled_available, evaluate
from owmr_gym.fullobs import FullObs, full_obs_dim, unpack
from owmr_gym.kinematics import wrap_angle
from owmr_gym.params import RobotParams
from owmr_gym.simulate import Measurement

from .gains import IFCGains
from .ifc import FORCE_SOURCES, InternalForceFeedback

__all__ = ["Controller", "wrap_angle", "check_fullobs", "check_torque_cap", "reference_callable"]

Reference = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def check_fullobs(fo: object, p: RobotParams) -> FullObs:
    """Validate a :class:`FullObs` (or a packed array (..., 15+9n)) and broadcast its fields.

    Raises ``ValueError`` naming the field for a wrong trailing size or NaN/inf.
    """
    if isinstance(fo, FullObs):
        n = p.n
        sizes = {
            "xi": 3, "zeta": 2 * n, "xi_dot": 3, "zeta_dot": 2 * n, "f": 3 * n,
            "tau_prev": 2 * n, "xi_r": 3, "xi_r_dot": 3, "xi_r_ddot": 3,
        }  # fmt: skip
        arrs = {k: as_array(getattr(fo, k), f"observation field {k}", v) for k, v in sizes.items()}
    elif isinstance(fo, np.ndarray | list | tuple):
        u = unpack(fo, p)
        arrs = {k: getattr(u, k) for k in u.__dataclass_fields__}
    else:
        raise ValueError(
            f"observation must be a FullObs or an array (..., {full_obs_dim(p)}), "
            f"got {type(fo).__name__}"
        )
    batch = np.broadcast_shapes(*(a.shape[:-1] for a in arrs.values()))
    return FullObs(**{k: np.broadcast_to(a, batch + a.shape[-1:]) for k, a in arrs.items()})


def check_torque_cap(cap: object, p: RobotParams) -> np.ndarray | None:
    """``cap`` as a read-only float array (2n,) [N m] (one bound per motor, in the order of
    the torques), or None; ``ValueError`` naming what is allowed for anything else (a
    scalar, another length, a non-number, NaN/inf, a bound <= 0)."""
    if cap is None:
        return None
    n2 = 2 * p.n
    allowed = f"None or {n2} finite torques > 0 [N m] (one per motor, shape ({n2},))"
    try:
        a = np.array(cap, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"torque_cap must be {allowed}, got {cap!r}") from None
    if a.shape != (n2,):
        raise ValueError(f"torque_cap must be {allowed}, got {cap!r} (shape {a.shape})")
    if not np.all(np.isfinite(a)) or not np.all(a > 0.0):
        raise ValueError(f"torque_cap must be {allowed}, got {a.tolist()}")
    a.setflags(write=False)
    return a


def reference_callable(reference: object) -> Reference:
    """A reference t -> (xi_r, xi_r', xi_r'') from a callable or a constant posture (3,)."""
    if callable(reference):
        return reference  # type: ignore[return-value]
    from owmr_gym.references import constant_reference

    return constant_reference(reference)


class Controller:
    """Base class: integrator bookkeeping, batching, ``predict`` and ``as_law``.

    Subclasses define :attr:`integrator_sizes` (name -> trailing size) and
    :meth:`_motion` (the motion torque tau_m and the updated motion integrators).
    The optional IFC (eq. 19) is added on top: tau = tau_m + tau_s (eq. 12), and the
    optional output cap is the last step: tau = clip(tau, -torque_cap, torque_cap) per motor
    (a non-finite torque stays non-finite, so the callers still see a controller that blew up).

    Args:
        params: the controller's robot model (may differ from the plant's).
        ifc: :class:`IFCGains` to add the internal-force feedback, or ``None``.
        force_source: ``"measured"`` or ``"estimated"`` (see :mod:`baselines.ifc`).
        dt: control period [s] used by :meth:`predict` (``__call__`` takes dt from its caller).
        reference: default reference for :meth:`as_law`: a callable
            t -> (xi_r, xi_r', xi_r'') or a constant posture (3,).
        wrap_angle: wrap the orientation error theta - theta_r to (-pi, pi].
        torque_cap: None (no cap) or the bound of each motor's output torque, (2n,) [N m],
            finite and > 0 (:func:`check_torque_cap`). A capped controller has no
            compiled twin (:meth:`law` is None: the compiled laws do not know the cap).
    """

    #: integrator name -> trailing size (filled per instance by subclasses)
    integrator_sizes: dict[str, int]
    #: the motion law of the class itself (owmr_gym.control_law.Law), None: no compiled twin
    _LAW: ClassVar[Law | None] = None

    def __init__(
        self,
        params: RobotParams | None = None,
        ifc: IFCGains | None = None,
        force_source: str = "measured",
        dt: float = 0.01,
        reference: object = None,
        wrap_angle: bool = True,
        torque_cap: object = None,
    ) -> None:
        params = RobotParams() if params is None else params
        if not isinstance(params, RobotParams):
            raise ValueError(f"params must be a RobotParams, got {type(params).__name__}")
        self.params = params
        #: None or the output cap (2n,) [N m], read-only: tau = clip(tau, -cap, cap)
        self.torque_cap = check_torque_cap(torque_cap, params)
        self.force_source = check_choice(force_source, "force_source", FORCE_SOURCES)
        self.ifc = ifc
        self._ifc = None if ifc is None else InternalForceFeedback(ifc, params, force_source)
        self.dt = check_positive(dt, "dt (control period)")
        if not isinstance(wrap_angle, bool):
            raise ValueError(f"wrap_angle must be True or False, got {wrap_angle!r}")
        self.wrap_angle = wrap_angle
        self.reference = None if reference is None else reference_callable(reference)
        sizes = dict(self._motion_integrators())
        if self._ifc is not None:
            sizes["f_cs"] = 3 * params.n  # integral of f_cs, eq. (19)
        self.integrator_sizes = sizes
        self._int: dict[str, np.ndarray] | None = None

    # ----- to be provided by subclasses -------------------------------------------------
    def _motion_integrators(self) -> dict[str, int]:
        return {}

    def _motion(
        self, fo: FullObs, dt: float, ints: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        raise NotImplementedError

    def _law_gains(self) -> np.ndarray:
        raise NotImplementedError

    # ----- the law as data (the seam to the compiled twins) --------------------------------
    def law(self) -> LawSpec | None:
        """This controller's law as data (:class:`owmr_gym.control_law.LawSpec`: law code,
        gains, options, Omega), or None if it has no compiled twin: only the reference
        classes themselves have one (a subclass may change the law, so it keeps the numpy
        path), and only without a :attr:`torque_cap` (the compiled laws and the env's fused
        step do not know the cap, so a capped controller keeps the numpy path). A snapshot:
        later changes to the controller do not reach it."""
        law = type(self).__dict__.get("_LAW")
        if law is None or self.torque_cap is not None:
            return None
        ifc = self._ifc
        return LawSpec(
            law, self.params, self._law_gains(), self.wrap_angle,
            None if ifc is None else ifc.omega, self.force_source,
            "all" if ifc is None else ifc.gains.integral_subspace,
            "all" if ifc is None else ifc.gains.torque_subspace,
        )  # fmt: skip

    @property
    def state_size(self) -> int:
        """k, the length of the packed integrator state (``predict``'s ``state``)."""
        return sum(self.integrator_sizes.values())

    def _unpack(self, state: object, batch: tuple[int, ...]) -> dict[str, np.ndarray]:
        st = np.asarray(state, dtype=float)
        if st.shape != (*batch, self.state_size):
            raise ValueError(
                f"state must be the packed integrators {(*batch, self.state_size)}, got {st.shape}"
            )
        out, o = {}, 0
        for k, v in self.integrator_sizes.items():
            out[k] = st[..., o : o + v].copy()
            o += v
        return out

    def _pack(self, ints: dict[str, np.ndarray], batch: tuple[int, ...]) -> np.ndarray:
        parts = [np.broadcast_to(ints[k], (*batch, v)) for k, v in self.integrator_sizes.items()]
        return np.concatenate(parts, axis=-1) if parts else np.zeros((*batch, 0))

    # ----- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Clear every integrator (the next call starts from zero integrals)."""
        self._int = None

    @property
    def integrators(self) -> dict[str, np.ndarray]:
        """Copies of the integrator states, name -> (..., size); zeros after reset()."""
        if self._int is None:
            return {k: np.zeros(v) for k, v in self.integrator_sizes.items()}
        return {k: v.copy() for k, v in self._int.items()}

    def _state_for(self, batch: tuple[int, ...]) -> dict[str, np.ndarray]:
        if self._int is not None:
            shapes = {v.shape[:-1] for v in self._int.values()}
            if shapes == {batch} or not self._int:
                return {k: v.copy() for k, v in self._int.items()}
            if any(np.any(v != 0.0) for v in self._int.values()):
                raise ValueError(
                    f"{type(self).__name__}: the integrators have batch shape "
                    f"{next(iter(shapes))} but the observation has batch shape {batch}; "
                    "call reset() before changing the batch size"
                )
        return {k: np.zeros((*batch, v)) for k, v in self.integrator_sizes.items()}

    # ----- the control law -----------------------------------------------------------------
    def _wrap_error(self, xi: np.ndarray, xi_r: np.ndarray) -> np.ndarray:
        """Posture error xi_e = xi - xi_r, (..., 3), theta part wrapped if ``wrap_angle``."""
        e = xi - xi_r
        if self.wrap_angle:
            e = np.concatenate([e[..., :2], wrap_angle(e[..., 2:3])], axis=-1)
        return e

    def _step(
        self, fo: FullObs, dt: float, ints: dict[str, np.ndarray]
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        tau, new = self._motion(fo, dt, ints)
        if self._ifc is not None:
            tau_s, new["f_cs"] = self._ifc.torque(
                fo.xi, fo.zeta, fo.xi_dot, fo.f, fo.tau_prev, ints["f_cs"], dt
            )
            tau = tau + tau_s  # Eq. (12): tau = tau_m + tau_s
        cap = self.torque_cap
        if cap is not None:  # the output cap, the last step; NaN/inf stay (callers flag them)
            tau = np.where(np.isfinite(tau), np.maximum(np.minimum(tau, cap), -cap), tau)
        return tau, new

    def __call__(self, fo: FullObs | np.ndarray, dt: float) -> np.ndarray:
        """Torques (..., 2n) [N m] for observation ``fo`` over a control period ``dt`` [s].

        Advances the integrators by one period (committed only if the call succeeds).
        """
        fo = check_fullobs(fo, self.params)
        dt = check_positive(dt, "dt (control period)")
        ints = self._state_for(fo.xi.shape[:-1])
        tau, new = self._step(fo, dt, ints)
        if not np.all(np.isfinite(tau)):
            from owmr_gym.checks import NumericalError

            raise NumericalError(f"{type(self).__name__} produced a non-finite torque")
        self._int = new
        return tau

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """SB3-style ``predict`` on full observations (..., 15+9n); uses ``self.dt``.

        ``episode_start`` (bool, the batch shape of ``observation``, or a scalar
        for an unbatched observation) resets the integrators of those rows before
        the step. ``state``: None (the controller keeps its own integrators; returns
        (torques, None)) or the packed integrators (..., :attr:`state_size`), in the
        order of :attr:`integrator_sizes` (the env keeps them in its arrays): then the
        controller's own are not touched and the new packed state is returned.
        ``deterministic`` is accepted for API compatibility (the controllers are
        deterministic). Returns (raw torques (..., 2n) [N m], state).
        """
        fo = check_fullobs(np.asarray(observation, dtype=float), self.params)
        batch = fo.xi.shape[:-1]
        es = None
        if episode_start is not None:
            es = np.asarray(episode_start)
            if es.dtype != bool and not np.all(np.isin(es, (0, 1))):
                raise ValueError(f"episode_start must be booleans, got {es!r}")
            es = es.astype(bool)
            if es.size == 1 and batch == ():
                es = es.reshape(())
            if es.shape != batch:
                raise ValueError(
                    f"episode_start must have the observation's batch shape {batch}, got {es.shape}"
                )
        if state is not None:
            ints = self._unpack(state, batch)
            if es is not None:
                for v in ints.values():
                    v[es] = 0.0
            tau, new = self._step(fo, self.dt, ints)
            return tau, self._pack(new, batch)
        if es is not None and np.all(es):
            ints = {k: np.zeros((*batch, v)) for k, v in self.integrator_sizes.items()}
        else:
            ints = self._state_for(batch)
            if es is not None:
                for v in ints.values():
                    v[es] = 0.0
        tau, new = self._step(fo, self.dt, ints)
        self._int = new
        return tau, None

    def as_law(
        self, reference: object = None, compiled: bool | None = None
    ) -> Callable[[Measurement], np.ndarray]:
        """A torque law for :func:`owmr_gym.simulate.simulate` following ``reference``.

        ``reference``: callable t -> (xi_r, xi_r', xi_r''), a constant posture (3,),
        or ``None`` for the controller's own default. The law resets the
        controller at t = 0, so it can be reused for several runs. ``compiled``: run
        the law's compiled twin (:func:`owmr_gym.control_law.evaluate`, the env's
        fused residual step runs the same code; agrees with this class to 1e-12);
        None: where there is one (:meth:`law`) and numba runs; False: this class.
        """
        ref = self.reference if reference is None else reference_callable(reference)
        if ref is None:
            raise ValueError(f"{type(self).__name__}.as_law needs a reference (none by default)")
        spec = self.law() if compiled is not False else None
        if compiled and spec is None:
            raise ValueError(f"{type(self).__name__} has no compiled law (law() is None)")
        if spec is not None and (compiled or compiled_available()):
            return self._compiled_law(spec, ref)

        def law(m: Measurement) -> np.ndarray:
            if m.t == 0.0:
                self.reset()
            xr, xr_d, xr_dd = ref(m.t)
            batch = m.xi.shape[:-1]
            fo = FullObs(
                xi=m.xi, zeta=m.zeta, xi_dot=m.xi_dot, zeta_dot=m.zeta_dot, f=m.f,
                tau_prev=m.tau_prev, xi_r=np.broadcast_to(xr, (*batch, 3)),
                xi_r_dot=np.broadcast_to(xr_d, (*batch, 3)),
                xi_r_ddot=np.broadcast_to(xr_dd, (*batch, 3)),
            )  # fmt: skip
            # simulate() has validated the measurement: skip check_fullobs (hot path)
            ints = self._state_for(batch)
            tau, self._int = self._step(fo, m.dt, ints)
            return tau

        return law

    def _compiled_law(self, spec: LawSpec, ref: Reference) -> Callable[[Measurement], np.ndarray]:
        def law(m: Measurement) -> np.ndarray:
            if m.t == 0.0:
                self.reset()
            xr, xr_d, xr_dd = ref(m.t)
            batch = m.xi.shape[:-1]
            parts = (m.xi, m.zeta, m.xi_dot, m.zeta_dot, m.f, m.tau_prev, xr, xr_d, xr_dd)
            fo = np.concatenate([np.broadcast_to(x, (*batch, np.shape(x)[-1])) for x in parts], -1)
            fo = fo.reshape(-1, fo.shape[-1])
            ints = self._state_for(batch)
            state = self._pack(ints, batch).reshape(len(fo), -1)
            tau, new = evaluate(spec, fo, state, m.dt)
            self._int = self._unpack(new.reshape(*batch, -1), batch)
            return tau.reshape(*batch, -1)

        return law

    def __repr__(self) -> str:
        ifc = "none" if self.ifc is None else f"{self.ifc!r}, force_source={self.force_source!r}"
        cap = "" if self.torque_cap is None else f", torque_cap={self.torque_cap.tolist()}"
        return f"{type(self).__name__}(ifc={ifc}{cap})"
