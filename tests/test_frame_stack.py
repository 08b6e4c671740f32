"""rl_zoo3's ``frame_stack`` (issue 11): the agent observes its last K observations.

The property that matters: the stacked observation a frame-stacked model sees when
:class:`agents.policies.AgentPolicy` evaluates it (serial and batched) is the one SB3's
``VecFrameStack(VecNormalize(...))`` fed it in training, through episode boundaries and
autoresets, so its actions are the same. Also: the run records ``frame_stack`` in every
config it writes, resume keeps it, evaluate honours the recorded value, frame_stack 1 is
no stacking at all, bad values are errors naming the key. Tiny budgets, short episodes.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.evaluate import evaluate
from agents.policies import AgentPolicy, gym_make, load_agent
from agents.runs import checkpoints
from agents.train import make_config, train, train_run
from agents.vecnorm import load_stats

ENV_ID = "owmr_gym/TrackingField-v0"  # per-episode payload and friction: why stacking
K = 3
TINY = """
owmr_gym/TrackingField-v0:
  n_envs: 2
  n_timesteps: 128{stack}
  policy: 'MlpPolicy'
  env_kwargs:
    action_mode: residual
    max_episode_steps: 25
  normalize: "{{'norm_obs': True, 'norm_reward': True}}"
  n_steps: 64
  batch_size: 64
  n_epochs: 1
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=[16, 16])"
"""
SHORT = {"max_episode_steps": 20}


def _yaml(tmp, stack: str | None, name: str = "tiny.yml"):
    f = tmp / name
    f.write_text(TINY.format(stack="" if stack is None else f"\n  frame_stack: {stack}"))
    return f


def _train(tmp, out, stack=K, seed=0, **kw):
    return train(
        "tracking",
        "ppo",
        seed=seed,
        out=tmp / out,
        env_id=ENV_ID,
        hyperparams=_yaml(tmp, None if stack is None else str(stack), f"{out}.yml"),
        eval_freq=128,
        eval_episodes=2,
        checkpoint_freq=64,
        progress_bar=False,
        tensorboard=False,
        **kw,
    )


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("stack"), "run")


def _obs_dim() -> int:
    env = gym_make(ENV_ID, action_mode="residual")
    d = env.observation_space.shape[0]
    env.close()
    return d


def test_the_run_records_frame_stack_everywhere_and_the_model_sees_k_observations(run):
    d = _obs_dim()
    cfg = json.loads((run.out / "config.json").read_text())
    assert cfg["frame_stack"] == K and cfg["hyperparams"]["frame_stack"] == K
    assert json.loads((run.out / "best" / "config.json").read_text())["frame_stack"] == K
    cks = checkpoints(run.out)
    assert cks and all(json.loads(c.config.read_text())["frame_stack"] == K for c in cks)
    pol = load_agent(run.out)  # the safe loader (nothing unpickled)
    assert pol.frame_stack == K and pol.config["frame_stack"] == K
    assert pol.model.observation_space.shape == (K * d,)
    assert pol.vecnorm.obs_rms.mean.shape == (d,)  # normalisation inside, per observation
    ck = load_agent(cks[0].model)  # a checkpoint with its own config
    assert ck.frame_stack == K


def test_training_wraps_vecframestack_outside_vecnormalize(run):
    """rl_zoo3's order (ExperimentManager.create_envs): VecNormalize, then VecFrameStack."""
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    from agents._learn import make_vec_envs

    venv, eval_env = make_vec_envs(run.config, 0)
    try:
        for v in (venv, eval_env):
            assert isinstance(v, VecFrameStack) and isinstance(v.venv, VecNormalize)
            assert v.observation_space.shape == (K * _obs_dim(),)
        assert eval_env.venv.training is False
    finally:
        venv.close()
        eval_env.close()


