"""ARS with paired episodes (agents/ars.py, issue 11): every candidate of an iteration plays
the same episodes (a zero policy on residual mode scores exactly its reference controller
on those seeds, for every candidate); the layout and the reward scaling are checked; an
interrupted iteration leaves theta alone; a loaded (or resumed) model searches on from its
own weights, loads without unpickling and predicts as sb3-contrib's loader; `owmr train
--algo ars` writes a run that `evaluate` scores."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch as th

pytest.importorskip("sb3_contrib")

from agents.ars import TRAIN_SEED_MIN, PairedARS, episode_seeds
from agents.cli import main
from agents.evaluate import evaluate
from agents.policies import load_agent, resolve_policy

ENV_ID = "owmr_gym/Tracking-v2"
STEPS = 12  #: episode length of the tiny runs
KW = {"action_mode": "residual", "controller": "invdyn@tuned", "residual_scale": 0.2,
      "observe_force": True, "max_episode_steps": STEPS}  # fmt: skip
TINY = f"""
owmr_gym/Tracking-v2: &tiny
  n_envs: 8
  n_timesteps: 192
  policy: 'LinearPolicy'
  policy_kwargs: "dict(with_bias=True)"
  env_kwargs:
    action_mode: residual
    controller: invdyn@tuned
    residual_scale: 0.2
    observe_force: true
    max_episode_steps: {STEPS}
  normalize: "{{'norm_obs': True, 'norm_reward': False}}"
  n_delta: 2
  n_top: 1
  delta_std: 0.05
  learning_rate: 0.05
owmr_gym/TrackingField-v0: *tiny
"""


def _venv(n: int, norm_reward: bool = False):
    from stable_baselines3.common.vec_env import VecNormalize

    from owmr_gym.sb3 import make_vec_env

    kw = dict(KW)
    mes = kw.pop("max_episode_steps")
    venv = make_vec_env(ENV_ID, n_envs=n, seed=0, env_kwargs={**kw, "max_episode_steps": mes})
    return VecNormalize(venv, norm_obs=True, norm_reward=norm_reward)


def _model(seed: int) -> PairedARS:
    return PairedARS("LinearPolicy", _venv(8), n_delta=2, seed=seed,
                     policy_kwargs={"with_bias": True})  # fmt: skip


class _Recorder:
    """A callback stand-in: counts steps; returns False from step ``stop_at`` on."""

    def __init__(self, stop_at: int | None = None) -> None:
        self.calls, self.stop_at = 0, stop_at

    def on_rollout_start(self) -> None: ...

    def on_rollout_end(self) -> None: ...

    def on_step(self) -> bool:
        self.calls += 1
        return self.stop_at is None or self.calls < self.stop_at


def test_episode_seeds_are_reproducible_and_outside_the_benchmark_seeds():
    a, b = episode_seeds(3, 7, 16), episode_seeds(3, 7, 16)
    assert a == b and len(set(a)) == 16
    assert episode_seeds(3, 8, 16) != a and episode_seeds(4, 7, 16) != a
    assert min(a) >= TRAIN_SEED_MIN > 10**6 + 10**5  # above the validation seeds 10**6 + j


def test_every_candidate_plays_the_same_episodes():
    """Zero candidates on residual mode: every candidate's return is that of the reference
    controller on the iteration's seeds, the same for all candidates to the bit."""
    model = _model(seed=5)
    rec = _Recorder()
    cand = th.zeros((model.pop_size, model.n_params))
    ret = model.evaluate_candidates(cand, rec, None).numpy()
    # the last step's callback waits for the update (_do_one_update)
    assert rec.calls == STEPS - 1 and model._pending is rec and model.num_timesteps == STEPS * 8
    assert np.all(ret == ret[0])
    seeds = episode_seeds(5, 0, 2)
    ref = resolve_policy("invdyn@tuned", "tracking", 0.02)
    short = {"max_episode_steps": STEPS}
    want = np.mean([evaluate(ref, "tracking", 1, s, env_id=ENV_ID, env_kwargs=short).episodes[0]
                    ["return"] for s in seeds])  # fmt: skip
    np.testing.assert_allclose(ret[0], want, rtol=1e-6)  # float32 returns
    # a candidate that acts differently scores differently, on the same episodes
    cand[1, -1] = 0.5  # the bias of the last motor
    ret = model.evaluate_candidates(cand, _Recorder(), None).numpy()
    assert ret[1] != ret[0] and np.all(ret[[0, 2, 3]] == ret[0])


def test_the_layout_and_the_rewards_are_checked():
    with pytest.raises(ValueError, match="multiple of 2 n_delta = 4, got 6"):
        PairedARS("LinearPolicy", _venv(6), n_delta=2)
    with pytest.raises(ValueError, match="norm_reward': False"):
        PairedARS("LinearPolicy", _venv(8, norm_reward=True), n_delta=2)
    with pytest.raises(ValueError, match="linear policies only"):
        PairedARS("MlpPolicy", _venv(8), n_delta=2)
    with pytest.raises(ValueError, match="squash_output=False"):  # same shapes, a tanh after
        PairedARS("LinearPolicy", _venv(8), n_delta=2, policy_kwargs={"squash_output": True})
    for kw in ({"alive_bonus_offset": -1.0}, {"n_eval_episodes": 3}):
        with pytest.raises(ValueError, match="n_eval_episodes=1 and alive_bonus_offset=0"):
            PairedARS("LinearPolicy", _venv(8), n_delta=2, **kw)
    model = PairedARS("LinearPolicy", _venv(8), n_delta=2)
    with pytest.raises(ValueError, match="async_eval is not supported"):
        model.evaluate_candidates(th.zeros((4, model.n_params)), _Recorder(), object())


