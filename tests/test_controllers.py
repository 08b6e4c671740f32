"""The one controller grammar and the registry (owmr_gym.controllers) that baselines fills:
every alias resolves to its canonical spec, every name builds the controller it names with
its task's gains, and the entry point finds the controllers without importing baselines."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import baselines
from baselines import (
    IFCGains,
    InverseDynamics,
    NullSpaceAllocation,
    PDPlus,
    ifc_gains,
    motion_controller,
)
from owmr_gym import controllers
from owmr_gym.controllers import ALIASES, ControllerSpec, make, names, parse
from owmr_gym.tasks import TASK_NAMES, TASKS

REPO = Path(__file__).resolve().parents[1]
MOTION = {"regulation": PDPlus, "tracking": InverseDynamics}  # Sections V-A, V-B


@pytest.mark.parametrize("task", TASK_NAMES)
@pytest.mark.parametrize("alias", sorted(ALIASES))
def test_every_alias_resolves_to_the_canonical_spec(alias, task):
    spec = parse(alias, task)
    assert spec == parse(ALIASES[alias], task)
    assert (
        spec.name in names(gain_sets=True) and parse(spec.name) == spec
    )  # canonical is a fixed point


def test_the_old_spellings_mean_what_they_meant():
    assert parse("inverse_dynamics") == ControllerSpec("invdyn")  # the env keyword
    assert parse("pd-plus-ifc") == ControllerSpec("pdplus", "ifc")  # the agents' CLI
    assert parse("inverse-dynamics-ifc") == ControllerSpec("invdyn", "ifc")
    # null-space: the task's motion controller with the null-space allocation
    assert parse("null-space", "regulation") == ControllerSpec("pdplus", "nsa")
    assert parse("null-space", "tracking") == ControllerSpec("invdyn", "nsa")


def test_agents_cli_names_are_aliases_of_the_grammar():
    from agents.policies import CONTROLLER_NAMES

    assert set(CONTROLLER_NAMES) <= set(ALIASES)
    assert {"pd-plus", "null-space", "inverse-dynamics-ifc-tuned"} <= set(CONTROLLER_NAMES)
    assert "inverse-dynamics-field-tuned" in CONTROLLER_NAMES  # derived, not restated


@pytest.mark.parametrize("name", names())
def test_canonical_names_round_trip(name):
    assert parse(name).name == name


def test_task_default_motion_fills_a_left_out_motion():
    for task, spec in TASKS.items():
        assert parse("", task) == ControllerSpec(spec.controller)
        assert parse("+ifc-est", task) == ControllerSpec(spec.controller, "ifc-est")
        assert motion_controller(task) is MOTION[task]


@pytest.mark.parametrize(
    "name, task, msg",
    [
        ("pid", None, r"unknown controller 'pid'; allowed: .*'pdplus', 'invdyn'.*aliases"),
        ("pdplus+x", None, r"unknown controller modifier 'x'.*'ifc', 'ifc-est'"),
        ("pdplus+", None, r"empty modifier"),
        ("pdplus+ifc+nsa", None, r"modifier 'ifc\+nsa'"),
        ("+ifc", None, r"leaves the motion controller to the task, but no task"),
        (3, None, r"must be a string, got 3"),
        ("+ifc", "parking", r"unknown task 'parking'; allowed: 'regulation', 'tracking'"),
    ],
)
def test_bad_names_say_what_is_allowed(name, task, msg):
    with pytest.raises(ValueError, match=msg):
        parse(name, task)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_each_name_builds_what_it_names_with_its_sections_gains(task):
    p = baselines.PDPlus().params
    for name in names():
        c = make(name, task=task, params=p, dt=0.02)
        spec = parse(name)
        motion = c.motion if spec.modifier == "nsa" else c
        assert type(motion) is baselines.MOTION_CLASSES[spec.motion]
        assert motion.dt == 0.02 and motion.params is p
        if spec.modifier == "nsa":
            assert isinstance(c, NullSpaceAllocation) and c.lam == baselines.DEFAULT_LAMBDA
            assert motion.ifc is None
        elif not spec.ifc:
            assert c.ifc is None and c.force_source == "measured"
        else:
            want = ifc_gains(task)
            if spec.modifier == "ifc-dec":
                want = IFCGains(want.Omega, "controllable", "null")
            assert c.ifc == want
            assert c.force_source == ("estimated" if spec.modifier == "ifc-est" else "measured")


def test_options_reach_the_factory_and_misplaced_ones_are_refused():
    om = IFCGains(Omega=1.0)
    assert make("pdplus+ifc", task="tracking", dt=0.01, ifc=om).ifc == om
    assert make("+nsa", task="regulation", dt=0.01, lam=0.25).lam == 0.25
    gains = baselines.PDPlusGains(Kp=1.0)
    assert make("pdplus", task="regulation", dt=0.01, gains=gains).gains == gains
    with pytest.raises(ValueError, match=r"ifc= \(IFC gains\) applies only to .*'pdplus'"):
        make("pdplus", task="regulation", dt=0.01, ifc=om)
    with pytest.raises(ValueError, match=r"lam .* applies only to '\+nsa'"):
        make("invdyn", task="regulation", dt=0.01, lam=1.0)
    with pytest.raises(ValueError, match="feeds the IFC the estimate"):
        make("pdplus+ifc-est", task="regulation", dt=0.01, force_source="measured")


def test_register_is_idempotent_and_refuses_a_second_owner():
    controllers.register("pdplus", baselines.build)  # the same factory again: no-op
    with pytest.raises(ValueError, match=r"'pdplus' is already registered"):
        controllers.register("pdplus", lambda spec, **kw: None)
    for bad in ("", "a+b", "null-space", 3):
        with pytest.raises(ValueError, match="motion name"):
            controllers.register(bad, baselines.build)
    assert {"pdplus", "invdyn"} <= set(controllers.registered())


def test_a_registered_motion_joins_the_grammar(monkeypatch):
    monkeypatch.setattr(controllers, "_FACTORIES", dict(controllers._FACTORIES))
    monkeypatch.setattr(controllers, "_EXTRA_MOTIONS", {})
    seen = {}

    def factory(spec, *, task, params, dt, **options):
        seen.update(spec=spec, task=task, dt=dt, options=options)
        return "ctrl"

    controllers.register("mpc", factory, "a model-predictive controller")
    assert "mpc+ifc" in names()
    assert make("mpc+ifc", task="tracking", dt=0.5, horizon=3) == "ctrl"
    assert seen == {
        "spec": ControllerSpec("mpc", "ifc"), "task": "tracking", "dt": 0.5,
        "options": {"horizon": 3},
    }  # fmt: skip


def _fake_dist(tmp_path: Path) -> Path:
    """A distribution whose only content is the project's entry point (as the installed
    metadata of ``pip install -e .`` declares it)."""
    import tomllib

    eps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["entry-points"]
    group = eps[controllers.ENTRY_POINT_GROUP]
    d = tmp_path / "owmr_fake-0.dist-info"
    d.mkdir()
    (d / "METADATA").write_text("Metadata-Version: 2.1\nName: owmr-fake\nVersion: 0\n")
    lines = [f"[{controllers.ENTRY_POINT_GROUP}]"] + [f"{k} = {v}" for k, v in group.items()]
    (d / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return tmp_path


def test_residual_env_finds_the_controllers_through_the_entry_point(tmp_path):
    """In a fresh process nothing imports baselines; the env's residual mode loads the
    entry point declared in pyproject.toml and gets the task's controller."""
    code = textwrap.dedent(
        """
        import sys
        import gymnasium as gym
        import owmr_gym
        env = gym.make("owmr_gym/Tracking-v1", action_mode="residual", ifc=True)
        ctrl = env.unwrapped._core.ctrl
        print(type(ctrl).__module__, type(ctrl).__name__, ctrl.ifc.Omega[0])
        """
    )
    path = os.pathsep.join([str(_fake_dist(tmp_path)), str(REPO)])
    env = {**os.environ, "PYTHONPATH": path}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
        timeout=300, check=True,
    ).stdout.split()  # fmt: skip
    assert out == ["baselines.inverse_dynamics", "InverseDynamics", "25.0"]


