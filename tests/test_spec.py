"""owmr_gym._spec: the plant options (PlantSpec), the kernel codes, layouts and bounds.

The spec and the keyword form of the plant functions give identical results; the codes
the dispatch sends are the ones the kernels test; the kernel arguments PlantStepper
exposes drive the plant kernel to the stepper's own result; tolerances float64 cannot
deliver are refused with a clear error (issue 16, item 5)."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401  (registers the ids)
from baselines.demo import pd_law
from owmr_gym import RobotParams, control_step, plant_step, simulate
from owmr_gym import backend as bk
from owmr_gym._spec import (
    DISTURBANCES,
    METHODS,
    MIN_ATOL,
    MIN_RTOL,
    PLANTS,
    Disturbance,
    Method,
    Plant,
    PlantSpec,
    Status,
    eval_row_offsets,
    step_row_offsets,
)
from owmr_gym.checks import check_int
from owmr_gym.integrate import ATOL_PER_RTOL, DEFAULT_RTOL, PlantStepper
from owmr_gym.scenarios import regulation_start

HAVE_NUMBA = bk.numba_available()
BACKENDS = [
    "numpy",
    pytest.param("numba", marks=pytest.mark.skipif(not HAVE_NUMBA, reason="numba")),
]
FIELDS = ("state", "work", "f", "f_cs", "zeta_dot", "tau_d")


def _inputs(p, batch=(), seed=0):
    rng = np.random.default_rng(seed)
    s = np.concatenate(
        [
            rng.uniform(-2, 2, (*batch, 3)),
            rng.uniform(-3, 3, (*batch, 2 * p.n)),
            rng.normal(0.0, 0.6, (*batch, 3)),
        ],
        axis=-1,
    )
    return s, rng.normal(0.0, 1.0, (*batch, 2 * p.n))


def test_codes_are_one_enum_per_choice():
    assert PLANTS == ("full", "compact")
    assert DISTURBANCES == ("none", "deadzone", "eq20-literal")
    assert METHODS == ("rk4", "dop853")
    assert [Disturbance.code(d) for d in DISTURBANCES] == [0, 1, 2]
    spec = PlantSpec(dt=0.02, plant="compact", disturbance="eq20-literal", method="dop853")
    assert spec.codes == (Plant.COMPACT, Disturbance.EQ20_LITERAL, Method.DOP853)
    if HAVE_NUMBA:  # the kernels test the same numbers
        from owmr_gym import _jit

        assert (_jit.RK4, _jit.DOP853, _jit.FULL) == (Method.RK4, Method.DOP853, Plant.FULL)
        assert (_jit.NO_DIST, _jit.DEADZONE) == (Disturbance.NONE, Disturbance.DEADZONE)
        assert (_jit.OK, _jit.MAX_STEPS) == (Status.OK, Status.MAX_STEPS)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba")
@pytest.mark.parametrize("n", [3, 4, 6])
def test_row_layouts_are_one_function_in_both_languages(n):
    from owmr_gym import _jit

    assert _jit._step_offsets(n) == step_row_offsets(n)
    assert _jit._eval_offsets(n) == eval_row_offsets(n)
    S = 2 * n + 6
    assert step_row_offsets(n)[-1] == S + 10 * n + 1
    assert eval_row_offsets(n)[-1] == S + 16 * n


def test_spec_validates_and_resolves():
    spec = PlantSpec(dt=0.02, substeps=np.int64(4), method="dop853")
    assert spec.substeps == 4 and type(spec.substeps) is int
    assert spec.atol == ATOL_PER_RTOL * DEFAULT_RTOL and spec.h == 0.005
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.dt = 0.01  # type: ignore[misc]
    bad = [
        ({"dt": 0.0}, r"dt \(control period\) must be finite and > 0"),
        ({"dt": 0.02, "substeps": 2.0}, r"substeps must be an integer >= 1, got 2.0"),
        ({"dt": 0.02, "substeps": True}, r"substeps must be an integer >= 1, got True"),
        ({"dt": 0.02, "plant": "rigid"}, r"unknown plant 'rigid'; allowed: 'full', 'compact'"),
        ({"dt": 0.02, "method": "euler"}, r"unknown method 'euler'"),
        ({"dt": 0.02, "max_steps": 0}, r"max_steps must be an integer >= 1, got 0"),
    ]
    for kw, msg in bad:
        with pytest.raises(ValueError, match=msg):
            PlantSpec(**kw)
    with pytest.raises(TypeError):
        PlantSpec(0.02)  # type: ignore[misc]  (keyword-only)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("method", METHODS)
def test_spec_and_keyword_forms_are_identical(backend, method):
    p = RobotParams()
    s, tau = _inputs(p, (5,), seed=3)
    kw = {"method": method, "rtol": 1e-8}
    spec = PlantSpec(dt=0.02, substeps=3, disturbance="deadzone", **kw)
    a = plant_step(s, tau, p, 0.02, 3, "full", "deadzone", backend=backend, **kw)
    b = plant_step(s, tau, p, spec, backend=backend)
    c = PlantStepper(p, spec, backend=backend)(s, tau)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), name)
        np.testing.assert_array_equal(getattr(c, name), getattr(a, name), name)
    np.testing.assert_array_equal(control_step(s, tau, p, spec, backend=backend), a.state)
    with pytest.raises(ValueError, match="either as a PlantSpec or as keywords"):
        plant_step(s, tau, p, spec, 3, backend=backend)
    with pytest.raises(ValueError, match="either as a PlantSpec or as keywords"):
        PlantStepper(p, spec, rtol=1e-9)


def test_simulate_takes_a_spec():
    p = RobotParams()
    law, s0 = pd_law(p), regulation_start(p)
    spec = PlantSpec(dt=0.02, substeps=2, method="rk4", disturbance="deadzone")
    a = simulate(law, s0, 0.4, p, dt=0.02, substeps=2, method="rk4", disturbance="deadzone")
    b = simulate(law, s0, 0.4, p, spec=spec)
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.f, b.f)
    with pytest.raises(ValueError, match="either as spec= or as keywords"):
        simulate(law, s0, 0.4, p, spec=spec, method="rk4")


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba")
def test_kernel_args_drive_the_kernel_to_the_steppers_result():
    """The contract the env's fused step relies on: PlantStepper.kernel_args() in the
    documented order, passed to the plant kernel, gives the stepper's own numbers."""
    from owmr_gym import _jit

    p = RobotParams(n=4)
    s, tau = _inputs(p, (3,), seed=5)
    for method in METHODS:
        st = PlantStepper(p, 0.02, 4, "full", "deadzone", backend="numba", method=method)
        prm, fpar, ipar = st.kernel_args()
        assert fpar.dtype == np.float64 and ipar.dtype == np.int64
        assert fpar.shape == (4,) and ipar.shape == (5,)
        h, dt, rtol, atol = fpar
        substeps, dist, plant, mcode, max_steps = ipar
        out = np.empty((3, step_row_offsets(p.n)[-1]))
        cnt = np.zeros((3, 2), dtype=np.int64)
        status, _row = _jit.STEP_BATCH[plant](
            s, tau, prm, h, substeps, dist, True, mcode, dt, rtol, atol, max_steps, out, cnt
        )
        assert status == Status.OK
        ref = st(s, tau)
        state, work, f, f_cs, zd, tau_d = bk.split_step(out, p.n, True)
        for got, name in zip((state, work, f, f_cs, zd, tau_d), FIELDS, strict=True):
            np.testing.assert_array_equal(got, getattr(ref, name), name)
        fpar[:] = np.nan  # fresh arrays: the stepper is not changed through them
        np.testing.assert_array_equal(st(s, tau).state, ref.state)
    with pytest.raises(ValueError, match="needs the numba backend"):
        PlantStepper(p, 0.02, backend="numpy").kernel_args()


