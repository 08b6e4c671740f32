"""Per-robot parameters in the batched plant (issue 14, item 3): ``PlantStepper(s, tau,
params=RowParams(...))`` steps robot b with its own RobotParams in one batched call and
gives it exactly (bit for bit) the numbers of a stepper of its own, on both plants
(rigid, friction), both backends and both integrators; the env's ``randomize`` uses it."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401 (registers the envs)
from owmr_gym import RobotParams
from owmr_gym.backend import numba_available
from owmr_gym.contact import to_friction_state
from owmr_gym.envs import OWMRVectorEnv
from owmr_gym.integrate import PlantStepper
from owmr_gym.params import RowParams
from owmr_gym.tasks import TASKS

BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not numba_available(), reason="numba missing"))]  # fmt: skip
P0 = RobotParams()
FIELDS = ("state", "work", "f", "f_cs", "zeta_dot", "tau_d", "slip_work", "slip_speed")


def _robots(B, seed=0):
    """B distinct robots around Table I (every randomizable field moved)."""
    rng = np.random.default_rng(seed)
    return [
        replace(
            P0,
            m0=rng.uniform(48, 72),
            I0=rng.uniform(0.24, 0.36),
            r=rng.uniform(0.09, 0.11),
            d=rng.uniform(0.012, 0.018),
            mu=rng.uniform(0.15, 0.8),
            tau_Lr=rng.uniform(0.0, 0.04),
            I_wb=rng.uniform(0.1, 0.2),
        )
        for _ in range(B)
    ]


def _inputs(B, contact, seed=1):
    rng = np.random.default_rng(seed)
    s = np.concatenate(
        [rng.normal(size=(B, 3)), rng.uniform(-3, 3, (B, 6)), rng.normal(scale=0.4, size=(B, 3))],
        axis=1,
    )
    if contact == "friction":  # moving, slightly off the no-slip rates: the wheels slip
        s = to_friction_state(s, P0) + np.concatenate(
            [np.zeros((B, 12)), rng.normal(scale=0.5, size=(B, 6))], axis=1
        )
    return s, rng.uniform(-3, 3, (B, 6))


def _assert_rows_equal(r, singles):
    for name in FIELDS:
        a = getattr(r, name)
        if a is None:
            assert getattr(singles[0], name) is None, name
            continue
        for b, rb in enumerate(singles):
            np.testing.assert_array_equal(a[b], getattr(rb, name)[0], err_msg=f"{name}, robot {b}")


CASES = [("rigid", "rk4", 4), ("rigid", "dop853", 1), ("friction", "dop853", 1),
         ("friction", "rk4", 40)]  # fmt: skip


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(("contact", "method", "substeps"), CASES)
def test_batched_per_robot_params_equal_a_stepper_per_robot(backend, contact, method, substeps):
    B = 5
    robots = _robots(B)
    s, tau = _inputs(B, contact)
    kw = dict(method=method, contact=contact, disturbance="deadzone", backend=backend)
    r = PlantStepper(P0, 0.02, substeps, **kw)(s, tau, RowParams(robots))
    singles = [
        PlantStepper(q, 0.02, substeps, **kw)(s[b : b + 1], tau[b : b + 1])
        for b, q in enumerate(robots)
    ]
    _assert_rows_equal(r, singles)
    other = PlantStepper(P0, 0.02, substeps, **kw)(s, tau)  # the params really are used
    assert not np.array_equal(r.state, other.state)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("contact", ["rigid", "friction"])
def test_shared_params_rows_equal_the_shared_stepper(backend, contact):
    """Robots sharing one RobotParams (the numpy path batches them as one group)."""
    B = 4
    q1, q2 = _robots(2, seed=3)
    rows = RowParams([q1, q2, q1, q1])
    s, tau = _inputs(B, contact, seed=4)
    st = PlantStepper(P0, 0.02, 1, method="dop853", contact=contact, backend=backend)
    r = st(s, tau, rows)
    for q, idx in ((q1, [0, 2, 3]), (q2, [1])):
        ref = PlantStepper(q, 0.02, 1, method="dop853", contact=contact, backend=backend)(
            s[idx], tau[idx]
        )
        for name in ("state", "work", "f", "f_cs", "zeta_dot"):
            np.testing.assert_array_equal(getattr(r, name)[idx], getattr(ref, name), err_msg=name)


def test_row_params_take_and_with_rows_keep_the_packed_rows():
    robots = _robots(4)
    pack = lambda ps: np.stack([[q.m0, q.mu] for q in ps])  # noqa: E731
    rp = RowParams(robots)
    full = rp.packed(pack)
    assert rp.packed(pack) is full and not full.flags.writeable
    np.testing.assert_array_equal(rp.take([2, 0]).packed(pack), full[[2, 0]])
    new = _robots(1, seed=9)[0]
    rp2 = rp.with_rows([1], [new])
    assert rp2.params[1] is new and rp.params[1] is robots[1]
    np.testing.assert_array_equal(rp2.packed(pack), pack(rp2.params))
    assert [len(g[1]) for g in RowParams([robots[0], robots[1], robots[0]]).groups()] == [2, 1]


def test_row_params_bad_input():
    with pytest.raises(ValueError, match="non-empty sequence of RobotParams"):
        RowParams([])
    with pytest.raises(ValueError, match="same n"):
        RowParams([P0, replace(P0, n=4)])
    st = PlantStepper(P0, 0.02, 4)
    s, tau = _inputs(3, "rigid")
    with pytest.raises(ValueError, match="RowParams"):
        st(s, tau, [P0, P0, P0])
    with pytest.raises(ValueError, match=r"B = 2 robots"):
        PlantStepper(P0, 0.02, 4, backend="numpy")(s, tau, RowParams([P0, P0]))
    with pytest.raises(ValueError, match="per-robot parameters"):
        st(s, tau, RowParams([P0, P0]))
    with pytest.raises(ValueError, match="n = 4 wheels"):
        st(s, tau, RowParams([replace(P0, n=4)] * 3))


RAND = {"m0": (48.0, 72.0), "I0": (0.24, 0.36), "mu": (0.15, 0.8), "r": (0.09, 0.11)}


@pytest.mark.parametrize(
    "kw",
    [
        {"randomize": RAND},
        {"randomize": RAND, "integrator": "dop853"},
        {"randomize": RAND, "contact": "friction"},
    ],
)
@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_randomized_vector_env_equals_single_envs_same_seeds(task, kw):
    """One batched plant call for all robots gives each the trajectory of its own env."""
    N, K = 4, 12
    venv = OWMRVectorEnv(task, N, **kw)
    singles = [gym.make(TASKS[task].env_id, **kw) for _ in range(N)]
    ov, _ = venv.reset(seed=7)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(ov[i], e.reset(seed=7 + i)[0])
    assert venv._core._rowp is not None and len(venv._core._rowp) == N
    rng = np.random.default_rng(2)
    for _ in range(K):
        a = rng.uniform(-1, 1, (N, venv.single_action_space.shape[0]))
        ov, rv, tv, _, iv = venv.step(a)
        for i, e in enumerate(singles):
            o, r, t, _, info = e.step(a[i])
            np.testing.assert_array_equal(ov[i], o)
            assert rv[i] == r and tv[i] == t
            for key in ("full_obs", "friction_utilisation", "kinetic_energy"):
                np.testing.assert_array_equal(iv[key][i], info[key], err_msg=key)


@pytest.mark.skipif(not numba_available(), reason="numba missing")
def test_parallel_per_robot_batches_equal_serial_and_report_a_blowup():
    from owmr_gym import backend as bk
    from owmr_gym.checks import NumericalError

    B = bk.PARALLEL_MIN_BATCH + 2
    robots = _robots(B, seed=5)
    s, tau = _inputs(B, "rigid", seed=6)
    st = PlantStepper(P0, 0.02, 4, backend="numba")
    serial = st(s, tau, RowParams(robots))
    old = bk.get_parallel()
    try:
        bk.set_parallel(True)
        par = st(s, tau, RowParams(robots))
        for name in ("state", "work", "f", "f_cs", "zeta_dot", "tau_d"):
            np.testing.assert_array_equal(getattr(par, name), getattr(serial, name), name)
        s[B - 2, -3:] = (2.0, -1.0, 3.0)
        with pytest.raises(NumericalError):
            PlantStepper(P0, 1.0, 1, backend="numba")(s, np.full_like(tau, 50.0), RowParams(robots))
    finally:
        bk.set_parallel(old)
    with pytest.raises(NumericalError):
        PlantStepper(P0, 1.0, 1, backend="numba")(s, np.full_like(tau, 50.0), RowParams(robots))