def test_without_a_factory_the_error_says_how_to_get_one(monkeypatch):
    monkeypatch.setattr(controllers, "_FACTORIES", {})
    monkeypatch.setattr(controllers, "_entry_points_loaded", True)
    with pytest.raises(ValueError, match=r"no factory is registered for the controller 'pdplus'"):
        make("pdplus", task="regulation", dt=0.01)


def test_installed_metadata_declares_the_entry_point():
    import importlib.metadata as md

    eps = md.entry_points(group=controllers.ENTRY_POINT_GROUP)
    if not eps:
        pytest.skip("the installed owmr-gym metadata predates the entry point: pip install -e .")
    assert {ep.value for ep in eps} == {"baselines.factory:register_controllers"}


@pytest.mark.parametrize("task", TASK_NAMES)
def test_reproduce_names_build_the_same_controllers(task):
    """Until baselines.reproduce calls controllers.make: its own factory builds equal
    controllers (same torques on one observation, integrators included)."""
    from baselines import reproduce
    from baselines.reproduction.runner import RUNNER_VARIANTS

    # the runner's own closed-loop constructions (+ifc-now) are not controllers of the grammar
    grammar = tuple(c for c in reproduce.CONTROLLERS if not c.endswith(RUNNER_VARIANTS))
    assert grammar == names()
    assert set(reproduce.CONTROLLERS) - set(grammar) == {m + v for m in ("pdplus", "invdyn")
                                                         for v in RUNNER_VARIANTS}  # fmt: skip
    rng = np.random.default_rng(1)
    p = baselines.PDPlus().params
    fo = rng.normal(size=(2, 15 + 9 * p.n))
    for name in names():
        a, b = reproduce.make_controller(name, task, p, 0.01), make(name, task=task, dt=0.01)
        for _ in range(2):
            np.testing.assert_array_equal(a.predict(fo)[0], b.predict(fo)[0])


def test_a_broken_entry_point_says_which_one(monkeypatch):
    import importlib.metadata as md

    bad = md.EntryPoint("broken", "owmr_no_such_module:register", controllers.ENTRY_POINT_GROUP)
    monkeypatch.setattr(md, "entry_points", lambda group: [bad] if group == bad.group else [])
    monkeypatch.setattr(controllers, "_FACTORIES", {})
    monkeypatch.setattr(controllers, "_entry_points_loaded", False)
    with pytest.raises(ModuleNotFoundError) as exc:
        make("pdplus", task="regulation", dt=0.01)
    assert "entry point broken = owmr_no_such_module:register" in "".join(exc.value.__notes__)
