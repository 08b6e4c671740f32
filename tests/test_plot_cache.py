"""agents.plot_cache: ``owmr plot``'s reference lines, each distinct evaluation played once
(in the process, and across commands through OUT/.owmr-cache/reference_lines.json).

The cached lines equal the freshly computed ones bit for bit; any changed input (policy,
env id, physics keywords, episodes, code identity) is computed again; a corrupt file or
entry is recomputed with a warning and rewritten; a multi-curve session scores each
reference once (the evaluations counted through a monkeypatch)."""

from __future__ import annotations

import itertools
import json
import warnings

import numpy as np
import pytest

import agents.evaluate as ev
from agents import plot_cache
from agents.cli import main
from agents.plot import load_runs, reference_lines

ENV = "owmr_gym/Regulation-v1"
REFS = ["pd-plus", "inverse-dynamics-tuned"]
#: three configurations of one section: other interface keywords, the same physics
CURVES = {
    "null": {"action_mode": "residual", "residual_space": "null", "max_episode_steps": 5},
    "full": {"action_mode": "residual", "residual_scale": 0.2, "max_episode_steps": 5},
    "torque": {"action_mode": "torque", "max_episode_steps": 5},
}


@pytest.fixture(autouse=True)
def _fresh_memo():
    plot_cache.clear_memo()
    yield
    plot_cache.clear_memo()


def fake_run(d, seed, kw, protocol="fixed", episodes=2, timesteps=(100, 200, 300), **extra):
    d.mkdir(parents=True)
    cfg = {"task": "regulation", "env_id": ENV, "seed": seed, "algo": "ppo", "env_kwargs": kw,
           "eval_protocol": protocol, "eval_episodes": episodes, **extra}  # fmt: skip
    (d / "config.json").write_text(json.dumps(cfg))
    res = -np.random.default_rng(seed).uniform(1.0, 50.0, size=(len(timesteps), episodes))
    np.savez(d / "evaluations.npz", timesteps=np.array(timesteps), results=res)
    return d


def _runs(tmp_path, name="null", seeds=(0, 1), **kw):
    return [fake_run(tmp_path / name / f"s{s}", s, CURVES[name], **kw) for s in seeds]


@pytest.fixture
def calls(monkeypatch):
    """Counts the reference evaluations: (policy, first seed) of every evaluate and
    evaluate_stream call."""
    seen: list[tuple] = []
    real_eval, real_stream = ev.evaluate, ev.evaluate_stream

    def evaluate(policy, task, episodes=10, seed=0, *a, **k):
        seen.append(("fixed", policy, seed, episodes))
        return real_eval(policy, task, episodes, seed, *a, **k)

    def evaluate_stream(policy, task, first_seed, *a, **k):
        seen.append(("stream", policy, first_seed))
        return real_stream(policy, task, first_seed, *a, **k)

    monkeypatch.setattr(ev, "evaluate", evaluate)
    monkeypatch.setattr(ev, "evaluate_stream", evaluate_stream)
    return seen


def _uncached(runs, policies):
    """reference_lines as it was before the cache: every run's episodes played."""
    out = {}
    for name in policies:
        returns = []
        for r in runs:
            kw = {"max_episode_steps": 5}
            if r.config["eval_protocol"] == "fixed":
                res = ev.evaluate(name, "regulation", 2, 10**6, env_kwargs=kw, env_id=ENV)
                returns += [e["return"] for e in res.episodes]
            else:
                s = 10**6 + r.config["seed"]
                blocks = ev.evaluate_stream(name, "regulation", s, 3, 2, kw, env_id=ENV)
                returns += [e["return"] for b in blocks for e in b]
        out[name] = float(np.mean(returns))
    return out


