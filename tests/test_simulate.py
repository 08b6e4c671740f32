"""Closed-loop simulate(): shapes, the measurement timing convention, energy balance,
errors, batching and determinism."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from conftest import random_states

from baselines.demo import pd_law
from owmr_gym import Measurement, RobotParams, forward_dynamics, kinetic_energy, simulate
from owmr_gym.scenarios import regulation_start, tracking_start


def _recording(law):
    """Wrap a law so that every Measurement it receives is kept."""
    seen: list[Measurement] = []

    def wrapped(m: Measurement):
        seen.append(m)
        return law(m)

    return wrapped, seen


@pytest.mark.parametrize("batch", [(), (4,), (2, 3)])
def test_shapes(params, rng, batch):
    p = params
    s0 = regulation_start(p) if batch == () else random_states(rng, p, batch)
    tr = simulate(pd_law(p), s0, 0.2, p, dt=0.01)
    T = 20
    assert tr.t.shape == (T + 1,)
    np.testing.assert_allclose(tr.t, np.arange(T + 1) * 0.01, atol=1e-15)
    assert tr.state.shape == (T + 1, *batch, 12)
    assert tr.tau.shape == (T, *batch, 6)
    assert tr.f.shape == tr.f_cs.shape == (T, *batch, 9)
    assert tr.energy_index.shape == tr.work.shape == (T, *batch)
    assert tr.kinetic_energy.shape == (T + 1, *batch)
    assert tr.xi.shape == tr.xi_dot.shape == (T + 1, *batch, 3)
    assert tr.zeta.shape == (T + 1, *batch, 6)
    assert tr.f_cs_norm.shape == (T, *batch)
    np.testing.assert_array_equal(tr.state[0], s0)
    # eq. (21) and the recorded kinetic energy are what they claim to be
    np.testing.assert_allclose(tr.energy_index, np.sum(tr.tau**2, axis=-1), rtol=1e-14)
    np.testing.assert_allclose(tr.kinetic_energy, kinetic_energy(tr.state, p), rtol=1e-13)
    np.testing.assert_allclose(tr.f_cs_norm, np.linalg.norm(tr.f_cs, axis=-1), rtol=1e-14)


@pytest.mark.parametrize("disturbance", ["none", "deadzone"])
def test_measurement_timing(params, disturbance):
    """At step k the law sees s_k and f(s_k, tau_{k-1}) (tau_{-1} = 0); the f recorded at
    step k is f(s_{k+1}, tau_k), i.e. exactly what the law receives at step k + 1."""
    p = params
    law, seen = _recording(pd_law(p))
    tr = simulate(law, tracking_start(p), 0.1, p, dt=0.01, disturbance=disturbance)
    T = 10
    assert len(seen) == T
    for k, m in enumerate(seen):
        assert m.t == pytest.approx(k * 0.01) and m.dt == 0.01
        np.testing.assert_array_equal(m.state, tr.state[k])
        np.testing.assert_array_equal(m.xi, tr.state[k][:3])
        np.testing.assert_array_equal(m.xi_dot, tr.state[k][-3:])
        prev = np.zeros(6) if k == 0 else tr.tau[k - 1]
        np.testing.assert_array_equal(m.tau_prev, prev)
        out = forward_dynamics(tr.state[k], prev, p, disturbance=disturbance)
        np.testing.assert_allclose(m.f, out.f, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(m.zeta_dot, out.zeta_dot, rtol=1e-12, atol=1e-12)
        if k >= 1:
            np.testing.assert_array_equal(m.f, tr.f[k - 1])
            np.testing.assert_array_equal(m.f_cs, tr.f_cs[k - 1])
    # the last recorded force is f(s_T, tau_{T-1})
    out = forward_dynamics(tr.state[T], tr.tau[T - 1], p, disturbance=disturbance)
    np.testing.assert_allclose(tr.f[T - 1], out.f, rtol=1e-10, atol=1e-10)
    assert np.max(np.abs(tr.f)) > 0.1  # non-trivial forces


def test_energy_balance_full_plant(params):
    """K(T) - K(0) = sum of the per-step net motor work, on the full plant, dead zone on."""
    p = params
    tr = simulate(pd_law(p), regulation_start(p), 2.0, p, dt=0.01, disturbance="deadzone")
    assert tr.energy_balance() < 1e-6
    assert np.max(tr.kinetic_energy) > 1e-3  # the robot moved


def test_energy_balance_exposes_compact_plant(params):
    """From the notes' free-rolling start the compact plant's balance is far off, the full
    plant's is not (same loop, same law)."""
    from owmr_gym import make_state

    p = params
    s0 = make_state([0.0, 0.0, 0.3], [0.0, 0.2, 0.0, -0.4, 0.0, 1.0], [0.5, -0.2, 0.3], p)

    def zero(m):
        return np.zeros(6)

    full = simulate(zero, s0, 0.5, p, dt=0.01, substeps=10, plant="full")
    compact = simulate(zero, s0, 0.5, p, dt=0.01, substeps=10, plant="compact")
    assert full.energy_balance() < 1e-6
    assert compact.energy_balance() > 0.1


def test_zero_duration(params):
    tr = simulate(pd_law(params), regulation_start(params), 0.0, params)
    assert tr.state.shape == (1, 12) and tr.tau.shape == (0, 6)
    assert tr.energy_balance() == 0.0


