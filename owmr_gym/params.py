"""Physical parameters of the OWMR with powered offset castor wheels.

All defaults are the paper's (Table I and Section V). Variants are made with
:func:`dataclasses.replace`, e.g. ``replace(RobotParams(), d=0.02)``; every
construction is validated, so an invalid variant raises :class:`ValueError`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = ["RobotParams", "RowParams", "default_alpha"]


def default_alpha(n: int) -> tuple[float, ...]:
    """Mount angles alpha_i of ``n`` evenly spaced wheels, numbered clockwise.

    alpha_k = -2 pi k / n wrapped to (-pi, pi]; for n = 3 this is the paper's
    (0, -2/3 pi, 2/3 pi) (Section II).
    """
    out = []
    for k in range(n):
        a = -2.0 * math.pi * k / n
        a = math.atan2(math.sin(a), math.cos(a))  # wrap to (-pi, pi]
        out.append(a)
    return tuple(out)


#: [-] d within this fraction of D counts as d = D (the singular geometry)
SINGULAR_RTOL = 1e-9


def _jbar_singular(d: float, D: float, alpha: tuple[float, ...]) -> str | None:
    """Why Jbar (eq. 3) loses rank at some configuration, or None if it never does.

    Jbar xi' = 0 with xi' != 0 means no wheel rolls or steers, so the body turns rigidly
    about every wheel centre O_i at once: all O_i must coincide. O_i lies at distance d
    from its steering axis F_i, and every F_i at distance D from C. Three or more distinct
    F_i on that circle have one common equidistant point, C itself, at distance D: so the
    geometry is singular iff d = D (every castor turned towards C, eta_i = pi). Two
    distinct F_i (chord c apart) admit a common O_i iff d >= c / 2; one F_i always does.
    Property 1 of the paper (d/D <= 1/2) is sufficient, not necessary (measured: the
    smallest singular value of Jbar over 20000 random configurations is 1.17 at d/D = 0.6
    and 0.49 at d/D = 2, against 1.74 at the bound d/D = 1/2; tests/test_params.py).
    """
    pts: list[tuple[float, float]] = []
    for a in alpha:
        q = (D * math.cos(a), D * math.sin(a))
        if all(math.hypot(q[0] - u, q[1] - v) > 1e-12 * D for u, v in pts):
            pts.append(q)
    if len(pts) == 1:
        return "all steering axes F_i coincide (equal mount angles alpha_i)"
    if len(pts) == 2:
        c = math.hypot(pts[0][0] - pts[1][0], pts[0][1] - pts[1][1])
        if d >= c / 2.0 * (1.0 - SINGULAR_RTOL):
            return (
                f"two distinct steering axes {c:.4g} m apart and castor offset d = {d} m >= "
                f"half that distance: both wheel centres O_i can meet, where the body turns "
                f"about them without moving any wheel; allowed: d < {c / 2.0:.4g} m"
            )
        return None
    if abs(d - D) <= SINGULAR_RTOL * D:
        return (
            f"castor offset d = {d} m equals the mount radius D = {D} m: every wheel centre O_i "
            "can sit at C (eta_i = pi), where the body turns without moving any wheel; "
            "allowed: any d != D (the paper's Property 1, d/D <= 1/2, is sufficient, "
            "not necessary)"
        )
    return None


def _check_friction_fields(p: RobotParams) -> None:
    """mu, v_slip, g finite and > 0 (issue 14); stored as floats."""
    for name in ("mu", "v_slip", "g"):
        v = getattr(p, name)
        if not isinstance(v, int | float | np.floating | np.integer) or isinstance(v, bool):
            raise ValueError(f"RobotParams.{name} must be a real number, got {v!r}")
        if not math.isfinite(v) or v <= 0.0:
            raise ValueError(f"RobotParams.{name} must be finite and > 0, got {v!r}")
        object.__setattr__(p, name, float(v))


@dataclass(frozen=True)
class RobotParams:
    """Robot model parameters (SI units).

    The field names are the paper's symbols. Arrays derived from them
    (``alpha_arr``, ``tau_L``, ``M_C``, ``M_zeta``) are cached properties.
    """

    r: float = 0.1  #: [m] wheel radius (Table I)
    d: float = 0.015  #: [m] castor offset O_i F_i (Table I)
    D: float = 0.2  #: [m] distance C F_i from body centre to steering axis (Table I)
    m0: float = 60.0  #: [kg] body mass (Table I)
    I0: float = 0.3  #: [kg m^2] body moment of inertia about C (Table I)
    I_wb: float = 0.15  #: [kg m^2] wheel inertia about its rolling axis (Table I)
    I_bw: float = 0.05  #: [kg m^2] wheel + bracket inertia about the steering axis (Table I)
    n: int = 3  #: [-] number of castor wheels (Section II; n = 4, 6 per Section VI)
    #: [rad] mount angles alpha_i of the wheels; ``None`` (default) means evenly
    #: spaced, clockwise from wheel 1 (Section II: 0, -2/3 pi, 2/3 pi for n = 3), so
    #: ``replace(p, n=4)`` gives four evenly spaced wheels. See ``mount_angles``.
    alpha: tuple[float, ...] | None = field(default=None)
    tau_Lr: float = 0.02  #: [N m] dead-zone bound of each rolling motor (Section V, eq. 20)
    tau_Ls: float = 0.01  #: [N m] dead-zone bound of each steering motor (Section V, eq. 20)
    # ----- friction-limited contact (issue 14; used only by owmr_gym.contact) -----
    #: [-] Coulomb friction coefficient wheel/floor, |F_i| <= mu N_i. Not in the paper;
    #: 0.8 is dry concrete under a rubber castor, 0.3 a dusty or polished floor (issue 14).
    mu: float = 0.8
    #: [m/s] regularisation speed of the friction law F_i = -mu N_i v_i / sqrt(|v_i|^2 +
    #: v_slip^2) (owmr_gym.contact): the slip speed at which a sliding contact carries
    #: mu N_i / sqrt(2). Numerical, not from the paper; the rigid plant is the limit
    #: v_slip -> 0. At 0.02 adaptive DOP853 takes 16-22 steps (median) per 20 ms period (README).
    v_slip: float = 0.02
    #: [m/s^2] gravity, for the normal loads N_i = static share of m0 g (owmr_gym.contact)
    g: float = 9.81

    def __post_init__(self) -> None:
        if isinstance(self.n, bool) or not isinstance(self.n, int | np.integer):
            raise ValueError(f"RobotParams.n must be an integer >= 2, got {self.n!r}")
        if self.n < 2:
            raise ValueError(
                f"RobotParams.n must be >= 2 (a redundant OWMR needs at least 2 "
                f"powered castors, Property 1), got {self.n}"
            )
        object.__setattr__(self, "n", int(self.n))
        for name in ("r", "d", "D", "m0", "I0", "I_wb", "I_bw"):
            v = getattr(self, name)
            if not isinstance(v, int | float | np.floating | np.integer) or isinstance(v, bool):
                raise ValueError(f"RobotParams.{name} must be a real number, got {v!r}")
            if not math.isfinite(v) or v <= 0.0:
                raise ValueError(f"RobotParams.{name} must be finite and > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("tau_Lr", "tau_Ls"):
            v = getattr(self, name)
            if not isinstance(v, int | float | np.floating | np.integer) or isinstance(v, bool):
                raise ValueError(f"RobotParams.{name} must be a real number, got {v!r}")
            if not math.isfinite(v) or v < 0.0:
                raise ValueError(f"RobotParams.{name} must be finite and >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.alpha is not None:  # None stays None: evenly spaced for whatever n is
            try:
                a = tuple(float(x) for x in self.alpha)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"RobotParams.alpha must be a sequence of n = {self.n} angles [rad], "
                    f"got {self.alpha!r}"
                ) from exc
            if len(a) != self.n:
                raise ValueError(f"RobotParams.alpha must have n = {self.n} entries, got {len(a)}")
            if not all(math.isfinite(x) for x in a):
                raise ValueError(f"RobotParams.alpha must be finite, got {a}")
            object.__setattr__(self, "alpha", a)
        reason = _jbar_singular(self.d, self.D, self.mount_angles)
        if reason is not None:
            raise ValueError(f"RobotParams: Jbar is singular at some configurations ({reason})")
        _check_friction_fields(self)

    # ----- derived arrays (cached; the dataclass is frozen) -----
    @property
    def mount_angles(self) -> tuple[float, ...]:
        """The resolved alpha_i, (n,) [rad]: ``alpha``, or evenly spaced if it is None."""
        return self.alpha if self.alpha is not None else default_alpha(self.n)

    @cached_property
    def alpha_arr(self) -> np.ndarray:
        """alpha_i as an array, shape (n,) [rad]."""
        return np.asarray(self.mount_angles, dtype=float)

    @cached_property
    def tau_L(self) -> np.ndarray:
        """Dead-zone bounds (tau_L1r, tau_L1s, ..., tau_Lns), shape (2n,) [N m] (eq. 20)."""
        return np.tile([self.tau_Lr, self.tau_Ls], self.n)

    @cached_property
    def M_C(self) -> np.ndarray:
        """Body mass matrix diag[m0, m0, I0], shape (3, 3) (eq. 6)."""
        return np.diag([self.m0, self.m0, self.I0])

    @cached_property
    def M_zeta(self) -> np.ndarray:
        """Wheel inertia diag[I_wb, I_bw, ...], shape (2n,) as the diagonal (eq. 6)."""
        return np.tile([self.I_wb, self.I_bw], self.n)

    @property
    def nq(self) -> int:
        """Number of joint coordinates, 2n (zeta = (phi_1, eta_1, ..., phi_n, eta_n))."""
        return 2 * self.n

    @property
    def state_dim(self) -> int:
        """Length of the plant state (xi, zeta, xi_dot): 2n + 6."""
        return 2 * self.n + 6


class RowParams:
    """One :class:`RobotParams` per robot of a batch (issue 14, ``randomize``: every robot is
    its own model): the plant steppers take it as ``stepper(s, tau, params=rows)`` for s
    (B, S), tau (B, 2n), robot b stepping with ``rows.params[b]``.

    ``params``: a sequence of B >= 1 RobotParams with one n. Immutable; :meth:`take` and
    :meth:`with_rows` make new ones. The kernels' packed parameter rows, (B, P) float64
    (P = 7 + 5n rigid, 8 + 6n friction), are built once per packer by :meth:`packed` (the
    plant modules call it; this module imports no kernel)."""

    __slots__ = ("_groups", "_packed", "n", "params")

    def __init__(self, params: Sequence[RobotParams]) -> None:
        ps = tuple(params)
        if not ps or not all(type(q) is RobotParams for q in ps):
            raise ValueError(f"RowParams needs a non-empty sequence of RobotParams, got {params!r}")
        n = ps[0].n
        if any(q.n != n for q in ps):
            raise ValueError(
                f"RowParams: every robot needs the same n, got {sorted({q.n for q in ps})}"
            )
        self.params: tuple[RobotParams, ...] = ps
        self.n: int = n
        self._packed: dict[Callable, np.ndarray] = {}
        self._groups: list[tuple[RobotParams, np.ndarray]] | None = None

    def __len__(self) -> int:
        return len(self.params)

    def __repr__(self) -> str:
        return f"RowParams(<{len(self.params)} robots, n = {self.n}>)"

    def packed(self, pack: Callable[[Sequence[RobotParams]], np.ndarray]) -> np.ndarray:
        """``pack(self.params)``, (B, P), computed once per ``pack`` (read-only)."""
        a = self._packed.get(pack)
        if a is None:
            a = pack(self.params)
            a.setflags(write=False)
            self._packed[pack] = a
        return a

    def groups(self) -> list[tuple[RobotParams, np.ndarray]]:
        """[(q, rows)]: the robots sharing one RobotParams object q, rows an index array (the
        numpy reference steps each group as one batch), in order of first appearance."""
        if self._groups is None:
            idx: dict[int, list[int]] = {}
            for b, q in enumerate(self.params):
                idx.setdefault(id(q), []).append(b)
            self._groups = [(self.params[v[0]], np.array(v, dtype=np.intp)) for v in idx.values()]
        return self._groups

    def take(self, rows: Sequence[int] | np.ndarray) -> RowParams:
        """The robots ``rows`` (index array or sequence), packed rows carried over."""
        rows = np.asarray(rows, dtype=np.intp)
        out = RowParams([self.params[i] for i in rows])
        for k, a in self._packed.items():
            b = a[rows]
            b.setflags(write=False)
            out._packed[k] = b
        return out

    def with_rows(
        self, rows: Sequence[int] | np.ndarray, params: Sequence[RobotParams]
    ) -> RowParams:
        """A copy with robot rows[j] replaced by params[j] (packed rows updated, not rebuilt)."""
        rows = np.asarray(rows, dtype=np.intp)
        ps = list(self.params)
        for i, q in zip(rows, params, strict=True):
            ps[i] = q
        out = RowParams(ps)
        for k, a in self._packed.items():
            b = a.copy()
            if len(rows):
                b[rows] = k([ps[i] for i in rows])
            b.setflags(write=False)
            out._packed[k] = b
        return out
