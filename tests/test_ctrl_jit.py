"""The compiled control laws (owmr_gym._ctrl_jit via owmr_gym.control_law) against the
numpy controllers of baselines, their reference: every law and variant, batched and for
one robot, with the integrators carried over several steps and reset by episode_start."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import baselines
from baselines import IFCGains, InverseDynamics, InverseDynamicsGains, PDPlus, PDPlusGains
from owmr_gym import RobotParams, controllers
from owmr_gym.control_law import Law, LawSpec, evaluate
from owmr_gym.kinematics import zeta_dot

pytest.importorskip("numba")

P = RobotParams()
#: the eq. (7) estimate agrees to eps * cond(A A^T) (~1e-11, the compact plant's kernel
#: against the numpy reference: owmr_gym/_jit.py); every other law to 1e-12
RTOL, RTOL_EST = 1e-12, 1e-9


def _fo(rng, N, p=P):
    """N plausible full observations (15 + 9n): zeta' = Jbar xi' as the plant gives."""
    xi = rng.uniform(-1.5, 1.5, (N, 3))
    zeta = rng.uniform(-np.pi, np.pi, (N, 2 * p.n))
    xd = rng.uniform(-0.5, 0.5, (N, 3))
    f = rng.uniform(-5, 5, (N, 3 * p.n))
    tau = rng.uniform(-2, 2, (N, 2 * p.n))
    ref = rng.uniform(-1, 1, (N, 9))
    ref[:, 2] += rng.choice([-2 * np.pi, 0.0, 2 * np.pi], N)  # wrap the theta error
    return np.concatenate([xi, zeta, xd, zeta_dot(xi, zeta, xd, p), f, tau, ref], axis=1)


def _named(name, task):
    return lambda N: controllers.make(name, task=task, dt=0.01)


CASES = {
    "pdplus": lambda N: PDPlus(),
    "invdyn": lambda N: InverseDynamics(),
    "pdplus+ifc": _named("pdplus+ifc", "regulation"),
    "invdyn+ifc": _named("invdyn+ifc", "tracking"),
    "pdplus+ifc-est": _named("pdplus+ifc-est", "regulation"),
    "invdyn+ifc-est": _named("invdyn+ifc-est", "tracking"),
    "pdplus+ifc-dec": _named("pdplus+ifc-dec", "regulation"),
    "invdyn+ifc-dec": _named("invdyn+ifc-dec", "tracking"),
    "controllable": lambda N: PDPlus(ifc=IFCGains(integral_subspace="controllable")),
    "null torque": lambda N: InverseDynamics(ifc=IFCGains(torque_subspace="null")),
    "est+dec": lambda N: PDPlus(
        ifc=IFCGains(integral_subspace="controllable", torque_subspace="null"),
        force_source="estimated",
    ),
    "row_scale": lambda N: InverseDynamics(
        ifc=IFCGains.tracking(row_scale=tuple(np.linspace(0.0, 2.0, N)))
    ),
    "no wrap": lambda N: PDPlus(wrap_angle=False, ifc=IFCGains()),
    "gains": lambda N: InverseDynamics(
        gains=InverseDynamicsGains(Kp=(1, 2, 3), Kd=0.7, Ki=(0.1, 0, 0.3)), dt=0.02
    ),
    "pd gains": lambda N: PDPlus(gains=PDPlusGains(Kp=3.0, Kd=(1, 2, 0.5), G=np.arange(6.0))),
    "model mismatch": lambda N: InverseDynamics(
        params=RobotParams(m0=75.0, I_wb=0.2, r=0.11), ifc=IFCGains(), force_source="estimated"
    ),
    "pdplus@tuned": _named("pdplus@tuned", "regulation"),
    "invdyn+ifc@tuned": _named("invdyn+ifc@tuned", "tracking"),
    "pdplus+ifc@tuned": _named("pdplus+ifc@tuned", "regulation"),
}


def _rtol(ctrl):
    return RTOL_EST if ctrl.force_source == "estimated" else RTOL


def _close(x, y, rtol, what):
    scale = max(np.abs(y).max(), 1e-300)
    np.testing.assert_allclose(x, y, rtol=0, atol=rtol * scale, err_msg=what)


@pytest.mark.parametrize("case", list(CASES))
def test_compiled_law_equals_the_numpy_controller_on_a_batch(case):
    """Five steps of a batch of 16 with the integrators carried, some rows restarting
    (episode_start) on each step: torques and integrators equal to 1e-12."""
    N = 16
    ctrl = CASES[case](N)
    spec = ctrl.law()
    assert isinstance(spec, LawSpec) and spec.width == ctrl.state_size
    rng = np.random.default_rng(abs(hash(case)) % 2**32)
    state = rng.normal(0, 0.5, (N, spec.width))
    for k in range(5):
        fo = _fo(rng, N, ctrl.params)
        es = rng.uniform(size=N) < 0.25
        tau_np, s_np = ctrl.predict(fo, state=state, episode_start=es)
        tau_jit, s_jit = evaluate(spec, fo, state, ctrl.dt, es)
        _close(tau_jit, tau_np, _rtol(ctrl), f"{case} step {k}: tau")
        if spec.width:
            _close(s_jit, s_np, _rtol(ctrl), f"{case} step {k}: integrators")
        assert np.abs(tau_np).max() > 0.0
        state = s_np


@pytest.mark.parametrize("case", ["invdyn+ifc", "pdplus+ifc-dec", "invdyn+ifc-est", "pdplus"])
def test_compiled_law_equals_the_numpy_controller_for_one_robot(case):
    """Unbatched: the controller's own __call__ (its internal integrators, reset() first)
    step after step against the compiled law on a batch of one."""
    ctrl = CASES[case](1)
    ctrl.reset()
    spec = ctrl.law()
    rng = np.random.default_rng(3)
    state = np.zeros((1, spec.width))
    for k in range(8):
        fo = _fo(rng, 1)[0]
        tau_np = ctrl(fo, ctrl.dt)
        tau_jit, state = evaluate(spec, fo[None], state, ctrl.dt)
        _close(tau_jit[0], tau_np, _rtol(ctrl), f"{case} step {k}")
        if spec.width:
            packed = np.concatenate([ctrl.integrators[k2] for k2 in ctrl.integrator_sizes])
            _close(state[0], packed, _rtol(ctrl), f"{case} step {k}: integrators")


def test_the_packed_state_is_the_controllers_integrators_in_order():
    """predict(state=...) on the packed layout gives what the controller's own integrators
    give, and leaves them alone."""
    rng = np.random.default_rng(5)
    a, b = InverseDynamics(ifc=IFCGains()), InverseDynamics(ifc=IFCGains())
    assert list(a.integrator_sizes) == ["xi_e", "f_cs"] and a.state_size == 3 + 9
    assert a.law().sizes == a.integrator_sizes
    state = np.zeros((4, a.state_size))
    for _ in range(3):
        fo = _fo(rng, 4)
        t1, _ = a.predict(fo)
        t2, state = b.predict(fo, state=state)
        np.testing.assert_array_equal(t1, t2)
    ints = a.integrators
    np.testing.assert_array_equal(state, np.concatenate([ints["xi_e"], ints["f_cs"]], -1))
    assert np.all(b.integrators["f_cs"] == 0.0)  # b's own state was never touched
    with pytest.raises(ValueError, match="packed integrators"):
        b.predict(fo, state=np.zeros((4, 5)))


def test_episode_start_rows_start_from_zero_integrators():
    """A row flagged episode_start gives the torque of a fresh controller, whatever its
    integrators held; the other rows keep theirs."""
    ctrl = InverseDynamics(ifc=IFCGains.tracking())
    spec = ctrl.law()
    rng = np.random.default_rng(7)
    fo = _fo(rng, 6)
    state = rng.normal(0, 3, (6, spec.width))
    es = np.array([1, 0, 1, 0, 0, 1], bool)
    tau, new = evaluate(spec, fo, state, 0.01, es)
    fresh, fresh_new = evaluate(spec, fo, np.zeros_like(state), 0.01)
    np.testing.assert_array_equal(tau[es], fresh[es])
    np.testing.assert_array_equal(new[es], fresh_new[es])
    assert np.abs(tau[~es] - fresh[~es]).min() > 1e-6


def test_only_the_reference_classes_have_a_law():
    """A subclass may change the law: it keeps the numpy path (law() is None), and so do
    the null-space allocation and user objects."""

    class Tweaked(PDPlus):
        def _motion(self, fo, dt, ints):
            tau, new = super()._motion(fo, dt, ints)
            return 2 * tau, new

    assert Tweaked().law() is None
    nsa = controllers.make("pdplus+nsa", task="regulation", dt=0.01)
    assert getattr(nsa, "law", lambda: None)() is None
    assert PDPlus().law().law is Law.PDPLUS and InverseDynamics().law().law is Law.INVDYN
    assert isinstance(baselines.PDPlus(ifc=IFCGains()).law().omega, np.ndarray)


def test_a_law_is_a_snapshot_and_checks_its_input():
    ctrl = PDPlus(ifc=IFCGains(row_scale=(1.0, 0.5)))
    spec = ctrl.law()
    assert spec.rows == 2 and spec.omega.shape == (2, 9)
    fo = _fo(np.random.default_rng(0), 3)
    with pytest.raises(ValueError, match="one Omega per robot"):
        evaluate(spec, fo, np.zeros((3, 9)), 0.01)
    with pytest.raises(ValueError, match="state must have shape"):
        evaluate(spec, fo[:2], np.zeros((2, 3)), 0.01)
    with pytest.raises(ValueError, match="fo must have shape"):
        evaluate(spec, fo[:, :10], np.zeros((3, 9)), 0.01)
    with pytest.raises(ValueError, match="gains"):
        replace(spec, gains=np.zeros(3))
    with pytest.raises(ValueError, match="force_source"):
        replace(spec, force_source="guessed")


def test_non_finite_results_are_returned_as_they_are():
    ctrl = InverseDynamics(ifc=IFCGains())
    fo = _fo(np.random.default_rng(1), 2)
    state = np.zeros((2, ctrl.state_size))
    state[1, 0] = np.inf
    tau, _ = evaluate(ctrl.law(), fo, state, 0.01)
    assert np.isfinite(tau[0]).all() and not np.isfinite(tau[1]).all()


@pytest.mark.parametrize("name", ["invdyn+ifc", "invdyn+ifc-dec", "pdplus"])
def test_as_law_runs_the_compiled_law_in_simulate(name):
    """simulate() with the compiled law (as_law's default where numba runs) follows the
    numpy law's closed loop (compiled=False) to 1e-9 over 1.5 s."""
    from owmr_gym import simulate
    from owmr_gym.scenarios import tracking_start

    ctrl = controllers.make(name, task="tracking", dt=0.01)
    runs = [
        simulate(ctrl.as_law(compiled=c), tracking_start(P), 1.5, P, dt=0.01, substeps=1)
        for c in (True, False)
    ]
    _close(runs[0].xi, runs[1].xi, RTOL_EST, "xi")
    _close(runs[0].tau, runs[1].tau, RTOL_EST, "tau")
    with pytest.raises(ValueError, match="no compiled law"):
        type("Sub", (PDPlus,), {})().as_law(compiled=True)


@pytest.mark.parametrize("case", [c for c in CASES if c != "row_scale"])
def test_a_row_of_a_batch_is_the_row_alone_bit_for_bit(case):
    """The law's work space is reused from row to row (law_scratch, once per batch): every
    row of a batch, computed after the others, is the same bits as that row computed
    alone, and a batch in reverse order gives the reversed results."""
    N = 9
    ctrl = CASES[case](N)
    spec = ctrl.law()
    rng = np.random.default_rng(7)
    fo = _fo(rng, N, ctrl.params)
    state = rng.normal(0, 0.5, (N, spec.width))
    es = np.arange(N) % 4 == 1
    tau, new = evaluate(spec, fo, state, ctrl.dt, es)
    assert np.isfinite(tau).all() and np.abs(tau).max() > 0.0
    for j in range(N):
        t1, n1 = evaluate(spec, fo[j : j + 1], state[j : j + 1], ctrl.dt, es[j : j + 1])
        np.testing.assert_array_equal(t1[0], tau[j], err_msg=f"{case} row {j}: tau")
        np.testing.assert_array_equal(n1[0], new[j], err_msg=f"{case} row {j}: integrators")
    tr, nr = evaluate(spec, fo[::-1], state[::-1], ctrl.dt, es[::-1])
    np.testing.assert_array_equal(tr, tau[::-1])
    np.testing.assert_array_equal(nr, new[::-1])
