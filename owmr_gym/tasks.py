"""The task registry: the two scenarios of the paper's Section V, defined once.

A *task* is one of the paper's closed-loop problems. Everything that needs
"which env, which default controller, which section, which task-only env
options" for a task reads :data:`TASKS`: the envs (their per-task keywords and
the residual mode's default controller), ``owmr reproduce``, ``owmr
evaluate`` / ``compare`` / ``train`` (``--task``) and the docs.

What is *not* here: the IFC gains Omega of each section (an
``IFCGains`` of the reference-controller package, ``baselines.tasks.ifc_gains``)
and the scenario's start state and reference (:mod:`owmr_gym.scenarios`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .checks import check_choice
from .envs._registration import FIELD_IDS, LATEST

__all__ = ["TASKS", "TASK_NAMES", "TaskSpec", "check_task"]


@dataclass(frozen=True)
class TaskSpec:
    """One task of Section V.

    Fields:
        name: the task's name, the ``--task`` value ("regulation" | "tracking").
        env_id: the latest Gymnasium id of its env (``gym.make(spec.env_id)``).
        controller: its default motion controller in the one controller grammar of
            :mod:`owmr_gym.controllers` (canonical spelling, no modifier): the
            paper's controller of that section, and the residual mode's default.
        section: the paper's section that defines the scenario ("V-A" | "V-B").
        options: env keyword arguments that only this task's env accepts (all other
            keywords are common to both envs).
        summary: one line for tables and ``--help``.
        field_env_id: the Gymnasium id of the same task under field conditions (issue
            14: friction plant, randomised robot, imperfect force sensor;
            :mod:`owmr_gym.envs.field`). Not in :attr:`env_ids` (another family).
    """

    name: str
    env_id: str
    controller: str
    section: str
    options: tuple[str, ...]
    summary: str
    field_env_id: str = ""

    @property
    def env_ids(self) -> tuple[str, ...]:
        """All registered Gymnasium ids of this task's env, oldest version first."""
        from gymnasium.envs.registration import registry

        family = self.env_id.rsplit("-v", 1)[0] + "-v"
        ids = (i for i in registry if i.startswith(family))
        return tuple(sorted(ids, key=lambda i: int(i[len(family) :])))


TASKS: dict[str, TaskSpec] = {
    "regulation": TaskSpec(
        name="regulation",
        env_id=LATEST["regulation"],
        controller="pdplus",  # PD+ (eq. 13)
        section="V-A",
        options=("start_radius",),
        summary="posture regulation to a constant goal xi_r (Section V-A: xi_r = 0)",
        field_env_id=FIELD_IDS["regulation"],
    ),
    "tracking": TaskSpec(
        name="tracking",
        env_id=LATEST["tracking"],
        controller="invdyn",  # inverse dynamics (eq. 17)
        section="V-B",
        options=("start_offset", "reference_kinds"),
        summary="tracking of a time-varying reference posture (Section V-B: eq. 22)",
        field_env_id=FIELD_IDS["tracking"],
    ),
}
#: the task names, in the order of the paper's sections
TASK_NAMES: tuple[str, ...] = tuple(TASKS)


def check_task(task: object) -> TaskSpec:
    """The :class:`TaskSpec` of ``task``; ``ValueError`` naming the allowed tasks otherwise."""
    return TASKS[check_choice(task, "task", TASK_NAMES)]
