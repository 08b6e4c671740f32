"""The benchmark harness (owmr bench) runs on a tiny size and prints its table.

No timing is asserted anywhere: only that every measurement is produced, that
ratios are what they claim to be (value / Pendulum-v1 rate, or the median of the
rounds' paired ratios where a row is timed in rounds beside Pendulum-v1), that a part that fails
is reported in its row while the others still run, and that bad options are clean
errors.
"""

from __future__ import annotations

import argparse
import math
import re
import statistics

import gymnasium as gym
import pytest

import agents.bench as bench
from agents import cli
from agents.bench import accuracy, apps, envs, modes, timing

TINY = [
    "--quick", "--repeats", "2", "--min-time", "0.001", "--sizes", "1,3",
    "--vec-envs", "4", "--mem-envs", "4", "--accuracy-seconds", "0.04",
]  # fmt: skip
NEW = "modes,modes-ppo,sb3,evaluate"  # issues 10, 11: tested on their own (test_batch_eval)


def _args(extra):
    parser = argparse.ArgumentParser()
    bench.build(parser)
    return parser.parse_args(TINY + extra)


def test_cli_prints_markdown_table(capsys):
    code = cli.main(["bench", *TINY, "--skip", f"ppo,memory,reproduce,{NEW}"])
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
    pend, rows = bench.run(_args(["--skip", f"ppo,memory,reproduce,{NEW}"]))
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
    _, rows = bench.run(_args(["--skip", f"env,memory,ppo,reproduce,{NEW}"]))
    failed = [r for r in rows if r.value is None]
    assert [(r.name, r.note) for r in failed] == [("accuracy", "failed: RuntimeError: disk full")]
    assert any(r.name.startswith("plant evaluation") for r in rows)  # ran before it
    assert "failed: RuntimeError: disk full" in timing.table(rows)


def test_env_rows_and_memory_probe_run():
    _, rows = bench.run(_args(["--skip", f"plant,ppo,reproduce,accuracy,{NEW}"]))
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
    # one repeat: the paired ratio is that repeat's ours / Pendulum-v1's, its own spread
    pend = float(r.note.split("Pendulum-v1 ")[1].split(" frames/s")[0])
    assert r.ratio == pytest.approx(r.value / pend, rel=1e-2)  # (the note rounds pend)
    assert f"({r.ratio:.3g}x-{r.ratio:.3g}x)" in r.note


@pytest.mark.parametrize(
    "extra",
    [
        ["--sizes", "0"],
        ["--sizes", "a"],
        ["--backends", "cuda"],
        ["--skip", "everything"],
        ["--only", "everything"],
    ],
)
def test_bad_options_exit_2(extra, capsys):
    assert cli.main(["bench", *TINY, *extra]) == 2
    assert "owmr bench: error" in capsys.readouterr().err


def test_median_rate_is_the_median_of_calls_times_units_over_time(monkeypatch):
    """On a fake clock whose calls cost 1/64 s, then 1/32 s, then 1/16 s per repeat:
    the rate is calls x units / time of the middle repeat (the median, not the best)."""
    now, cost = [0.0], [2.0**-6]
    monkeypatch.setattr(timing.time, "perf_counter", lambda: now[0])

    def chunk():
        now[0] += cost[0]

    calls, t = timing._calls_for(chunk, 0.125)  # the call count the repeats use
    assert t == calls * 2.0**-6 >= 0.125
    now[0] = 0.0
    seen = []
    real_rate = timing._rate

    def slower(c, n, u):  # each timed repeat after the calibration twice as slow
        cost[0] *= 2
        seen.append(n)
        return real_rate(c, n, u)

    monkeypatch.setattr(timing, "_rate", slower)
    rate = timing.median_rate(chunk, units=7, repeats=3, min_time=0.125)
    assert seen == [calls, calls]  # the calibration's run is the first repeat
    # repeats at 1/64, 1/32, 1/16 s per call: median 1/32
    assert rate == calls * 7 / (calls * 2.0**-5)


def _finite_positive(x):
    return x is not None and math.isfinite(x) and x > 0


