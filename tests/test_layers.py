"""The package's import graph, read from the source (ast): every import of a dreach module, at the
top of a file or inside a function, counts; only ``if TYPE_CHECKING:`` blocks (never run) do not.

- no import circle between modules;
- each package imports only the layers below it (docs/layout.md draws them);
- a function-level import of a dreach module only in cli.py (its start-up laziness), each with a
  ``# deferred:`` line saying why;
- no name with a leading underscore imported from another module;
- ``dreach.robots()``, ``dreach.robot()`` and ``dreach.run()`` stay the public functions after every
  module is imported (no subpackage may take their names).
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import dreach

PACKAGE = Path(dreach.__file__).resolve().parent

# Bottom to top; a unit imports only units of lower layers (and its own modules). A unit is a
# top-level module or package of dreach (its name below dreach.).
LAYERS = [
    {"exceptions", "jit", "geometry"},
    {"checks", "files", "sums"},
    {"urdf"},
    {"spec"},
    {"snn", "arms"},
    {"loop"},
    {"runs"},
    {"agents"},
    {"envs", "render"},
    {"bench", "sweep"},
    {"api", "policy_probe"},
    {"cli"},
    {"__init__"},
]
LAYER_OF = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = _modules()


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def _imports(name: str, path: Path):
    """(target module, imported names, line, inside a function) of each dreach import in a file."""
    tree = ast.parse(path.read_text())
    is_pkg = path.name == "__init__.py"
    found = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if _type_checking(child):
                continue
            func = in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef)
            if isinstance(child, ast.ImportFrom):
                if child.level:
                    base = name.split(".") if is_pkg else name.split(".")[:-1]
                    base = base[:len(base) - child.level + 1]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                if target.split(".")[0] == "dreach":
                    names = [a.name for a in child.names]
                    subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in MODULES]
                    found.append((target, names, child.lineno, func))
                    found.extend((s, [], child.lineno, func) for s in subs)
            elif isinstance(child, ast.Import):
                found.extend((a.name, [], child.lineno, func) for a in child.names
                             if a.name.split(".")[0] == "dreach")
            visit(child, func)

    visit(tree, False)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _edges() -> dict[str, set[str]]:
    """Module -> modules it imports (a package's own ancestors excluded: importing a submodule runs
    its package's __init__ first, which Python allows while that package is initialising)."""
    edges = {}
    for name, imports in GRAPH.items():
        targets = set()
        for target, _, _, _ in imports:
            if target in MODULES and not name.startswith(target + ".") and target != name:
                targets.add(target)
        edges[name] = targets
    return edges


def _circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            strong(v)
    return out


def test_the_walk_sees_imports_at_every_level():
    """The walk itself: a known module-level, a known function-level and a relative import."""
    api = {(t, f) for t, _, _, f in GRAPH["dreach.api"]}
    assert ("dreach.runs.experiment", False) in api and ("dreach.spec", False) in api
    cli = {(t, f) for t, _, _, f in GRAPH["dreach.cli"]}
    assert ("dreach.api", True) in cli
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circle():
    assert _circles(_edges()) == []


def test_each_package_imports_only_the_layers_below_it():
    assert set(LAYER_OF) == {_unit(m) for m in MODULES}, "a new top-level module or package: place it in LAYERS"
    upward = []
    for name, targets in _edges().items():
        for target in targets:
            a, b = _unit(name), _unit(target)
            if a != b and LAYER_OF[b] >= LAYER_OF[a]:
                upward.append(f"{name} -> {target}")
    assert upward == []


def test_function_level_imports_only_in_cli_each_with_its_reason():
    lines = {name: MODULES[name].read_text().splitlines() for name in MODULES}
    outside, unexplained = [], []
    for name, imports in GRAPH.items():
        for target, _, line, in_function in imports:
            if not in_function:
                continue
            if name != "dreach.cli":
                outside.append(f"{name}:{line} {target}")
                continue
            before = [t.strip() for t in lines[name][max(0, line - 4):line - 1]]
            if not any(t.startswith("# deferred:") for t in before):
                unexplained.append(f"{name}:{line} {target}")
    assert outside == []
    assert unexplained == []


def test_no_private_name_crosses_a_module_boundary():
    private = [f"{name}: {target}.{n}" for name, imports in GRAPH.items() for target, names, _, _ in imports
               for n in names if n.startswith("_") and f"{target}.{n}" not in MODULES]
    assert private == []


def test_public_functions_keep_their_names_after_every_module_is_imported():
    for name in MODULES:
        if name.split(".")[-1] not in ("__main__",):
            try:
                importlib.import_module(name)
            except ImportError as exc:  # an optional extra (torch, NEST) missing here
                pytest.skip(f"{name}: {exc}")
    for name in ("robots", "robot", "run", "train", "evaluate", "load_spec"):
        assert callable(getattr(dreach, name)) and not isinstance(getattr(dreach, name), type(dreach)), name
    assert "ur5" in dreach.robots() or "panda" in dreach.robots()
    assert dreach.robot("chain3").n_joints == 3


@pytest.mark.parametrize("module", ["dreach.policy_probe", "dreach.sweep.claims", "dreach.sweep.projection"])
def test_the_python_m_commands_the_docs_name_still_start(module):
    """Each ``python -m`` entry point the docs name starts: ``--help`` gives its usage, or (claims,
    which reads a sweep's dir) its one-line error, never an ImportError's traceback."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=120)
    text = proc.stdout + proc.stderr
    assert proc.returncode in (0, 2) and "Traceback" not in text, text[-2000:]
    assert "usage" in text.lower() or text.strip().startswith("error:"), text[-2000:]
