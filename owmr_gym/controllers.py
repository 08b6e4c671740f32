"""The one controller grammar and the controller registry.

**Grammar.** A reference controller is named ``<motion>[+<modifier>][@<gains>]``:

- motion: ``pdplus`` (PD+, eq. 13) or ``invdyn`` (inverse dynamics, eq. 17), or a
  motion another package registered; left out (``"+ifc"``, ``""``), it is the
  task's default (:attr:`owmr_gym.tasks.TaskSpec.controller`);
- modifier (at most one): see :data:`MODIFIERS` (``ifc``, ``ifc-est``, ``ifc-dec``,
  ``nsa``);
- gains: the gain set, ``paper`` (the default, Section V's values), ``tuned`` (the
  same law with gains searched for the ideal env's return), ``field`` (searched on the
  task's field-conditions env) or ``fieldcap`` (the field search with a constant output
  torque cap searched too), see :data:`GAIN_SETS`.

``pdplus+ifc`` is the canonical spelling. The spellings of earlier releases
(``inverse_dynamics`` of the env keyword, ``pd-plus-ifc`` and ``null-space`` of
the agents' CLI) are aliases in one table, :data:`ALIASES`; :func:`parse` turns
any of them into a :class:`ControllerSpec`, whose :attr:`~ControllerSpec.name` is
canonical.

**Registry.** The controllers themselves live above this package (the
reference policies in ``baselines``), so this package never imports them:
a package registers one *factory* per motion with :func:`register`, either when
it is imported or through the package entry point group
:data:`ENTRY_POINT_GROUP` (loaded on the first lookup of a motion that has no
factory, as Gymnasium loads its plugin entry points). A factory is called as::

    factory(spec: ControllerSpec, *, task: str, params: RobotParams | None,
            dt: float, **options) -> controller

and returns an object with ``reset()`` and ``predict(obs, state=None,
episode_start=None, deterministic=True) -> (actions, state)`` (the
``baselines.Controller`` contract). :func:`make` parses a name and calls the
factory of its motion.
"""

from __future__ import annotations

import importlib.metadata
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .tasks import check_task

__all__ = [
    "ALIASES",
    "CAPPED_GAIN_SETS",
    "ENTRY_POINT_GROUP",
    "GAIN_SETS",
    "GAIN_SET_SUFFIXES",
    "MODIFIERS",
    "SEARCHED_GAIN_SETS",
    "SEARCHED_LAWS",
    "MOTIONS",
    "ControllerSpec",
    "Factory",
    "canonical",
    "make",
    "names",
    "parse",
    "register",
    "registered",
]

