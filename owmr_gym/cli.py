"""The library's side of the ``owmr`` command line: the subcommand interface.

The command itself is ``agents.cli`` (the application layer, which may import
every layer). A subcommand module anywhere (:mod:`baselines.demo`,
the reproduction, the agents, the bench) exposes::

    def add_parser(subparsers: argparse._SubParsersAction) -> None:
        p = subparsers.add_parser("name", help=...)
        ...
        p.set_defaults(func=run)   # run(args) -> exit code (int)

and raises :class:`UsageError` (or a ``ValueError`` from a check) for bad input:
the command prints it as one line and exits with code 2, without a traceback.
"""

from __future__ import annotations

__all__ = ["UsageError"]


class UsageError(Exception):
    """A user error: printed as one line, exit code 2, no traceback."""