def test_the_batched_candidates_act_as_the_policy_would():
    """The actions evaluate_candidates computes for a candidate are the policy's own
    prediction with that candidate's parameters loaded (the layout of W and b)."""
    model = _model(seed=2)
    rng = np.random.default_rng(0)
    cand = th.as_tensor(rng.normal(0, 0.3, (model.pop_size, model.n_params)), dtype=th.float32)
    W, b = model._split(cand)
    obs = rng.normal(size=(model.pop_size, 2, W.shape[2])).astype(np.float32)
    a = np.clip(np.einsum("pad,pmd->pma", W, obs) + b[:, None, :], -1, 1)
    for p in range(model.pop_size):
        model.policy.load_from_vector(cand[p].numpy())
        want = model.policy.predict(obs[p], deterministic=True)[0]
        np.testing.assert_allclose(a[p], want, rtol=0, atol=1e-5)


def test_a_search_defaults_to_periods_of_whole_iterations(tmp_path):
    from agents.train import make_config

    hp = tmp_path / "tiny_ars.yml"
    hp.write_text(TINY)
    cfg = make_config("tracking", "ars", hyperparams=hp, timesteps=1000)
    it = 8 * STEPS  # an episode on each of the 8 envs
    assert cfg["eval_freq"] % it == 0 and cfg["checkpoint_freq"] % it == 0
    assert cfg["eval_freq"] >= 100 and cfg["checkpoint_freq"] >= 250  # total // 10, // 4


def test_a_stop_at_the_last_step_keeps_the_finished_update():
    """A callback that says stop at an iteration's last step (run after the update) ends
    learning with that update kept."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAtEnd(BaseCallback):
        def _on_step(self) -> bool:
            return self.n_calls < STEPS  # False at the STEPS-th call: the deferred one

    model = _model(seed=4)
    model.learn(5 * 8 * STEPS, callback=StopAtEnd())
    assert model._n_updates == 1 and model.weights.abs().sum() > 0
    assert model.num_timesteps == 8 * STEPS


def test_an_interrupted_iteration_does_not_move_theta():
    model = _model(seed=1)
    model.learn(8 * STEPS)  # one full iteration: theta moves
    theta = model.weights.clone()
    assert theta.abs().sum() > 0 and model._n_updates == 1

    from stable_baselines3.common.callbacks import BaseCallback

    class StopSoon(BaseCallback):
        def _on_step(self) -> bool:
            return self.n_calls < 3

    model.learn(10 * 8 * STEPS, callback=StopSoon(), reset_num_timesteps=False)
    assert model._n_updates == 1 and th.equal(model.weights, theta)
    assert th.equal(th.nn.utils.parameters_to_vector(model.policy.parameters()), theta)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("ars")
    hp = tmp / "tiny_ars.yml"
    hp.write_text(TINY)
    out = tmp / "run"
    argv = ["train", "--task", "tracking", "--algo", "ars", "--hyperparams", str(hp),
            "--out", str(out), "--eval-episodes", "2", "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    return out


def test_owmr_train_ars_writes_a_run_that_evaluate_scores(run, monkeypatch):
    import cloudpickle
    from sb3_contrib import ARS

    cfg = json.loads((run / "config.json").read_text())
    assert cfg["algo"] == "ars" and cfg["status"] == "finished" and cfg["num_timesteps"] == 192
    assert cfg["eval_freq"] == 8 * STEPS  # one iteration: an episode on every env

    def refuse(*a, **k):
        raise AssertionError("the safe loader unpickled a field")

    with monkeypatch.context() as m:
        m.setattr(cloudpickle, "loads", refuse)
        pol = load_agent(run)
    model = pol.model
    assert isinstance(model, PairedARS) and model._n_updates == 2
    w = th.nn.utils.parameters_to_vector(model.policy.parameters())
    assert w.abs().sum() > 0 and th.equal(model.weights, w)  # the centre is the loaded policy
    ref = ARS.load(run / "model.zip", device="cpu")
    o = np.random.default_rng(0).normal(size=(5, *model.observation_space.shape)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(o)[0], ref.predict(o)[0])
    r = evaluate(pol, "tracking", 2, 10**6, env_id=ENV_ID)
    assert len(r.episodes) == 2 and all(np.isfinite(e["return"]) for e in r.episodes)


def test_a_resumed_ars_run_searches_on_from_its_weights(run):
    from agents.train import train_run

    before = th.nn.utils.parameters_to_vector(load_agent(run).model.policy.parameters()).detach()
    ck = run / "checkpoints" / "rl_model_192_steps.zip"  # saved after the 2nd update
    assert load_agent(ck, config_file=run / "config.json").model._n_updates == 2
    train_run(None, run, resume=True, timesteps=288, progress_bar=False)
    model = load_agent(run / "model.zip").model
    after = th.nn.utils.parameters_to_vector(model.policy.parameters()).detach()
    assert model.num_timesteps == 288 and model._n_updates == 3
    # one more update from the loaded centre: a small step from it, not from zero
    assert 0 < float((after - before).norm()) < float(before.norm())
