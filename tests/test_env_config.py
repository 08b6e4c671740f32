"""The env options: one declaration (owmr_gym.envs.config.EnvConfig) from which the
signature, the docs table and the defaults derive; bad values, references, seeds and
reset options rejected with a clear message and no state change."""

from __future__ import annotations

import dataclasses
import inspect
import pydoc
import re

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.envs.config import EnvConfig, defaults, make_config, valid_kwargs
from owmr_gym.references import SinusoidalReference, paper_trajectory

REG, TRK = "owmr_gym/Regulation-v1", "owmr_gym/Tracking-v1"
TASKS = {"regulation": REG, "tracking": TRK}


@pytest.mark.parametrize("task", TASKS)
def test_signature_docs_table_and_config_agree(task):
    """help(gym.make(...).unwrapped) shows every option as a keyword with the config's
    default; the docs table has one row per option; both match EnvConfig's fields."""
    env = gym.make(TASKS[task]).unwrapped
    sig = inspect.signature(type(env))
    params = dict(sig.parameters)
    assert next(iter(params)) == "render_mode" and params.pop("render_mode").default is None
    assert tuple(params) == valid_kwargs(task)
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params.values())
    fields = {f.name: f for f in dataclasses.fields(EnvConfig)}
    for name, p in params.items():
        assert p.default is fields[name].default is defaults(task)[name], name
        assert p.annotation == fields[name].type, name
    text = pydoc.render_doc(type(env), renderer=pydoc.plaintext)
    (init,) = [ln for ln in text.splitlines() if "__init__(self" in ln]
    assert "**kwargs" not in init and "torque_limit: 'float | tuple" in init
    args = type(env).__doc__.split("## Arguments", 1)[1].split("##", 1)[0]
    rows = re.findall(r"^\s*\| ``(\w+)`` \| ([^|]+) \|", args, re.M)
    table = dict(rows)
    assert set(table) == set(valid_kwargs(task)) | {"render_mode"}
    for name in valid_kwargs(task):
        shown = table[name].strip()
        d = fields[name].default
        if isinstance(d, int | float) and not isinstance(d, bool) and name != "max_yaw_rate":
            assert float(shown) == d, name
    # passing every default explicitly gives the default config
    explicit = make_config(task, {k: p.default for k, p in params.items()})
    implicit = make_config(task, {})
    for f in dataclasses.fields(EnvConfig):
        np.testing.assert_array_equal(getattr(explicit, f.name), getattr(implicit, f.name))


def test_task_only_options_of_the_registry_are_declared_options():
    """The task registry names which options are task-only; each one is an EnvConfig
    field, accepted by its task's env only."""
    from owmr_gym.tasks import TASKS as SPECS

    names = {f.name for f in dataclasses.fields(EnvConfig)}
    for task, spec in SPECS.items():
        assert set(spec.options) <= names and set(spec.options) <= set(valid_kwargs(task))
        for other in set(SPECS) - {task}:
            assert not set(spec.options) & set(valid_kwargs(other))
            with pytest.raises(ValueError, match="unknown keyword"):
                gym.make(TASKS[other], **{spec.options[0]: defaults(task)[spec.options[0]]})


@pytest.mark.parametrize(
    "name",
    [
        "dt", "substeps", "rtol", "torque_limit", "posture_weight", "force_weight",
        "energy_weight", "residual_scale", "wrench_limit", "null_limit", "force_obs_limit",
        "max_position_error", "max_speed", "max_yaw_rate", "start_radius",
    ],
)  # fmt: skip
def test_booleans_are_not_numbers(name):
    """dt=True used to mean 1 s: every numeric option rejects booleans (and strings)."""
    for bad in (True, np.True_, "0.5"):
        with pytest.raises(ValueError, match=name.split("_")[0]):
            gym.make(REG, **{name: bad})
    with pytest.raises(ValueError, match="torque_limit"):
        gym.make(REG, torque_limit=(1.0, True))


def test_torque_limit_is_bounded_so_the_reward_stays_finite():
    with pytest.raises(ValueError, match=r"torque_limit must be <= 1e\+150"):
        gym.make(REG, torque_limit=1e308)
    with pytest.raises(ValueError, match="energy_weight"):
        gym.make(REG, torque_limit=1e150, energy_weight=1e10)
    with pytest.raises(ValueError, match="wrench_limit"):
        gym.make(REG, action_mode="wrench", wrench_limit=(1e300, 1.0, 1.0))
    env = gym.make(REG, torque_limit=1e150)  # the largest: blows the plant up, reward finite
    env.reset(seed=0)
    _, r, term, _, info = env.step(np.ones(6, np.float32))
    assert np.isfinite(r) and term and info["termination_reason"] == "numerical_error"


def test_observation_bounds_that_overflow_float32_are_rejected():
    with pytest.raises(ValueError, match="float32"):
        gym.make(REG, max_speed=1e39)


