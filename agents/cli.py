"""The ``owmr`` command line (console script ``owmr = "agents.cli:main"``).

It lives in the application layer because it names every layer's commands:
``demo`` (the plant, :mod:`baselines.demo`), ``reproduce`` and ``tune`` (the
reference controllers, :mod:`baselines.reproduce`, :mod:`baselines.tuning`),
``train`` / ``evaluate`` / ``compare`` / ``sweep`` (the agents) and ``bench``
(:mod:`agents.bench`). Each subcommand
module exposes ``add_parser(subparsers)``, which registers the subcommand and
sets ``func`` (taking the parsed args and returning an exit code); bad input
raises :class:`owmr_gym.cli.UsageError` (or a ``ValueError`` from a check).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from types import TracebackType

from owmr_gym.checks import NumericalError
from owmr_gym.cli import UsageError

__all__ = ["COMMANDS", "UsageError", "build_parser", "main"]

#: subcommand name -> module that implements it (imported when the parser is built)
COMMANDS: dict[str, str] = {
    "demo": "baselines.demo",
    "reproduce": "baselines.reproduce",
    "tune": "baselines.tuning",
    "evaluate": "agents.evaluate",
    "train": "agents.train_cli",
    "compare": "agents.compare_cli",
    "plot": "agents.plot",
    "sweep": "agents.sweep_cli",
    "bench": "agents.bench",
}
#: packages whose ValueErrors are input checks (the project's rule: bad input raises a
#: ValueError naming what was wrong); a ValueError raised elsewhere is a bug
_OWN_PACKAGES = ("owmr_gym", "baselines", "agents")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="owmr", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        importlib.import_module(module).add_parser(sub)
        assert name in sub.choices, f"{module} did not register {name!r}"
    return parser


def _raised_by_own_code(tb: TracebackType | None) -> bool:
    """Whether the innermost frame of ``tb`` is in one of this project's packages."""
    last = None
    while tb is not None:
        last, tb = tb, tb.tb_next
    if last is None:
        return False
    module = str(last.tb_frame.f_globals.get("__name__", ""))
    return module.split(".", 1)[0] in _OWN_PACKAGES


def main(argv: list[str] | None = None) -> int:
    """Run ``owmr``; a user error prints one line and returns 2.

    User errors: :class:`UsageError`, ``FileNotFoundError``, ``NumericalError`` (the
    plant blew up for the given settings) and a ``ValueError`` raised by this project's
    own checks. Anything else (a bug, or a ``ValueError`` from inside a dependency)
    keeps its traceback.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # e.g. `owmr evaluate ... | head`: the reader left; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python docs' recipe
        return 141  # 128 + SIGPIPE, as a shell reports it
    except (UsageError, FileNotFoundError, NumericalError, ValueError) as exc:
        if isinstance(exc, ValueError) and not _raised_by_own_code(exc.__traceback__):
            raise
        print(f"owmr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
