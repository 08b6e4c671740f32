"""The plant modules import one another one way only (issue 13): no import circle.

Walks the AST of every plant module and collects every import of another ``owmr_gym``
module, at module level AND inside functions (a function-local import is still an
edge: it is how the old circle was held together), then checks the graph has no cycle
and is the documented layering (owmr_gym/_spec.py, owmr_gym/backend.py)::

    checks, params  <-  _spec  <-  _jit  <-  backend  <-  dynamics  <-  integrate  <-  simulate
                        kinematics  <-  dynamics

with the kernels' rooms below ``_jit`` (which gathers them)::

    _jit_cache, _spec  <-  _jit_plant, _jit_dop853  <-  _jit_integrate  <-  _jit_batch  <-  _jit
                                                      _jit_integrate  <-  _jit_lockstep

(``_jit_lockstep``, the rows side by side, is imported by the env's fused kernels only.)
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "owmr_gym"
JIT_ROOMS = ("_jit_cache", "_jit_plant", "_jit_dop853", "_jit_integrate", "_jit_batch",
             "_jit_lockstep")  # fmt: skip
PLANT = ("_spec", "kinematics", "dynamics", "_jit", *JIT_ROOMS, "backend", "integrate",
         "simulate", "contact", "_contact_jit", "contact_step")  # fmt: skip
#: what each plant module may import from owmr_gym (the layering)
ALLOWED = {
    "_spec": {"checks"},
    "kinematics": {"checks", "params"},
    "_jit": {"_spec", *JIT_ROOMS},
    "_jit_cache": set(),
    "_jit_plant": {"_spec", "_jit_cache"},
    "_jit_dop853": {"_spec", "_jit_cache"},
    "_jit_integrate": {"_spec", "_jit_cache", "_jit_plant", "_jit_dop853"},
    "_jit_batch": {"_spec", "_jit_cache", "_jit_plant", "_jit_integrate"},
    "_jit_lockstep": {"_spec", "_jit_cache", "_jit_plant", "_jit_dop853", "_jit_integrate"},
    "backend": {"_spec", "checks", "_jit"},
    "dynamics": {"_spec", "checks", "kinematics", "params", "backend"},
    "integrate": {"_spec", "checks", "dynamics", "params", "backend", "contact_step"},
    "simulate": {"_spec", "checks", "dynamics", "integrate", "params", "contact"},
    # the friction plant (issue 14): numpy reference, its kernels, its control period
    "contact": {"_spec", "checks", "dynamics", "kinematics", "params"},
    "_contact_jit": {"_spec", "checks", "_jit_cache", "_jit_plant", "_jit_dop853", "contact"},
    "contact_step": {
        "_spec",
        "checks",
        "contact",
        "dynamics",
        "params",
        "backend",
        "_contact_jit",
    },
}


def owmr_imports(module: str) -> set[str]:
    """owmr_gym modules (top-level names under owmr_gym) that ``module`` imports anywhere."""
    tree = ast.parse((PKG / f"{module}.py").read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:  # from .x import y / from . import x
                if node.module:
                    out.add(node.module.split(".")[0])
                else:
                    out.update(a.name for a in node.names)
            elif node.level == 0 and node.module and node.module.startswith("owmr_gym"):
                parts = node.module.split(".")
                if len(parts) > 1:
                    out.add(parts[1])
                else:
                    out.update(a.name for a in node.names)
            elif node.level > 1:
                out.add("<outside the package: " + "." * node.level + (node.module or "") + ">")
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "owmr_gym":
                    out.add(parts[1] if len(parts) > 1 else "<owmr_gym>")
    return out


GRAPH = {m: owmr_imports(m) for m in PLANT}


def test_walker_sees_function_local_imports():
    """The walker is not blind to the imports that made the old circle (inside functions)."""
    src = "def f():\n    from .integrate import plant_step\n    from owmr_gym import backend\n"
    tree = ast.parse(src)
    found = {n.module or n.names[0].name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert found == {"integrate", "owmr_gym"}
    assert "_jit" in GRAPH["backend"]  # backend's lazy import of the kernels is an edge


@pytest.mark.parametrize("module", PLANT)
def test_plant_module_imports_only_its_layer(module):
    extra = GRAPH[module] - ALLOWED[module]
    assert not extra, f"owmr_gym/{module}.py imports {sorted(extra)}; allowed: {ALLOWED[module]}"


def test_plant_modules_form_no_import_circle():
    """Depth-first search over the plant modules' import graph finds no back edge."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for dep in sorted(GRAPH.get(m, set()) & set(PLANT)):
            if state.get(dep) == 1:
                cycle = [*path[path.index(dep) :], m, dep]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, [*path, m])
        state[m] = 2

    for m in PLANT:
        if m not in state:
            visit(m, [])


def test_numpy_reference_never_imports_the_kernels():
    """The numpy reference modules reach numba only through the dispatch (backend)."""
    for m in ("_spec", "kinematics", "dynamics", "integrate", "simulate", "contact"):
        for k in ("_jit", *JIT_ROOMS, "_contact_jit"):
            assert k not in GRAPH[m], (m, k)
