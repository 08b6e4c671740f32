"""The invariants the fused steps' bookkeeping relies on (issue 10, the single env's
Python overhead):

- what a step returns (observation, info arrays) never changes afterwards: the core
  hands out the arrays its kernel wrote and never writes into them again, and the
  buffers it does reuse (the residual / wrench kernel's float64 action) are never
  handed out;
- the full observation the core keeps between steps (``EnvCore._fo``, the kernel's
  input) is always the concatenation of the state arrays, whichever path (fused,
  general, reset, autoreset, copy) ran last;
- the friction utilisation the measure writes into ``res`` is the env's formula of
  before it moved there (``hypot(f_ix, f_iy) * (1 / (mu N_i))``) bit for bit on both
  paths, i.e. ``owmr_gym.contact.friction_utilisation`` to rounding;
- the packed kernel arguments unpack to the arrays they were packed from.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.contact import friction_utilisation, normal_loads
from owmr_gym.envs._kernels import RES_FRICTION, res_width
from owmr_gym.envs.measure import measure_numpy
from owmr_gym.envs.vector import OWMRVectorEnv

REG, TRK = "owmr_gym/Regulation-v2", "owmr_gym/Tracking-v2"
MODES = [
    (REG, {}),
    (TRK, {"observation_mode": "full"}),
    (TRK, {"action_mode": "residual", "controller": "invdyn@tuned"}),
    (REG, {"action_mode": "residual", "controller": "pdplus+ifc", "residual_space": "null"}),
    (REG, {"action_mode": "wrench"}),
    (TRK, {"action_mode": "wrench", "observe_force": True}),
]
IDS = ["reg-torque", "trk-torque-full", "trk-invdyn", "reg-pdplus-ifc-null", "reg-wrench",
       "trk-wrench-force"]  # fmt: skip


def _fused(core) -> bool:
    return core._fused or core._fused_map is not None


class _General:
    """``with _General(core):`` the general path (numpy maps, the plant stepper) runs."""

    def __init__(self, core) -> None:
        self.core = core

    def __enter__(self) -> None:
        self.saved = self.core._fused, self.core._fused_map
        self.core._fused, self.core._fused_map = False, None

    def __exit__(self, *exc) -> None:
        self.core._fused, self.core._fused_map = self.saved


def _state_concat(core) -> np.ndarray:
    return np.concatenate([core.S, core.zd, core.f, core.tau_prev, core.ref], axis=-1)


def _check_cache(core, where: str) -> None:
    """core._fo, when kept, is the state; the state arrays exist whenever it is not."""
    if core._fo is None:
        for k in ("_S", "_zd", "_f", "_tau_prev"):
            assert core.__dict__[k] is not None, f"{where}: {k} lost with the cached fo"
    else:
        np.testing.assert_array_equal(core._fo, _state_concat(core), err_msg=where)
    np.testing.assert_array_equal(core._true_full_obs(), _state_concat(core), err_msg=where)


@pytest.mark.parametrize(("env_id", "kw"), MODES, ids=IDS)
def test_a_step_s_observation_and_info_never_change_afterwards(env_id, kw):
    """Every array a step returns (observation and info) keeps its values through the
    following steps and resets, on the fused path (ndarray actions, float32 and
    float64; lists) and the general path alike; the caller's action is not written."""
    env = gym.make(env_id, max_episode_steps=25, **kw)
    core = env.unwrapped._core
    rng = np.random.default_rng(0)
    obs, info = env.reset(seed=3)
    kept = [(obs, info, copy.deepcopy((obs, dict(info))))]
    for k in range(80):
        a = rng.uniform(-1.2, 1.2, env.action_space.shape)
        a = a.astype(np.float32) if k % 3 == 0 else (a.tolist() if k % 5 == 1 else a)
        a_before = copy.deepcopy(a)
        if k % 4 == 2:
            with _General(core):
                obs, _, term, trunc, info = env.step(a)
        else:
            obs, _, term, trunc, info = env.step(a)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, a_before)
        kept.append((obs, info, copy.deepcopy((obs, dict(info)))))
        if term or trunc:
            obs, info = env.reset()
            kept.append((obs, info, copy.deepcopy((obs, dict(info)))))
    for j, (obs, info, (obs0, info0)) in enumerate(kept):
        np.testing.assert_array_equal(obs, obs0, err_msg=f"step {j}: observation")
        assert info.keys() == info0.keys()
        for key, v in info0.items():
            np.testing.assert_array_equal(info[key], v, err_msg=f"step {j}: info[{key!r}]")


