"""The per-task defaults of Section V: the task registry (owmr_gym.tasks) and the IFC gains
(baselines.tasks) hold the paper's values, and every user reaches them through the one
controller grammar (tests/test_controllers.py: every alias resolves to the canonical spec)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import owmr_gym  # noqa: F401
from baselines import InverseDynamics, PDPlus, ifc_gains, motion_controller
from owmr_gym.envs._registration import LATEST
from owmr_gym.tasks import TASK_NAMES, TASKS, check_task

OMEGA = {"regulation": (10.0, 10.0, 2.0) * 3, "tracking": (25.0, 25.0, 10.0) * 3}  # V-A, V-B
MOTION = {"regulation": PDPlus, "tracking": InverseDynamics}
SECTION = {"regulation": "V-A", "tracking": "V-B"}


@pytest.mark.parametrize("task", ["regulation", "tracking"])
def test_each_task_has_its_sections_gains_controller_and_envs(task):
    spec = check_task(task)
    np.testing.assert_array_equal(ifc_gains(task).Omega, OMEGA[task])
    assert motion_controller(task) is MOTION[task] and spec.section == SECTION[task]
    assert spec.env_id == LATEST[task] and spec.env_id in spec.env_ids
    assert spec.env_ids == (
        spec.env_id.replace("-v2", "-v0"),
        spec.env_id.replace("-v2", "-v1"),
        spec.env_id,
    )
    # the residual env mode's default controller is the task's, with its Omega
    env = gym.make(spec.env_id, action_mode="residual", ifc=True)
    ctrl = env.unwrapped._core.ctrl
    assert type(ctrl) is MOTION[task] and ctrl.ifc == ifc_gains(task)


def test_task_only_options_are_what_the_other_env_refuses():
    for task, spec in TASKS.items():
        other = TASKS[next(t for t in TASK_NAMES if t != task)]
        for option in spec.options:
            with pytest.raises(ValueError, match=rf"unknown keyword argument\(s\) '{option}'"):
                gym.make(other.env_id, **{option: ()})


def test_unknown_task_names_the_allowed_ones():
    for f in (ifc_gains, motion_controller, check_task):
        with pytest.raises(ValueError, match=r"parking.*regulation.*tracking"):
            f("parking")
