"""The reference controllers' laws as data: the seam to their compiled twins.

A reference controller (``baselines``: PD+ eq. 13, inverse dynamics eq. 17, with or
without the IFC of eq. 19) describes its law with a :class:`LawSpec` (its
``law()`` method); this package, which never imports the controllers, evaluates a
spec in compiled code (:mod:`owmr_gym._ctrl_jit`, numba): batched with
:func:`evaluate`, and per robot inside the env's fused residual step. The numpy
controllers stay the reference; the compiled laws agree with them to 1e-12
(relative; the eq. (7) estimate of ``force_source="estimated"`` to eps * cond(A A^T),
about 1e-11, as the compact plant's kernel), which tests/test_ctrl_jit.py checks.

Integrator state: one array (..., :attr:`LawSpec.width`), the motion integrator
first (inverse dynamics: the integral of xi_e, 3), then the IFC's integral of f_cs
(3n): the order of ``Controller.integrator_sizes``.

Nothing here imports numba; :func:`evaluate` and :meth:`LawSpec.kernel_args` do.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag

import numpy as np

from .checks import check_choice, check_positive
from .params import RobotParams

__all__ = ["Law", "LawFlag", "LawSpec", "compiled_available", "evaluate"]


class Law(IntEnum):
    """The motion law; the member value IS the code the kernels receive."""

    PDPLUS = 0  #: eq. (13), gains (Kp 3, Kd 3, G 2n)
    INVDYN = 1  #: eq. (17), gains (Kp 3, Kd 3, Ki 3)


class LawFlag(IntFlag):
    """Options of a law, one bit each (the kernels test them)."""

    WRAP = 1  #: wrap theta - theta_r to (-pi, pi]
    IFC = 2  #: add tau_s of eq. (19)
    ESTIMATED = 4  #: IFC fed the eq. (7) estimate instead of the measured f
    CONTROLLABLE = 8  #: IFC integral on the controllable subspace (Im B)
    NULL_TORQUE = 16  #: IFC torque projected onto Ker(Jbar^T)


#: lipar layout (int64): law, n, flags, omega rows (0: one Omega for all), width, motion
#: integrator width, and the offsets in lpar of the gains, M_zeta, Omega, packed params
LIPAR = ("law", "n", "flags", "rows", "width", "k_motion", "o_gain", "o_mz", "o_omega", "o_prm")


@dataclass(frozen=True, eq=False)
class LawSpec:
    """One reference law, its gains and options, validated once here.

    law: :class:`Law`; params: the controller's robot model; gains: the motion gains'
    diagonals concatenated, PD+ (Kp (3), Kd (3), G (2n)), inverse dynamics (Kp, Kd, Ki,
    3 each); wrap_angle: wrap the orientation error; omega: ``None`` (no IFC), the IFC's
    Omega (3n,) or one per robot of a batch of B (B, 3n) (``IFCGains.row_scale``);
    force_source ``"measured"`` / ``"estimated"``; integral_subspace ``"all"`` /
    ``"controllable"``; torque_subspace ``"all"`` / ``"null"`` (see ``baselines.ifc``).
    """

    law: Law
    params: RobotParams
    gains: np.ndarray
    wrap_angle: bool = True
    omega: np.ndarray | None = None
    force_source: str = "measured"
    integral_subspace: str = "all"
    torque_subspace: str = "all"

    def __post_init__(self) -> None:
        object.__setattr__(self, "law", Law(self.law))
        if not isinstance(self.params, RobotParams):
            raise ValueError(f"params must be a RobotParams, got {type(self.params).__name__}")
        n = self.params.n
        g = np.array(self.gains, dtype=float).ravel()
        size = 6 + 2 * n if self.law == Law.PDPLUS else 9
        if g.shape != (size,) or not np.isfinite(g).all():
            raise ValueError(f"{self.law.name} needs {size} finite gains, got {g.shape}")
        object.__setattr__(self, "gains", g)
        if self.omega is not None:
            om = np.array(self.omega, dtype=float)
            if om.shape[-1:] != (3 * n,) or om.ndim > 2 or not np.isfinite(om).all():
                raise ValueError(f"omega must be finite, (3n,) or (B, 3n), got {om.shape}")
            object.__setattr__(self, "omega", om)
        check_choice(self.force_source, "force_source", ("measured", "estimated"))
        check_choice(self.integral_subspace, "integral_subspace", ("all", "controllable"))
        check_choice(self.torque_subspace, "torque_subspace", ("all", "null"))

    @property
    def sizes(self) -> dict[str, int]:
        """Integrator name -> size, in the packed order (``Controller.integrator_sizes``)."""
        out = {"xi_e": 3} if self.law == Law.INVDYN else {}
        if self.omega is not None:
            out["f_cs"] = 3 * self.params.n
        return out

    @property
    def width(self) -> int:
        """The packed integrator width k (0, 3, 3n or 3 + 3n)."""
        return sum(self.sizes.values())

    @property
    def rows(self) -> int:
        """B if Omega is per robot ((B, 3n)), else 0 (any batch)."""
        return 0 if self.omega is None or self.omega.ndim == 1 else self.omega.shape[0]

    @property
    def flags(self) -> int:
        f = LawFlag.WRAP if self.wrap_angle else LawFlag(0)
        if self.omega is not None:
            f |= LawFlag.IFC
            if self.force_source == "estimated":
                f |= LawFlag.ESTIMATED
            if self.integral_subspace == "controllable":
                f |= LawFlag.CONTROLLABLE
            if self.torque_subspace == "null":
                f |= LawFlag.NULL_TORQUE
        return int(f)

    def kernel_args(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(lpar float64, lipar int64): the kernels' packed arguments for control period
        ``dt`` [s]. lpar = (dt, gains, M_zeta (2n), Omega (3n or B 3n), packed params
        (``_jit.pack_params``)); lipar: see :data:`LIPAR`. Imports numba."""
        from ._jit import pack_params

        p = self.params
        om = np.zeros(3 * p.n) if self.omega is None else self.omega.ravel()
        parts = [np.array([check_positive(dt, "dt")]), self.gains, p.M_zeta, om, pack_params(p)]
        offs = np.cumsum([0, *(len(x) for x in parts)])
        lpar = np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)
        k_motion = 3 if self.law == Law.INVDYN else 0
        lipar = np.array(
            [int(self.law), p.n, self.flags, self.rows, self.width, k_motion, *offs[1:5]],
            dtype=np.int64,
        )
        return lpar, lipar