def _sb3_stream(run, limits, seed, steps):
    """Steps of ``model.predict`` on VecFrameStack(VecNormalize(DummyVecEnv)) with the run's
    frozen statistics, sub-env i with time limit limits[i] (so rows autoreset at their own
    steps): per step (raw observations, episode starts, stacked observations, actions)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

    kw = {k: v for k, v in run.config["env_kwargs"].items() if k != "max_episode_steps"}
    fns = [lambda m=m: gym_make(ENV_ID, max_episode_steps=m, **kw) for m in limits]
    vn = VecNormalize(DummyVecEnv(fns), training=False, norm_reward=False)
    load_stats(run.out / "vecnormalize.json").apply_to(vn)  # SB3's own normalisation
    vn.training, vn.norm_reward = False, False
    venv = VecFrameStack(vn, K)
    model = load_agent(run.out).model
    venv.seed(seed)
    obs = venv.reset()
    start = np.ones(len(limits), dtype=bool)
    out = []
    try:
        for _ in range(steps):
            a, _ = model.predict(obs, deterministic=True)
            out.append((vn.get_original_obs().copy(), start.copy(), obs.copy(), a))
            obs, _, dones, _ = venv.step(a)
            start = np.asarray(dones, dtype=bool)
    finally:
        venv.close()
    return model, out


def test_agent_policy_stack_equals_vecframestack_through_autoresets(run):
    """Serial (one AgentPolicy per row) and batched (one stack per row, exact and
    one-forward): the same stacked observations and actions as SB3, bit for bit, across
    time-limit autoresets at different steps per row."""
    limits = (7, 11)
    model, stream = _sb3_stream(run, limits, seed=5, steps=30)
    assert sum(int(s[1].sum()) for s in stream) > 6  # several episode starts per row
    serial = [load_agent(run.out) for _ in limits]
    exact, fast = load_agent(run.out), load_agent(run.out)
    fast.exact_batch = False
    for p in (*serial, exact, fast):
        p.model = model  # the very network the SB3 side used
        p.reset()
    for raw, start, stacked, actions in stream:
        for i, p in enumerate(serial):
            a = p.act(raw[i], {}, bool(start[i]))
            np.testing.assert_array_equal(p._stack[0], stacked[i])
            np.testing.assert_array_equal(
                a, model.predict(stacked[i : i + 1], deterministic=True)[0][0]
            )
        a = fast.act_batch(raw, {}, start)
        np.testing.assert_array_equal(fast._stack, stacked)
        np.testing.assert_array_equal(a, actions)  # the same batch through the same forward
        a = exact.act_batch(raw, {}, start)
        np.testing.assert_array_equal(exact._stack, stacked)
        rows = [model.predict(stacked[i : i + 1], deterministic=True)[0][0] for i in range(2)]
        np.testing.assert_array_equal(a, np.stack(rows))


def test_reset_clears_the_history(run):
    """After reset() the stack is zeros with the first observation last, whatever came before."""
    pol = load_agent(run.out)
    d = _obs_dim()
    rng = np.random.default_rng(0)
    for _ in range(4):
        pol.act(rng.normal(size=d).astype(np.float32), {}, False)
    assert np.count_nonzero(pol._stack[0, : (K - 1) * d]) > 0
    pol.reset()
    o = rng.normal(size=d).astype(np.float32)
    pol.act(o, {}, False)  # the first step after reset() starts afresh even without the flag
    assert not pol._stack[0, : (K - 1) * d].any()
    np.testing.assert_array_equal(pol._stack[0, -d:], pol.vecnorm.normalize_obs(o[None])[0])


def _same(a, b):
    assert len(a.episodes) == len(b.episodes)
    for x, y in zip(a.episodes, b.episodes, strict=True):
        assert x.keys() == y.keys()
        for k in x:
            assert x[k] == y[k] or (math.isnan(x[k]) and math.isnan(y[k])), k


def test_evaluate_serial_equals_batched_and_honours_the_recorded_frame_stack(run, tmp_path):
    s = evaluate(run.out, "tracking", 3, 7, env_kwargs=SHORT, batch=False)
    b = evaluate(run.out, "tracking", 3, 7, env_kwargs=SHORT, batch=2)
    _same(s, b)
    assert s.env_id == ENV_ID
    # the same as an explicit 3-frame policy; another stacking is refused by the shapes
    p = load_agent(run.out)
    explicit = AgentPolicy(p.model, p.vecnorm, p.config, name=p.name, frame_stack=K)
    _same(s, evaluate(explicit, "tracking", 3, 7, env_kwargs=SHORT, batch=False))
    other = AgentPolicy(p.model, p.vecnorm, p.config, name="two", frame_stack=2)
    hint = r"3 of this env's observations side by side, but it records frame_stack 2"
    with pytest.raises(ValueError, match=hint):
        evaluate(other, "tracking", 1, env_kwargs=SHORT)
    # a config that lost the key: caught by the observation space, with the hint
    lost = tmp_path / "lost"
    shutil.copytree(run.out, lost, ignore=shutil.ignore_patterns("checkpoints", "best", "tb"))
    cfg = json.loads((lost / "config.json").read_text())
    del cfg["frame_stack"], cfg["hyperparams"]["frame_stack"]
    (lost / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"side by side, but it records frame_stack 1"):
        evaluate(lost, "tracking", 1, env_kwargs=SHORT)
    # compare's path: the same evaluate on the same episodes for the agent row
    again = evaluate(run.out, "tracking", 3, 7, env_kwargs=SHORT)
    _same(s, again)


def test_the_safe_loader_rebuilds_a_stacked_observation_space(run):
    from agents.sb3load import load_model

    safe = load_model(run.out / "model.zip", "ppo")
    trusted = load_model(run.out / "model.zip", "ppo", allow_pickle=True)
    assert safe.observation_space == trusted.observation_space
    assert safe.observation_space.shape == (K * _obs_dim(),)


def test_an_rl_zoo3_runs_frame_stack_is_read_from_its_config_yml(run, tmp_path):
    zoo = tmp_path / "zoo"
    (zoo / ENV_ID.replace("/", "-")).mkdir(parents=True)
    shutil.copy(run.out / "model.zip", zoo / "model.zip")
    (zoo / ENV_ID.replace("/", "-") / "config.yml").write_text(
        f"frame_stack: {K}\nnormalize: false\nenv_kwargs: {{action_mode: residual}}\n"
    )
    pol = load_agent(zoo / "model.zip")
    assert pol.config["source"] == "rl_zoo3" and pol.frame_stack == K
    (zoo / ENV_ID.replace("/", "-") / "config.yml").write_text("normalize: false\n")
    assert load_agent(zoo / "model.zip").frame_stack == 1  # the zoo: no key, no stacking


def test_frame_stack_1_is_bit_identical_to_no_stacking(tmp_path):
    import torch

    a = _train(tmp_path, "none", stack=None)
    b = _train(tmp_path, "one", stack=1)
    assert a.config["frame_stack"] == b.config["frame_stack"] == 1
    pa, pb = load_agent(a.out), load_agent(b.out)
    assert pa.model.observation_space == pb.model.observation_space
    sa, sb = pa.model.policy.state_dict(), pb.model.policy.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    np.testing.assert_array_equal(pa.vecnorm.obs_rms.mean, pb.vecnorm.obs_rms.mean)
    for batch in (False, True):
        ea = evaluate(a.out, "tracking", 2, 3, env_kwargs=SHORT, batch=batch)
        eb = evaluate(b.out, "tracking", 2, 3, env_kwargs=SHORT, batch=batch)
        _same(ea, eb)
    ea_np = np.load(a.out / "evaluations.npz")["results"]
    np.testing.assert_array_equal(ea_np, np.load(b.out / "evaluations.npz")["results"])


def test_resume_keeps_frame_stack_and_refuses_another(tmp_path):
    first = _train(tmp_path, "r")
    resumed = train_run(None, first.out, resume=True, timesteps=256, progress_bar=False,
                        tensorboard=False)  # fmt: skip
    assert resumed.config["frame_stack"] == K and resumed.config["resumed_at"] == [128]
    assert resumed.config["num_timesteps"] >= 256
    assert json.loads((resumed.out / "config.json").read_text())["frame_stack"] == K
    last = checkpoints(resumed.out)[-1]
    assert last.steps >= 256 and json.loads(last.config.read_text())["frame_stack"] == K
    pol = load_agent(resumed.out)
    assert pol.frame_stack == K and pol.model.observation_space.shape == (K * _obs_dim(),)
    # a configuration with another stacking does not continue this run
    cfg = make_config(
        "tracking",
        "ppo",
        seed=0,
        env_id=ENV_ID,
        hyperparams=tmp_path / "r.yml",
        eval_freq=128,
        eval_episodes=2,
        checkpoint_freq=64,
        frame_stack=2,
    )
    with pytest.raises(ValueError, match=r"another configuration \(frame_stack differ"):
        train_run(cfg, first.out, resume=True, timesteps=512, progress_bar=False)


@pytest.mark.parametrize("value", ["0", "-2", "2.5", "'4'", "true", "null", "[4]"])
def test_bad_frame_stack_in_a_yaml_names_the_key(tmp_path, value):
    with pytest.raises(ValueError, match=r"frame_stack must be an integer >= 1 .*1: no stacking"):
        make_config("tracking", "ppo", env_id=ENV_ID, hyperparams=_yaml(tmp_path, value))


@pytest.mark.parametrize("value", [0, -1, 2.0, "3", True])
def test_bad_frame_stack_arguments_name_the_key(tmp_path, value, run):
    with pytest.raises(ValueError, match=r"frame_stack must be an integer >= 1"):
        make_config(
            "tracking", "ppo", env_id=ENV_ID, hyperparams=_yaml(tmp_path, None), frame_stack=value
        )
    p = load_agent(run.out)
    with pytest.raises(ValueError, match=r"frame_stack must be an integer >= 1"):
        AgentPolicy(p.model, p.vecnorm, p.config, frame_stack=value)


def test_a_corrupt_recorded_frame_stack_is_refused_on_load(run, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(run.out, bad, ignore=shutil.ignore_patterns("checkpoints", "best", "tb"))
    cfg = json.loads((bad / "config.json").read_text())
    (bad / "config.json").write_text(json.dumps({**cfg, "frame_stack": 0}))
    with pytest.raises(ValueError, match=r"frame_stack \(config\) must be an integer >= 1"):
        load_agent(bad)


def test_the_shipped_stack_yaml_is_the_field_yaml_with_frame_stack_4():
    import yaml

    from agents.policies import task_of
    from agents.train import HYPERPARAMS_DIR

    base = yaml.safe_load((HYPERPARAMS_DIR / "ppo_residual_field.yml").read_text())
    path = HYPERPARAMS_DIR / "ppo_residual_field_stack.yml"
    stack = yaml.safe_load(path.read_text())
    assert list(stack) == list(base)
    for env_id, hp in stack.items():
        assert hp == {**base[env_id], "frame_stack": 4}
        cfg = make_config(task_of(env_id), "ppo", env_id=env_id, hyperparams=path)
        assert cfg["frame_stack"] == 4
    assert "frame_stack" in path.read_text().split("owmr_gym/")[0]  # the header says why


SAC_TINY = """
owmr_gym/TrackingField-v0:
  n_envs: 1
  n_timesteps: 120
  frame_stack: 2
  policy: 'MlpPolicy'
  env_kwargs: {{action_mode: residual, max_episode_steps: 25}}
  normalize: {normalize}
  learning_starts: 50
  buffer_size: 1000
  batch_size: 32
  policy_kwargs: "dict(net_arch=[16, 16])"
