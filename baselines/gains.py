"""Controller gains: frozen dataclasses with the paper's Section V values as defaults.

Every gain is a diagonal matrix, stored as the tuple of its diagonal. A gain can
be given as a scalar (``k`` times the identity), as the diagonal (a sequence) or
as a square diagonal matrix; anything else (wrong size, off-diagonal entries,
negative, NaN/inf) raises :class:`ValueError` naming the field. Zero entries are
allowed (e.g. ``Ki = 0`` gives a PD outer loop, ``Omega = 0`` switches the IFC
off); negative ones are not (eq. 13, 17, 19 require positive matrices).

Sizes: ``Kp``, ``Kd``, ``Ki`` act on xi (3). ``G`` acts on zeta' (2n) and
``Omega`` on f_cs (3n); they depend on the number of wheels, so a scalar is kept
as a scalar (broadcast when the controller is built), ``Omega`` may also be a
per-wheel triple (tiled over the wheels), and the final size is checked against
the controller's :class:`~owmr_gym.RobotParams` when the controller is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from owmr_gym.checks import check_choice

__all__ = [
    "PDPlusGains",
    "InverseDynamicsGains",
    "IFCGains",
    "INTEGRAL_SUBSPACES",
    "TORQUE_SUBSPACES",
    "diag_gain",
    "expand_gain",
]

#: IFC integral variants: "all" = eq. (19) as printed; "controllable" = anti-windup
#: projection onto the internal-force directions the null-space torques can reach.
INTEGRAL_SUBSPACES = ("all", "controllable")
#: IFC torque variants: "all" = tau_s of eq. (19) as printed; "null" = tau_s projected
#: onto Ker(Jbar^T), so that the IFC cannot move the body (decoupled from the motion loop).
TORQUE_SUBSPACES = ("all", "null")


def diag_gain(value: object, name: str, size: int | None = None) -> float | tuple[float, ...]:
    """Validate a diagonal gain; return a float (scalar gain) or the diagonal as a tuple.

    ``size`` is the required length of the diagonal (``None``: any length >= 1).
    Raises ``ValueError`` for a wrong size, a non-diagonal matrix, NaN/inf or a
    negative entry.
    """
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"gain {name} must be numeric, got {value!r}") from exc
    if a.ndim == 2:
        if a.shape[0] != a.shape[1]:
            raise ValueError(f"gain matrix {name} must be square, got shape {a.shape}")
        off = a - np.diag(np.diag(a))
        if np.any(off != 0.0):
            raise ValueError(f"gain matrix {name} must be diagonal (the paper's gains are)")
        a = np.diag(a)
    elif a.ndim > 2:
        raise ValueError(f"gain {name} must be a scalar, a diagonal or a matrix, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"gain {name} must be finite, got {a.tolist()}")
    if np.any(a < 0.0):
        raise ValueError(f"gain {name} must be >= 0 (a positive diagonal matrix), got {a.tolist()}")
    if a.ndim == 0:
        return float(a)
    if size is not None and a.shape[0] != size:
        raise ValueError(
            f"gain {name} must be a scalar or have {size} diagonal entries "
            f"(a {size}x{size} matrix), got {a.shape[0]}"
        )
    if a.shape[0] == 0:
        raise ValueError(f"gain {name} is empty")
    return tuple(float(x) for x in a)


def expand_gain(g: float | tuple[float, ...], name: str, size: int, tile: int = 0) -> np.ndarray:
    """Diagonal of gain ``g`` as an array of length ``size``.

    A scalar is broadcast; a diagonal of length ``tile`` (if given) is tiled
    ``size // tile`` times (per-wheel pattern); otherwise the length must be ``size``.
    """
    if isinstance(g, float):
        return np.full(size, g)
    a = np.asarray(g, dtype=float)
    if tile and a.shape[0] == tile and size % tile == 0:
        return np.tile(a, size // tile)
    if a.shape[0] != size:
        raise ValueError(
            f"gain {name} has {a.shape[0]} diagonal entries but this robot needs {size}"
            + (f" (or a per-wheel pattern of {tile})" if tile else "")
        )
    return a


@dataclass(frozen=True)
class PDPlusGains:
    """Gains of the PD+ regulator, eq. (13): tau_m = -J^T (Kp xi_e + Kd xi') - G zeta'."""

    Kp: float | tuple[float, ...] = (2.5, 2.5, 2.5)  #: [N, N, N m per m, m, rad] Section V-A
    Kd: float | tuple[float, ...] = (0.5, 0.5, 0.5)  #: [N s/m, N s/m, N m s/rad] Section V-A
    #: [N m s/rad] on zeta' (2n). The paper prints diag[0.5, 0.5, 0.5] but G
    #: multiplies the 6-vector zeta'; read as diag(0.5) of size 2n (notes, 2).
    G: float | tuple[float, ...] = (0.5, 0.5, 0.5, 0.5, 0.5, 0.5)

    def __post_init__(self) -> None:
        object.__setattr__(self, "Kp", diag_gain(self.Kp, "Kp", 3))
        object.__setattr__(self, "Kd", diag_gain(self.Kd, "Kd", 3))
        object.__setattr__(self, "G", diag_gain(self.G, "G"))


@dataclass(frozen=True)
class InverseDynamicsGains:
    """Gains of the inverse-dynamics tracker, eq. (17) (PID outer loop), Section V-B."""

    Kp: float | tuple[float, ...] = (5.0, 5.0, 5.0)  #: [1/s^2] Section V-B
    Kd: float | tuple[float, ...] = (2.5, 2.5, 2.5)  #: [1/s] Section V-B
    Ki: float | tuple[float, ...] = (0.25, 0.25, 0.25)  #: [1/s^3] Section V-B

    def __post_init__(self) -> None:
        for name in ("Kp", "Kd", "Ki"):
            object.__setattr__(self, name, diag_gain(getattr(self, name), name, 3))


@dataclass(frozen=True)
class IFCGains:
    """Gains and options of the integral internal-force feedback, eq. (19).

    ``Omega`` acts on f_cs (3n); the default is Section V-A (regulation),
    :meth:`tracking` gives Section V-B's. ``integral_subspace``: ``"all"``
    integrates every component of f_cs as eq. (19) prints; ``"controllable"``
    integrates only its projection onto the internal-force directions that
    torques in Ker(Jbar^T) can change at the current state (anti-windup; notes,
    section 2: Ker(Q_c^T) has 6 dimensions, such torques only 2n - 3 = 3).
    ``torque_subspace``: ``"all"`` applies tau_s as eq. (19) prints (it has a
    component along Jbar, so it also moves the body, and a constant F_cs
    shifts the PD+ equilibrium); ``"null"`` applies N N^T tau_s, its part in
    Ker(Jbar^T), which changes the internal force only. With both options
    ("controllable", "null") the force loop on the controllable subspace is
    exactly df_cs/dt = -Omega f_cs (checked in the tests).
    ``f_cs_des`` is 0 for the OWMR (Section IV-C) and is not a field.

    ``row_scale``: ``None`` (default), or one factor >= 0 per robot of a batch of B
    (a sequence of B floats): row b uses ``row_scale[b] * Omega``, e.g. (1, 0) runs
    "with IFC" and "without IFC" (Omega = 0 gives F_cs = 0 and tau_s = 0 exactly) in
    one batched controller. A controller built with it accepts only batches of B.

    Only the force entries of Omega act: the IFC torque is P^T Qhat^-T F_cs and the
    third column of each P_i^T(1:2, :) is zero while Q_i^-T leaves the x, y parts of
    F_cs,i unchanged, so the moment entries (every third, the 2 of Section V-A and the
    10 of Section V-B) do not change tau_s (tested).
    """

    #: [1/s] Section V-A: diag[10, 10, 2, 10, 10, 2, 10, 10, 2] (per wheel: x, y, torque)
    Omega: float | tuple[float, ...] = (10.0, 10.0, 2.0, 10.0, 10.0, 2.0, 10.0, 10.0, 2.0)
    integral_subspace: str = field(default="all")  #: "all" (eq. 19) or "controllable"
    torque_subspace: str = field(default="all")  #: "all" (eq. 19) or "null"
    #: [-] per-robot factor on Omega for a batch of B robots (None: the same Omega for all)
    row_scale: tuple[float, ...] | None = field(default=None)

    def __post_init__(self) -> None:
        om = diag_gain(self.Omega, "Omega")
        if isinstance(om, tuple) and len(om) % 3 != 0:
            raise ValueError(
                f"gain Omega acts on f_cs (3 entries per wheel); got {len(om)} diagonal entries"
            )
        object.__setattr__(self, "Omega", om)
        check_choice(self.integral_subspace, "IFCGains.integral_subspace", INTEGRAL_SUBSPACES)
        check_choice(self.torque_subspace, "IFCGains.torque_subspace", TORQUE_SUBSPACES)
        if self.row_scale is not None:
            rs = diag_gain(self.row_scale, "row_scale")
            if isinstance(rs, float):
                raise ValueError(
                    "IFCGains.row_scale must be one factor per robot of the batch (a sequence "
                    f"of B >= 1 floats) or None, got the scalar {self.row_scale!r}"
                )
            object.__setattr__(self, "row_scale", rs)

    @classmethod
    def regulation(cls, **kw: object) -> IFCGains:
        """Section V-A: Omega = diag[10, 10, 2] per wheel."""
        return cls(Omega=(10.0, 10.0, 2.0) * 3, **kw)  # type: ignore[arg-type]

    @classmethod
    def tracking(cls, **kw: object) -> IFCGains:
        """Section V-B: Omega = diag[25, 25, 10] per wheel."""
        return cls(Omega=(25.0, 25.0, 10.0) * 3, **kw)  # type: ignore[arg-type]
