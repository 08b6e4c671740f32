"""The env's options: ONE declaration per ``gym.make`` keyword, and what derives from it.

Each option is a field of the frozen :class:`EnvConfig` declared with
:func:`_option`: its default (the field default), its check (a function that
returns the validated, normalised value), its documentation (one line, with the
unit) and the action mode it applies to (None: all). Which options only one task's
env accepts is the task registry's (``owmr_gym.tasks.TaskSpec.options``). From these
fields derive

- the defaults and :func:`valid_kwargs` (``dataclasses.fields``),
- the validation (:meth:`EnvConfig.__post_init__` runs the checks in field order,
  so a check may use the fields above it, e.g. ``params.n``),
- and, in :mod:`.signature`, the "Arguments" table of the env docstrings and the typed
  keyword signatures of the env classes and the vector entry points, which ``help`` and
  ``inspect`` show instead of ``**kwargs``.

The residual mode's controller options are checked by
:mod:`owmr_gym.envs.controller` (its ``check_controller``, ``check_controller_kwargs``,
``check_ifc``); this module only calls them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..checks import check_choice, check_positive
from ..dynamics import DISTURBANCES, PLANTS
from ..integrate import DEFAULT_RTOL, MAX_STEPS_PER_PERIOD, METHODS, _check_integration
from ..integrate import _check_substeps as _integrate_substeps
from ..params import RobotParams
from ..tasks import TASK_NAMES, TASKS
from . import _fieldchecks as fc
from ._refgen import REFERENCE_KINDS
from .controller import check_controller, check_controller_kwargs, check_ifc

__all__ = [
    "ACTION_MODES",
    "MAX_LIMIT",
    "NULL_SPACES",
    "OBSERVATION_MODES",
    "RESIDUAL_BASES",
    "RESIDUAL_ONLY",
    "RESIDUAL_SPACES",
    "EnvConfig",
    "make_config",
    "real_array",
    "valid_kwargs",
]

ACTION_MODES = ("torque", "wrench", "residual")
#: wrench mode's null-space parametrisation: the projector onto Ker(Jbar^T) (v2) or the
#: SVD basis of v0/v1 (discontinuous in the state; kept for those versions)
NULL_SPACES = ("projector", "svd")
#: residual mode: the residual acts on every motor ("full"), only in Ker(Jbar^T) ("null"),
#: or lowers each motor's torque cap below its limit ("cap": tau = clip(tau_ref, +-c)),
#: or blends two reference controllers per motor ("blend", with ``blend_controller``)
RESIDUAL_SPACES = ("full", "null", "cap", "blend")
#: residual mode: the residual is added to the reference controller's raw torque ("raw",
#: v2's behaviour) or to it clipped to +-torque_limit ("clipped": authority on every step)
RESIDUAL_BASES = ("raw", "clipped")
OBSERVATION_MODES = ("default", "full")
#: [N m, N] largest torque / wrench / null-space limit: its square times 2n stays far from
#: float overflow, so tau^T tau (eq. 21) and the reward are finite for any reachable torque
MAX_LIMIT = 1e150


# ----------------------------------------------------------------------------- checks
def _describe(x: object) -> str:
    r = repr(x)
    return f"{type(x).__name__} {r if len(r) <= 80 else r[:77] + '...'}"


def real_array(x: object, what: str) -> np.ndarray:
    """``x`` as a float64 array; ``ValueError`` naming ``what`` for strings, complex
    values (never silently dropped to their real part) and other non-numbers."""
    if isinstance(x, np.ndarray) and x.dtype.kind not in "biuf":
        raise ValueError(f"{what} must be real numbers, got a {x.dtype} array")
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be real numbers, got {_describe(x)}") from exc


def _not_bool(v: object, name: str, what: str) -> None:
    """Booleans (and strings) are not numbers here: ``dt=True`` must not mean 1 s."""
    if isinstance(v, bool | np.bool_ | str | bytes) or (
        isinstance(v, np.ndarray) and v.dtype.kind in "bUS"
    ):
        raise ValueError(f"{name} must be {what}, got {v!r}")
    if isinstance(v, list | tuple) and any(isinstance(x, bool | np.bool_ | str | bytes) for x in v):
        raise ValueError(f"{name} must be {what}, got {v!r}")


def _number(*, zero: bool = False) -> Callable[[object, str, Any], float]:
    def check(v: object, name: str, cfg: Any) -> float:
        _not_bool(v, name, "a real number")
        return check_positive(v, name, allow_zero=zero)

    return check


def _limit(unit: str) -> Callable[[object, str, Any], float]:
    def check(v: object, name: str, cfg: Any) -> float:
        _not_bool(v, name, f"a real number [{unit}]")
        x = check_positive(v, name)
        if x > MAX_LIMIT:
            raise ValueError(f"{name} must be <= {MAX_LIMIT:g} {unit}, got {v!r}")
        return x

    return check


def _vec(v: object, name: str, sizes: dict[int, Any], what: str, unit: str) -> np.ndarray:
    _not_bool(v, name, what)
    a = real_array(v, f"{name} ({what})").reshape(-1)
    if a.size not in sizes:
        raise ValueError(f"{name} must be {what}, got {a.size} values")
    if not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{name} must be finite and > 0, got {a.tolist()}")
    if np.any(a > MAX_LIMIT):
        raise ValueError(
            f"{name} must be <= {MAX_LIMIT:g} {unit} (tau^T tau and the reward must stay "
            f"finite), got {a.tolist()}"
        )
    return sizes[a.size](a)


def _params(v: object, name: str, cfg: Any) -> RobotParams:
    p = RobotParams() if v is None else v
    if not isinstance(p, RobotParams):
        raise ValueError(f"params must be an owmr_gym.RobotParams, got {type(p).__name__}")
    return p


def _choice(allowed: tuple[str, ...]) -> Callable[[object, str, Any], str]:
    def check(v: object, name: str, cfg: Any) -> str:
        return check_choice(v, name, allowed)

    return check


def _dt(v: object, name: str, cfg: Any) -> float:
    _not_bool(v, name, "a real number [s]")
    return check_positive(v, "dt (control period)")


def _substeps(v: object, name: str, cfg: Any) -> int:
    return _integrate_substeps(v)


def _rtol(v: object, name: str, cfg: Any) -> float:
    _not_bool(v, name, "a real number in (0, 1)")
    return _check_integration(cfg.integrator, v, None, MAX_STEPS_PER_PERIOD)[1]


def _torque_limit(v: object, name: str, cfg: Any) -> np.ndarray:
    n = cfg.params.n
    return _vec(
        v,
        name,
        {1: lambda a: np.full(2 * n, a[0]), 2: lambda a: np.tile(a, n), 2 * n: lambda a: a},
        f"a positive number [N m], a pair (rolling, steering) or {2 * n} per-motor limits",
        "N m",
    )


def _wrench_limit(v: object, name: str, cfg: Any) -> np.ndarray:
    return _vec(v, name, {3: lambda a: a}, "three limits (F_x, F_y, M_z)", "N, N m")


def _controller(v: object, name: str, cfg: Any) -> object:
    return check_controller(v, cfg.task)


def _blend_controller(v: object, name: str, cfg: Any) -> str | None:
    """The canonical name of the blend's second controller (None: no blend); a name is
    required with ``residual_space="blend"`` and an error with any other space."""
    blend = cfg.residual_space == "blend"
    if v is None:
        if blend:
            raise ValueError(
                'residual_space="blend" needs blend_controller=, the name of the second '
                "reference controller (e.g. 'pdplus@field')"
            )
        return None
    if not blend:
        raise ValueError(
            f"blend_controller={v!r} applies to residual_space='blend' only, not "
            f"{cfg.residual_space!r}"
        )
    if not isinstance(v, str):
        raise ValueError(
            "blend_controller must be a controller name (e.g. 'pdplus@field'), got "
            f"{type(v).__name__}"
        )
    return check_controller(v, cfg.task)


def _controller_kwargs(v: object, name: str, cfg: Any) -> dict:
    return check_controller_kwargs(v)


def _ifc(v: object, name: str, cfg: Any) -> object:
    return check_ifc(v)


def _bool(v: object, name: str, cfg: Any) -> bool:
    if not isinstance(v, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {v!r}")
    return bool(v)


def _kinds(v: object, name: str, cfg: Any) -> tuple[str, ...]:
    kinds = (v,) if isinstance(v, str) else v
    try:
        kinds = tuple(kinds)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(
            f"reference_kinds must be a kind or a sequence of kinds from {REFERENCE_KINDS}, "
            f"got {kinds!r}"
        ) from None
    if not kinds:
        raise ValueError(f"reference_kinds must not be empty; allowed: {REFERENCE_KINDS}")
    for kd in kinds:
        check_choice(kd, "reference kind", REFERENCE_KINDS)
    return kinds


def _option(
    default: object,
    check: Callable[[object, str, Any], Any],
    doc: str,
    *,
    mode: str | None = None,
    shown: str | None = None,
) -> Any:
    """One env keyword: default, check (value, name, config so far) -> value, doc line,
    the action mode it applies to (None: all; given in another mode it is an error, not
    ignored), and the default as the docs show it. Which task's env accepts a task-only
    keyword is the task registry's (``owmr_gym.tasks.TaskSpec.options``)."""
    meta = {"check": check, "doc": doc, "mode": mode, "shown": shown}
    return field(default=default, metadata=meta)


