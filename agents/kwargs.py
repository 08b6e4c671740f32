"""The rl-zoo3 ``policy_kwargs`` / ``normalize`` strings, parsed without ``eval``.

rl-baselines3-zoo writes keyword dictionaries as Python source, e.g.
``"dict(log_std_init=-2, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.ReLU)"``
or ``"{'norm_obs': True, 'norm_reward': False}"``, and evaluates them. Evaluating a
string from a file runs whatever it says (``eval`` with empty builtins is no sandbox:
``nn.__builtins__['__import__']('os')`` escapes), so :func:`parse_kwargs` walks the
string's syntax tree instead and accepts only

- literals: numbers (with a sign), strings, ``True``, ``False``, ``None``; lists, tuples
  and ``{...}`` dicts of them (constant keys);
- ``dict(key=value, ...)`` with keyword arguments only;
- the activation functions :data:`ACTIVATIONS` as ``nn.NAME`` (or ``torch.nn.NAME``,
  ``th.nn.NAME``), which become the ``torch.nn`` classes.

Anything else (another call, a name, an attribute, a subscript, an operator) is a
``ValueError`` naming the offending piece of source.
"""

from __future__ import annotations

import ast
from typing import Any

__all__ = ["ACTIVATIONS", "parse_kwargs"]

#: torch.nn activation classes a policy_kwargs string may name
ACTIVATIONS = (
    "ReLU",
    "Tanh",
    "ELU",
    "LeakyReLU",
    "SELU",
    "SiLU",
    "GELU",
    "Sigmoid",
    "Softplus",
    "Mish",
    "Identity",
)
_NN_PREFIXES = ("nn", "torch.nn", "th.nn")
_ALLOWED = (
    "numbers, strings, True/False/None, lists, tuples, {...} dicts, dict(key=value, ...) "
    f"and nn.<activation> ({', '.join(ACTIVATIONS)})"
)


class _Reject(ValueError):
    pass


def _source(node: ast.AST, text: str) -> str:
    return ast.get_source_segment(text, node) or ast.unparse(node)


def _convert(node: ast.AST, text: str) -> Any:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, int | float | str | bool) or node.value is None:
            return node.value
    elif (
        isinstance(node, ast.UnaryOp)
        and isinstance(node.op, ast.USub | ast.UAdd)
        and isinstance(node.operand, ast.Constant)
        and isinstance(node.operand.value, int | float)
        and not isinstance(node.operand.value, bool)
    ):
        v = node.operand.value
        return -v if isinstance(node.op, ast.USub) else v
    elif isinstance(node, ast.List):
        return [_convert(e, text) for e in node.elts]
    elif isinstance(node, ast.Tuple):
        return tuple(_convert(e, text) for e in node.elts)
    elif isinstance(node, ast.Dict):
        out = {}
        for k, v in zip(node.keys, node.values, strict=True):
            if k is None:  # {**x}
                raise _Reject(f"`**{_source(v, text)}`")
            key = _convert(k, text)
            if not isinstance(key, int | float | str | bool) and key is not None:
                raise _Reject(f"`{_source(k, text)}` (a dict key must be a constant)")
            out[key] = _convert(v, text)
        return out
    elif isinstance(node, ast.Call):
        if not (isinstance(node.func, ast.Name) and node.func.id == "dict"):
            raise _Reject(f"`{_source(node.func, text)}` (only dict(...) may be called)")
        if node.args:
            raise _Reject(f"`{_source(node.args[0], text)}` (dict(...) takes key=value only)")
        out = {}
        for kw in node.keywords:
            if kw.arg is None:
                raise _Reject(f"`**{_source(kw.value, text)}`")
            out[kw.arg] = _convert(kw.value, text)
        return out
    elif isinstance(node, ast.Attribute):
        prefix = ast.unparse(node.value)
        if prefix in _NN_PREFIXES and node.attr in ACTIVATIONS:
            import torch.nn as nn

            return getattr(nn, node.attr)
    raise _Reject(f"`{_source(node, text)}`")


def parse_kwargs(text: str, what: str = "policy_kwargs") -> Any:
    """The value of the rl-zoo3 keyword string ``text`` (usually a dict); see the module doc.

    Raises ``ValueError`` naming ``what``, the offending token and what is allowed.
    """
    if not isinstance(text, str):
        raise ValueError(f"{what} must be a string, got {type(text).__name__}")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"{what} {text!r} is not a Python expression: {exc.msg}") from None
    try:
        return _convert(tree.body, text.strip())
    except _Reject as exc:
        raise ValueError(f"{what} {text!r}: {exc} is not allowed; allowed: {_ALLOWED}") from None
