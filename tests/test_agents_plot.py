"""agents.plot (owmr plot): learning curves from evaluations.npz and the reference lines on
the same evaluation episodes the runs' EvalCallback played."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from agents.cli import main
from agents.evaluate import evaluate_stream
from agents.plot import _segments, learning_curve, load_run, load_runs, reference_lines

ENV = "owmr_gym/Regulation-v1"
KW = {"action_mode": "residual", "max_episode_steps": 5}


def fake_run(d, seed, timesteps=(100, 200, 300), episodes=2, **extra):
    d.mkdir(parents=True)
    cfg = {"task": "regulation", "env_id": ENV, "seed": seed, "algo": "ppo", "env_kwargs": KW}
    (d / "config.json").write_text(json.dumps({**cfg, **extra}))
    rng = np.random.default_rng(seed)
    res = -rng.uniform(1.0, 50.0, size=(len(timesteps), episodes))
    np.savez(
        d / "evaluations.npz",
        timesteps=np.array(timesteps),
        results=res,
        ep_lengths=np.full(res.shape, 5),
    )
    return d, res


def test_evaluate_stream_replays_the_eval_callback_episodes():
    """SB3's evaluate_policy on the callback's env (make_vec_env, n_envs=1, seeded once),
    called twice, scores a controller exactly as evaluate_stream does."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.policies import gym_make, make_controller

    kw = {"observation_mode": "full", "max_episode_steps": 15}  # obs = the controller's input
    eid = "owmr_gym/Tracking-v1"
    venv = make_vec_env(
        lambda **_: gym_make(eid, **kw), n_envs=1, seed=1234, vec_env_cls=DummyVecEnv
    )
    u = venv.envs[0].unwrapped
    ctrl = make_controller("inverse-dynamics-tuned", "tracking", u.dt, u.params)
    lim = np.asarray(u.cfg.torque_limit)

    class Model:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            tau, _ = ctrl.predict(obs, episode_start=episode_start)
            return tau / lim, None

    sb3 = [
        evaluate_policy(Model(), venv, n_eval_episodes=3, return_episode_rewards=True)[0]
        for _ in range(2)
    ]
    ours = evaluate_stream("inverse-dynamics-tuned", "tracking", 1234, 2, 3, kw, env_id=eid)
    got = [[e["return"] for e in b] for b in ours]
    np.testing.assert_allclose(got, sb3, rtol=0, atol=1e-5)  # Monitor rounds to 6 digits
    assert len({round(x, 3) for b in got for x in b}) == 6  # six different episodes
    with pytest.raises(ValueError, match="evaluations must be an integer >= 1"):
        evaluate_stream("pd-plus", "tracking", 0, 0, 3)


def test_fixed_protocol_replays_the_same_validation_episodes_at_every_evaluation():
    """A "fixed" run's evaluation env (agents._learn.make_vec_envs) replays episodes seeded
    10**6 + i at every evaluation, whatever the training seed; a controller scored on it
    by SB3's evaluate_policy equals agents.evaluate.evaluate(seed=10**6) episode by episode."""
    from stable_baselines3.common.evaluation import evaluate_policy

    from agents._learn import eval_seeds, make_vec_envs
    from agents.evaluate import evaluate
    from agents.policies import make_controller

    eid = "owmr_gym/Tracking-v2"
    kw = {"observation_mode": "full", "max_episode_steps": 15}  # obs = the controller's input
    cfg = {"env_id": eid, "n_envs": 2, "env_kwargs": kw, "normalize": False,
           "eval_episodes": 3, "eval_protocol": "fixed"}  # fmt: skip
    assert eval_seeds(cfg) == [10**6, 10**6 + 1, 10**6 + 2]
    got = []
    for seed in (0, 7):
        venv, eval_env = make_vec_envs(cfg, seed)
        assert eval_env.num_envs == 3

        class Model:
            ctrl = make_controller("inverse-dynamics-tuned", "tracking", 0.02, None)  # env's dt
            lim = np.array([1.0, 0.5] * 3)

            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                tau, _ = self.ctrl.predict(obs, episode_start=episode_start)
                return tau / self.lim, None

        for _ in range(2):  # two evaluations: the same episodes
            got.append(evaluate_policy(Model(), eval_env, n_eval_episodes=3,
                                       return_episode_rewards=True)[0])  # fmt: skip
        venv.close()
        eval_env.close()
    ref = evaluate("inverse-dynamics-tuned", "tracking", 3, 10**6, env_kwargs=kw, env_id=eid)
    want = [e["return"] for e in ref.episodes]
    assert len(set(np.round(want, 6))) == 3  # three different episodes
    for g in got:
        np.testing.assert_allclose(sorted(g), sorted(want), rtol=0, atol=1e-5)


