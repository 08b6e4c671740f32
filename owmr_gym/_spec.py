"""The plant's shared vocabulary: options, kernel codes, constants, layouts and messages.

A private module with public names, at the bottom of the plant's import graph: the
numpy reference (:mod:`owmr_gym.dynamics`, :mod:`owmr_gym.integrate`), the numba
kernels (:mod:`owmr_gym._jit`) and the dispatch between them (:mod:`owmr_gym.backend`)
all import it, and it imports none of them (only :mod:`owmr_gym.checks`). Everything
that more than one of them needs is defined here once:

- :class:`PlantSpec`, the validated options of a control period (plant, disturbance,
  method, dt, substeps, rtol, atol, max_steps);
- the kernel codes (:class:`Plant`, :class:`Disturbance`, :class:`Method`,
  :class:`Status`): one ``IntEnum`` each, whose member order IS the code the numba
  kernels receive, and whose labels are the option strings (``"eq20-literal"`` ...);
- the DOP853 tableau and step-size control constants, the tolerances' defaults and
  bounds, and the blow-up limit;
- the layout of a kernel's output row (:func:`step_row_offsets`), plain integer
  arithmetic that :mod:`owmr_gym._jit` compiles as it is;
- the error messages of a blow-up, a step-count or step-size failure.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from .checks import as_array, check_choice, check_int, check_positive

__all__ = [
    "Plant",
    "Disturbance",
    "Method",
    "Status",
    "PLANTS",
    "DISTURBANCES",
    "METHODS",
    "CONTACTS",
    "PlantSpec",
    "DEFAULT_RTOL",
    "ATOL_PER_RTOL",
    "MIN_RTOL",
    "MIN_ATOL",
    "MAX_STEPS_PER_PERIOD",
    "BLOWUP_LIMIT",
    "SAFETY",
    "MIN_FACTOR",
    "MAX_FACTOR",
    "ERR_EXP",
    "MIN_STEP_FRACTION",
    "LAST_STRETCH",
    "dop853_tableau",
    "step_row_offsets",
    "eval_row_offsets",
    "check_state",
    "check_torque",
    "broadcast_batch",
    "check_substeps",
    "check_max_steps",
    "check_tolerances",
    "check_integration",
    "BLOWUP_MESSAGE",
    "nonfinite_message",
    "max_steps_message",
    "underflow_message",
]


# --------------------------------------------------------------------------- #
# Kernel codes: one enum per choice; member value = code, label = option string
# --------------------------------------------------------------------------- #
class _Coded(IntEnum):
    """An option whose members are numbered for the kernels and named for users."""

    @property
    def label(self) -> str:
        """The option string: the member name in lower case, ``_`` read as ``-``."""
        return self.name.lower().replace("_", "-")

    @classmethod
    def labels(cls) -> tuple[str, ...]:
        return tuple(m.label for m in cls)

    @classmethod
    def code(cls, label: str) -> int:
        """The kernel code of an option string (validated beforehand)."""
        return int(cls[label.upper().replace("-", "_")])


class Plant(_Coded):
    """``plant=``: the full plant (eq. 5, all rows) or the compact one (eq. 6-7)."""

    FULL = 0
    COMPACT = 1


class Disturbance(_Coded):
    """``disturbance=``: the three readings of eq. (20) (owmr_gym.dynamics)."""

    NONE = 0
    DEADZONE = 1
    EQ20_LITERAL = 2


class Method(_Coded):
    """``method=``: fixed-step RK4 or adaptive DOP853 over a control period."""

    RK4 = 0
    DOP853 = 1


class Status(IntEnum):
    """What a kernel returns; :mod:`owmr_gym.backend` turns it into an exception."""

    OK = 0
    BAD_INPUT = 1  #: the state or the torque is not finite (ValueError)
    BLOWUP = 2  #: the end state is not finite or above BLOWUP_LIMIT
    BAD_ACCEL = 3  #: xi'' not finite
    BAD_FORCE = 4  #: the interactive force not finite
    MAX_STEPS = 5  #: method "dop853": the step cap was reached
    STEP_UNDERFLOW = 6  #: method "dop853": the step fell below MIN_STEP_FRACTION dt


PLANTS = Plant.labels()  #: ("full", "compact")
DISTURBANCES = Disturbance.labels()  #: ("none", "deadzone", "eq20-literal")
METHODS = Method.labels()  #: ("rk4", "dop853")
#: ``contact=``: "rigid" (no slip, eq. 3) or "friction" (friction cones, owmr_gym.contact)
CONTACTS = ("rigid", "friction")

# --------------------------------------------------------------------------- #
# Constants
# --------------------------------------------------------------------------- #
#: relative tolerance of ``method="dop853"``. Measured at the env period dt = 0.02 s with 4
#: substeps (first trial step 5 ms), atol = ATOL_PER_RTOL * rtol, numba kernel (issue 6):
#: zero-torque energy drift from the notes' start (bench.energy_drift), max over 10 s, is
#: 5.9e-7 / 2.7e-7 / 6.3e-8 / 1.6e-8 / 1.3e-8 at rtol 1e-6 / 3e-7 / 1e-7 / 3e-8 / 1e-8, at
#: 25.6 / 25.9 / 26.2 / 26.8 / 28.7 evaluations per period (about 2.1 steps; RK4 x 4 takes
#: 17 and drifts 2.4e-4). The paper's closed loops (PD+ regulation, inverse-dynamics
#: tracking, dead zone, 10 s) stay within 3e-11 of solve_ivp at all of them. 1e-7 is the
#: cheapest with a wide (16x) margin on the 1e-6 drift goal; tighter costs ~1-10% more.
#: With 1 substep (first trial step = dt) at 1e-7: 17.8 evaluations, drift 2.3e-7.
DEFAULT_RTOL = 1e-7

#: default absolute tolerance of ``method="dop853"`` is ``ATOL_PER_RTOL * rtol``, in state
#: units (m, rad, m/s, rad/s): it only matters for components near zero (velocities
#: ~0.1-1 m/s, angles ~1 rad), where it keeps the control relative down to 1e-3 of them.
#: (Measured at rtol 1e-7: atol = rtol, 1e-3 rtol, 1e-6 rtol give drift 1.0e-7, 6.3e-8,
#: 6.0e-8 at the same 26.2 evaluations per period.)
ATOL_PER_RTOL = 1e-3

#: smallest rtol: 100 float64 epsilons (2.2e-14), the floor scipy.integrate.solve_ivp
#: applies too. Below it the tolerance asks for more than the rounding of the state
#: itself (eps |y|, summed over 12 stages) lets the local error estimate resolve: that
#: estimate is rounding noise, and from about rtol 1e-20 the steps fail outright (measured
#: on 50 random states and torques at dt = 0.02 s: 10/50 periods hit the step cap at
#: 1e-20, 50/50 at 1e-25; rtol 1e-30 ended every period in a step underflow).
MIN_RTOL = 100.0 * float(np.finfo(np.float64).eps)

#: smallest atol: the smallest normal float64 (2.2e-308); below it the error scale is
#: subnormal and error / scale overflows.
MIN_ATOL = float(np.finfo(np.float64).tiny)

#: cap on the DOP853 steps (accepted + rejected) in one control period; beyond it
#: NumericalError (the state is blowing up or the tolerance is out of reach)
MAX_STEPS_PER_PERIOD = 10_000

#: |state| above this (or non-finite) at the end of a period is a blow-up (NumericalError)
BLOWUP_LIMIT = 1e12

# DOP853 step-size control (Hairer, Norsett, Wanner, Solving ODEs I, sec. II.4, II.10)
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
ERR_EXP = -1.0 / 8.0  #: the error estimate is of order 8 in h (7 + 1)
MIN_STEP_FRACTION = 1e-12  #: a step below this fraction of dt is an underflow: NumericalError
LAST_STRETCH = 1.01  #: Hairer's DOP853: take the rest of the period if t + 1.01 h >= dt


@functools.cache
def dop853_tableau() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A (12, 12), B (12,), C (12,), E3 (13,), E5 (13,)) of Dormand-Prince 8(5,3)
    (Hairer, Norsett, Wanner, Solving ODEs I, sec. II.10), read from scipy's public
    class attributes scipy.integrate.DOP853.A/.B/.C/.E3/.E5. E3/E5 weigh the 12
    stages and, as 13th entry, f at the new point (FSAL); read-only copies."""
    from scipy.integrate import DOP853

    arrs = tuple(
        np.array(getattr(DOP853, k), dtype=np.float64, order="C")
        for k in ("A", "B", "C", "E3", "E5")
    )
    for a in arrs:
        a.setflags(write=False)
    A, B, C, E3, E5 = arrs
    if A.shape != (12, 12) or B.shape != (12,) or E3.shape != (13,) or E5.shape != (13,):
        raise ImportError("scipy.integrate.DOP853 has an unexpected tableau layout")
    return A, B, C, E3, E5