def compiled_available() -> bool:
    """True if :func:`evaluate` runs: numba imports and the backend setting is not
    ``"numpy"`` (``OWMR_BACKEND=numpy`` keeps every caller on the numpy controllers)."""
    from . import backend

    return backend.get_backend() != "numpy" and backend.numba_available()


def evaluate(
    spec: LawSpec,
    fo: np.ndarray,
    state: np.ndarray,
    dt: float,
    episode_start: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The compiled law of ``spec`` on a batch: (tau (N, 2n) [N m], new state (N, k)).

    fo: full observations (N, 15+9n) (:mod:`owmr_gym.fullobs`); state: the packed
    integrators (N, k = spec.width) before the step; dt: the control period [s];
    episode_start: (N,) bool, rows whose integrators start from zero (None: none).
    The inputs are not modified. A non-finite result is returned as it is (the
    callers decide: the env terminates the row). Equals the numpy controller's
    ``predict(fo, state=state, episode_start=episode_start)`` (see the module doc).
    """
    from . import _ctrl_jit

    fo = np.ascontiguousarray(fo, dtype=np.float64)
    n = spec.params.n
    if fo.ndim != 2 or fo.shape[1] != 15 + 9 * n:
        raise ValueError(f"fo must have shape (N, {15 + 9 * n}), got {fo.shape}")
    N = fo.shape[0]
    state = np.ascontiguousarray(state, dtype=np.float64)
    if state.shape != (N, spec.width):
        raise ValueError(f"state must have shape ({N}, {spec.width}), got {state.shape}")
    if spec.rows and spec.rows != N:
        raise ValueError(f"this law has one Omega per robot (B = {spec.rows}); the batch is {N}")
    es = np.zeros(N, bool) if episode_start is None else np.asarray(episode_start, bool)
    if es.shape != (N,):
        raise ValueError(f"episode_start must have shape ({N},), got {es.shape}")
    lpar, lipar = spec.kernel_args(dt)
    tau = np.empty((N, 2 * n))
    new = np.empty((N, spec.width))
    _ctrl_jit.law_batch(fo, state, es, tau, new, lpar, lipar)
    return tau, new