# ----------------------------------------------------------------------------- schema
@dataclass(frozen=True)
class EnvConfig:
    """Validated environment configuration: the ``gym.make`` keyword arguments.

    ``EnvConfig(task, **options)`` checks every option (``ValueError`` naming it) and
    stores the normalised value (e.g. ``torque_limit`` as a (2n,) array [N m],
    ``params`` as a :class:`~owmr_gym.RobotParams`, ``controller`` as the name).
    Defaults are measured; see the README "Environments" section.
    """

    task: str  #: "regulation" | "tracking"
    params: RobotParams | None = _option(  # noqa: RUF009 (a field())
        None, _params, "physical parameters (Table I)", shown="``RobotParams()``"
    )
    plant: str = _option(
        "full",
        _choice(PLANTS),
        '``"full"`` eq. (5) (energy-conserving) or ``"compact"`` eq. (6)-(7)',
    )
    disturbance: str = _option(
        "deadzone",
        _choice(DISTURBANCES),
        '``"none"``, ``"deadzone"`` (eq. 20 as a dead zone) or ``"eq20-literal"``',
    )
    dt: float = _option(0.02, _dt, "control period [s] (``env.unwrapped.dt``)")
    substeps: int = _option(
        1,
        _substeps,
        '``"rk4"``: steps per control period (v0: 4, h = 5 ms); ``"dop853"``: the first '
        "trial step is dt/substeps",
    )
    integrator: str = _option(
        "dop853",
        _choice(METHODS),
        '``"dop853"``: adaptive Dormand-Prince 8(5,3) within each control period (error '
        'control, rtol); ``"rk4"``: ``substeps`` fixed RK4 steps (v0)',
    )
    rtol: float = _option(
        DEFAULT_RTOL,
        _rtol,
        '``"dop853"`` relative tolerance (atol = 1e-3 rtol); zero-torque energy drift '
        "2.3e-7 over 10 s at the defaults",
    )
    # --- field conditions (issue 14, items 2-5): contact, sensors, randomisation -------
    contact: str = _option(
        "rigid",
        fc.check_contact,
        '``"rigid"`` no slip (eq. 3) or ``"friction"`` friction cones (``owmr_gym.contact``; '
        "full plant only, general path, ~5x the step cost)",
    )
    obs_noise: float | dict = _option(  # noqa: RUF009 (a field())
        0.0,
        fc.check_obs_noise,
        "std of Gaussian noise on the measured state (full_obs xi, zeta, xi', zeta' and the "
        'default observation): one number in each entry\'s unit, or {"xi", "zeta", "xi_dot", '
        '"zeta_dot"} -> std (``owmr_gym.envs.sensors``)',
    )
    force_noise: float = _option(
        0.0,
        fc.check_std("N"),
        "std [N] of Gaussian noise on the measured interactive force f (full_obs, the IFC) "
        "and f_cs (``observe_force``)",
    )
    force_delay: int = _option(
        0,
        fc.check_delay,
        "the measured force is that of this many control periods back (>= 0; the reset's "
        "before that)",
    )
    randomize: dict | None = _option(  # noqa: RUF009 (a field())
        None,
        fc.check_randomize,
        "{parameter: (low, high)} of ``RobotParams`` fields (m0, I0, I_wb, I_bw, r, d, mu, "
        "tau_Lr, tau_Ls) drawn uniformly per episode and robot from ``env.np_random``; the "
        "controllers keep ``params`` (model mismatch); general path, one batched plant call",
    )
    # --- end of the field block ------------------------------------------------------
    torque_limit: float | tuple[float, ...] | np.ndarray = _option(  # noqa: RUF009 (a field())
        (1.0, 0.5),
        _torque_limit,
        f"[N m]: one number, (rolling, steering), or 2n values; each <= {MAX_LIMIT:g}",
    )
    posture_weight: float = _option(1.0, _number(zero=True), "reward weight of the posture error")
    force_weight: float = _option(
        0.01, _number(zero=True), "reward weight of the internal force ||f_cs||"
    )
    energy_weight: float = _option(
        0.1, _number(zero=True), "reward weight of the energy index tau^T tau"
    )
    action_mode: str = _option(
        "torque", _choice(ACTION_MODES), '``"torque"``, ``"wrench"``, ``"residual"``'
    )
    controller: str | object | None = _option(
        None,
        _controller,
        'residual mode: a name of the controller grammar (``"pdplus"`` eq. 13, ``"invdyn"`` '
        'eq. 17, with a modifier such as ``"+ifc-est"``) or a controller object; an error '
        "in another mode",
        shown="per env",
        mode="residual",
    )
    ifc: bool | object = _option(
        False,
        _ifc,
        "residual mode: add the integral internal-force control (eq. 19, paper gains), "
        "or a ``baselines.IFCGains``",
        mode="residual",
    )
    controller_kwargs: dict | None = _option(  # noqa: RUF009 (a field())
        None,
        _controller_kwargs,
        "residual mode: more constructor arguments of the controller (gains, force_source)",
        mode="residual",
    )
    residual_scale: float = _option(
        1.0, _number(), "residual mode: residual range as a fraction of torque_limit"
    )
    residual_space: str = _option(
        "full",
        _choice(RESIDUAL_SPACES),
        'residual mode: ``"full"`` tau = tau_ref + u, or ``"null"`` tau = tau_ref + alpha N u '
        "with N the projector onto Ker(Jbar^T) (no effect on the motion in the full plant "
        "without the dead zone; a small one with it, see the Action Space; alpha in "
        "[0, 1] the largest that keeps every motor within torque_limit); u = a * "
        'residual_scale * torque_limit; or ``"cap"`` tau = clip(tau_ref, -c, c) with the '
        "cap c = max(0, torque_limit + min(0, u)) per motor (a >= 0: the limit itself, "
        "a = -1: (1 - residual_scale) torque_limit; the agent only lowers the saturation "
        "of the reference torque, e.g. to stay inside the friction cone; ``residual_base`` "
        'makes no difference); or ``"blend"`` tau = tau_ref + w (tau_B - tau_ref), w = (1 '
        "+ a) / 2 per motor, tau_B the torque of ``blend_controller`` (a = -1: the "
        "controller, a = 1: the blend controller, a = 0: their mean; residual_scale and "
        "residual_base make no difference)",
        mode="residual",
    )
    blend_controller: str | None = _option(
        None,
        _blend_controller,
        'residual mode, ``residual_space="blend"``: the second reference controller B '
        '(a name of the controller grammar, e.g. ``"pdplus@field"``; with its own '
        "integrators; ``ifc=`` and ``controller_kwargs`` apply to ``controller`` only)",
        mode="residual",
    )
    residual_base: str = _option(
        "raw",
        _choice(RESIDUAL_BASES),
        'residual mode: what u is added to: ``"raw"`` tau_ref as the controller gives it '
        "(where abs(tau_ref) >= (1 + residual_scale) torque_limit no action changes the "
        'applied torque), or ``"clipped"`` clip(tau_ref) to +-torque_limit (with '
        "residual_scale >= 2 every torque within the limits is reachable on every step); "
        '``"null"`` then takes alpha against the clipped base. New option, default ``"raw"`` '
        "keeps every trajectory bit for bit (no version bump)",
        mode="residual",
    )
    wrench_limit: float | tuple[float, ...] | np.ndarray = _option(  # noqa: RUF009 (a field())
        (30.0, 30.0, 6.0),
        _wrench_limit,
        "wrench mode: (F_x, F_y, M_z) at a = 1 [N, N, N m]",
    )
    null_limit: float = _option(
        0.5, _limit("N m"), "wrench mode: null-space command at nu = 1 [N m]"
    )
    null_space: str = _option(
        "projector",
        _choice(NULL_SPACES),
        'wrench mode\'s null-space command: ``"projector"`` (v2: 2n entries u, torques N u, '
        'N = 1 - Jbar (Jbar^T Jbar)^-1 Jbar^T, continuous in the state) or ``"svd"`` (v0, '
        "v1, registered with it: 2n - 3 coefficients on an SVD basis of Ker(Jbar^T), which "
        "flips sign along trajectories); no effect in the other modes",
    )
    observation_mode: str = _option(
        "default",
        _choice(OBSERVATION_MODES),
        '``"default"`` (table above) or ``"full"``',
    )
    observe_force: bool = _option(False, _bool, "append f_cs to the default observation")
    force_obs_limit: float = _option(500.0, _number(), "f_cs sensor saturation [N, N m]")
    max_position_error: float = _option(10.0, _number(), "safe set: position error [m]")
    max_speed: float = _option(3.0, _number(), "safe set: speed ||(x', y')|| [m/s]")
    max_yaw_rate: float = _option(
        2.0 * math.pi, _number(), "safe set: yaw rate |theta'| [rad/s]", shown="2 pi"
    )
    start_radius: float = _option(
        2.0,
        _number(zero=True),
        "radius of the random start disc around the goal [m]",
    )
    start_offset: float = _option(
        0.5,
        _number(zero=True),
        "start offset from the reference [m] (and [rad] for the heading)",
    )
    reference_kinds: str | tuple[str, ...] = _option(
        REFERENCE_KINDS, _kinds, "kinds of random references"
    )

    def __post_init__(self) -> None:
        check_choice(self.task, "task", TASK_NAMES)
        for f in _OPTIONS:
            v = getattr(self, f.name)
            if not _applies(f.name, self.task) and v is not f.default:
                raise ValueError(f"{f.name} is not an option of the {self.task} env")
            mode = f.metadata["mode"]
            if mode is not None and mode != self.action_mode and not _unset(v, f.default):
                raise ValueError(
                    f"{f.name}={v!r} applies to action_mode={mode!r} only; the env has "
                    f"action_mode={self.action_mode!r} (drop {f.name} or use action_mode="
                    f"{mode!r})"
                )
            object.__setattr__(self, f.name, f.metadata["check"](v, f.name, self))
        # the worst energy term of the reward, -energy_weight * tau^T tau at the limits
        tl = self.torque_limit
        if not math.isfinite(self.energy_weight * float(np.add.reduce(tl * tl))):
            raise ValueError(
                "energy_weight * sum(torque_limit^2) overflows: the reward would be -inf; "
                f"lower torque_limit or energy_weight (got {self.energy_weight!r})"
            )
        if not math.isfinite(self.residual_scale * float(tl.max())):
            raise ValueError(
                f"residual_scale * torque_limit overflows (residual_scale={self.residual_scale!r})"
            )


