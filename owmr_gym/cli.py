"""The ``owmr`` command line.

Each subcommand lives in its own module, which exposes ``add_parser(subparsers)``
that registers the subcommand and sets ``func`` (taking the parsed args and
returning an exit code). Modules are imported lazily so that ``owmr --help``
stays fast and optional dependencies load only when used.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from .checks import NumericalError

# subcommand name -> module that implements it (imported lazily)
# A module that does not exist yet (work in progress) is skipped; an import
# error inside an existing module is raised.
COMMANDS: dict[str, str] = {
    "demo": "owmr_gym.demo",
    "reproduce": "baselines.reproduce",
    "evaluate": "agents.evaluate",
    "train": "agents.train",
    "compare": "agents.compare",
    "sweep": "agents.sweep",
    "bench": "owmr_gym.bench",
}


class UsageError(Exception):
    """A user error: printed as one line, exit code 2, no traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="owmr", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module in COMMANDS.items():
        if importlib.util.find_spec(module) is None:
            continue
        importlib.import_module(module).add_parser(sub)
        assert name in sub.choices, f"{module} did not register {name!r}"
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (UsageError, ValueError, FileNotFoundError, NumericalError) as exc:
        print(f"owmr {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
