"""The package's shape: imports point down the layers, and no module imports itself back through others.

Layers, top to bottom (a module may import its own layer and the ones below, never one above):
  3  uav_snn_rl.cli                              command-line entry points: the only ones that print tables or exit
  2  training, evaluation, reporting, export     what a run does
  1  uav_snn_rl.policy                           a trained policy outside the trainer
  0  envs, models, objectives, checkpoint, runtime, runfiles, conf   the task, the networks, the run's files
The package's own ``__init__`` is its front door (it may reach anything, lazily).
Above them all, ``tools/`` (benchmarks, the reference CSV's maker): a tool may use the package, the package
never imports a tool, and every module a tool imports exists (a tool cannot rot on a move unseen).
Every import counts, also those inside functions.
"""

import ast
import importlib
from pathlib import Path

import pytest

from tests.conftest import ROOT

PACKAGE = ROOT / "uav_snn_rl"
LAYERS = {
    "uav_snn_rl.cli": 3,
    "uav_snn_rl.training": 2,
    "uav_snn_rl.evaluation": 2,
    "uav_snn_rl.reporting": 2,
    "uav_snn_rl.export": 2,
    "uav_snn_rl.policy": 1,
    "uav_snn_rl.envs": 0,
    "uav_snn_rl.models": 0,
    "uav_snn_rl.objectives": 0,
    "uav_snn_rl.checkpoint": 0,
    "uav_snn_rl.runtime": 0,
    "uav_snn_rl.runfiles": 0,
    "uav_snn_rl.conf": 0,
}


def module_name(path: Path) -> str:
    if path.is_relative_to(ROOT / "conf"):
        parts = ["uav_snn_rl", "conf", *path.relative_to(ROOT / "conf").with_suffix("").parts]
    else:
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "conf").glob("*.py")]
    return {module_name(p): p for p in files}


def imports_of(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """The package's modules that ``path`` imports (``from pkg import submodule`` resolves to the submodule)."""
    is_package = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("uav_snn_rl"))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                anchor = name.split(".") if is_package else name.split(".")[:-1]
                base = ".".join(anchor[: len(anchor) - node.level + 1] + ([base] if base else []))
            if not base.startswith("uav_snn_rl"):
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                out.add(sub if sub in modules else base)
    return {m for m in out if m in modules and m != name}


def layer_of(name: str) -> int | None:
    best = None
    for prefix, layer in LAYERS.items():
        if name == prefix or name.startswith(prefix + "."):
            if best is None or len(prefix) > len(best[0]):
                best = (prefix, layer)
    return None if best is None else best[1]


@pytest.fixture(scope="module")
def graph():
    modules = all_modules()
    return {name: imports_of(path, name, modules) for name, path in modules.items()}


def test_every_module_has_a_layer(graph):
    assert [m for m in graph if m != "uav_snn_rl" and layer_of(m) is None] == []


def test_imports_only_point_down(graph):
    upward = [
        f"{m} (layer {layer_of(m)}) imports {dep} (layer {layer_of(dep)})"
        for m, deps in graph.items()
        if m != "uav_snn_rl"
        for dep in deps
        if layer_of(dep) is None or layer_of(dep) > layer_of(m)
    ]
    assert upward == []


def test_no_import_cycle(graph):
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str):
        state[m] = 1
        path.append(m)
        for dep in sorted(graph[m]):
            if state.get(dep) == 1:
                pytest.fail("import cycle: " + " -> ".join(path[path.index(dep) :] + [dep]))
            if dep not in state:
                visit(dep)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_checker_sees_a_cycle_and_an_upward_import(tmp_path):
    # the checks above must be able to fail: a fake upward import is found as one
    fake = {"uav_snn_rl.envs.x": {"uav_snn_rl.training.y"}, "uav_snn_rl.training.y": {"uav_snn_rl.envs.x"}}
    assert layer_of("uav_snn_rl.envs.x") < layer_of("uav_snn_rl.training.y")
    with pytest.raises(pytest.fail.Exception, match="import cycle"):
        test_no_import_cycle(fake)
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from uav_snn_rl.training import trainer\n")
    assert imports_of(src, "uav_snn_rl.envs.m", {"uav_snn_rl.training.trainer": src}) == {"uav_snn_rl.training.trainer"}


def test_only_the_command_line_layer_prints_tables_or_exits():
    offenders = []
    for name, path in all_modules().items():
        if layer_of(name) == 3 or name == "uav_snn_rl":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call):
                f = node.func
                called = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
                if called == "print" or (called == "exit" and isinstance(f, ast.Attribute)):
                    offenders.append(f"{name}:{node.lineno} {called}")
    assert offenders == []


def test_no_function_in_the_library_is_over_60_lines():
    long = []
    for name, path in all_modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno >= 60:
                long.append(f"{name}.{node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert long == []


TOOLS = sorted((ROOT / "tools").glob("*.py"))


def missing_imports(path: Path, modules: dict[str, Path]) -> list[str]:
    """The ``uav_snn_rl`` imports of a file that do not resolve: no such module, or (``from m import x``) ``x``
    neither a submodule nor a name of ``m``, as ``tools/aggregate.py``'s ``main`` once was."""
    missing = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            missing += [a.name for a in node.names if a.name.startswith("uav_snn_rl") and a.name not in modules]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("uav_snn_rl"):
            if node.module not in modules:
                missing.append(node.module)
                continue
            module = importlib.import_module(node.module)
            missing += [
                f"{node.module}.{a.name}"
                for a in node.names
                if f"{node.module}.{a.name}" not in modules and not hasattr(module, a.name)
            ]
    return missing


@pytest.mark.parametrize("tool", TOOLS, ids=lambda p: p.name)
def test_a_tool_imports_only_what_exists(tool):
    assert missing_imports(tool, all_modules()) == []


def test_the_import_check_sees_a_name_that_moved(tmp_path):
    src = tmp_path / "t.py"
    src.write_text("def f():\n    from uav_snn_rl.reporting.aggregate import main, aggregate\n")
    assert missing_imports(src, all_modules()) == ["uav_snn_rl.reporting.aggregate.main"]


def test_the_package_never_imports_a_tool():
    tools = {p.stem for p in TOOLS}
    offenders = []
    for name, path in all_modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            offenders += [f"{name} imports {n}" for n in names if n.split(".")[0] in {"tools", *tools}]
    assert offenders == []