def test_reference_lines_of_a_fixed_run_score_the_validation_episodes(tmp_path):
    from agents.evaluate import evaluate

    a, _ = fake_run(tmp_path / "s0", 0, eval_protocol="fixed", eval_episodes=2)
    b, _ = fake_run(tmp_path / "s1", 1, eval_protocol="fixed", eval_episodes=2)
    refs = reference_lines(load_runs([a, b], "regulation"), ["pd-plus"])
    kw = {"max_episode_steps": 5}
    res = evaluate("pd-plus", "regulation", 2, 10**6, env_kwargs=kw, env_id=ENV)
    assert refs["pd-plus"] == pytest.approx(np.mean([e["return"] for e in res.episodes]), 1e-14)


def test_learning_curve_and_reference_lines_equal_a_hand_computation(tmp_path):
    (a, ra), (b, rb) = fake_run(tmp_path / "s0", 0), fake_run(tmp_path / "s1", 1)
    runs = load_runs([a, b], "regulation")
    c = learning_curve(runs)
    per = np.array([ra.mean(axis=1), rb.mean(axis=1)])
    np.testing.assert_array_equal(c.timesteps, [100, 200, 300])
    np.testing.assert_allclose(c.per_run, per, rtol=1e-15)
    np.testing.assert_allclose(c.mean, (per[0] + per[1]) / 2, rtol=1e-15)
    half = stats.t.ppf(0.975, 1) * np.abs(per[0] - per[1]) / 2  # sd of two = |d| / sqrt 2
    np.testing.assert_allclose(c.low, c.mean - half, rtol=1e-12)
    np.testing.assert_allclose(c.high, np.minimum(c.mean + half, 0.0), rtol=1e-12)
    assert np.all(c.high <= 0.0)
    one = learning_curve(runs[:1])
    assert np.all(np.isnan(one.low)) and np.all(np.isnan(one.high))

    refs = reference_lines(runs, ["pd-plus"])
    hand = [
        e["return"]
        for s in (0, 1)
        for blk in evaluate_stream(
            "pd-plus", "regulation", 10**6 + s, 3, 2, {"max_episode_steps": 5}, env_id=ENV
        )
        for e in blk
    ]
    assert len(hand) == 12
    assert refs["pd-plus"] == pytest.approx(np.mean(hand), rel=1e-14)


def test_a_resumed_run_has_one_eval_stream_per_segment(tmp_path):
    d, _ = fake_run(tmp_path / "r", 3, timesteps=(100, 200, 300, 400), resumed_at=[200])
    assert _segments(load_run(d)) == [(10**6 + 3, 2), (10**6 + 3 + 100_000, 2)]