def test_modes_cover_issue_10():
    """Residual: both tasks x PD+ / inverse dynamics x with / without IFC x full / null,
    and the cap and blend spaces on each task's own law with the IFC (vector rows too);
    wrench on both tasks; the vector env and PPO rows time residual and wrench per task."""
    res = {(m.env_id, m.kwargs["controller"], m.kwargs["residual_space"]) for m in modes.MODES
           if m.kwargs.get("action_mode") == "residual"}  # fmt: skip
    ids = {envs.TASKS[t].env_id for t in ("regulation", "tracking")}
    own = {envs.TASKS[t].env_id: envs.TASKS[t].controller + "+ifc" for t in envs.TASKS}
    assert res == {
        (e, c + i, s) for e in ids for c in ("pdplus", "invdyn") for i in ("", "+ifc")
        for s in ("full", "null")
    } | {(e, own[e], s) for e in ids for s in ("cap", "blend")}  # fmt: skip
    from owmr_gym.backend import get_backend

    for m in modes.MODES:  # the structured spaces run on the fused kernel, timed vectorised
        if m.kwargs.get("residual_space") in ("cap", "blend"):
            fused = gym.make(m.env_id, **m.kwargs).unwrapped._core._fused_map is not None
            assert m.vector and fused == (get_backend() != "numpy")
    for sel in ("vector", "ppo"):
        picked = [m for m in modes.MODES if getattr(m, sel)]
        for e in ids:
            kinds = {m.kwargs["action_mode"] for m in picked if m.env_id == e}
            assert kinds == {"residual", "wrench"}, (sel, e)
    assert {m.env_id for m in modes.MODES if m.kwargs == {"action_mode": "wrench"}} == ids


def test_mode_rows_only_filter_and_structure():
    _, rows = bench.run(_args(["--only", "modes"]))
    assert [r.name for r in rows[:1]] == ["Pendulum-v1 (anchor)"]
    single = [r for r in rows if r.name == "single env, residual/wrench"]
    vec = [r for r in rows if r.name == "native vector env, residual/wrench"]
    assert len(rows) == 1 + len(single) + len(vec)  # nothing from the other parts
    assert [r.config for r in single] == [m.config for m in modes.MODES]
    assert [r.config for r in vec] == [f"N=4, {m.config}" for m in modes.MODES if m.vector]
    for r in single + vec:
        assert _finite_positive(r.value) and _finite_positive(r.ratio), r
        # the ratio: the median of the rounds' paired ratios, inside their spread
        assert r.note.startswith("ratio: median over 2 rounds of this row's rate")
        spread = r.note.split("single rounds ")[1].split(")")[0]  # "0.81x-0.93x"
        lo, hi = (float(x.rstrip("x")) for x in spread.split("x-"))
        assert lo * (1 - 6e-3) <= r.ratio <= hi * (1 + 6e-3)  # (the note: 3 digits)
        anchor = float(r.note.split("Pendulum-v1 ")[-1].split(" steps/s")[0].replace(",", ""))
        # the value and the anchor are the medians of the rounds' rates, so their ratio
        # lies within the rounds' ratios too (order statistics of dominated lists)
        assert lo * (1 - 6e-3) <= r.value / anchor <= hi * (1 + 6e-3)
        assert r.goal
    assert {r.goal for r in single} == {">= 0.5x (aim 0.8x)"}
    assert {r.goal for r in vec} == {">= 1x (aim 2x)"}


def test_paired_rates_run_the_chunks_in_rounds_of_alternating_order(monkeypatch):
    """On a fake clock: each chunk's call count is set once (to last min_time), every
    round runs each chunk once with that count, the order reversed every other round,
    and a rate is calls x units over that run's time, so a slowdown of the machine in one
    round hits both rates of the round and cancels in their ratio."""
    from agents.bench import timing

    now, log = [0.0], []
    slow = {1, 2}  # the rounds in which the machine runs at half speed
    calib = [0]  # calls before the rounds (the calibration), counted below
    per_round = [0]

    def chunk(name, cost):  # costs and times powers of 2: exact float sums
        def run():
            log.append(name)
            k = len(log) - 1 - calib[0]
            r = k // per_round[0] if k >= 0 and per_round[0] else -1
            now[0] += cost * (2.0 if r in slow else 1.0)

        return run

    monkeypatch.setattr(timing.time, "perf_counter", lambda: now[0])
    a, b = chunk("a", 2.0**-6), chunk("b", 2.0**-4)
    na, nb = timing._calls_for(a, 0.125)[0], timing._calls_for(b, 0.125)[0]
    calib[0], per_round[0] = len(log), na + nb
    assert na * 2.0**-6 >= 0.125 and nb * 2.0**-4 >= 0.125  # each run long enough
    log.clear()
    rates = timing.paired_rates([a, b], [10.0, 20.0], repeats=4, min_time=0.125)
    assert len(log) == calib[0] + 4 * (na + nb)
    blocks = [log[calib[0] + i * (na + nb) :][: na + nb] for i in range(4)]
    assert blocks[0] == ["a"] * na + ["b"] * nb == blocks[2]
    assert blocks[1] == ["b"] * nb + ["a"] * na == blocks[3]
    fast_a, fast_b = 10.0 / 2.0**-6, 20.0 / 2.0**-4
    assert rates == [
        [fast_a, fast_a / 2, fast_a / 2, fast_a],  # the slow rounds show in the rates...
        [fast_b, fast_b / 2, fast_b / 2, fast_b],
    ]
    q, lo, hi = timing.paired_median(*rates)  # ...and cancel in the paired ratios
    assert q == lo == hi == fast_a / fast_b
    q, lo, hi = timing.paired_median([2.0, 4.0, 9.0], [1.0, 2.0, 3.0])
    assert (q, lo, hi) == (2.0, 2.0, 3.0)
    # the median of the ratios (1, 10, 1.5 -> 1.5), not the ratio of the medians (3 / 1)
    assert timing.paired_median([1.0, 10.0, 3.0], [1.0, 1.0, 2.0]) == (1.5, 1.0, 10.0)


