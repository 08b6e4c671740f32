"""The native vector env's SAME_STEP hot path (issue 10: the env's share of PPO through
``owmr_gym.sb3``) changes no result:

- float32 / float64 action arrays go to the fused kernel unchecked (it rejects a
  non-finite row itself and leaves the state untouched): every other input, and a
  rejected row, takes the checked path, with the same ``ValueError`` and no state
  change; every container of the same numbers gives the same trajectory, and the
  kernels only ever see C-contiguous actions (no specialisation compiled at run time);
- ``OWMRVecEnv`` hands the vector env's observations on without a copy where they are
  fresh arrays the env never touches again (the default observation), and copies the
  full observation (the env's state): no returned array changes afterwards;
- the reference cache's gather of every row (one comparison, one ``take``) equals the
  row-by-row lookup through refills, cleared rows, a reference that turns non-finite,
  pickling and deepcopy.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.envs.reset import REF_CHUNK, ReferenceCache
from owmr_gym.envs.vector import OWMRVectorEnv

SAME, NEXT = AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP
MODES = {
    "torque": ("regulation", {"max_speed": 0.05}),
    "residual": ("tracking", {"action_mode": "residual", "controller": "invdyn+ifc",
                              "max_speed": 0.1}),
    "residual-null": ("regulation", {"action_mode": "residual", "residual_space": "null",
                                     "max_speed": 0.05}),
    "wrench": ("regulation", {"action_mode": "wrench", "max_speed": 0.05}),
    "full-obs": ("tracking", {"observation_mode": "full", "max_speed": 0.05}),
    "friction": ("regulation", {"contact": "friction", "max_speed": 0.05}),  # general path
}  # fmt: skip


def _env(mode: str, n: int = 4, autoreset=SAME, **kw) -> OWMRVectorEnv:
    task, base = MODES[mode]
    v = OWMRVectorEnv(task, n, max_episode_steps=8, autoreset_mode=autoreset, **base, **kw)
    v.reset(seed=3)
    return v


def _state(v: OWMRVectorEnv) -> tuple:
    c = v._core
    ints = None if c._ints is None else c._ints.copy()
    return c._true_full_obs().copy(), c.steps.copy(), c.episode_start.copy(), ints


def _same_state(a: tuple, b: tuple) -> None:
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def _same_out(a: tuple, b: tuple, where: str) -> None:
    for x, y in zip(a[:4], b[:4], strict=True):
        np.testing.assert_array_equal(x, y, err_msg=where)
    assert a[4].keys() == b[4].keys(), where
    for k, x in a[4].items():
        y = b[4][k]
        if isinstance(x, dict) or (isinstance(x, np.ndarray) and x.dtype == object):
            continue  # final_info / final_obs / termination_reason: compared via the others
        np.testing.assert_array_equal(x, y, err_msg=f"{where}: {k}")


@pytest.mark.parametrize("mode", sorted(MODES))
def test_every_container_of_the_same_actions_gives_the_same_trajectory(mode):
    """float32 and float64 C arrays (the kernel's inputs), an F-ordered and a strided
    float64 array, a list and an int array (the checked path): the same steps, bit for
    bit, through autoresets, in both autoreset modes; no kernel sees a non-C array."""
    odd = _odd_layouts()  # what other tests in this process may have compiled
    for autoreset in (SAME, NEXT):
        envs = [_env(mode, autoreset=autoreset) for _ in range(6)]
        A = envs[0]._core.act_dim
        rng = np.random.default_rng(0)
        ended = 0
        for t in range(20):
            a = rng.uniform(-1.2, 1.2, (4, A)).astype(np.float32)
            if t % 5 == 4:
                a = np.round(a)  # integral values, so the int array holds the same numbers
            wide = np.zeros((4, 2 * A))
            wide[:, ::2] = a
            forms = [a, a.astype(np.float64), np.asfortranarray(a.astype(np.float64)),
                     wide[:, ::2], a.tolist(), a.astype(np.int64) if t % 5 == 4 else a]  # fmt: skip
            outs = [v.step(f) for v, f in zip(envs, forms, strict=True)]
            for j, out in enumerate(outs[1:], 1):
                _same_out(outs[0], out, f"{mode} {autoreset} step {t} form {j}")
            ended += int(np.sum(outs[0][2] | outs[0][3]))
        assert ended > 0, mode
    assert _odd_layouts() <= odd, "a kernel was compiled for a non-C action array"


def _odd_layouts() -> set:
    """The kernels' compiled signatures whose action array is not C-contiguous (each
    such call compiles a specialisation at run time)."""
    pytest.importorskip("numba")
    from owmr_gym.envs import _envjit, _mapjit

    kernels = (_envjit.step_torque, _envjit.step_torque_rows, _envjit.step_torque_parallel,
               _envjit.clip_actions, _mapjit.step_mapped, _mapjit.step_mapped_rows,
               _mapjit.step_mapped_parallel, _mapjit.torques_mapped)  # fmt: skip
    return {(k.__name__, sig[0].layout) for k in kernels for sig in k.signatures
            if sig[0].layout != "C"}  # fmt: skip


@pytest.mark.parametrize("mode", sorted(MODES))
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_action_raises_the_checked_error_and_changes_nothing(mode, bad):
    """A NaN / inf entry in any row of a float32 or float64 array: the ValueError of the
    action check (naming the entry), the state untouched, and the next valid step the
    one a twin env that never saw the bad action takes."""
    v, twin = _env(mode), _env(mode)
    A = v._core.act_dim
    rng = np.random.default_rng(1)
    for dtype in (np.float32, np.float64):
        for row in (0, 3):
            good = rng.uniform(-1, 1, (4, A)).astype(dtype)
            _same_out(v.step(good), twin.step(good), "before")
            a = good.copy()
            a[row, A - 1] = bad
            before = _state(v)
            with pytest.raises(ValueError, match=rf"action must be finite .* at index \[{row}, "):
                v.step(a)
            _same_state(before, _state(v))
    good = rng.uniform(-1, 1, (4, A))
    _same_out(v.step(good), twin.step(good), "after the rejected steps")


@pytest.mark.parametrize("mode", ["torque", "wrench"])
def test_wrong_inputs_are_rejected_as_before(mode):
    v = _env(mode)
    A = v._core.act_dim
    before = _state(v)
    for a, match in [
        (np.zeros((4, A + 1), np.float32), "action must have shape"),
        (np.zeros((3, A)), "action must have shape"),
        (np.zeros((4, A), np.complex128), "must be real numbers"),
        (np.array([["a"] * A] * 4), "must be real numbers"),
    ]:
        with pytest.raises(ValueError, match=match):
            v.step(a)
        _same_state(before, _state(v))


@pytest.mark.parametrize("mode", ["torque", "residual", "wrench", "full-obs"])
def test_sb3_returns_arrays_that_never_change_afterwards(mode):
    """OWMRVecEnv (info_keys=(), as owmr train builds it) through autoresets: every
    observation, reward, done and terminal observation it returned keeps its values,
    and none of them shares memory with the vector env's state."""
    pytest.importorskip("stable_baselines3")
    from owmr_gym.sb3 import OWMRVecEnv

    ve = _env(mode, n=5)
    venv = OWMRVecEnv(ve, info_keys=())
    assert venv._fresh_obs  # the full mode too: the vector env hands out a copy of its state
    venv.seed(2)
    kept = [(venv.reset(),)]
    rng = np.random.default_rng(3)
    ends = 0
    for _ in range(30):
        venv.step_async(rng.uniform(-1, 1, (5, ve._core.act_dim)).astype(np.float32))
        obs, rew, done, infos = venv.step_wait()
        term = [i["terminal_observation"] for i in infos if "terminal_observation" in i]
        ends += len(term)
        kept.append((obs, rew, done, *term))
        core = ve._core
        for x in (obs, *term):
            for s in (core._true_full_obs(), core.f_cs, core.ref):
                assert not np.shares_memory(x, s)
    assert ends > 0
    for j, (got, want) in enumerate(zip(kept, copy.deepcopy(kept), strict=True)):
        for x, y in zip(got, want, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"call {j}")
    # the values were right when returned: a twin with copies everywhere gives the same
    twin = OWMRVecEnv(_env(mode, n=5), info_keys=())
    twin._fresh_obs = False
    twin.seed(2)
    np.testing.assert_array_equal(twin.reset(), kept[0][0])
    rng = np.random.default_rng(3)
    for j in range(30):
        twin.step_async(rng.uniform(-1, 1, (5, ve._core.act_dim)).astype(np.float32))
        obs, rew, done, _ = twin.step_wait()
        for x, y in zip((obs, rew, done), kept[j + 1][:3], strict=True):
            np.testing.assert_array_equal(x, y, err_msg=f"step {j}")