"""


def test_off_policy_stacking_with_normalize_is_refused_without_it_trains_and_resumes(tmp_path):
    """SB3's off-policy algorithms put VecNormalize.get_original_obs() (unstacked) into the
    replay buffer (stable-baselines3 issue #693): refused, naming why; without
    normalisation SAC stacks, resumes with its replay buffer and evaluates."""
    bad = tmp_path / "sac_norm.yml"
    bad.write_text(SAC_TINY.format(normalize="true"))
    for algo in ("sac", "tqc"):
        with pytest.raises(ValueError, match=r"frame_stack 2 with normalize.*#693"):
            make_config("tracking", algo, env_id=ENV_ID, hyperparams=bad)
    ok = tmp_path / "sac.yml"
    ok.write_text(SAC_TINY.format(normalize="false"))
    normed = tmp_path / "sac_normed_no_stack.yml"
    normed.write_text(SAC_TINY.format(normalize="true").replace("  frame_stack: 2\n", ""))
    with pytest.raises(ValueError, match=r"frame_stack 3 with normalize.*#693"):  # the argument
        make_config("tracking", "sac", env_id=ENV_ID, hyperparams=normed, frame_stack=3)
    cfg = make_config("tracking", "sac", env_id=ENV_ID, hyperparams=normed)
    with pytest.raises(ValueError, match=r"frame_stack 2 with normalize.*#693"):  # a config
        train_run({**cfg, "frame_stack": 2}, tmp_path / "never", progress_bar=False)
    assert not (tmp_path / "never").exists()
    kw = {"eval_freq": 60, "eval_episodes": 1, "checkpoint_freq": 60}
    r = train("tracking", "sac", seed=0, out=tmp_path / "sac", env_id=ENV_ID, hyperparams=ok,
              progress_bar=False, tensorboard=False, **kw)  # fmt: skip
    r = train_run(None, r.out, resume=True, timesteps=160, progress_bar=False, tensorboard=False)
    assert r.config["frame_stack"] == 2 and r.config["num_timesteps"] >= 160
    pol = load_agent(r.out)
    assert pol.frame_stack == 2 and pol.vecnorm is None
    s = evaluate(r.out, "tracking", 2, 1, env_kwargs=SHORT, batch=False)
    _same(s, evaluate(r.out, "tracking", 2, 1, env_kwargs=SHORT))


def test_compare_scores_a_frame_stacked_agent(run):
    from agents.compare import compare

    res = compare("tracking", seeds=2, agents=[run.out], env_kwargs=SHORT, plots=False,
                  log=None, env_id=ENV_ID)  # fmt: skip
    (row,) = [r for r in res.rows if r.kind == "agent"]
    _same(res.results[row.name], evaluate(run.out, "tracking", 2, 0, env_kwargs=SHORT))
    assert row.interface["frame_stack"] == 3  # results.json says what the policy saw