def test_mode_ppo_and_sb3_rows_run_with_a_tiny_budget():
    pytest.importorskip("stable_baselines3")
    picked = [m for m in modes.MODES if m.ppo]
    rows = modes.mode_ppo_rows(n_envs=2, n_steps=16, total=32, repeats=1)
    # every mode over a DummyVecEnv of single envs, then over owmr_gym.sb3
    assert [r.config.split(";")[0] for r in rows] == [m.config for m in picked] * 2
    half = len(picked)
    assert {r.name for r in rows[:half]} == {"PPO fps, residual/wrench"}
    assert {r.name for r in rows[half:]} == {"PPO fps, residual/wrench, owmr_gym.sb3"}
    assert all("DummyVecEnv n_envs=2, n_steps=16" in r.config for r in rows[:half])
    assert all("owmr_gym.sb3 n_envs=2, n_steps=16" in r.config for r in rows[half:])
    for r in rows:
        assert r.goal.startswith(">= 0.9x")
        assert _finite_positive(r.value) and _finite_positive(r.ratio)
        assert "Pendulum-v1" in r.note and "per CPU second" in r.note
        assert ("env.step" if "DummyVecEnv n_envs" in r.config else "step_wait") in r.note
        assert "a do-nothing env with these spaces" in r.note
    rows = modes.sb3_share_rows(n_envs=3, n_steps=8, rollouts=1, repeats=1)
    assert [r.config.split(";")[0] for r in rows] == [
        f"{envs.ENV_ID}, torque",
        *(m.config for m in picked),
    ]
    for r in rows:
        assert r.name == "PPO env share, owmr_gym.sb3" and r.goal == "< 5 % of learn()"
        assert r.unit == "% of learn()" and 0.0 < r.value < 100.0 and r.ratio is None
        assert "step_wait + reset" in r.note  # how it is measured
        fps_ratio = float(r.note.split(" = ")[1].split("x Pendulum")[0])
        assert _finite_positive(fps_ratio)


def test_paired_ratio_compares_each_run_with_the_pendulum_run_beside_it():
    """A run as fast as 0.9x the Pendulum-v1 run of its own repeat is 0.9x, however the
    load moved between repeats (the ratio of the two medians would not be)."""
    pend = [10.0, 4.0, 7.0]
    assert modes.paired_ratio([0.9 * p for p in pend], pend) == pytest.approx(0.9, rel=1e-12)
    ours = [9.0, 3.0, 7.7]  # 0.9, 0.75, 1.1 -> median 0.9
    assert modes.paired_ratio(ours, pend) == pytest.approx(0.9, rel=1e-12)
    assert statistics.median(ours) / statistics.median(pend) != pytest.approx(0.9)


def test_episode_rollouts_cover_one_whole_episode_and_its_autoreset():
    ids = [envs.ENV_ID, "owmr_gym/Tracking-v2"]
    T = max(gym.spec(e).max_episode_steps for e in ids)
    for n_steps in (1, 7, 64, T, T + 1, 4 * T):
        k = modes.episode_rollouts(n_steps, ids)
        assert k * n_steps >= T + 1 > (k - 1) * n_steps, n_steps


