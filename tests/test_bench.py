"""The benchmark harness (owmr bench) runs on a tiny size and prints its table.

No timing is asserted anywhere: only that every measurement is produced, that
ratios are what they claim to be (value / Pendulum-v1 rate), that a part that fails
is reported in its row while the others still run, and that bad options are clean
errors.
"""

from __future__ import annotations

import argparse
import math
import re

import pytest

import agents.bench as bench
from agents import cli
from agents.bench import accuracy, apps, envs, timing

TINY = [
    "--quick", "--repeats", "2", "--min-time", "0.001", "--sizes", "1,3",
    "--vec-envs", "4", "--mem-envs", "4", "--accuracy-seconds", "0.04",
]  # fmt: skip


def _args(extra):
    parser = argparse.ArgumentParser()
    bench.build(parser)
    return parser.parse_args(TINY + extra)


def test_cli_prints_markdown_table(capsys):
    code = cli.main(["bench", *TINY, "--skip", "ppo,memory,reproduce"])
    out = capsys.readouterr().out
    assert code == 0
    lines = [ln for ln in out.splitlines() if ln.startswith("|")]
    assert lines[0].startswith("| measurement | configuration | value | ratio to Pendulum-v1")
    assert lines[1].count("---") == 5
    body = "\n".join(lines[2:])
    for name in ("Pendulum-v1 (anchor)", "plant evaluation", "control step", "accuracy"):
        assert name in body
    for cfg in ("numpy, B=1", "numpy, B=3", "numba, B=1", "numba, B=3"):
        assert cfg in body
    assert all(ln.count("|") == 6 for ln in lines)  # no cell broke the table


def test_rows_ratios_and_values_are_consistent():
    pend, rows = bench.run(_args(["--skip", "ppo,memory,reproduce"]))
    assert pend > 0 and rows[0].ratio == 1.0
    plant = [r for r in rows if r.name.startswith(("plant evaluation", "control step"))]
    # 2 backends x (evaluation at 2 sizes | control step at 2 sizes + stepper for the
    # env's integration and for v0's RK4 x 4)
    assert len(plant) == 2 * 2 + 2 * (2 + 2)
    for r in plant:
        assert r.value > 0 and math.isclose(r.ratio, r.value / pend, rel_tol=1e-12)
    _dt, substeps, method = envs.env_defaults()
    assert (method, substeps) == ("dop853", 1)  # the v1 default the rows describe
    assert any(f"{method}, substeps={substeps}" in r.config for r in plant)
    acc = [r for r in rows if r.name.startswith("accuracy")]
    # 2 scenarios x 3 integrations + drift: env default, v0, RK4 h = 1 ms
    assert len(acc) == 2 * 3 + 3
    for r in acc:
        assert math.isfinite(r.value) and r.value >= 0.0
    closed = [r for r in acc if "drift" not in r.name]
    for scenario in {r.name for r in closed}:  # finer RK4 steps are closer to solve_ivp
        rk4 = sorted(
            (int(re.search(r"substeps=(\d+)", r.config).group(1)), r.value)
            for r in closed
            if r.name == scenario and "rk4" in r.config
        )
        errs = [e for _, e in rk4]
        assert len(errs) == 2 and errs == sorted(errs, reverse=True), (scenario, rk4)


def test_a_failing_part_is_reported_and_the_others_still_run(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(accuracy, "accuracy_rows", broken)
    _, rows = bench.run(_args(["--skip", "env,memory,ppo,reproduce"]))
    failed = [r for r in rows if r.value is None]
    assert [(r.name, r.note) for r in failed] == [("accuracy", "failed: RuntimeError: disk full")]
    assert any(r.name.startswith("plant evaluation") for r in rows)  # ran before it
    assert "failed: RuntimeError: disk full" in timing.table(rows)


def test_env_rows_and_memory_probe_run():
    _, rows = bench.run(_args(["--skip", "plant,ppo,reproduce,accuracy"]))
    by = {r.name: r for r in rows}
    assert by["single env (gym.make)"].value > 0
    rtf = by["real-time factor"]
    assert rtf.value is not None and rtf.value > 0
    assert math.isclose(rtf.value, by["single env (gym.make)"].value * envs.env_defaults()[0])
    vec = by["native vector env"]
    assert vec.value > 0 and math.isclose(vec.ratio, vec.value / rows[0].value, rel_tol=1e-12)
    mem = by["vector env peak memory"]
    assert mem.value is not None and mem.value >= 0, mem.note


def test_ppo_rows_run_with_a_tiny_budget():
    pytest.importorskip("stable_baselines3")
    rows = apps.ppo_rows([1], n_steps=64, total=64, repeats=1)
    r, null = rows  # our env, then the null env with the same spaces
    assert r.value > 0 and r.ratio > 0
    assert "Pendulum-v1" in r.note and "env.step" in r.note
    assert null.name.startswith("PPO fps, null env") and null.value > 0
    share = float(r.note.split("env.step ")[1].split("%")[0])
    assert 0.0 < share < 100.0  # a fraction of learn(), not a timing artefact


@pytest.mark.parametrize(
    "extra",
    [["--sizes", "0"], ["--sizes", "a"], ["--backends", "cuda"], ["--skip", "everything"]],
)
def test_bad_options_exit_2(extra, capsys):
    assert cli.main(["bench", *TINY, *extra]) == 2
    assert "owmr bench: error" in capsys.readouterr().err


def test_median_rate_counts_units():
    calls = []
    rate = timing.median_rate(lambda: calls.append(1), units=7, repeats=3, min_time=1e-4)
    assert rate > 0 and len(calls) >= 1 + 3  # warm-up plus three timed repeats
