"""Batched evaluation (issue 11): evaluate(batch=...) plays its episodes at once on the native
vector env and gives the serial results bit for bit (every metric, termination reason,
length, recorded trace) for every reference policy compare scores, the null-space
allocation, trained agents, on both tasks, ideal and field envs, the paper scenario and
episodes that end early; bad batch arguments are clear errors; non-batchable policies
fall back to the serial player. No timing is asserted."""

from __future__ import annotations

import math

import numpy as np
import pytest

import agents.evaluate as ev
from agents import _play
from agents.compare import REFERENCE_POLICIES
from agents.evaluate import evaluate
from agents.policies import PRETRAINED_DIR, AgentPolicy, ControllerPolicy, Policy, load_agent

SHORT = {"max_episode_steps": 40}
IDEAL = {"regulation": "owmr_gym/Regulation-v2", "tracking": "owmr_gym/Tracking-v2"}
FIELD = {"regulation": "owmr_gym/RegulationField-v0", "tracking": "owmr_gym/TrackingField-v0"}
#: the policies compare scores: the reference rows and the null-space sweep's policy
POLICIES = [(name, None) for name in REFERENCE_POLICIES] + [("null-space", 0.3)]
#: tracking episodes that end early: speed failures at different steps, and truncations
FAILING = {"max_speed": 0.3, "max_episode_steps": 80}


def assert_same(a: ev.EvalResult, b: ev.EvalResult) -> None:
    """Every episode entry and every trace bit for bit (floats ==, same dtypes and shapes)."""
    assert (a.policy, a.env_id, a.env_kwargs) == (b.policy, b.env_id, b.env_kwargs)
    assert len(a.episodes) == len(b.episodes)
    for i, (x, y) in enumerate(zip(a.episodes, b.episodes, strict=True)):
        assert x.keys() == y.keys(), i
        for k in x:
            assert type(x[k]) is type(y[k]), (i, k, type(x[k]), type(y[k]))
            assert x[k] == y[k] or (math.isnan(x[k]) and math.isnan(y[k])), (i, k, x[k], y[k])
    assert a.summary == b.summary
    assert len(a.traces) == len(b.traces)
    for i, (x, y) in enumerate(zip(a.traces, b.traces, strict=True)):
        assert x.keys() == y.keys() == set(_play.TRACE_KEYS)
        for k in x:
            assert x[k].dtype == y[k].dtype and x[k].shape == y[k].shape, (i, k)
            np.testing.assert_array_equal(x[k], y[k], err_msg=f"episode {i} trace {k}")


def both(policy, task, episodes=3, batch=True, **kw):
    """(serial, batched) results of the same evaluation."""
    kw.setdefault("env_kwargs", SHORT)
    s = evaluate(policy, task, episodes, 7, record=True, batch=False, **kw)
    b = evaluate(policy, task, episodes, 7, record=True, batch=batch, **kw)
    return s, b


@pytest.mark.parametrize("task", ["regulation", "tracking"])
@pytest.mark.parametrize(("name", "lam"), POLICIES, ids=[p for p, _ in POLICIES])
def test_reference_policies_batched_equal_serial_on_the_ideal_env(name, lam, task):
    s, b = both(name, task, lam=lam, env_id=IDEAL[task])
    assert_same(s, b)
    assert [e["length"] for e in b.episodes] == [40] * 3


@pytest.mark.parametrize("task", ["regulation", "tracking"])
@pytest.mark.parametrize(("name", "lam"), POLICIES, ids=[p for p, _ in POLICIES])
def test_reference_policies_batched_equal_serial_on_the_field_env(name, lam, task):
    """Randomised plant parameters and sensor noise, drawn per env from its own seed;
    batches of 2 and 1 (three episodes)."""
    s, b = both(name, task, batch=2, lam=lam, env_id=FIELD[task])
    assert_same(s, b)


