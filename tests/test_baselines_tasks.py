"""The per-task defaults of Section V are defined once (baselines.tasks) and every user
(reproduction, residual env mode, agents' reference policies) gets the same ones."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401
from agents.policies import make_controller as agent_controller
from baselines import InverseDynamics, PDPlus, ifc_gains, motion_controller
from baselines.reproduce import TASKS
from baselines.reproduce import make_controller as reproduce_controller

OMEGA = {"regulation": (10.0, 10.0, 2.0) * 3, "tracking": (25.0, 25.0, 10.0) * 3}  # V-A, V-B
MOTION = {"regulation": PDPlus, "tracking": InverseDynamics}
ENV = {"regulation": "owmr_gym/Regulation-v1", "tracking": "owmr_gym/Tracking-v1"}


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_every_user_gets_the_sections_gains_and_controller(task):
    np.testing.assert_array_equal(ifc_gains(task).Omega, OMEGA[task])
    assert motion_controller(task) is MOTION[task]
    # reproduction
    assert TASKS[task].ifc() == ifc_gains(task)
    motion = "pdplus" if MOTION[task] is PDPlus else "invdyn"
    assert TASKS[task].motion == motion
    assert reproduce_controller(f"{motion}+ifc", task).ifc == ifc_gains(task)
    # residual env mode: default reference controller and ifc=True
    env = gym.make(ENV[task], action_mode="residual", ifc=True)
    ctrl = env.unwrapped._core.ctrl
    assert type(ctrl) is MOTION[task] and ctrl.ifc == ifc_gains(task)
    # agents' reference policies
    name = "pd-plus-ifc" if task == "regulation" else "inverse-dynamics-ifc"
    assert agent_controller(name, task, dt=0.02).ifc == ifc_gains(task)
    assert type(agent_controller("null-space", task, dt=0.02).motion) is MOTION[task]


def test_unknown_task_names_the_allowed_ones():
    for f in (ifc_gains, motion_controller):
        with pytest.raises(ValueError, match=r"parking.*regulation.*tracking"):
            f("parking")