@pytest.mark.parametrize("duration", [0.015, 0.1001, 1.0 / 3.0])
def test_duration_not_a_multiple_of_dt(params, duration):
    with pytest.raises(ValueError, match=r"must be a whole number of control periods dt"):
        simulate(pd_law(params), regulation_start(params), duration, params, dt=0.01)


@pytest.mark.parametrize(
    "kwargs, msg",
    [
        ({"duration": -1.0}, r"duration must be finite and >= 0"),
        ({"duration": math.nan}, r"duration must be finite and >= 0"),
        ({"dt": 0.0}, r"dt \(control period\) must be finite and > 0"),
        ({"plant": "ideal"}, r"unknown plant 'ideal'"),
        ({"disturbance": "x"}, r"unknown disturbance 'x'"),
        ({"substeps": 0}, r"substeps must be an integer >= 1"),
    ],
)
def test_bad_arguments(params, kwargs, msg):
    args = {"duration": 0.1, **kwargs}
    s0 = regulation_start(params)
    keep = s0.copy()
    with pytest.raises(ValueError, match=msg):
        simulate(pd_law(params), s0, args.pop("duration"), params, **args)
    np.testing.assert_array_equal(s0, keep)


def test_bad_initial_state(params):
    s0 = regulation_start(params)
    s0[5] = math.nan
    with pytest.raises(ValueError, match="state0 must be finite"):
        simulate(pd_law(params), s0, 0.1, params)
    with pytest.raises(ValueError, match=r"state0 must have shape \(\.\.\., 12\)"):
        simulate(pd_law(params), np.zeros(9), 0.1, params)


@pytest.mark.parametrize(
    "bad, msg",
    [
        (lambda m: np.full(6, math.nan), "must be finite"),
        (lambda m: np.full(6, math.inf), "must be finite"),
        (lambda m: np.zeros(5), r"must have shape \(\.\.\., 6\)"),
        (lambda m: np.zeros((2, 6)), r"must broadcast to shape \(6,\) .*got shape \(2, 6\)"),
        (lambda m: "torque", "numeric array"),
    ],
)
def test_law_returning_bad_torque_names_the_time(params, bad, msg):
    """A law that goes bad at t = 0.03 s: ValueError naming the time and the problem."""
    law = pd_law(params)

    def flaky(m):
        return bad(m) if m.t > 0.025 else law(m)

    s0 = regulation_start(params)
    keep = s0.copy()
    with pytest.raises(ValueError, match=r"torque returned by the law at t = 0\.03 s") as exc:
        simulate(flaky, s0, 0.1, params, dt=0.01)
    assert re.search(msg, str(exc.value)), str(exc.value)
    np.testing.assert_array_equal(s0, keep)


def test_batch_equals_single_runs(params, rng):
    p = params
    s0 = random_states(rng, p, 3, speed=0.2)
    batch = simulate(pd_law(p), s0, 0.3, p, dt=0.01, disturbance="deadzone")
    for i in range(3):
        single = simulate(pd_law(p), s0[i], 0.3, p, dt=0.01, disturbance="deadzone")
        for name in ("state", "tau", "f", "f_cs", "energy_index", "kinetic_energy", "work"):
            np.testing.assert_allclose(
                getattr(batch, name)[:, i],
                getattr(single, name),
                rtol=1e-10,
                atol=1e-10,
                err_msg=name,
            )


def test_same_inputs_same_trajectory_bit_for_bit(params):
    p = params
    runs = [
        simulate(pd_law(p), tracking_start(p), 0.5, p, dt=0.01, substeps=2, disturbance="deadzone")
        for _ in range(2)
    ]
    for name in ("state", "tau", "f", "f_cs", "energy_index", "kinetic_energy", "work"):
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name))


def test_works_for_other_wheel_counts(rng):
    for n in (4, 6):
        p = RobotParams(n=n)
        s0 = random_states(rng, p, 2, speed=0.3)
        tr = simulate(pd_law(p), s0, 0.2, p, dt=0.01, substeps=5)
        assert tr.state.shape == (21, 2, 2 * n + 6) and tr.f.shape == (20, 2, 3 * n)
        assert tr.energy_balance() < 1e-6


@pytest.mark.parametrize("plant, rtol", [("full", 1e-12), ("compact", 1e-9)])
def test_backend_argument_selects_the_plant_implementation(plant, rtol):
    """simulate(backend=...) reaches plant_step/forward_dynamics: the numba and numpy
    runs agree (full: the fast path's 1e-12; compact: its Cholesky solve, eps * cond)."""
    pytest.importorskip("numba")
    p = RobotParams()
    runs = {
        be: simulate(pd_law(p), regulation_start(p), 2.0, p, plant=plant, backend=be)
        for be in ("numpy", "numba")
    }
    a, b = runs["numpy"], runs["numba"]
    np.testing.assert_allclose(b.state, a.state, rtol=rtol, atol=rtol)
    np.testing.assert_allclose(b.f_cs, a.f_cs, rtol=rtol, atol=rtol * np.abs(a.f_cs).max())
    with pytest.raises(ValueError, match="backend"):
        simulate(pd_law(p), regulation_start(p), 0.1, p, backend="fortran")