def test_interleaved_runs_every_job_once_per_round_in_a_shuffled_order():
    calls = []
    jobs = [lambda j=j: calls.append(j) or j * 10 for j in range(5)]
    out = modes.interleaved(jobs, 4)
    assert out == [[j * 10] * 4 for j in range(5)]  # per job, its results
    rounds = [calls[5 * r : 5 * r + 5] for r in range(4)]
    assert all(sorted(r) == list(range(5)) for r in rounds)  # each job once per round
    assert len({tuple(r) for r in rounds}) > 1  # not one fixed order
    calls.clear()
    modes.interleaved(jobs, 4)
    assert [calls[5 * r : 5 * r + 5] for r in range(4)] == rounds  # seeded: the same orders


def test_the_vector_rows_warm_up_runs_past_the_first_autoreset(monkeypatch):
    """Before a vector row's timed rounds, a small vector env of the same mode steps past
    its time limit and the autoreset after it (so no kernel compiles inside a round)."""
    m = next(m for m in modes.MODES if m.vector)
    seen = {"truncated": 0, "after": 0}
    real = modes.make_vector_env

    def counting(n, env_id, kwargs):
        venv = real(n, env_id, kwargs)
        step = venv.step

        def counted(a):
            out = step(a)
            if seen["truncated"]:
                seen["after"] += 1  # the autoreset step (NEXT_STEP) and later
            seen["truncated"] += int(out[3].all())
            return out

        venv.step = counted
        return venv

    monkeypatch.setattr(modes, "make_vector_env", counting)
    steps = modes.warm_up_autoreset(m)
    assert steps == gym.spec(m.env_id).max_episode_steps + 2
    assert seen["truncated"] == 1 and seen["after"] >= 1


def test_mode_rows_take_the_median_of_the_rounds_ratios_and_count_robot_steps(monkeypatch):
    """With the rounds' rates given: the row's value is the median rate, its ratio the
    median of the rounds' ratios (here 1.5; the ratio of the medians would be 3), and a
    vector row counts robot-steps (steps x N per chunk) against Pendulum-v1's 1000 steps."""
    ours, pend = [1.0, 10.0, 3.0], [1.0, 1.0, 2.0]
    units = []

    def fixed(chunks, u, repeats, min_time):
        units.append(list(u))
        return [list(ours), list(pend)]

    picked = [m for m in modes.MODES if m.vector][:2]
    monkeypatch.setattr(modes, "MODES", tuple(picked))
    monkeypatch.setattr(modes, "paired_rates", fixed)
    monkeypatch.setattr(modes, "warm_up_autoreset", lambda m: 0)
    for r in modes.mode_single_rows(repeats=3, min_time=0.0, steps=50):
        assert (r.value, r.ratio) == (3.0, 1.5)
        assert "single rounds 1x-10x" in r.note
    assert units == [[50, 50]] * 2
    units.clear()
    for r in modes.mode_vector_rows(n_envs=4, repeats=3, min_time=0.0):
        assert (r.value, r.ratio) == (3.0, 1.5)
    assert units == [[20 * 4, 1000]] * 2


def test_ppo_rows_ratio_is_the_median_of_the_repeats_paired_ratios(monkeypatch):
    """Three repeats with given fps: ours / Pendulum-v1 per repeat 1, 10, 1.5 -> 1.5 (the
    ratio of the medians would be 3); the null env's likewise."""
    pytest.importorskip("stable_baselines3")
    fps = {"Pendulum-v1": [1.0, 1.0, 2.0], envs.ENV_ID: [1.0, 10.0, 3.0]}
    fps[apps.register_null_env()] = [2.0, 2.0, 2.0]  # 2, 2, 1 -> 2
    runs = {k: iter(v) for k, v in fps.items()}

    def fake(env_id, n_envs, n_steps, total, env_kwargs=None, vec="dummy"):
        if n_steps == 64:  # the warm-up runs
            return apps.PPORun(1.0, 0.1, 1.0)
        return apps.PPORun(next(runs[env_id]), 0.1, 1.0)

    monkeypatch.setattr(apps, "ppo_fps", fake)
    ours, null = apps.ppo_rows([2], n_steps=128, total=256, repeats=3)
    assert (ours.value, ours.ratio) == (3.0, 1.5)
    assert "(1x-10x)" in ours.note
    assert (null.value, null.ratio) == (2.0, 2.0)
