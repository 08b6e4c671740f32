"""contact="friction" as a plant option (PlantSpec, plant_step, control_step, PlantStepper,
simulate): the same numbers as owmr_gym.contact_step.friction_step, the rigid default
unchanged, and clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from owmr_gym import RobotParams, control_step, plant_step, simulate
from owmr_gym._spec import PlantSpec
from owmr_gym.contact import to_friction_state
from owmr_gym.contact_step import friction_step
from owmr_gym.integrate import PlantStepper

DT = 0.02


def start(p):
    s = np.zeros(p.state_dim)
    s[4 : 3 + 2 * p.n : 2] = (0.2, -0.4, 1.0)
    s[3 + 2 * p.n :] = (0.3, -0.1, 0.2)
    return s


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_plant_step_is_friction_step(backend):
    p = RobotParams()
    sf = to_friction_state(start(p), p)
    tau = np.array([0.5, -0.2, 0.3, 0.1, -0.4, 0.2])
    ref = friction_step(sf, tau, p, DT, 4, "deadzone", backend=backend, method="dop853")
    spec = PlantSpec(dt=DT, substeps=4, disturbance="deadzone", method="dop853",
                     contact="friction")  # fmt: skip
    kw = {"disturbance": "deadzone", "method": "dop853", "contact": "friction"}
    keywords = plant_step(sf, tau, p, DT, 4, backend=backend, **kw)
    for r in (plant_step(sf, tau, p, spec, backend=backend), keywords,
              PlantStepper(p, spec, backend=backend)(sf, tau)):  # fmt: skip
        for k in ("state", "work", "f", "f_cs", "zeta_dot", "tau_d", "slip_work", "slip_speed"):
            np.testing.assert_array_equal(getattr(r, k), getattr(ref, k), err_msg=k)
    s_new, w = control_step(sf, tau, p, spec, return_work=True, backend=backend)
    np.testing.assert_array_equal(s_new, ref.state)
    np.testing.assert_array_equal(w, ref.work)


def test_rigid_default_has_no_slip_fields():
    p = RobotParams()
    r = plant_step(start(p), np.zeros(6), p, DT)
    assert r.slip_work is None and r.slip_speed is None
    assert PlantSpec(dt=DT).contact == "rigid"


def test_simulate_on_the_friction_plant():
    """simulate(contact="friction") runs the same loop as friction_step by hand, keeps the
    rigid part in Trajectory.state, and balances energy with the slip dissipation."""
    p = RobotParams(mu=0.3)
    gain = np.tile([2.0, 1.0], 3)
    bias = np.array([1.0, 0.0, -0.5, 0.2, 0.8, -0.3])

    def law(m):  # damping on the true wheel rates the Measurement carries, plus a push
        return -gain * m.zeta_dot + bias

    tr = simulate(law, start(p), 0.2, p, dt=DT, substeps=4, disturbance="deadzone",
                  contact="friction")  # fmt: skip
    assert tr.state.shape == (11, p.state_dim) and tr.wheel_rates.shape == (11, 6)
    sf = to_friction_state(start(p), p)
    for k in range(10):
        r = friction_step(sf, tr.tau[k], p, DT, 4, "deadzone", method="dop853")
        np.testing.assert_array_equal(tr.tau[k], -gain * sf[12:] + bias)
        sf = r.state
        np.testing.assert_array_equal(tr.state[k + 1], sf[:12])
        np.testing.assert_array_equal(tr.wheel_rates[k + 1], sf[12:])
        np.testing.assert_array_equal(tr.slip_work[k], r.slip_work)
    dK = tr.kinetic_energy[-1] - tr.kinetic_energy[0]
    assert abs(dK - (tr.work.sum() - tr.slip_work.sum())) < 1e-7 * np.abs(tr.work).sum()
    assert tr.slip_work.sum() > 0.0


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"contact": "sticky"}, "unknown contact 'sticky'"),
        ({"contact": "friction", "plant": "compact"}, "needs plant 'full'"),
    ],
)
def test_bad_contact(kw, match):
    with pytest.raises(ValueError, match=match):
        PlantSpec(dt=DT, **kw)
    with pytest.raises(ValueError, match=match):
        plant_step(np.zeros(18), np.zeros(6), RobotParams(), DT, **kw)


def test_spec_and_keyword_contact_not_both():
    with pytest.raises(ValueError, match="not both"):
        plant_step(np.zeros(18), np.zeros(6), RobotParams(), PlantSpec(dt=DT), contact="friction")
