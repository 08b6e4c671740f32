"""The ``owmr`` command line (agents.cli): the demo runs and reports its energy check; user
errors exit non-zero with a one-line message, never a traceback; bugs keep theirs."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import cli
from owmr_gym.checks import NumericalError

REPO = Path(__file__).resolve().parents[1]
BUILD_PARSER = cli.build_parser


def test_demo_prints_energy_check(capsys):
    rc = cli.main(["demo", "--duration", "1"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "owmr demo" in out and "T=1.0 s" in out
    m = re.search(r"energy check\s+K\(T\) - K\(0\) - W = ([-+0-9.eE]+)", out)
    assert m, out
    assert abs(float(m.group(1))) < 1e-6  # full plant: K(T) - K(0) = net motor work
    assert re.search(r"final posture\s+\(", out)


def test_demo_options_are_used(capsys):
    assert cli.main(["demo", "--duration", "0.5", "--dt", "0.005", "--disturbance", "none"]) == 0
    out = capsys.readouterr().out
    assert "disturbance=none" in out and "dt=0.005 s" in out and "T=0.5 s" in out


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["demo", "--bogus"], "unrecognized arguments: --bogus"),
        (["demo", "--duration", "abc"], "invalid float value: 'abc'"),
        (["demo", "--disturbance", "friction"], "invalid choice: 'friction'"),
        (["demo", "--method", "euler"], "invalid choice: 'euler'"),
        (["no-such-command"], "invalid choice: 'no-such-command'"),
        ([], "the following arguments are required: COMMAND"),
    ],
)
def test_bad_usage_exits_nonzero_without_traceback(capsys, argv, msg):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["demo", "--duration", "0.015"], "whole number of control periods"),
        (["demo", "--duration", "-1"], "duration must be finite and >= 0"),
        (["demo", "--dt", "0"], r"dt \(control period\) must be finite and > 0"),
        (["demo", "--duration", "nan"], "duration must be finite"),
        # a control period far too long for the PD law: blow-up is a one-line error too
        (
            ["demo", "--dt", "1", "--method", "rk4", "--substeps", "1", "--duration", "20"],
            "integration blew up",
        ),
        (["demo", "--substeps", "0"], "substeps must be an integer >= 1"),
    ],
)
def test_bad_values_exit_2_with_one_line(capsys, argv, msg):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(r"^owmr demo: error: .*" + msg, err, re.M), err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_module_entry_point_without_traceback():
    """The real process: `python -m agents.cli demo --duration 0.015` exits 2, one line."""
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(
        [sys.executable, "-m", "agents.cli", "demo", "--duration", "0.015"],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "owmr demo: error:" in proc.stderr and "Traceback" not in proc.stderr


def _with_command(monkeypatch, func):
    """agents.cli with one extra subcommand ``boom`` running ``func``."""

    def build():
        parser = BUILD_PARSER()
        sub = next(a for a in parser._actions if a.dest == "command")
        sub.add_parser("boom").set_defaults(func=func)
        return parser

    monkeypatch.setattr(cli, "build_parser", build)


def test_a_bug_keeps_its_traceback(monkeypatch):
    """Only user errors become one line: a ValueError raised inside a dependency (here
    numpy) or any other exception propagates."""

    def numpy_bug(args):
        np.zeros(2).reshape(3)

    _with_command(monkeypatch, numpy_bug)
    with pytest.raises(ValueError, match="cannot reshape"):
        cli.main(["boom"])
    _with_command(monkeypatch, lambda args: {}["missing"])
    with pytest.raises(KeyError):
        cli.main(["boom"])


@pytest.mark.parametrize(
    "exc",
    [cli.UsageError("--x must be >= 1"), FileNotFoundError("no model"), NumericalError("blew up")],
)
def test_user_errors_are_one_line(monkeypatch, capsys, exc):
    def raise_(args):
        raise exc

    _with_command(monkeypatch, raise_)
    assert cli.main(["boom"]) == 2
    assert capsys.readouterr().err == f"owmr boom: error: {exc}\n"


def test_every_subcommand_registers_and_the_library_names_none():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == set(cli.COMMANDS)
    packages = {m.split(".")[0] for m in cli.COMMANDS.values()}
    assert packages <= {"owmr_gym", "baselines", "agents"}


def test_a_closed_pipe_is_no_traceback():
    """`owmr ... | head`: the reader closes the pipe early; no BrokenPipeError traceback."""
    import subprocess
    import sys

    cmd = (
        f"{sys.executable} -m agents.cli evaluate --task regulation --policy pd-plus "
        "--episodes 1 --json | head -c 1"
    )
    r = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], capture_output=True, text=True)
    assert "Traceback" not in r.stderr and "BrokenPipeError" not in r.stderr, r.stderr