#: motion controllers of the paper (name -> what it is); more can be registered
MOTIONS: dict[str, str] = {
    "pdplus": "PD+ posture regulator, eq. (13) (Section V-A)",
    "invdyn": "inverse-dynamics tracking controller, eq. (17) (Section V-B)",
}
#: modifiers (the part after "+") -> what they change
MODIFIERS: dict[str, str] = {
    "ifc": "with the IFC of eq. (19), measured f (the paper's scheme)",
    "ifc-est": "with the IFC fed the eq. (7) estimate (compact model, previous torque)",
    "ifc-dec": "with the IFC, integral on the controllable subspace and tau_s in Ker(Jbar^T)",
    "nsa": "null-space allocation of the motion command (notes, section 5)",
}
#: gain sets (the part after "@") -> what they are; "paper" is the default and not spelled
GAIN_SETS: dict[str, str] = {
    "paper": "the paper's Section V gains",
    "tuned": "gains tuned for the env's return under its torque limits (owmr tune; "
    "baselines/tuned.json)",
    "field": "gains tuned the same way on the task's field-conditions env (owmr tune "
    "--field; baselines/tuned.json)",
    "fieldcap": "the field search again with a constant output cap k x the torque limit "
    "searched with the gains, k in [0.3, 1] (owmr tune --field --cap; baselines/tuned.json)",
}
#: the capped gain sets -> the gain set each extends (searched on the same env, its gains
#: the first trials; the controllers also clip their output torque at the searched cap)
CAPPED_GAIN_SETS: dict[str, str] = {"fieldcap": "field"}
#: the gain sets that :mod:`baselines.tuning` searched (each motion alone and with +ifc)
SEARCHED_GAIN_SETS = ("tuned", "field", *CAPPED_GAIN_SETS)
#: the agents' CLI spelling of each law a searched gain set holds -> its canonical name
SEARCHED_LAWS: dict[str, str] = {
    "pd-plus": "pdplus",
    "pd-plus-ifc": "pdplus+ifc",
    "inverse-dynamics": "invdyn",
    "inverse-dynamics-ifc": "invdyn+ifc",
}
#: the suffix of each searched gain set in the agents' CLI spellings ("pd-plus-field-tuned")
GAIN_SET_SUFFIXES: dict[str, str] = {
    "tuned": "-tuned",
    "field": "-field-tuned",
    "fieldcap": "-field-capped",
}
#: old spellings -> canonical grammar ("" motion = the task's default motion controller)
ALIASES: dict[str, str] = {
    # env keyword controller= (v0, v1)
    "inverse_dynamics": "invdyn",
    # agents' CLI (--policy, owmr evaluate / compare): the paper's gains, the null-space
    # allocation, then each searched gain set ("pd-plus-tuned" ... "inverse-dynamics-ifc-
    # field-capped")
    **SEARCHED_LAWS,
    "null-space": "+nsa",
    **{
        f"{alias}{GAIN_SET_SUFFIXES[g]}": f"{law}@{g}"
        for g in SEARCHED_GAIN_SETS
        for alias, law in SEARCHED_LAWS.items()
    },
}
ENTRY_POINT_GROUP = "owmr_gym.controllers"

Factory = Callable[..., Any]
_FACTORIES: dict[str, Factory] = {}
_EXTRA_MOTIONS: dict[str, str] = {}  # registered motions beyond MOTIONS
_LOCK = threading.Lock()
_entry_points_loaded = False


@dataclass(frozen=True)
class ControllerSpec:
    """A parsed controller name: ``motion``, at most one ``modifier`` ("" for none) and
    the gain set ``gains`` (a key of :data:`GAIN_SETS`)."""

    motion: str
    modifier: str = ""
    gains: str = "paper"

    @property
    def name(self) -> str:
        """The canonical spelling, e.g. ``"pdplus+ifc"`` or ``"invdyn@tuned"``."""
        mod = f"+{self.modifier}" if self.modifier else ""
        return self.motion + mod + ("" if self.gains == "paper" else f"@{self.gains}")

    @property
    def ifc(self) -> bool:
        """Whether the controller has the internal-force controller (an ``ifc*`` modifier)."""
        return self.modifier.startswith("ifc")


def _motions() -> dict[str, str]:
    return {**MOTIONS, **_EXTRA_MOTIONS}


def names(gain_sets: bool = False) -> tuple[str, ...]:
    """Every canonical controller name: each motion alone and with each modifier, with
    the paper's gains; with ``gain_sets``, also the searched ones (each motion alone and
    with ``+ifc``, each of :data:`SEARCHED_GAIN_SETS`: the combinations
    :mod:`baselines.tuning` searched)."""
    out = tuple(m + v for m in _motions() for v in ("", *(f"+{k}" for k in MODIFIERS)))
    if gain_sets:
        out += tuple(f"{law}@{g}" for g in SEARCHED_GAIN_SETS for law in SEARCHED_LAWS.values())
    return out


def _allowed() -> str:
    return (
        f"<motion>[+<modifier>] with motion in {', '.join(map(repr, _motions()))} "
        f"(or left out: the task's default), modifier in {', '.join(map(repr, MODIFIERS))} "
        f"and gains in {', '.join(map(repr, GAIN_SETS))}; "
        f"aliases: {', '.join(map(repr, ALIASES))}"
    )