@pytest.mark.parametrize("backend", BACKENDS)
def test_tolerances_float64_cannot_deliver_are_refused(backend):
    """rtol = 1e-30 used to end every step in NumericalError blaming a blow-up."""
    p = RobotParams()
    s, tau = _inputs(p, seed=7)
    for rtol in (1e-30, 1e-16, MIN_RTOL * 0.99):
        with pytest.raises(ValueError, match=r"rtol .* below 2.22e-14 = 100 float64 eps"):
            plant_step(s, tau, p, 0.02, method="dop853", rtol=rtol, backend=backend)
    with pytest.raises(ValueError, match=r"atol .* below 2.23e-308"):
        plant_step(s, tau, p, 0.02, method="dop853", atol=MIN_ATOL / 4, backend=backend)
    with pytest.raises(ValueError, match=r"rtol .* below 2.22e-14"):
        gym.make("owmr_gym/Regulation-v1", rtol=1e-30)
    # the bound itself works: a period at rtol = MIN_RTOL completes, close to rtol 1e-10
    tight = plant_step(s, tau, p, 0.02, method="dop853", rtol=MIN_RTOL, backend=backend)
    loose = plant_step(s, tau, p, 0.02, method="dop853", rtol=1e-10, backend=backend)
    assert np.all(np.isfinite(tight.state))
    np.testing.assert_allclose(tight.state, loose.state, rtol=1e-8, atol=1e-10)


def test_check_int():
    assert check_int(np.int32(3), "k") == 3
    for bad in (True, 2.0, "2", None, 0):
        with pytest.raises(ValueError, match=r"k must be an integer >= 1, got"):
            check_int(bad, "k")
    assert check_int(0, "seed", minimum=0) == 0
    assert math.isfinite(MIN_RTOL) and MIN_RTOL == 100 * np.finfo(float).eps