def _tiny_ppo(env_id: str) -> AgentPolicy:
    """A PPO trained a few hundred steps on ``env_id`` in torque mode, no normalisation."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from agents._torch import setup_torch
    from agents.policies import gym_make

    setup_torch()
    env = gym_make(env_id, max_episode_steps=32, action_mode="torque")
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(192)
    cfg = {"env_id": env_id, "env_kwargs": {"action_mode": "torque"}}
    return AgentPolicy(model, None, cfg, name="tiny-ppo")


@pytest.mark.parametrize("task", ["regulation", "tracking"])
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_pretrained_agents_batched_equal_serial(algo, task):
    """The shipped agents (VecNormalize statistics; PPO residual in the null space on v2,
    SAC on v0) on their own env and on the field env."""
    pol = load_agent(PRETRAINED_DIR / task / algo, name=algo)
    assert pol.batched and pol.exact_batch
    assert_same(*both(pol, task))
    assert_same(*both(pol, task, batch=2, env_id=FIELD[task]))


def test_tiny_trained_ppo_batched_equal_serial_on_both_env_kinds():
    for task in ("regulation", "tracking"):
        for env_id in (IDEAL[task], FIELD[task]):
            pol = _tiny_ppo(env_id)
            assert_same(*both(pol, task, env_id=env_id))


@pytest.mark.parametrize(
    ("policy", "task"),
    [
        ("pd-plus-ifc", "regulation"),
        ("inverse-dynamics-ifc-tuned", "tracking"),
        ("ppo", "tracking"),
    ],
)
def test_paper_scenario_batched_equal_serial(policy, task):
    s, b = both(policy, task, scenario="paper")
    assert_same(s, b)
    assert b.episodes[0]["return"] == b.episodes[2]["return"]  # every episode identical


@pytest.mark.parametrize("policy", ["inverse-dynamics", "pd-plus-tuned", "null-space", "ppo"])
def test_episodes_ending_early_batched_equal_serial(policy):
    """Speed failures at different steps beside time-limit truncations in the same batch
    (8 episodes in batches of 3, 3, 2): the steps after an env's end are ignored."""
    s, b = both(policy, "tracking", 8, batch=3, env_kwargs=FAILING)
    assert_same(s, b)
    if policy == "inverse-dynamics":  # this one fails in some episodes, not all
        lengths = [e["length"] for e in b.episodes]
        reasons = {e["termination_reason"] for e in b.episodes}
        assert len(set(lengths)) > 2 and max(lengths) == 80 and min(lengths) < 80
        assert reasons == {"", "speed"}
        assert 0 < b.summary["failures"] < 1
        assert [len(t["t"]) for t in b.traces] == lengths


def test_episodes_failing_at_their_first_step_batched_equal_serial():
    kw = {"start_radius": 1.0, "max_position_error": 0.7, "max_episode_steps": 30}
    s, b = both("pd-plus", "regulation", 8, env_kwargs=kw)
    assert_same(s, b)
    assert {e["length"] for e in b.episodes} == {1, 30}
    assert {e["termination_reason"] for e in b.episodes} == {"", "position_error"}


def test_more_episodes_than_one_batch_and_batch_sizes():
    """Batches of 1, of near-equal sizes, and True (all at once): the same results."""
    s = evaluate("pd-plus", "regulation", 5, 2, env_kwargs={"max_episode_steps": 12}, batch=False)
    for batch in (1, 2, 4, 5, 64, True, np.int64(3)):
        b = evaluate(
            "pd-plus", "regulation", 5, 2, env_kwargs={"max_episode_steps": 12}, batch=batch
        )
        assert_same(s, b)
        assert [e["seed"] for e in b.episodes] == [2, 3, 4, 5, 6]


def test_batch_sizes_bound_and_split():
    assert _play.batch_size(True, 10) == 10
    assert _play.batch_size(True, 1000) == _play.MAX_BATCH
    assert _play.batch_size(False, 10) == 0
    assert _play.batch_size(4, 10) == 4 and _play.batch_size(40, 10) == 10


@pytest.mark.parametrize(
    ("batch", "match"),
    [
        (0, ">= 1, got 0"),
        (-3, ">= 1, got -3"),
        (2.5, "got float 2.5"),
        ("4", "got str '4'"),
        (None, "got NoneType"),
        (np.float64(2.0), "got float64"),
    ],
)
def test_bad_batch_is_a_clear_error(batch, match):
    with pytest.raises(ValueError, match=f"batch must be True, False or an integer .*{match}"):
        evaluate("pd-plus", "regulation", 2, batch=batch)


class _Serial(Policy):
    """A custom policy without act_batch: zero torque."""

    name = "zero"

    def __init__(self):
        self.env_kwargs = {"action_mode": "torque"}
        self.dim = 0

    def check_env(self, env):
        self.dim = env.action_space.shape[0]

    def act(self, obs, info, episode_start):
        return np.zeros(self.dim)


class _DuckController:
    """A controller that is not a baselines one (predict and reset only)."""

    def __init__(self, inner):
        self.inner, self.dt = inner, inner.dt

    def reset(self):
        self.inner.reset()

    def predict(self, obs, episode_start=None):
        return self.inner.predict(obs, episode_start=episode_start)


def test_policies_without_a_batched_act_are_played_serially(monkeypatch):
    from agents.policies import make_controller

    dt = ev.make_env("regulation").unwrapped.dt
    duck = ControllerPolicy(_DuckController(make_controller("pd-plus", "regulation", dt)))
    assert not _Serial().batched and not duck.batched
    assert ControllerPolicy(make_controller("pd-plus", "regulation", dt)).batched
    want = {}
    for pol in (_Serial(), duck):
        want[pol.name] = evaluate(pol, "regulation", 2, env_kwargs=SHORT, record=True, batch=False)

    def no_batch(*a, **k):
        raise AssertionError("the batch player was used")

    monkeypatch.setattr(ev, "play_batch", no_batch)
    for pol in (_Serial(), duck):
        got = evaluate(pol, "regulation", 2, env_kwargs=SHORT, record=True)
        assert_same(want[pol.name], got)


