"""agents.evaluate: one evaluation path for every policy, checked against a direct simulation."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from agents.cli import main
from agents.evaluate import METRICS, evaluate, make_env
from agents.policies import CONTROLLER_NAMES, ControllerPolicy, make_controller
from owmr_gym import make_state, simulate
from owmr_gym.scenarios import regulation_goal, tracking_reference, tracking_start

STEPS = 60
SHORT = {"max_episode_steps": STEPS}


def _direct_metrics(name: str, task: str, seed: int, scenario: str) -> dict[str, float]:
    """The metrics of ``name`` from owmr_gym.simulate.simulate, computed independently."""
    env = make_env(task, SHORT)
    cfg = env.unwrapped.cfg
    p, dt = cfg.params, cfg.dt
    opts = {"scenario": "paper"} if scenario == "paper" else None
    _, info = env.reset(seed=seed, options=opts)
    env.close()
    if task == "tracking":
        assert scenario == "paper"
        s0, ref = tracking_start(p), tracking_reference()
    else:
        s0, ref = make_state(info["xi"], info["zeta"], info["xi_dot"], p), regulation_goal()
    lim = cfg.torque_limit
    law0 = make_controller(name, task, dt, p).as_law(ref)
    raw = []

    def law(m):  # the env clips the torque to its limits: so does this closed loop
        tau = law0(m)
        raw.append(np.asarray(tau))
        return np.clip(tau, -lim, lim)

    traj = simulate(
        law,
        s0,
        STEPS * dt,
        p,
        dt=dt,
        substeps=cfg.substeps,
        plant=cfg.plant,
        disturbance=cfg.disturbance,
        method=cfg.integrator,
        rtol=cfg.rtol,
    )
    t = traj.t[1:]
    xr = np.array([ref(tk)[0] for tk in t])
    e = traj.xi[1:] - xr
    e[:, 2] = np.arctan2(np.sin(e[:, 2]), np.cos(e[:, 2]))
    en = np.linalg.norm(e, axis=-1)
    fcs = traj.f_cs_norm
    tt = np.sum(traj.tau**2, axis=-1)
    rew = -(cfg.posture_weight * en + cfg.force_weight * fcs + cfg.energy_weight * tt)
    raw = np.array(raw)
    return {
        "return": rew.sum(),
        "posture_error_rms": math.sqrt(np.mean(en**2)),
        "posture_error_final": en[-1],
        "energy_index": tt.sum() * dt,
        "internal_force_integral": fcs.sum() * dt,
        "internal_force_peak": fcs.max(),
        "saturation": np.mean(np.abs(raw) > lim),
        "failures": 0.0,
    }


@pytest.mark.parametrize(
    "name, task, seed, scenario",
    [
        ("pd-plus-ifc", "regulation", 3, "random"),
        ("pd-plus", "regulation", 0, "paper"),
        ("inverse-dynamics-ifc", "tracking", 0, "paper"),
        ("null-space", "tracking", 0, "paper"),
    ],
)
def test_controller_metrics_equal_direct_closed_loop(name, task, seed, scenario):
    res = evaluate(name, task, episodes=1, seed=seed, scenario=scenario, env_kwargs=SHORT)
    ep = res.episodes[0]
    assert ep["length"] == STEPS and ep["failures"] == 0
    direct = _direct_metrics(name, task, seed, scenario)
    for k in METRICS:
        assert ep[k] == pytest.approx(direct[k], rel=1e-9, abs=1e-12), k
    if name == "inverse-dynamics-ifc":
        assert ep["saturation"] > 0  # the clipping path is exercised


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_controller_names_are_the_grammars(task):
    """The CLI's spellings are aliases: each builds the controller of its canonical name
    (same class, gains, IFC, dt), and canonical names are accepted too."""
    from owmr_gym.controllers import canonical

    for name in CONTROLLER_NAMES:
        a = make_controller(name, task, 0.02, lam=0.5)
        b = make_controller(canonical(name, task), task, 0.02, lam=0.5)
        assert repr(a) == repr(b) and a.dt == b.dt == 0.02
        assert getattr(a, "ifc", None) == getattr(b, "ifc", None)
    assert make_controller("null-space", task, 0.02, lam=0.5).lam == 0.5
    est = make_controller("+ifc-est", task, 0.02)
    assert est.force_source == "estimated" and est.ifc is not None
    with pytest.raises(ValueError, match=r"unknown controller 'pd_plus'; allowed: .*'pdplus'"):
        make_controller("pd_plus", task, 0.02)


def test_every_controller_through_the_same_function():
    seen = set()
    for task in ("regulation", "tracking"):
        for name in CONTROLLER_NAMES:
            res = evaluate(name, task, episodes=3, seed=5, env_kwargs={"max_episode_steps": 20})
            assert [e["seed"] for e in res.episodes] == [5, 6, 7]
            assert res.env_kwargs["action_mode"] == "torque"
            for e in res.episodes:
                # the reward terms the env reports add up to the return
                parts = e["return_posture"] + e["return_force"] + e["return_energy"]
                assert parts == pytest.approx(e["return"], rel=1e-12)
                assert 0.0 <= e["saturation"] <= 1.0
                assert e["posture_error_final"] <= e["posture_error_rms"] * math.sqrt(20) + 1e-12
            for k in METRICS:
                xs = [e[k] for e in res.episodes]
                assert res.summary[k] == pytest.approx(np.mean(xs), rel=1e-12, abs=1e-15)
                lo, hi = res.ci95[k]
                assert lo <= res.summary[k] <= hi
            c = make_controller(name, task, 0.02, lam=0.5)
            law = (task, repr(c), repr(getattr(c, "gains", None)), repr(getattr(c, "ifc", None)))
            seen.add((law, round(res.summary["return"], 9)))
    # different control laws behave differently on the same episodes, and names of one law
    # (a field search that kept the ideal tuned gains) behave the same
    laws = {law for law, _ in seen}
    assert len(seen) == len(laws) == len({r for _, r in seen})


def test_same_seed_same_metrics_and_controller_object_accepted():
    a = evaluate("inverse-dynamics", "tracking", episodes=2, seed=11, env_kwargs=SHORT)
    env = make_env("tracking", SHORT)
    ctrl = make_controller("inverse-dynamics", "tracking", env.unwrapped.dt)
    env.close()
    b = evaluate(ctrl, "tracking", episodes=2, seed=11, env_kwargs=SHORT)
    c = evaluate(ControllerPolicy(ctrl, "mine"), "tracking", episodes=2, seed=11, env_kwargs=SHORT)
    assert a.episodes == b.episodes
    assert [e["return"] for e in a.episodes] == [e["return"] for e in c.episodes]
    d = evaluate("inverse-dynamics", "tracking", episodes=2, seed=12, env_kwargs=SHORT)
    assert d.episodes[0]["return"] == a.episodes[1]["return"]  # episode i uses seed + i


def test_record_traces_integrate_to_metrics():
    res = evaluate(
        "null-space", "regulation", episodes=1, seed=2, env_kwargs=SHORT, lam=0.1, record=True
    )
    tr, ep = res.traces[0], res.episodes[0]
    dt = make_env("regulation").unwrapped.dt
    assert tr["t"].shape == (STEPS,) and tr["tau"].shape == (STEPS, 6)
    assert np.sum(tr["energy_index"]) * dt == pytest.approx(ep["energy_index"], rel=1e-12)
    assert np.sum(tr["tau"] ** 2) * dt == pytest.approx(ep["energy_index"], rel=1e-12)
    assert np.max(tr["f_cs_norm"]) == ep["internal_force_peak"]


def test_evaluate_bad_arguments():
    with pytest.raises(ValueError, match="unknown task"):
        evaluate("pd-plus", "parking")
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate("pid", "regulation")
    with pytest.raises(ValueError, match="episodes"):
        evaluate("pd-plus", "regulation", episodes=0)
    with pytest.raises(ValueError, match="scenario"):
        evaluate("pd-plus", "regulation", scenario="moon")
    with pytest.raises(ValueError, match="lambda"):
        evaluate("pd-plus", "regulation", lam=1.0)
    with pytest.raises(ValueError, match="action_mode"):
        evaluate("pd-plus", "regulation", env_kwargs={"action_mode": "wrench"})
    with pytest.raises(ValueError, match="unknown keyword"):
        evaluate("pd-plus", "regulation", env_kwargs={"colour": "red"})
    env = make_env("regulation")
    ctrl = make_controller("pd-plus", "regulation", env.unwrapped.dt / 2)
    with pytest.raises(ValueError, match="control period"):
        evaluate(ctrl, "regulation", episodes=1, env_kwargs=SHORT)


def test_cli_json_has_every_metric(capsys):
    rc = main(
        [
            "evaluate",
            "--task",
            "regulation",
            "--policy",
            "pd-plus-ifc",
            "--episodes",
            "2",
            "--seed",
            "4",
            "--json",
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(METRICS) <= set(out["summary"])
    assert len(out["episodes"]) == 2
    for k in METRICS:
        assert isinstance(out["summary"][k], float)
        assert out["summary"][k] == pytest.approx(np.mean([e[k] for e in out["episodes"]]))
        assert len(out["ci95"][k]) == 2
    assert [e["seed"] for e in out["episodes"]] == [4, 5]
    assert out["env_id"] == "owmr_gym/Regulation-v2"  # a controller: the latest version


def test_cli_text_and_lambda(capsys):
    rc = main(
        [
            "evaluate",
            "--task",
            "tracking",
            "--policy",
            "null-space",
            "--lambda",
            "0.5",
            "--episodes",
            "1",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "null-space(lambda=0.5)" in text
    for k in METRICS:
        assert k in text


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--task", "regulation", "--policy", "pid"], "unknown policy 'pid'"),
        (["--task", "regulation", "--policy", "/nonexistent/model.zip"], "no such model file"),
        (["--task", "regulation", "--policy", "pd-plus", "--lambda", "1"], "--lambda"),
        (["--task", "regulation", "--policy", "null-space", "--lambda", "-1"], "lam must be"),
        (["--task", "regulation", "--policy", "pd-plus", "--episodes", "0"], "--episodes"),
    ],
)
def test_cli_errors_are_one_line(capsys, argv, needle):
    assert main(["evaluate", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err and "Traceback" not in err


def test_cli_unknown_task_and_corrupt_model(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--task", "parking", "--policy", "pd-plus"])
    assert exc.value.code == 2
    assert "invalid choice: 'parking'" in capsys.readouterr().err
    bad = tmp_path / "model.zip"
    bad.write_bytes(b"this is not a zip file")
    assert main(["evaluate", "--task", "tracking", "--policy", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "not a stable-baselines3 model" in err and "\n" not in err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["evaluate", "--task", "tracking", "--policy", str(empty)]) == 2
    assert "no model" in capsys.readouterr().err


def test_owmr_help_does_not_import_torch():
    code = (
        "import sys; from agents.cli import build_parser; build_parser(); "
        "print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_pretrained_ppo_is_shipped_and_evaluates(task, capsys):
    """`owmr evaluate --policy ppo` works right after install; the MANIFEST lists every model."""
    pytest.importorskip("stable_baselines3")
    from agents.policies import PRETRAINED_DIR, env_ids, load_agent

    d = PRETRAINED_DIR / task / "ppo"
    for f in ("model.zip", "vecnormalize.json", "config.json"):
        assert (d / f).is_file(), f
    assert not list(PRETRAINED_DIR.rglob("*.pkl"))  # no pickled statistics are shipped
    manifest = json.loads((PRETRAINED_DIR / "MANIFEST.json").read_text())
    listed = {e["path"] for e in manifest}
    shipped = {
        p.parent.relative_to(PRETRAINED_DIR).as_posix()
        for p in PRETRAINED_DIR.glob("*/*/model.zip")
    }
    assert listed == shipped and f"{task}/ppo" in listed
    for e in manifest:
        assert e["command"] and e["seed"] is not None and e["budget_timesteps"] > 0
        assert e["stable_baselines3"] and e["torch"] and e["wall_time_s"] > 0
    pol = load_agent(d)
    recorded = pol.config["env_id"]
    assert recorded == pol.env_id and recorded in env_ids(task)
    res = evaluate("ppo", task, episodes=1, seed=0, env_kwargs=SHORT)
    assert res.env_id == recorded  # scored on the env it was trained on, from its recorded id
    other = next(i for i in env_ids(task) if i != recorded and "Field" not in i)
    told = evaluate("ppo", task, episodes=1, seed=0, env_kwargs=SHORT, env_id=other)
    assert told.env_id == other != recorded  # unless told otherwise
    assert res.env_kwargs["action_mode"] == pol.env_kwargs["action_mode"]
    assert main(["evaluate", "--task", task, "--policy", "ppo", "--episodes", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(METRICS) <= set(out["summary"])


def test_tuned_and_grammar_names_are_policies():
    """The tuned aliases and any grammar name resolve; the alias and its canonical spelling
    are the same controller; tuned gains are not the paper's."""
    from agents.evaluate import evaluate as ev

    kw = {"max_episode_steps": 15}
    a = ev("inverse-dynamics-tuned", "tracking", 2, env_kwargs=kw)
    b = ev("invdyn@tuned", "tracking", 2, env_kwargs=kw)
    c = ev("inverse-dynamics", "tracking", 2, env_kwargs=kw)
    assert a.summary == b.summary
    assert a.summary["return"] != c.summary["return"]
    ev("pdplus+ifc-est", "regulation", 1, env_kwargs=kw)
    with pytest.raises(ValueError, match="controller grammar"):
        ev("pd-plus-fast", "regulation", 1, env_kwargs=kw)
    with pytest.raises(ValueError, match="null-space"):
        ev("pd-plus-tuned", "regulation", 1, env_kwargs=kw, lam=1.0)


def test_intervals_stay_within_what_a_metric_can_be():
    """Two very different episodes give a wide t interval; it is clipped to the metric's
    range (a return is never positive, a fraction stays in [0, 1], ...)."""
    from agents.evaluate import BOUNDS, EXTRA, METRICS, summarize

    assert set(METRICS + EXTRA) <= set(BOUNDS)
    eps = [
        {k: (-1.0 if k.startswith("return") else 0.0) for k in METRICS + EXTRA},
        {k: (-900.0 if k.startswith("return") else 1.0) for k in METRICS + EXTRA},
    ]
    for e in eps:
        e["length"] = 1000
    summary, ci = summarize(eps)
    for k, (lo, hi) in ci.items():
        a, b = BOUNDS[k]
        assert a <= lo <= hi <= b, (k, lo, hi)
    assert ci["return"][1] == 0.0 and ci["failures"] == (0.0, 1.0)
    assert summary["return"] == -450.5  # the mean itself is never clipped