# --------------------------------------------------------------------------- #
# Layouts of the kernels' output rows (plain integer code: numba compiles it as is)
# --------------------------------------------------------------------------- #
def step_row_offsets(n):
    """Offsets of a control period's output row for n wheels, S = 2n + 6:
    (o_f, o_fcs, o_zd, o_td, o_w, width) for the row
    state (S) | f (3n) | f_cs (3n) | zeta' (2n) | tau_d (2n) | work (1)."""
    S = 2 * n + 6
    o_f = S
    o_fcs = o_f + 3 * n
    o_zd = o_fcs + 3 * n
    o_td = o_zd + 2 * n
    o_w = o_td + 2 * n
    return o_f, o_fcs, o_zd, o_td, o_w, o_w + 1


def eval_row_offsets(n):
    """Offsets of a plant evaluation's output row for n wheels, S = 2n + 6:
    (o_zdd, o_f, o_fc, o_fcs, o_fcm, o_td, width) for the row
    ds (S) | zeta'' (2n) | f (3n) | f_c (3n) | f_cs (3n) | f_cm (3n) | tau_d (2n)."""
    S = 2 * n + 6
    o_zdd = S
    o_f = o_zdd + 2 * n
    o_fc = o_f + 3 * n
    o_fcs = o_fc + 3 * n
    o_fcm = o_fcs + 3 * n
    o_td = o_fcm + 3 * n
    return o_zdd, o_f, o_fc, o_fcs, o_fcm, o_td, o_td + 2 * n