@pytest.mark.parametrize("protocol", ["fixed", "stream"])
def test_cached_lines_equal_fresh_ones_bit_for_bit(tmp_path, calls, protocol):
    runs = load_runs(_runs(tmp_path, protocol=protocol), "regulation")
    fresh = _uncached(runs, REFS)
    played = len(calls)
    path = plot_cache.cache_path(tmp_path / "out")
    first = reference_lines(runs, REFS, path)
    assert first == fresh  # exact: the same returns in the same order
    # fixed: both runs replay one evaluation, once per policy; stream: one per run
    assert len(calls) - played == (2 if protocol == "fixed" else 4)
    plot_cache.clear_memo()  # a new process: from the file alone
    n = len(calls)
    assert reference_lines(runs, REFS, path) == fresh
    assert len(calls) == n
    other = plot_cache.cache_path(tmp_path / "elsewhere")  # from the memo, written there too
    assert reference_lines(runs, REFS, other) == fresh and len(calls) == n
    assert json.loads(other.read_text())["entries"] == json.loads(path.read_text())["entries"]
    data = json.loads(path.read_text())
    assert data["schema"] == plot_cache.CACHE_SCHEMA
    e = next(iter(data["entries"].values()))
    assert set(e["inputs"]) == {"policy", "task", "env_id", "env_kwargs", "episodes", "code"}
    assert e["inputs"]["env_kwargs"] == {"max_episode_steps": 5}  # interface keys dropped


def test_a_changed_input_is_computed_again(tmp_path, calls, monkeypatch):
    path = plot_cache.cache_path(tmp_path / "out")
    base = load_runs(_runs(tmp_path), "regulation")
    reference_lines(base, ["pd-plus"], path)
    assert len(calls) == 1
    variants = {
        "episodes": _runs(tmp_path, "full", episodes=3),
        "physics": [
            fake_run(tmp_path / "phys" / "s0", 0, {**CURVES["null"], "max_episode_steps": 6})
        ],
        "env id": [fake_run(tmp_path / "v2" / "s0", 0, CURVES["null"])],
    }
    cfg = json.loads((variants["env id"][0] / "config.json").read_text())
    cfg["env_id"] = "owmr_gym/Regulation-v2"
    (variants["env id"][0] / "config.json").write_text(json.dumps(cfg))
    for what, dirs in variants.items():
        n = len(calls)
        reference_lines(load_runs(dirs, "regulation"), ["pd-plus"], path)
        assert len(calls) == n + 1, what
    n = len(calls)
    reference_lines(base, ["pd-plus-tuned"], path)  # another policy
    assert len(calls) == n + 1
    # another code identity (e.g. tuned.json edited): recomputed, the old entries dropped
    real = plot_cache.code_identity()
    with monkeypatch.context() as m:
        m.setattr(plot_cache, "code_identity", lambda: {**real, "data": "other"})
        n = len(calls)
        assert reference_lines(base, ["pd-plus"], path) == reference_lines(base, ["pd-plus"])
        assert len(calls) == n + 1
    entries = json.loads(path.read_text())["entries"].values()
    assert {e["inputs"]["code"]["data"] for e in entries} == {"other"}
    plot_cache.clear_memo()
    n = len(calls)
    reference_lines(base, ["pd-plus"], path)  # the original code's entry was dropped
    assert len(calls) == n + 1


def test_the_code_identity_follows_the_source_and_the_tuned_gains(tmp_path, monkeypatch):
    """The hash covers the packages' source and baselines' data files (tuned.json)."""
    plot_cache._source_digest()  # the real one, cached before the packages are faked
    pkgs = {n: tmp_path / n for n in ("owmr_gym", "baselines", "agents")}
    for d in pkgs.values():
        d.mkdir()
        (d / "m.py").write_text("x = 1\n")
    (pkgs["baselines"] / "tuned.json").write_text('{"kp": 1.0}')
    monkeypatch.setattr(plot_cache, "_package_dirs", lambda: pkgs)
    digest = plot_cache._source_digest.__wrapped__  # the uncached function
    code = {"*.py": {"owmr_gym": True, "baselines": True, "agents": False}}
    src0 = digest()
    data0 = plot_cache._digest(plot_cache._files("*.json", {"baselines": True}))
    (pkgs["owmr_gym"] / "m.py").write_text("x = 2\n")
    assert digest() != src0
    (pkgs["agents"] / "pretrained").mkdir()
    (pkgs["agents"] / "pretrained" / "m.py").write_text("y = 1\n")  # agents: top level only
    src1 = digest()
    assert plot_cache._digest(plot_cache._files("*.py", code["*.py"])) == src1
    (pkgs["agents"] / "pretrained" / "m.py").write_text("y = 2\n")
    assert digest() == src1
    (pkgs["baselines"] / "tuned.json").write_text('{"kp": 2.0}')
    assert plot_cache._digest(plot_cache._files("*.json", {"baselines": True})) != data0
    ident = plot_cache.code_identity()
    assert ident["data"] != data0 and {"source", "numpy", "backend"} <= set(ident)