class _Late:
    """A reference that is NaN from t = t_bad on (wrapping a drawn one)."""

    def __init__(self, ref, t_bad: float) -> None:
        self.ref, self.t_bad = ref, t_bad

    def __call__(self, t):
        vals = self.ref(t)
        late = np.reshape(t, (-1, 1)) >= self.t_bad
        return tuple(np.where(late, np.nan, v) for v in vals)


@pytest.mark.parametrize("seed", range(4))
def test_reference_cache_gather_equals_the_row_loop_through_copies(seed):
    """The gather of every row (fast: one comparison and one take; else the stale /
    non-finite handling) equals the row loop, step by step: random resets (cleared rows),
    ahead 0 or 1, chunk refills, references that turn non-finite (also in their first
    sample), and a gather cache replaced mid-way by its deepcopy or its pickle."""
    from owmr_gym.envs._refgen import draw_reference

    N, dt = 24, 0.02
    rng = np.random.default_rng(seed)
    refs = [draw_reference(rng, ("sines", "circle", "figure8")) for _ in range(N)]
    refs[2] = _Late(refs[2], 2.0)  # NaN from sample 100 on
    refs[5] = _Late(refs[5], 0.0)  # NaN from the first sample
    gather, loop = ReferenceCache(N, dt), ReferenceCache(N, dt)
    loop.GATHER_MIN_ROWS = N + 1  # the row loop
    steps = rng.integers(0, 40, N)
    r1, r2 = np.full((N, 9), 7.0), np.full((N, 9), 7.0)
    for k in range(2 * REF_CHUNK + 60):
        if rng.random() < 0.05:
            i = int(rng.integers(N))
            steps[i] = 0
            gather.clear(i), loop.clear(i)
        if k in (150, 400):
            gather = copy.deepcopy(gather) if k == 150 else pickle.loads(pickle.dumps(gather))
        ahead = int(rng.integers(2))
        b1 = gather.write(refs, steps, range(N), ahead, r1)
        b2 = loop.write(refs, steps, range(N), ahead, r2)
        assert b1 == b2, k
        np.testing.assert_array_equal(r1, r2, err_msg=f"step {k}")
        span = np.minimum(gather.k1, gather.kbad) - gather.k0
        np.testing.assert_array_equal(gather.span, np.maximum(span, 0), err_msg=f"span {k}")
        steps += 1
    assert b1 is not None and 5 in b1