_OPTIONS = tuple(f for f in fields(EnvConfig) if f.name != "task")
#: the options that apply to action_mode="residual" only (an error in another mode)
RESIDUAL_ONLY = tuple(f.name for f in _OPTIONS if f.metadata["mode"] == "residual")


_TASK_ONLY = frozenset(o for spec in TASKS.values() for o in spec.options)


def _applies(name: str, task: str) -> bool:
    """Whether the env of ``task`` accepts the option ``name`` (the task registry says
    which options are task-only)."""
    return name not in _TASK_ONLY or name in TASKS[task].options


def _unset(v: object, default: object = None) -> bool:
    """None, False or the option's string default: a mode-specific option left unset."""
    if isinstance(default, str) and isinstance(v, str) and v == default:
        return True
    return v is None or (isinstance(v, bool | np.bool_) and not v)


def valid_kwargs(task: str) -> tuple[str, ...]:
    """Keyword arguments accepted by the env of ``task`` (besides ``render_mode``)."""
    return tuple(f.name for f in _OPTIONS if _applies(f.name, task))


def defaults(task: str) -> dict[str, Any]:
    """{keyword: default} of the env of ``task`` (the field defaults)."""
    return {f.name: f.default for f in _OPTIONS if _applies(f.name, task)}


def make_config(task: str, kwargs: dict[str, Any]) -> EnvConfig:
    """Check the env keyword arguments, fill in the defaults; ``ValueError`` says what is wrong."""
    check_choice(task, "task", TASK_NAMES)
    allowed = valid_kwargs(task)
    unknown = sorted(set(kwargs) - set(allowed))
    if unknown:
        raise ValueError(
            f"unknown keyword argument(s) {', '.join(map(repr, unknown))} for the {task} env; "
            f"valid ones: render_mode, {', '.join(allowed)}"
        )
    return EnvConfig(task, **kwargs)