def parse(name: object, task: str | None = None) -> ControllerSpec:
    """The :class:`ControllerSpec` of a controller name in the grammar or an alias.

    ``task`` fills in a left-out motion (``"+ifc"``, ``"null-space"``, ``""``) with the
    task's default motion controller; without a task such a name is a ``ValueError``.
    """
    if not isinstance(name, str):
        raise ValueError(f"a controller name must be a string, got {name!r}; allowed: {_allowed()}")
    text = ALIASES.get(name, name)
    text, at, gains = text.partition("@")
    if at and gains not in GAIN_SETS:
        raise ValueError(f"unknown gain set {gains!r} in {name!r}; allowed: {_allowed()}")
    motion, plus, modifier = text.partition("+")
    motion = ALIASES.get(motion, motion)
    if plus and not modifier:
        raise ValueError(f"unknown controller {name!r} (empty modifier); allowed: {_allowed()}")
    if modifier and modifier not in MODIFIERS:
        raise ValueError(
            f"unknown controller modifier {modifier!r} in {name!r}; allowed: {_allowed()}"
        )
    if not motion:
        if task is None:
            raise ValueError(
                f"controller {name!r} leaves the motion controller to the task, but no task "
                "was given"
            )
        motion = check_task(task).controller
    if motion not in _motions():
        _load_entry_points()
        if motion not in _motions():
            raise ValueError(f"unknown controller {name!r}; allowed: {_allowed()}")
    return ControllerSpec(motion, modifier, gains or "paper")


def canonical(name: object, task: str | None = None) -> str:
    """The canonical spelling of a controller name or alias (see :func:`parse`)."""
    return parse(name, task).name


def register(motion: str, factory: Factory, description: str = "") -> None:
    """Register ``factory`` for the motion controller ``motion`` (idempotent).

    Registering the same factory again is a no-op; another factory for a motion that
    already has one is a ``ValueError`` (two packages claim the name). ``description``
    names a new motion in :func:`names` and the error messages.
    """
    if not isinstance(motion, str) or not motion or "+" in motion or motion in ALIASES:
        raise ValueError(f"a motion name must be a non-empty string without '+', got {motion!r}")
    if not callable(factory):
        raise ValueError(f"the factory for {motion!r} must be callable, got {factory!r}")
    with _LOCK:
        old = _FACTORIES.get(motion)
        if old is not None and old is not factory:
            raise ValueError(
                f"controller {motion!r} is already registered (by {_where(old)}); "
                f"cannot register {_where(factory)}"
            )
        _FACTORIES[motion] = factory
        if motion not in MOTIONS:
            _EXTRA_MOTIONS[motion] = description or motion


def registered() -> tuple[str, ...]:
    """The motions that have a factory now (entry points loaded)."""
    _load_entry_points()
    return tuple(_FACTORIES)


def make(
    name: object,
    *,
    task: str,
    params: Any = None,
    dt: float,
    **options: Any,
) -> Any:
    """The controller ``name`` (grammar or alias) with ``task``'s defaults.

    ``params``: the controller's model (an ``owmr_gym.RobotParams``; None: the paper's);
    ``dt``: its control period [s]; ``options`` go to the motion's factory (for the
    reference controllers: ``ifc=`` an IFC gains object, ``lam=`` the null-space weight
    and the constructor's keywords such as ``gains=``).
    """
    check_task(task)
    spec = parse(name, task)
    return _factory(spec.motion)(spec, task=task, params=params, dt=dt, **options)


def _factory(motion: str) -> Factory:
    if motion not in _FACTORIES:
        _load_entry_points()
    try:
        return _FACTORIES[motion]
    except KeyError:
        raise ValueError(
            f"no factory is registered for the controller {motion!r}: the package that "
            f"provides it registers one when imported or through the {ENTRY_POINT_GROUP!r} "
            "entry point of its installed metadata (reinstall the project if it is missing)"
        ) from None


def _load_entry_points() -> None:
    """Load every entry point of :data:`ENTRY_POINT_GROUP` once (each registers its motions
    when loaded, or is a callable that does when called)."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
            if callable(obj):
                obj()
        except Exception as exc:
            exc.add_note(
                f"while loading the {ENTRY_POINT_GROUP!r} entry point {ep.name} = {ep.value}"
            )
            raise


def _where(f: Factory) -> str:
    return f"{getattr(f, '__module__', '?')}.{getattr(f, '__qualname__', repr(f))}"