# --------------------------------------------------------------------------- #
# Validation
# --------------------------------------------------------------------------- #
def check_state(s: object, p, name: str = "state") -> np.ndarray:
    """Validated state array, shape (..., 2n + 6) (p: RobotParams)."""
    return as_array(s, name, p.state_dim)


def check_torque(tau: object, p, name: str = "tau") -> np.ndarray:
    """Validated torque array, shape (..., 2n) (p: RobotParams)."""
    return as_array(tau, name, 2 * p.n)


def broadcast_batch(s: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Broadcast the batch axes of a state (..., 2n+6) and a torque (..., 2n).

    Raises ``ValueError`` naming both shapes when they do not broadcast.
    """
    ls, lt = s.shape[:-1], tau.shape[:-1]
    if ls == lt:
        return s, tau
    try:
        lead = np.broadcast_shapes(ls, lt)
    except ValueError:
        raise ValueError(
            f"the batch shape {ls} of the state and {lt} of the torque do not broadcast; "
            f"give tau shape {(*ls, tau.shape[-1])} or a single torque ({tau.shape[-1]},)"
        ) from None
    return np.broadcast_to(s, (*lead, s.shape[-1])), np.broadcast_to(tau, (*lead, tau.shape[-1]))


def check_substeps(substeps: object) -> int:
    """``substeps`` as an int >= 1 (ValueError otherwise)."""
    return check_int(substeps, "substeps")


def check_max_steps(max_steps: object) -> int:
    """``max_steps`` as an int >= 1 (ValueError otherwise)."""
    return check_int(max_steps, "max_steps")


def _real(x: object) -> float:
    """float(x), NaN for anything that is not a real number (booleans included)."""
    if isinstance(x, bool):
        return math.nan
    try:
        return float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def check_tolerances(rtol: object, atol: object) -> tuple[float, float]:
    """(rtol, atol) as floats: rtol in [MIN_RTOL, 1), atol finite >= MIN_ATOL or None
    (then ATOL_PER_RTOL * rtol). ValueError otherwise."""
    if type(rtol) is float and MIN_RTOL <= rtol < 1.0:  # the common case, no conversion
        r = rtol
    else:
        r = _real(rtol)
        if not (0.0 < r < 1.0):
            raise ValueError(
                f"rtol (relative tolerance of method 'dop853') must be a finite number in "
                f"(0, 1), got {rtol!r}"
            )
        if r < MIN_RTOL:
            raise ValueError(
                f"rtol (relative tolerance of method 'dop853') = {rtol!r} is below "
                f"{MIN_RTOL:.3g} = 100 float64 epsilons, the smallest tolerance float64 "
                "arithmetic can deliver (below it the error estimate is rounding noise; far "
                f"below, every step ends in NumericalError); use rtol >= {MIN_RTOL:.3g}"
            )
    if atol is None:
        return r, ATOL_PER_RTOL * r
    a = _real(atol)
    if not (0.0 < a < math.inf):
        raise ValueError(
            f"atol (absolute tolerance of method 'dop853') must be a finite number > 0 "
            f"or None (ATOL_PER_RTOL * rtol), got {atol!r}"
        )
    if a < MIN_ATOL:
        raise ValueError(
            f"atol (absolute tolerance of method 'dop853') = {atol!r} is below "
            f"{MIN_ATOL:.3g}, the smallest normal float64 (the error scale would be "
            "subnormal); use a larger atol or None (ATOL_PER_RTOL * rtol)"
        )
    return r, a


def check_integration(method, rtol, atol, max_steps) -> tuple[str, float, float, int]:
    """Validated (method, rtol, atol, max_steps); the tolerances are checked for every
    method (so a bad value never passes silently), used only by "dop853"."""
    method = check_choice(method, "method", METHODS)
    return method, *check_tolerances(rtol, atol), check_max_steps(max_steps)


# --------------------------------------------------------------------------- #
# The options of a control period
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, kw_only=True)
class PlantSpec:
    """The validated options of one control period (everything but the robot and the
    implementation): ``plant_step(s, tau, p, spec)``, ``PlantStepper(p, spec)``.

    Fields (keyword-only; validated in ``__post_init__``, ``ValueError`` naming the
    field and what is allowed):
        dt: [s] control period, finite > 0 (the torque is held over it)
        substeps: int >= 1; "rk4": RK4 steps per period, "dop853": the first trial
            step is dt / substeps
        plant: one of :data:`PLANTS` (default "full")
        disturbance: one of :data:`DISTURBANCES` (default "none"), eq. (20)
        method: one of :data:`METHODS` (default "rk4")
        rtol: [-] relative tolerance of "dop853", in [MIN_RTOL, 1) (default DEFAULT_RTOL)
        atol: [state units] absolute tolerance of "dop853", finite >= MIN_ATOL; None
            (default) is stored as ATOL_PER_RTOL * rtol
        max_steps: int >= 1, cap on the "dop853" steps per period (MAX_STEPS_PER_PERIOD)
        contact: one of :data:`CONTACTS` (default "rigid"); "friction" is the friction
            plant of :mod:`owmr_gym.contact` (state (..., 4n + 6), full plant only)

    The tolerances are checked for every method, used by "dop853" only. A new plant
    option (e.g. a contact model) is one more field here with its code enum above.
    """

    dt: float
    substeps: int = 1
    plant: str = "full"
    disturbance: str = "none"
    method: str = "rk4"
    rtol: float = DEFAULT_RTOL
    atol: float | None = None
    max_steps: int = MAX_STEPS_PER_PERIOD
    contact: str = "rigid"

    def __post_init__(self) -> None:
        check_choice(self.plant, "plant", PLANTS)
        check_choice(self.contact, "contact", CONTACTS)
        if self.contact == "friction" and self.plant != "full":
            raise ValueError(
                f"contact 'friction' is the full plant (eq. 5) with friction cones; it needs "
                f"plant 'full', got plant {self.plant!r}"
            )
        check_choice(self.disturbance, "disturbance", DISTURBANCES)
        if not (type(self.dt) is float and 0.0 < self.dt < math.inf):
            object.__setattr__(self, "dt", check_positive(self.dt, "dt (control period)"))
        if type(self.substeps) is not int or self.substeps < 1:
            object.__setattr__(self, "substeps", check_substeps(self.substeps))
        method, rtol, atol, max_steps = check_integration(
            self.method, self.rtol, self.atol, self.max_steps
        )
        object.__setattr__(self, "method", method)
        object.__setattr__(self, "rtol", rtol)
        object.__setattr__(self, "atol", atol)
        object.__setattr__(self, "max_steps", max_steps)

    @property
    def h(self) -> float:
        """[s] the RK4 step (and the first DOP853 trial step), dt / substeps."""
        return self.dt / self.substeps

    @property
    def codes(self) -> tuple[int, int, int]:
        """Kernel codes (plant, disturbance, method)."""
        return (
            Plant.code(self.plant),
            Disturbance.code(self.disturbance),
            Method.code(self.method),
        )


# --------------------------------------------------------------------------- #
# Messages (one text per failure, numpy reference and kernels alike)
# --------------------------------------------------------------------------- #
BLOWUP_MESSAGE = (
    "integration blew up (non-finite or |state| > 1e12); the torque or the "
    "step is too large for this state: use more substeps"
)


def nonfinite_message(what: str) -> str:
    """The plant evaluation produced a non-finite ``what`` (xi_ddot, f, ...)."""
    return (
        f"the plant produced a non-finite {what} (numerical blow-up); "
        "reduce the step or the torque, or check the state"
    )


def max_steps_message(max_steps: int, dt: float, rtol: float, atol: float) -> str:
    return (
        f"method 'dop853' needed more than max_steps = {max_steps} steps in one control "
        f"period dt = {dt} s (rtol = {rtol}, atol = {atol}): the state is blowing up or the "
        "tolerance is out of reach; reduce the torque, loosen rtol/atol or raise max_steps"
    )


def underflow_message(dt: float, rtol: float, atol: float) -> str:
    return (
        f"method 'dop853': the step fell below {MIN_STEP_FRACTION:g} of the control period "
        f"dt = {dt} s (rtol = {rtol}, atol = {atol}): the integration is blowing up "
        "(non-finite or exploding state); reduce the torque or check the state"
    )