def test_a_corrupt_cache_is_recomputed_with_a_warning(tmp_path, calls):
    runs = load_runs(_runs(tmp_path), "regulation")
    path = plot_cache.cache_path(tmp_path / "out")
    want = reference_lines(runs, REFS, path)
    good = json.loads(path.read_text())
    for text in ("{not json", json.dumps({"schema": 99, "entries": {}}), "[]"):
        path.write_text(text)
        plot_cache.clear_memo()
        n = len(calls)
        with pytest.warns(UserWarning, match="corrupt reference-line cache"):
            assert reference_lines(runs, REFS, path) == want
        assert len(calls) == n + 2  # both recomputed
        assert json.loads(path.read_text())["entries"].keys() == good["entries"].keys()
    # one tampered entry: short returns, or inputs that are not its key's
    key, entry = next(iter(good["entries"].items()))
    for bad in (
        {**entry, "returns": entry["returns"][:1]},
        {**entry, "returns": [float("nan")] * len(entry["returns"])},
        {**entry, "inputs": {**entry["inputs"], "policy": "pd-plus-ifc"}},
        "junk",
    ):
        path.write_text(json.dumps({**good, "entries": {**good["entries"], key: bad}}))
        plot_cache.clear_memo()
        n = len(calls)
        with pytest.warns(UserWarning, match="corrupt entry"):
            assert reference_lines(runs, REFS, path) == want
        assert len(calls) == n + 1  # only that one
    plot_cache.clear_memo()
    n = len(calls)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # rewritten: no warning any more
        assert reference_lines(runs, REFS, path) == want
    assert len(calls) == n


def test_a_multi_curve_session_scores_each_reference_once(tmp_path, calls, monkeypatch, capsys):
    """Three curves of one section (2 runs each, the same validation episodes) into one
    output directory: 2 evaluations (one per reference) instead of 3 x 2 x 2 = 12; a
    later command into the same directory plays none; --no-cache plays them again."""
    pytest.importorskip("matplotlib")
    out = tmp_path / "curves"
    fresh = itertools.count()

    def session(*extra):
        for name in CURVES:
            dirs = [str(d) for d in _runs(tmp_path / f"x{next(fresh)}", name)]
            args = ["plot", "--runs", *dirs, "--out", str(out), "--name", name, "--references"]
            assert main([*args, *REFS, *extra]) == 0
        return {n: json.loads((out / f"{n}.json").read_text())["references"] for n in CURVES}

    lines = session()
    assert len(calls) == len(REFS)
    assert sorted(c[1] for c in calls) == sorted(REFS)
    assert all(v == lines["null"] for v in lines.values())  # the same episodes, one line
    plot_cache.clear_memo()  # the next command: a new process
    assert session() == lines
    assert len(calls) == len(REFS)
    plot_cache.clear_memo()
    assert session("--no-cache") == lines
    assert len(calls) == 2 * len(REFS)  # once per process without the file
    # what it was before the cache: every run of every curve played every reference
    monkeypatch.setattr(plot_cache, "cached_returns", lambda compute, *a, **k: compute())
    n = len(calls)
    assert session() == lines
    assert len(calls) - n == len(CURVES) * 2 * len(REFS)
    assert not list(out.rglob("*.tmp"))
    assert sorted(p.name for p in out.glob("*.json")) == sorted(f"{n}.json" for n in CURVES)
