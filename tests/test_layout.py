"""The package layout (issue 19): imports run one way, ``cli`` → ``api`` → the stage folders,
with no circle among the modules' import-time (module-level) imports."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "urdfcal"
#: What ``cli/`` must not import: it calls the API, not the identification, the CPC model or
#: the URDF export.
INTERNALS = ("urdfcal.identify", "urdfcal.model.cpc", "urdfcal.robot.export")
API_MODULES = ("api", "calibrated", "checking", "diffing", "planning", "simulating")
STAGES = ("robot", "model", "data", "identify", "design", "simulate", "report", "cli")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_time_nodes(body: list[ast.stmt]) -> list[ast.Import | ast.ImportFrom]:
    """The imports a module runs when it is imported: its top level, ``if``/``try``/``with``
    blocks and class bodies, but not function bodies nor ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                found += _import_time_nodes(node.body)
            found += _import_time_nodes(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                found += _import_time_nodes(block)
        elif isinstance(node, (ast.With, ast.ClassDef)):
            found += _import_time_nodes(node.body)
    return found


def _all_imports(tree: ast.Module) -> list[ast.Import | ast.ImportFrom]:
    return [node for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))]


def _targets(node: ast.Import | ast.ImportFrom, modules: dict[str, Path]) -> set[str]:
    """The urdfcal modules an import statement loads (a ``from package import module`` loads
    the submodule; every module loads its parent packages first)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        assert node.level == 0, "urdfcal uses absolute imports only"
        base = node.module or ""
        names = [base] + [f"{base}.{alias.name}" for alias in node.names]
    targets = set()
    for name in names:
        parts = name.split(".")
        targets |= {".".join(parts[:i]) for i in range(1, len(parts) + 1)}
    return {name for name in targets if name in modules}


def _graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        graph[name] = set().union(
            *(_targets(node, modules) for node in _import_time_nodes(tree.body))
        ) - {name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import circle (its modules in order, the first repeated at the end), or []."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(name: str) -> list[str]:
        state[name] = 1
        path.append(name)
        for target in sorted(graph[name]):
            if state.get(target) == 1:
                return path[path.index(target) :] + [target]
            if target not in state and (found := visit(target)):
                return found
        state[name] = 2
        path.pop()
        return []

    for name in sorted(graph):
        if name not in state and (found := visit(name)):
            return found
    return []


def test_the_cycle_finder_finds_a_circle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) == []


def test_the_graph_reads_import_time_imports_only():
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "import urdfcal.robot.chain\n"
        "from urdfcal.model import cpc\n"
        "if TYPE_CHECKING:\n    from urdfcal.api import fit\n"
        "def f():\n    from urdfcal.report import plots\n"
    )
    modules = _modules()
    found = set().union(*(_targets(node, modules) for node in _import_time_nodes(tree.body)))
    expected = {"urdfcal", "urdfcal.robot", "urdfcal.robot.chain", "urdfcal.model"}
    assert found == expected | {"urdfcal.model.cpc"}


def test_no_import_circles():
    modules = _modules()
    assert len(modules) > 60 and all(f"urdfcal.{stage}" in modules for stage in STAGES)
    assert _cycle(_graph(modules)) == []


def test_the_package_root_holds_no_stage_module():
    """The stages live in their folders; the root holds the API, the errors and the shared
    input, output, progress and thread helpers."""
    root = sorted(path.stem for path in PACKAGE.glob("*.py"))
    assert root == [
        "__init__",
        "__main__",
        "api",
        "calibrated",
        "checking",
        "diffing",
        "errors",
        "inputs",
        "observing",
        "output",
        "planning",
        "progress",
        "simulating",
        "threads",
    ]


def test_cli_modules_call_the_api_not_the_internals():
    """No CLI module imports anything from identify/, cpc or export (anywhere in the file, in
    functions too): they call the API."""
    offenders = []
    paths = sorted((PACKAGE / "cli").glob("*.py"))
    assert len(paths) >= 10
    for path in paths:
        for node in _all_imports(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            for name in names:
                if any(name == m or name.startswith(m + ".") for m in INTERNALS):
                    offenders.append(f"{path.name}: {name}")
    assert offenders == []


def test_imports_run_one_way():
    """The stage folders import neither the API modules nor ``cli/``, and the API modules do
    not import ``cli/`` (only ``python -m urdfcal`` does): not even inside a function."""
    modules = _modules()
    api = tuple(f"urdfcal.{name}" for name in API_MODULES)
    offenders = []
    for name, path in modules.items():
        if name.startswith("urdfcal.cli") or name == "urdfcal.__main__":
            continue
        in_stage = name.count(".") > 0 and name.split(".")[1] in STAGES
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for target in set().union(*(_targets(node, modules) for node in _all_imports(tree))):
            if target.startswith("urdfcal.cli") or (in_stage and target.startswith(api)):
                offenders.append(f"{name} -> {target}")
    assert offenders == []