@pytest.mark.parametrize(
    "mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP], ids=["next", "same"]
)
@pytest.mark.parametrize(("task", "kw"), [
    ("regulation", {"max_speed": 0.3}),
    ("tracking", {"action_mode": "residual", "controller": "invdyn+ifc", "max_speed": 0.3}),
    ("regulation", {"action_mode": "wrench", "max_speed": 0.3}),
], ids=["torque", "residual", "wrench"])  # fmt: skip
def test_vector_env_returns_are_not_overwritten_and_the_cache_is_the_state(task, kw, mode):
    """The vector env through autoresets (fused steps of all rows, general steps of some,
    resets): returned arrays keep their values, and the kept full observation is the
    state after every call."""
    N = 5
    v = OWMRVectorEnv(task, N, max_episode_steps=9, autoreset_mode=mode, **kw)
    rng = np.random.default_rng(1)
    obs, info = v.reset(seed=2)
    _check_cache(v._core, "reset")
    kept = [(obs, info, copy.deepcopy((obs, info)))]
    ended = 0
    for k in range(40):
        a = rng.uniform(-1, 1, (N, v._core.act_dim))
        if k % 4 == 2:
            with _General(v._core):
                out = v.step(a)
        else:
            out = v.step(a)
        _check_cache(v._core, f"step {k}")
        kept.append((out, None, copy.deepcopy(out)))
        ended += int(np.sum(out[2] | out[3]))
    assert ended >= N
    for j, (a, b, c) in enumerate(kept):
        got = (a, b) if b is not None else a
        for x, y in zip(got, c, strict=True):
            if isinstance(y, dict):
                for key in y:
                    if isinstance(y[key], np.ndarray) and y[key].dtype != object:
                        np.testing.assert_array_equal(x[key], y[key], err_msg=f"{j}: {key}")
            else:
                np.testing.assert_array_equal(x, y, err_msg=f"call {j}")


@pytest.mark.parametrize(("env_id", "kw"), MODES, ids=IDS)
def test_the_kept_full_observation_is_the_state_on_every_path(env_id, kw):
    """Fused steps, general steps, a failed fused step (non-finite action), resets,
    deepcopy and pickle: core._fo, when kept, equals the state arrays, and a copy steps
    exactly as the original."""
    env = gym.make(env_id, max_episode_steps=30, **kw)
    core = env.unwrapped._core
    rng = np.random.default_rng(5)
    env.reset(seed=7)
    _check_cache(core, "reset")
    for k in range(70):
        a = rng.uniform(-1.1, 1.1, env.action_space.shape)
        if k % 9 == 5:
            bad = np.array(a)
            bad[1] = np.nan  # the fused step fails, the general path raises
            with pytest.raises(ValueError, match="finite"):
                env.step(bad)
            _check_cache(core, f"step {k}: after the rejected action")
        if k % 4 == 1:
            with _General(core):
                _, _, term, trunc, _ = env.step(a)
        else:
            _, _, term, trunc, _ = env.step(a)
        _check_cache(core, f"step {k}")
        if k % 10 == 3:
            for twin in (copy.deepcopy(env), pickle.loads(pickle.dumps(env))):
                _check_cache(twin.unwrapped._core, f"step {k}: copy")
                b = rng.uniform(-1, 1, env.action_space.shape)
                r1, r2 = copy.deepcopy(env).step(b), twin.step(b)
                np.testing.assert_array_equal(r1[0], r2[0])
                np.testing.assert_array_equal(r1[4]["full_obs"], r2[4]["full_obs"])
        if term or trunc:
            env.reset()
            _check_cache(core, f"step {k}: reset")


def test_a_fused_step_leaves_the_state_arrays_to_be_made_from_its_output():
    """After a fused step S, zeta', f, tau_prev are views of the step's fo, made on
    first read; after a general step they are arrays of their own again."""
    env = gym.make(TRK, action_mode="residual")
    core = env.unwrapped._core
    if not _fused(core):
        pytest.skip("the numba path is off (OWMR_BACKEND=numpy)")
    env.reset(seed=0)
    info = env.step(np.zeros(6))[4]
    assert core.__dict__["_S"] is None and core._fo is not None
    assert np.shares_memory(core.S, info["full_obs"]) and core.S.base is core._fo
    with _General(core):
        env.step(np.zeros(6))
    assert not np.shares_memory(core.S, info["full_obs"])
    _check_cache(core, "general step")


@pytest.mark.parametrize("kw", [{}, {"observe_force": True}, {"observation_mode": "full"}])
@pytest.mark.parametrize("env_id", [REG, TRK])
def test_friction_utilisation_column_is_the_contact_function_on_both_paths(env_id, kw):
    """res[:, RES_FRICTION:] is |(f_ix, f_iy)| * (1 / (mu N_i)) bit for bit (the formula
    the env's info used before the measure wrote it) from the numba measure and its
    numpy reference, and owmr_gym.contact.friction_utilisation(f) to rounding."""
    env = gym.make(env_id, **kw)
    core = env.unwrapped._core
    p = core.p
    cone_inv = 1.0 / (p.mu * normal_loads(p))

    def formula(f):
        fw = f.reshape(*f.shape[:-1], p.n, 3)
        return np.hypot(fw[..., 0], fw[..., 1]) * cone_inv

    env.reset(seed=1)
    rng = np.random.default_rng(2)
    fos, fcs = [], []
    for _ in range(30):
        info = env.step(rng.uniform(-1, 1, env.action_space.shape))[4]
        fos.append(info["full_obs"])
        fcs.append(info["f_cs"])
        f = info["full_obs"][core.lay.fo.f]
        np.testing.assert_array_equal(info["friction_utilisation"], formula(f))
        want = friction_utilisation(f, p)
        np.testing.assert_allclose(info["friction_utilisation"], want, rtol=1e-15, atol=0)
    fo, fc = np.array(fos), np.array(fcs)
    _, res_np = measure_numpy(fo, fc, core.lay)
    assert res_np.shape == (len(fo), res_width(core.n))
    want = formula(fo[:, core.lay.fo.f])
    np.testing.assert_array_equal(res_np[:, RES_FRICTION:], want)
    if core._kernel is not None:
        _, res_nb = core._measure_kernel(fo, fc)
        np.testing.assert_array_equal(res_nb[:, RES_FRICTION:], want)


