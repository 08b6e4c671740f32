"""The envs' Gymnasium-facing signatures and "Arguments" tables, derived from the options'
one declaration (:class:`.config.EnvConfig`): typed keyword signatures for the env classes
and the vector entry points, and the docstring table of every option with its default."""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any

from .config import _OPTIONS, _applies
from .controller import check_controller

__all__ = ["args_table", "env_signature", "vector_signature"]


def _shown(f: Any, task: str) -> str:
    if f.metadata["shown"] is not None:
        if f.name == "controller":
            return f'``"{check_controller(None, task)}"``'
        return f.metadata["shown"]
    return _value(f.default)


def _value(d: Any) -> str:
    """A default as the docs table shows it."""
    if isinstance(d, str):
        return f'``"{d}"``'
    if isinstance(d, tuple) and all(isinstance(x, str) for x in d):
        return "(" + ", ".join(f'"{x}"' for x in d) + ")"
    return repr(d)


def args_table(task: str, defaults: dict[str, Any] | None = None) -> str:
    """The "Arguments" section of the env docstring: one row per option of ``task``;
    ``defaults`` {option: value} overrides the shown defaults (the field tasks')."""
    rows = [
        "",
        "    ## Arguments",
        "",
        "    ``gym.make(id, **kwargs)``; an unknown keyword raises ``ValueError`` listing the "
        "valid ones.",
        "",
        "    | keyword | default | meaning |",
        "    |---|---|---|",
    ]
    for f in _OPTIONS:
        if _applies(f.name, task):
            shown = _shown(f, task) if f.name not in (defaults or {}) else _value(defaults[f.name])
            rows.append(f"    | ``{f.name}`` | {shown} | {f.metadata['doc']} |")
    rows.append('    | ``render_mode`` | None | ``"rgb_array"`` or ``"human"`` |')
    return "\n".join(rows) + "\n\n"


def _keyword_params(task: str, defaults: dict[str, Any] | None = None) -> list[inspect.Parameter]:
    K = inspect.Parameter.KEYWORD_ONLY
    d = defaults or {}
    return [
        inspect.Parameter(f.name, K, default=d.get(f.name, f.default), annotation=f.type)
        for f in _OPTIONS
        if _applies(f.name, task)
    ]


def env_signature(
    task: str, defaults: dict[str, Any] | None = None
) -> Callable[[Callable], Callable]:
    """Decorator: give an env ``__init__(self, render_mode=None, **kwargs)`` the explicit
    signature (self, render_mode, *, every option of ``task`` with its default; ``defaults``
    {option: value} overrides some, as the field tasks do)."""
    P = inspect.Parameter
    sig = inspect.Signature(
        [
            P("self", P.POSITIONAL_OR_KEYWORD),
            P("render_mode", P.POSITIONAL_OR_KEYWORD, default=None, annotation="str | None"),
            *_keyword_params(task, defaults),
        ],
        return_annotation="None",
    )

    def deco(fn: Callable) -> Callable:
        fn.__signature__ = sig  # type: ignore[attr-defined]
        return fn

    return deco


def vector_signature(
    task: str, head: Callable, defaults: dict[str, Any] | None = None
) -> Callable[[Callable], Callable]:
    """Decorator: a vector entry point's signature = ``head``'s (minus ``**kwargs``) plus
    every option of ``task`` as a keyword with its default (``defaults`` overrides some)."""
    own = [
        p
        for p in inspect.signature(head).parameters.values()
        if p.kind is not inspect.Parameter.VAR_KEYWORD and p.name not in ("self", "task")
    ]
    sig = inspect.Signature(
        [*own, *_keyword_params(task, defaults)],
        return_annotation=inspect.signature(head).return_annotation,
    )

    def deco(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def wrapper(*a: Any, **kw: Any) -> Any:
            return fn(*a, **kw)

        wrapper.__signature__ = sig  # type: ignore[attr-defined]
        return wrapper

    return deco
