"""Input validation shared by the plant, the integrator, the envs and the controllers.

Every check raises :class:`ValueError` naming the argument, what it got and what
is allowed, and never modifies its input. Numerical blow-up inside the plant is
reported as :class:`NumericalError`.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = [
    "NumericalError",
    "as_array",
    "check_choice",
    "check_int",
    "check_positive",
    "check_writable",
]


class NumericalError(FloatingPointError):
    """The plant produced a non-finite or exploding value (numerical blow-up)."""


def as_array(x: object, name: str, last: int | Sequence[int], *, finite: bool = True) -> np.ndarray:
    """Return ``x`` as a float array whose trailing shape is ``last``.

    ``last`` is the required size of the last axis (an int) or the required
    trailing shape (a tuple). Leading axes are batch axes and are free.
    Raises ``ValueError`` for a wrong shape or (if ``finite``) NaN/inf.
    """
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(x).__name__}") from exc
    tail = (last,) if isinstance(last, int) else tuple(last)
    if a.ndim < len(tail) or a.shape[a.ndim - len(tail) :] != tail:
        want = "(..., " + ", ".join(str(t) for t in tail) + ")"
        raise ValueError(f"{name} must have shape {want}, got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0].tolist()
        raise ValueError(
            f"{name} must be finite (no NaN or inf); found {a[tuple(bad)]} at index {bad}"
        )
    return a


def check_choice(value: object, name: str, allowed: Sequence[str]) -> str:
    """Raise ``ValueError`` unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        hint = ""
        if value is None and any(a in ("null", "none", "None") for a in allowed):
            hint = " (a bare null in YAML reads as None: quote it, e.g. 'null')"
        raise ValueError(
            f"unknown {name} {value!r}; allowed: {', '.join(map(repr, allowed))}{hint}"
        )
    return str(value)


def check_positive(value: object, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float > 0 (or >= 0), else raise ``ValueError``."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {value!r}") from exc
    ok = np.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def check_int(value: object, name: str, *, minimum: int = 1) -> int:
    """Return ``value`` as an int >= ``minimum``, else raise ``ValueError``.

    Python and numpy integers are accepted; booleans, floats (even ``2.0``) and strings
    are not."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_writable(path: str | Path, what: str = "--out") -> Path:
    """``path`` if it is (or can be created as) a writable directory; else ``ValueError``.

    Tests the nearest existing ancestor by creating and removing a temporary file
    (so read-only file systems and permissions are caught, even for root), and
    creates nothing else.
    """
    path = Path(path)
    anc = path
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise ValueError(f"{what} {path}: {anc} is a file, not a directory")
    try:
        fd, tmp = tempfile.mkstemp(dir=anc, prefix=".owmr-write-test-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise ValueError(
            f"{what} {path} is not writable ({anc}: {exc.strerror or exc}); choose another "
            "directory"
        ) from None
    return path
