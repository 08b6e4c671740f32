"""The single env's info (``StepInfo``): its cheap ``copy.deepcopy`` is a deep copy.

What a deep copy of the info must be, checked against Python's generic deepcopy of the
same entries (a plain ``dict``): equal values of the same types, dtypes, shapes and
memory order; no writeable memory shared with the original (the env's own arrays are
read-only views of its state, immutable, and shared as deepcopy shares a tuple);
mutating either never changes the other; the memo honoured (the info itself, nested
containers). Plus ``copy.copy``,
pickling, and what stable-baselines3's ``DummyVecEnv`` (which deep-copies every step's
infos) returns through autoresets: the same as with the generic deepcopy.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import owmr_gym  # noqa: F401  (registers the ids)
from owmr_gym.envs.base import StepInfo

REG, TRK = "owmr_gym/Regulation-v2", "owmr_gym/Tracking-v2"
MODES = {
    "torque": (REG, {}),
    "residual": (TRK, {"action_mode": "residual", "controller": "invdyn+ifc"}),
    "residual-null": (REG, {"action_mode": "residual", "residual_space": "null"}),
    "wrench": (REG, {"action_mode": "wrench"}),
    "full-obs": (TRK, {"observation_mode": "full"}),
}


def _info(mode: str, seed: int = 0) -> StepInfo:
    env_id, kw = MODES[mode]
    env = gym.make(env_id, **kw)
    env.reset(seed=seed)
    a = np.random.default_rng(seed).uniform(-1, 1, env.action_space.shape).astype(np.float32)
    info = env.step(a)[4]
    assert type(info) is StepInfo
    return info


def _extras() -> dict:
    """Entries a wrapper may add, one of each kind the copy treats differently."""
    f = np.asfortranarray(np.arange(12.0).reshape(3, 4))  # float64, F order
    obj = np.empty(3, dtype=object)
    obj[:] = [[1, 2], {"k": [3]}, "s"]
    return {
        "episode": {"r": -1.5, "l": 7, "t": 0.25, "hist": [1.0, 2.0]},  # Monitor's, nested
        "terminal_observation": np.linspace(0.0, 1.0, 19, dtype=np.float32),
        "fortran": f,
        "strided": np.arange(20.0)[::3],  # a non-contiguous view
        "objects": obj,  # elements a shallow copy would share
        "ints": np.arange(5, dtype=np.int32),
        "masked": np.ma.masked_array([1.0, 2.0, 3.0], mask=[0, 1, 0]),  # a subclass
        "scalar": np.float64(2.5),
        "flag": True,
        "none": None,
        "pair": ([1, 2], (3, [4])),
    }


def _same(a, b, where: str, layout: bool = True) -> None:
    """a and b are equal and of the same kind, recursively (no identity required);
    ``layout``: arrays in the same memory order too (two copies; a copy of a strided
    view is contiguous)."""
    assert type(a) is type(b), (where, type(a), type(b))
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        if layout:
            assert a.flags.c_contiguous == b.flags.c_contiguous, where
            assert a.flags.f_contiguous == b.flags.f_contiguous, where
        if a.dtype == object:
            for i, (x, y) in enumerate(zip(a.flat, b.flat, strict=True)):
                _same(x, y, f"{where}[{i}]", layout)
        else:
            np.testing.assert_array_equal(a, b, err_msg=where)
            if isinstance(a, np.ma.MaskedArray):
                np.testing.assert_array_equal(a.mask, b.mask, err_msg=where)
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]", layout)
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]", layout)
    else:
        assert a == b, (where, a, b)


def _immutable(a: np.ndarray) -> bool:
    """Read-only, and so is the array owning its memory (numpy refuses to make it writeable)."""
    b = a.base
    return not a.flags.writeable and (b is None or not b.flags.writeable)


def _mutables(x, path=""):
    """(path, object) of every mutable object reachable from x (arrays that are not
    immutable, lists, dicts)."""
    if isinstance(x, np.ndarray):
        if _immutable(x):
            return
        yield path, x
        if x.dtype == object:
            for i, e in enumerate(x.flat):
                yield from _mutables(e, f"{path}[{i}]")
    elif isinstance(x, dict):
        yield path, x
        for k, v in x.items():
            yield from _mutables(v, f"{path}[{k!r}]")
    elif isinstance(x, list | tuple):
        if isinstance(x, list):
            yield path, x
        for i, v in enumerate(x):
            yield from _mutables(v, f"{path}[{i}]")


def _mutate_all(x) -> None:
    """Change every mutable object reachable from x in place."""
    for _, m in list(_mutables(x)):
        if isinstance(m, np.ndarray):
            if m.dtype != object:
                m[...] = 99 if m.dtype.kind in "iub" else 99.5
        elif isinstance(m, dict):
            m["__mutated__"] = 1
        else:
            m.append("__mutated__")


def _no_shared_memory(a, b) -> None:
    ids_a = {id(m) for _, m in _mutables(a)}
    for path, m in _mutables(b):
        assert id(m) not in ids_a, f"{path} is shared"
    arrays_a = [m for _, m in _mutables(a) if isinstance(m, np.ndarray)]
    for path, m in _mutables(b):
        if isinstance(m, np.ndarray):
            for o in arrays_a:
                assert not np.shares_memory(m, o), f"{path} shares memory"


@pytest.mark.parametrize("mode", sorted(MODES))
def test_deepcopy_equals_the_generic_one_and_is_independent_both_ways(mode):
    info = _info(mode)
    info.update(_extras())
    generic = copy.deepcopy(dict(info))  # Python's own, on a plain dict of the same entries
    c = copy.deepcopy(info)
    assert type(c) is StepInfo
    _same(dict(c), generic, "copy vs generic deepcopy")
    _same(dict(c), dict(info), "copy vs original", layout=False)
    _no_shared_memory(info, c)
    # mutating every mutable part of the copy leaves the original as it was ...
    _mutate_all(c)
    _same(dict(info), generic, "original after mutating the copy", layout=False)
    # ... and mutating the original leaves a fresh copy as it was
    c2 = copy.deepcopy(info)
    _mutate_all(info)
    _same(dict(c2), generic, "copy after mutating the original")


def test_deepcopy_honours_the_memo():
    """The info itself through the memo (a list holding it twice, an entry holding it),
    and objects the info shares with the rest of the copied structure (not arrays: the
    one departure from the generic deepcopy, documented in StepInfo)."""
    info = _info("residual")
    shared = [1.0, 2.0]
    info["shared"] = shared
    info["me"] = info
    pair = copy.deepcopy([info, info, shared])
    assert pair[0] is pair[1] and pair[0]["me"] is pair[0]
    assert pair[0]["shared"] is pair[2] and pair[2] is not shared
    # the same (writeable) array object under two keys: two equal, independent arrays
    info["alias"] = info["mine"] = np.arange(3.0)
    c = copy.deepcopy(info)
    np.testing.assert_array_equal(c["alias"], c["mine"])
    assert c["alias"] is not c["mine"] and not np.shares_memory(c["alias"], c["mine"])


ENV_ARRAYS = ("posture_error", "f_cs", "tau", "xi", "zeta", "xi_dot", "zeta_dot", "full_obs",
              "friction_utilisation", "slip_speed")  # fmt: skip


@pytest.mark.parametrize("mode", sorted(MODES))
def test_the_envs_info_arrays_are_immutable_so_the_state_cannot_be_changed_through_them(mode):
    """The info's arrays are views of the env's state (full observation, f_cs) and of the
    step's record: writing into one raises, numpy refuses to make a view writeable again,
    the next step is the same as without the attempt, and a deep copy shares them."""
    env_id, kw = MODES[mode]
    runs = []
    for attempt in (False, True):
        env = gym.make(env_id, **kw)
        env.reset(seed=3)
        a = np.full(env.action_space.shape, 0.3, np.float32)
        obs, _, _, _, info = env.step(a)
        for k in ENV_ARRAYS:
            assert _immutable(info[k]), k
            if attempt:
                with pytest.raises(ValueError, match="read-only"):
                    info[k][...] = 7.0
                if info[k].base is not None:  # a view of the state: no way back
                    with pytest.raises(ValueError):
                        info[k].flags.writeable = True
        assert obs.flags.writeable
        if attempt:
            obs[...] = 5.0  # the observation is the caller's to write
        c = copy.deepcopy(info)
        assert all(c[k] is info[k] for k in ENV_ARRAYS)
        runs.append(env.step(a)[0])
    np.testing.assert_array_equal(runs[0], runs[1])


@given(
    st.lists(
        st.tuples(
            st.sampled_from(["float64", "float32", "int64", "bool", "object"]),
            st.integers(0, 4),
            st.integers(1, 3),
            st.booleans(),
        ),
        max_size=6,
    )
)
def test_deepcopy_of_any_added_arrays_is_the_generic_one(specs):
    """Arrays of any dtype, shape, order and stride a wrapper may add (hypothesis)."""
    info = StepInfo(a=np.arange(3.0), t=0.5, reason="")
    rng = np.random.default_rng(len(specs))
    for i, (dt, n, m, fortran) in enumerate(specs):
        if dt == "object":
            x = np.empty((n, m), dtype=object)
            for j in np.ndindex(x.shape):
                x[j] = [float(j[0]), {"m": j[1]}]
        else:
            x = (rng.normal(size=(n, 2 * m)) * 10).astype(dt)[:, ::2]  # a strided view
        info[f"x{i}"] = np.asfortranarray(x) if fortran else x
    generic = copy.deepcopy(dict(info))
    c = copy.deepcopy(info)
    _same(dict(c), generic, "copy")
    _no_shared_memory(info, c)
    _mutate_all(c)
    _same(dict(info), generic, "original after mutating the copy", layout=False)


def test_copy_copy_and_pickle():
    info = _info("wrench")
    info["episode"] = {"r": 1.0, "l": 2, "t": 0.0}
    s = copy.copy(info)
    assert type(s) is StepInfo and list(s) == list(info)
    assert all(s[k] is info[k] for k in info)  # shallow: every value shared
    s["new"] = 1
    assert "new" not in info
    for proto in (2, pickle.HIGHEST_PROTOCOL):
        back = pickle.loads(pickle.dumps(info, protocol=proto))
        assert type(back) is StepInfo
        _same(dict(back), dict(info), f"pickle protocol {proto}", layout=False)
    # a copy of a copy is a copy too
    _same(dict(copy.deepcopy(copy.deepcopy(info))), dict(info), "deepcopy of a deepcopy", False)


class _PlainInfo(gym.Wrapper):
    """The same env with its info as a plain dict (so DummyVecEnv's deepcopy is Python's)."""

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, r, term, trunc, dict(info)


@pytest.mark.parametrize("mode", ["torque", "residual", "wrench", "full-obs"])
def test_dummy_vec_env_infos_through_autoresets_are_those_of_the_generic_deepcopy(mode):
    """SB3's DummyVecEnv deep-copies every step's infos (and adds TimeLimit.truncated,
    terminal_observation and Monitor's episode): with StepInfo they are the same as with
    the generic deepcopy, step by step, through terminations and truncations."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    env_id, kw = MODES[mode]
    limits = {"residual": (7, 0.02), "wrench": (13, 0.005)}.get(mode, (13, 0.01))  # both ends
    kw = {**kw, "max_episode_steps": limits[0], "max_speed": limits[1]}
    fast = make_vec_env(env_id, n_envs=3, seed=5, env_kwargs=kw)
    plain = make_vec_env(env_id, n_envs=3, seed=5, env_kwargs=kw, wrapper_class=_PlainInfo)
    fast.reset(), plain.reset()
    rng = np.random.default_rng(1)
    ends = {False: 0, True: 0}
    for t in range(40):
        a = rng.uniform(-1.5, 1.5, (3, *fast.action_space.shape)).astype(np.float32)
        o1, r1, d1, i1 = fast.step(a)
        o2, r2, d2, i2 = plain.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for e, (x, y) in enumerate(zip(i1, i2, strict=True)):
            assert type(x) is StepInfo and type(y) is dict
            for d in (x, y):
                if "episode" in d:
                    d["episode"]["t"] = 0.0  # wall time
            _same(dict(x), y, f"step {t}, env {e}")  # both deep copies: the same layout
            _no_shared_memory(fast.buf_infos[e], x)  # the copy owns its arrays
            if d1[e]:
                ends[x["TimeLimit.truncated"]] += 1
                assert "terminal_observation" in x and "episode" in x
    assert ends[False] > 0 and ends[True] > 0, ends  # terminations and truncations
    fast.close(), plain.close()


def test_deepcopy_shares_only_what_cannot_change():
    """Shared: views of the env's read-only arrays. Copied: a read-only view of writeable
    memory a wrapper adds (np.broadcast_to), and the env's views once their owner has
    been made writeable again (numpy allows it for the owner itself)."""
    info = _info("residual")
    src = np.arange(3.0)
    info["broadcast"] = np.broadcast_to(src, (2, 3))  # read-only, its memory is not
    c = copy.deepcopy(info)
    assert c["xi"] is info["xi"] and c["full_obs"] is info["full_obs"]
    assert not np.shares_memory(c["broadcast"], src)
    src[:] = 7.0
    np.testing.assert_array_equal(c["broadcast"], np.broadcast_to(np.arange(3.0), (2, 3)))
    owner = info["full_obs"].base
    before = np.array(info["full_obs"])
    owner.setflags(write=True)  # deliberately: the earlier copy c shares what changes now
    c2 = copy.deepcopy(info)
    for k in ("xi", "zeta", "tau", "full_obs"):
        assert not np.shares_memory(c2[k], info[k]), k
    owner[...] = -1.0
    np.testing.assert_array_equal(c2["full_obs"], before)  # the copy kept its values


SEALED_CASES = {
    **{m: (*MODES[m], "array") for m in MODES},
    "general-path": (TRK, {"action_mode": "residual", "controller": "invdyn+ifc"}, "list"),
    "sensors": (REG, {"obs_noise": 0.01, "force_noise": 0.5}, "array"),
    "field": ("owmr_gym/TrackingField-v0", {}, "array"),
}


def _case_info(case: str) -> StepInfo:
    env_id, kw, kind = SEALED_CASES[case]
    env = gym.make(env_id, **kw)
    env.reset(seed=2)
    a = np.random.default_rng(2).uniform(-1, 1, env.action_space.shape).astype(np.float32)
    info = env.step(a.tolist() if kind == "list" else a)[4]
    assert type(info) is StepInfo
    return info


@pytest.mark.parametrize("case", sorted(SEALED_CASES))
def test_the_envs_info_records_its_values_and_their_owners(case):
    """The contract of StepInfo's fast deepcopy: the env records the values it put in the
    info, in order, and every array among them is one of the recorded read-only owners
    or a view of one (so checking the owners' flags shows that all of them are
    immutable), on the fused and the general path, with sensors and on a field env."""
    info = _case_info(case)
    assert all(x is y for x, y in zip(info._values, info.values(), strict=True))
    assert len(info._values) == len(info)
    owners = info._owners
    for k, v in info.items():
        if isinstance(v, np.ndarray):
            assert any(v is o or v.base is o for o in owners), k
            assert not v.flags.writeable, k
        else:
            assert type(v) in (float, int, bool, str), (k, type(v))
    assert not any(o.flags.writeable for o in owners)


def _slow(info: StepInfo) -> StepInfo:
    """The same info without its record of values: its deepcopy takes the item loop."""
    plain = StepInfo(info)
    plain._owners = info._owners
    return plain


@pytest.mark.parametrize(
    "change", ["none", "added", "replaced", "deleted", "reinserted", "owner-writeable"]
)
def test_the_fast_deepcopy_is_the_item_loops_copy(change):
    """Whatever a wrapper did to the info, the fast path shares and copies exactly what
    the item loop does (and so, by the tests above, what the generic deepcopy would
    need): untouched, an entry added (DummyVecEnv's TimeLimit.truncated, an array), an
    env entry replaced by a writeable array, deleted, deleted and put back at the end,
    or an owner made writeable again (then nothing of the env's may be shared)."""
    info = _info("residual")
    if change == "added":
        info["TimeLimit.truncated"] = False
        info["terminal_observation"] = np.zeros(25, np.float32)
    elif change == "replaced":
        info["xi"] = np.arange(3.0)
    elif change == "deleted":
        del info["f_cs"]
    elif change == "reinserted":
        info["f_cs"] = info.pop("f_cs")
    elif change == "owner-writeable":
        info["full_obs"].base.setflags(write=True)
    fast, slow = copy.deepcopy(info), copy.deepcopy(_slow(info))
    assert list(fast) == list(slow) == list(info)
    for k, v in info.items():
        assert (fast[k] is v) == (slow[k] is v), k
        _same(fast[k], slow[k], k)
        if isinstance(v, np.ndarray) and fast[k] is not v:
            assert not np.shares_memory(fast[k], v), k
    if change == "owner-writeable":
        assert fast["xi"] is not info["xi"] and fast["full_obs"] is not info["full_obs"]
    elif change == "replaced":
        assert fast["xi"] is not info["xi"] and fast["zeta"] is info["zeta"]
    else:
        assert all(fast[k] is info[k] for k in ENV_ARRAYS if k in info)
    _mutate_all(fast)  # and the copy stays independent
    _same(dict(slow), dict(copy.deepcopy(_slow(info))), "original after mutating the copy")