def test_act_batch_of_the_wrong_shape_is_a_clear_error():
    class Bad(_Serial):
        batched = True

        def act_batch(self, obs, info, episode_start):
            return np.zeros((len(obs), 3))

    with pytest.raises(ValueError, match=r"act_batch returned actions of shape \(2, 3\), expected"):
        evaluate(Bad(), "regulation", 2, env_kwargs=SHORT)


def test_act_batch_rows_are_act_for_controllers_and_agents():
    """The contract of Policy.act_batch on a vector env's batch: row i is act(row i)."""
    dt = ev.make_env("tracking").unwrapped.dt
    pol_c = ev.resolve_policy("inverse-dynamics-ifc", "tracking", dt)
    pol_a = load_agent(PRETRAINED_DIR / "tracking" / "sac", name="sac")
    for pol, env_id in ((pol_c, IDEAL["tracking"]), (pol_a, "owmr_gym/Tracking-v0")):
        kw = ev._merge_kwargs({}, pol)
        pol.check_env(ev.make_env("tracking", kw, env_id))
        venv = _play.make_vec(env_id, kw, 3)
        obs, info = venv.reset(seed=[0, 1, 2])
        batch = pol.act_batch(obs, info, np.ones(3, dtype=bool))
        assert batch.shape == (3, venv.single_action_space.shape[0]) and batch.dtype == np.float64
        for i in range(3):
            pol.reset()
            row_info = {k: v[i] for k, v in info.items() if not k.startswith("_")}
            np.testing.assert_array_equal(pol.act(obs[i], row_info, True), batch[i])
        venv.close()


def test_agent_one_batched_forward_is_close_and_exact_batch_checked():
    """exact_batch=False: one forward for the batch; equal to the serial run up to torch's
    float32 rounding, amplified a little by the closed loop over a short episode."""
    pol = load_agent(PRETRAINED_DIR / "tracking" / "ppo", name="ppo")
    s = evaluate(pol, "tracking", 4, 0, env_kwargs=SHORT, batch=False)
    pol.exact_batch = False
    b = evaluate(pol, "tracking", 4, 0, env_kwargs=SHORT)
    for x, y in zip(s.episodes, b.episodes, strict=True):
        assert x["length"] == y["length"]
        assert math.isclose(x["return"], y["return"], rel_tol=1e-4)
    with pytest.raises(ValueError, match="exact_batch must be True or False"):
        AgentPolicy(pol.model, exact_batch=1)


def test_ray_task_function_runs_the_batched_evaluate():
    """agents._ray._evaluate_one (what each compare --ray task runs) goes through the
    default (batched) evaluate and gives the serial result."""
    from agents._ray import _evaluate_one

    res, seconds = _evaluate_one(
        "pd-plus", None, "regulation", 3, "random", SHORT, IDEAL["regulation"]
    )
    want = evaluate("pd-plus", "regulation", 3, 0, env_kwargs=SHORT, record=True, batch=False)
    assert_same(want, res)
    assert seconds > 0


def test_bench_evaluate_rows_report_speed_ups():
    from agents.bench.evaluate import EVAL_CASES, evaluate_rows

    rows = evaluate_rows(episodes=2, steps=5, repeats=1)
    assert [r.config.split(" on ")[0] for r in rows] == [f"{lab} {n}" for lab, n, _ in EVAL_CASES]
    for r in rows:
        assert r.name == "evaluate, batched vs serial" and r.unit == "x faster"
        assert r.value > 0 and math.isfinite(r.value) and r.ratio is None
        assert "env-steps/s" in r.note


def test_the_default_path_is_the_batch_player(monkeypatch):
    """evaluate() with its defaults (as compare calls it) plays controllers and agents in
    batches: one play_batch call, no serial episode."""
    calls = []
    real = ev.play_batch

    def counted(*a, **k):
        calls.append(a[3])  # the seeds
        return real(*a, **k)

    def no_serial(*a, **k):
        raise AssertionError("the serial player was used")

    monkeypatch.setattr(ev, "play_batch", counted)
    monkeypatch.setattr(ev, "play", no_serial)
    for pol in ("pd-plus-ifc-tuned", "ppo"):
        evaluate(pol, "tracking", 3, 5, env_kwargs=SHORT, record=True)
    assert calls == [[5, 6, 7], [5, 6, 7]]