def test_plot_command_writes_png_and_json(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    (a, ra), (b, rb) = fake_run(tmp_path / "s0", 0), fake_run(tmp_path / "s1", 1)
    out = tmp_path / "out"
    args = ["plot", "--runs", str(a), str(b), "--out", str(out), "--references", "pd-plus"]
    assert main(args) == 0
    png = out / "learning_curve_regulation.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((out / "learning_curve_regulation.json").read_text())
    np.testing.assert_allclose(data["mean"], (ra.mean(axis=1) + rb.mean(axis=1)) / 2)
    assert set(data["references"]) == {"pd-plus"}
    assert "pd-plus" in capsys.readouterr().out


def test_runs_evaluated_a_few_steps_apart_average_at_the_mean_step(tmp_path):
    """As many evaluations, each less than half an interval from the first run's (a resume
    from a mid-iteration checkpoint): averaged, plotted at the mean step; half an interval
    or more apart, or fewer evaluations: refused."""
    from agents.plot import learning_curve

    a, ra = fake_run(tmp_path / "s0", 0)
    b, rb = fake_run(tmp_path / "s1", 1, timesteps=(100, 230, 330))
    curve = learning_curve(load_runs([a, b]))
    np.testing.assert_array_equal(curve.timesteps, [100, 215, 315])
    np.testing.assert_allclose(curve.mean, (ra.mean(axis=1) + rb.mean(axis=1)) / 2)
    c, _ = fake_run(tmp_path / "s2", 2, timesteps=(100, 200, 350))  # 50: half an interval
    with pytest.raises(ValueError, match="different evaluation timesteps"):
        load_runs([a, c])


def test_bad_input_gives_clear_errors(tmp_path, capsys):
    a, _ = fake_run(tmp_path / "s0", 0)
    b, _ = fake_run(tmp_path / "s1", 1, timesteps=(100, 250, 300))
    with pytest.raises(ValueError, match="no runs given"):
        load_runs([])
    with pytest.raises(ValueError, match="different evaluation timesteps"):
        load_runs([a, b])
    c, _ = fake_run(tmp_path / "s2", 2)
    (c / "evaluations.npz").unlink()
    with pytest.raises(FileNotFoundError, match=r"no evaluations\.npz in"):
        load_runs([a, c])
    with pytest.raises(FileNotFoundError, match="no such run directory"):
        load_run(tmp_path / "nope")
    with pytest.raises(ValueError, match="is a regulation run, not tracking"):
        load_runs([a], "tracking")
    with pytest.raises(ValueError, match="same training seed"):
        load_runs([a, a])
    d, _ = fake_run(tmp_path / "s3", 3)
    np.savez(d / "evaluations.npz", timesteps=np.array([1, 2]), results=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="one row per timestep"):
        load_run(d)
    # the CLI: one line, exit code 2, no traceback, nothing written
    out = tmp_path / "out"
    assert main(["plot", "--runs", str(a), str(b), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "different evaluation timesteps" in err and "Traceback" not in err
    assert not (out / "learning_curve_regulation.png").exists()


def _curve(per_run, t):
    from agents.plot import LearningCurve

    per = np.asarray(per_run, dtype=float)
    m = per.mean(axis=0)
    return LearningCurve("tracking", ENV, [], np.asarray(t), per, m, m, m)


def test_flatness_fits_the_last_third_and_tells_rising_from_flat():
    """An equivalence test: flat only when the whole interval of the gain lies within the
    margin; an interval that merely contains 0 is undecided, not flat."""
    from agents.plot import FLAT_TOLERANCE, flatness

    t = np.arange(1, 10) * 1000
    rising = [-200 + 10 * np.arange(9) + d for d in (0.0, 3.0, -2.0)]  # +10 per point
    fl = flatness(_curve(rising, t))
    assert (fl["from_step"], fl["to_step"], fl["points"]) == (7000, 9000, 3)
    assert fl["gain"] == pytest.approx(20.0, rel=1e-12)  # slope 0.01 per step x 2000 steps
    assert fl["low"] == pytest.approx(20.0) and fl["verdict"] == "rising" and not fl["flat"]
    assert fl["margin"] == pytest.approx(FLAT_TOLERANCE * abs(np.mean(rising, axis=0)[-1]))
    falling = [-100 - 10 * np.arange(9) + d for d in (0.0, 1.0)]
    assert flatness(_curve(falling, t))["verdict"] == "falling"
    # slopes of both signs, +-12 over the span: the interval contains 0 but is wide
    noisy = [-120 + np.r_[np.zeros(6), [-6.0, 0.0, 6.0]] * s for s in (1.0, -1.0, 0.5)]
    nz = flatness(_curve(noisy, t))
    assert nz["low"] < 0 < nz["high"] and nz["verdict"] == "undecided" and not nz["flat"]
    calm = [-120 + np.r_[np.zeros(6), [-0.1, 0.0, 0.1]] * s for s in (1.0, -1.0, 0.5)]
    assert flatness(_curve(calm, t))["verdict"] == "flat"  # within +-2.4 as a whole
    one = flatness(_curve(rising[:1], t))
    assert np.isnan(one["low"]) and one["verdict"] == "undecided"  # 20 > 2 % of -120
    tiny = [-1000 + 0.1 * np.arange(9)]
    assert flatness(_curve(tiny, t))["verdict"] == "flat"  # 0.2 of 999: within 2 %
    with pytest.raises(ValueError, match="3 or more evaluation points"):
        flatness(_curve([[-1.0, -2.0]], [1, 2]))


def test_the_axis_spans_the_runs_and_the_best_reference(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from agents.plot import plot_learning_curve

    c = _curve([[-114.0, -113.0, -112.0], [-115.0, -112.0, -111.0]], [1, 2, 3])
    c.references = {"best": -106.0, "weak": -1400.0}
    opened = []
    orig = plt.subplots
    plt.subplots = lambda *a, **k: opened.append(orig(*a, **k)) or opened[-1]
    try:
        plot_learning_curve(c, tmp_path / "c.png")
    finally:
        plt.subplots = orig
    ax = opened[0][1]
    lo, hi = ax.get_ylim()
    assert lo < -115.0 and hi > -106.0 and lo > -200.0  # the weak line does not squash it
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "weak: -1400.0 (below the axis)" in labels and "best: -106.0" in labels