@pytest.mark.parametrize("mode", ["torque", "wrench"])
@pytest.mark.parametrize(
    "kw", [{"controller": "pdplus"}, {"ifc": True}, {"controller_kwargs": {"gains": None}}]
)
def test_controller_options_outside_residual_mode_are_errors(mode, kw):
    (name,) = kw
    with pytest.raises(ValueError, match=rf"{name}=.*action_mode='residual' only"):
        gym.make(TRK, action_mode=mode, **kw)
    gym.make(TRK, action_mode=mode, ifc=False, controller=None)  # the defaults are fine


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"xi": "abc"}, r"reset option 'xi' must be real numbers, got str 'abc'"),
        ({"xi": [1j, 0, 0]}, r"reset option 'xi' must be real numbers, got list \[1j"),
        ({"zeta": np.zeros(6, complex)}, r"'zeta' must be real numbers, got a complex128"),
    ],
)
def test_bad_reset_values_name_the_option(options, match):
    env = gym.make(REG)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.reset(options=options)


def test_complex_actions_are_rejected_not_truncated_to_their_real_part():
    env = gym.make(REG)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="complex128"):
        env.step(np.full(6, 0.5 + 1j))
    with pytest.raises(ValueError, match=r"got list \[1j"):
        env.step([1j] * 6)


def test_a_rejected_reset_leaves_the_env_needing_a_reset_under_the_time_limit():
    """gym.make's TimeLimit zeroes its counter before calling our reset: continuing the
    old episode after a rejected reset would run it past its limit (1999 steps of 1000).
    A rejected reset (options or seed) therefore leaves the env needing a reset."""
    env = gym.make(REG, max_episode_steps=20)
    env.reset(seed=0)
    for _ in range(15):
        env.step(np.zeros(6, np.float32))
    for bad in ({"options": {"xi": (1.0, 2.0)}}, {"seed": 1.5}, {"seed": -1}):
        with pytest.raises(ValueError):
            env.reset(**bad)
        with pytest.raises(gym.error.ResetNeeded):
            env.step(np.zeros(6, np.float32))
    env.reset(seed=0)
    n = 0
    while True:
        n += 1
        *_, term, trunc, _ = env.step(np.zeros(6, np.float32))
        if term or trunc:
            break
    assert trunc and n == 20


class _NaNLater(SinusoidalReference):
    """A reference that turns NaN from t = T s on."""

    T = 0.5

    def __call__(self, t):
        xr, xrd, xrdd = super().__call__(t)
        ta = np.asarray(t, dtype=float)
        bad = (ta.reshape((*ta.shape[:-2], 1)) if ta.ndim >= 2 else ta) >= self.T
        return tuple(np.where(bad, np.nan, v) for v in (xr, xrd, xrdd))


class _NaNNow(_NaNLater):
    T = 0.0


def _ref(cls=SinusoidalReference, freq=0.1):
    return cls(offset=np.zeros(3), amp=np.ones((3, 1)), freq=np.full((3, 1), freq),
               phase=np.zeros((3, 1)))  # fmt: skip


def test_references_are_checked_at_reset():
    env = gym.make(TRK)
    env.reset(seed=0, options={"reference": paper_trajectory()})
    with pytest.raises(ValueError, match=r"reference.*freq.*1e\+200"):
        env.reset(options={"reference": _ref(freq=1e200)})
    with pytest.raises(ValueError, match="reference"):
        env.reset(options={"reference": _ref(_NaNNow)})


def test_a_reference_that_turns_non_finite_terminates_with_reference_error():
    """Single env and vector env: the episode ends with reason "reference_error", every
    observation stays finite (the row keeps its last finite reference)."""
    env = gym.make(TRK)
    obs, _ = env.reset(seed=0, options={"reference": _ref(_NaNLater)})
    steps = 0
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(6, np.float32))
        steps += 1
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        if term or trunc:
            break
    assert term and info["termination_reason"] == "reference_error"
    assert steps == 25  # t = 0.5 s at dt = 0.02 s
    venv = gym.make_vec(TRK, num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0, options={"reference": _ref(_NaNLater)})
    for _ in range(25):
        ov, rv, tv, _, iv = venv.step(np.zeros((2, 6), np.float32))
        assert np.all(np.isfinite(ov)) and np.all(np.isfinite(rv))
    assert tv.all() and iv["termination_reason"].tolist() == ["reference_error"] * 2


def test_a_yaml_null_for_a_choice_says_to_quote_it():
    """residual_space: null in a YAML file arrives as None; the error says why."""

    allowed = r"'full', 'null', 'cap', 'blend'"
    with pytest.raises(ValueError, match=rf"unknown residual_space None; allowed: {allowed} "
                       r"\(a bare null in YAML reads as None: quote it"):  # fmt: skip
        gym.make("owmr_gym/Tracking-v2", action_mode="residual", residual_space=None)