def test_packed_kernel_arguments_unpack_to_what_was_packed():
    pytest.importorskip("numba")
    from owmr_gym.envs import _envjit, _mapjit

    n = 3
    rng = np.random.default_rng(0)
    fpar, lim, pprm, mprm = rng.random(4), rng.random(2 * n), rng.random(7 + 5 * n), rng.random(11)
    lpar, mpar, lipar = rng.random(5), rng.random(2 * n), np.arange(10, dtype=np.int64)
    ipar = np.array([4, 0, 0, 1, 100], np.int64)
    fp, ip = _envjit.pack_args(fpar, lim, pprm, mprm, ipar, n, 5, 2, lpar, mpar, lipar)
    assert fp.dtype == np.float64 and ip.dtype == np.int64
    np.testing.assert_array_equal(fp[: _envjit.FP_HEAD], fpar)
    np.testing.assert_array_equal(ip[:5], ipar)
    assert (ip[5], ip[6], ip[_envjit.IP_MODE]) == (n, 5, 2)
    got = _mapjit._unpack_mapped.py_func(fp, ip)
    for x, y in zip(got, (lim, pprm, mprm, lpar, lipar, mpar), strict=True):
        np.testing.assert_array_equal(x, y)
    fp, ip = _envjit.pack_args(fpar, lim, pprm, mprm, ipar, n, 5)
    for x, y in zip(_envjit.unpack.py_func(fp, ip), (lim, pprm, mprm), strict=True):
        np.testing.assert_array_equal(x, y)


def test_reference_cache_gathers_all_rows_as_the_row_loop_does():
    """ReferenceCache.write of every row at once (the gather) equals the row-by-row loop:
    the same samples, the same rows reported non-finite (a reference that turns NaN
    later), through chunk refills and cleared rows."""
    from owmr_gym.envs._refgen import draw_reference
    from owmr_gym.envs.reset import REF_CHUNK, ReferenceCache

    class Late(type(draw_reference(np.random.default_rng(0), ("circle",)))):
        def __call__(self, t):  # NaN from t = 3 s on
            vals = super().__call__(t)
            late = np.reshape(t, (-1, 1)) >= 3.0 if np.ndim(t) else t >= 3.0  # (C, 1)
            return tuple(np.where(late, np.nan, v) for v in vals)

    N, dt = 20, 0.02
    rng = np.random.default_rng(1)
    refs = [draw_reference(rng, ("sines", "circle", "figure8")) for _ in range(N)]
    refs[3] = Late(refs[3].offset, refs[3].amp, refs[3].freq, refs[3].phase)
    gather, loop = ReferenceCache(N, dt), ReferenceCache(N, dt)
    loop.GATHER_MIN_ROWS = N + 1  # the row loop
    steps = rng.integers(0, 50, N)
    r1, r2 = np.full((N, 9), 7.0), np.full((N, 9), 7.0)
    for k in range(2 * REF_CHUNK + 30):
        if k % 37 == 5:
            i = int(rng.integers(N))
            steps[i] = 0
            gather.clear(i)
            loop.clear(i)
        b1 = gather.write(refs, steps, range(N), 1, r1)
        b2 = loop.write(refs, steps, range(N), 1, r2)
        assert b1 == b2, k
        np.testing.assert_array_equal(r1, r2, err_msg=f"step {k}")
        steps += 1
    assert b1 == [3]  # the late reference is reported, the others are not


def test_vector_tracking_env_with_many_rows_equals_the_row_loop():
    """N >= GATHER_MIN_ROWS (the gather) gives the vector env's trajectories of the row
    loop bit for bit, through autoresets."""
    from owmr_gym.envs.reset import ReferenceCache

    N = 2 * ReferenceCache.GATHER_MIN_ROWS
    kw = {"action_mode": "residual", "controller": "invdyn+ifc", "max_speed": 0.3}
    v1 = OWMRVectorEnv("tracking", N, max_episode_steps=15, **kw)
    v2 = OWMRVectorEnv("tracking", N, max_episode_steps=15, **kw)
    v2._core._refcache.GATHER_MIN_ROWS = N + 1
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(v1.reset(seed=4)[0], v2.reset(seed=4)[0])
    for k in range(40):
        a = rng.uniform(-1, 1, (N, 6))
        o1, r1, t1, _, i1 = v1.step(a)
        o2, r2, t2, _, i2 = v2.step(a)
        np.testing.assert_array_equal(i1["full_obs"], i2["full_obs"], err_msg=f"step {k}")
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(t1, t2)
