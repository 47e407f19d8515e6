"""The package layout (issue 19): imports run one way, ``cli`` → ``api`` → the stage folders,
with no circle among the modules' import-time (module-level) imports; and the size rule: no
module over 500 lines, no function (methods and nested functions too) over 80."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "urdfcal"
#: What ``cli/`` must not import: it calls the API, not the identification, the CPC model or
#: the URDF export.
INTERNALS = ("urdfcal.identify", "urdfcal.model.cpc", "urdfcal.robot.export")
API_MODULES = ("api", "calibrated", "checking", "diffing", "planning", "simulating")
API_MODULES += ("pixel_calibration", "pixel_planning", "pixel_simulation")  # issue 21
STAGES = ("robot", "model", "data", "identify", "design", "simulate", "report", "cli")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


@functools.cache
def _parsed(path: Path) -> tuple[str, ast.Module]:
    """(text, syntax tree) of a module, read and parsed once per session (the trees are
    only read, never changed)."""
    text = path.read_text(encoding="utf-8")
    return text, ast.parse(text)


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
        tree = _parsed(path)[1]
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
        "fitting",
        "inputs",
        "observing",
        "output",
        "pixel_calibration",
        "pixel_planning",
        "pixel_simulation",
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
        for node in _all_imports(_parsed(path)[1]):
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
        tree = _parsed(path)[1]
        for target in set().union(*(_targets(node, modules) for node in _all_imports(tree))):
            if target.startswith("urdfcal.cli") or (in_stage and target.startswith(api)):
                offenders.append(f"{name} -> {target}")
    assert offenders == []


# --- the size rule ---------------------------------------------------------------------------

MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80  # from the ``def`` line to the last, docstring included

#: Offenders still being split, each with its current size as its ceiling (it may shrink,
#: not grow): remove an entry once it obeys the rule (the stale-entry test says when).
ALLOWED_MODULES: dict[str, int] = {}
ALLOWED_FUNCTIONS: dict[tuple[str, str], int] = {}

_Defs = (ast.FunctionDef, ast.AsyncFunctionDef)


def _functions(tree: ast.AST, prefix: str = "") -> list[tuple[str, int]]:
    """(qualified name, lines) of every function under ``tree``: ``Class.method``,
    ``outer.inner`` for nested ones; lines from the ``def`` to the last, docstring included."""
    found = []
    for node in ast.iter_child_nodes(tree):
        name = f"{prefix}{getattr(node, 'name', '')}"
        if isinstance(node, _Defs):
            found.append((name, node.end_lineno - node.lineno + 1))
        if isinstance(node, (*_Defs, ast.ClassDef)):
            found += _functions(node, f"{name}.")
        else:
            found += _functions(node, prefix)
    return found


def size_offenders(
    package: Path,
    allowed_modules: dict[str, int] | None = None,
    allowed_functions: dict[tuple[str, str], int] | None = None,
) -> list[str]:
    """Every module of ``package`` (a folder, searched recursively) over MAX_MODULE_LINES
    lines and every function over MAX_FUNCTION_LINES, as ``path: N lines`` and
    ``path:line name: N lines`` (paths relative to ``package``); an allowed one only when it
    exceeds its ceiling (which the message then gives)."""
    allowed_modules = allowed_modules or {}
    allowed_functions = allowed_functions or {}
    found = []
    for path in sorted(package.rglob("*.py")):
        relative = path.relative_to(package).as_posix()
        text, tree = _parsed(path)
        lines, limit = len(text.splitlines()), allowed_modules.get(relative, MAX_MODULE_LINES)
        if lines > limit:
            found.append(f"{relative}: {lines} lines (at most {limit})")
        for name, size in _functions(tree):
            limit = allowed_functions.get((relative, name), MAX_FUNCTION_LINES)
            if size > limit:
                found.append(f"{relative} {name}: {size} lines (at most {limit})")
    return found


def test_no_module_or_function_is_over_the_size_rule():
    assert size_offenders(PACKAGE, ALLOWED_MODULES, ALLOWED_FUNCTIONS) == []


def test_the_allow_list_holds_only_todays_offenders():
    """Each allowed module or function exists and is still over the rule: once it obeys,
    its entry goes (so it cannot grow back)."""
    over = set(size_offenders(PACKAGE))
    stale = [m for m in ALLOWED_MODULES if not any(o.startswith(f"{m}: ") for o in over)]
    stale += [
        f"{m} {f}"
        for m, f in ALLOWED_FUNCTIONS
        if not any(o.startswith(f"{m} {f}: ") for o in over)
    ]
    assert stale == []


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def _function(name: str, lines: int, indent: str = "") -> str:
    """A function of exactly ``lines`` lines (docstring included)."""
    body = [f'{indent}    """Doc."""'] + [f"{indent}    x = {k}" for k in range(lines - 2)]
    return "\n".join([f"{indent}def {name}():", *body]) + "\n"


def test_the_size_check_names_every_new_offender(tmp_path):
    package = tmp_path / "pkg"
    _write(package / "small.py", _function("fits", 80) + "x = 0\n" * 420)  # 500 lines
    _write(package / "big.py", "x = 0\n" * 501)
    nested = _function("outer", 3)[:-1] + "\n" + _function("inner", 81, "    ")
    method = "class Thing:\n" + _function("method", 81, "    ")
    _write(package / "sub" / "deep.py", nested + method + _function("long", 81))
    assert size_offenders(package) == [
        "big.py: 501 lines (at most 500)",
        "sub/deep.py outer: 84 lines (at most 80)",
        "sub/deep.py outer.inner: 81 lines (at most 80)",
        "sub/deep.py Thing.method: 81 lines (at most 80)",
        "sub/deep.py long: 81 lines (at most 80)",
    ]


def test_an_allowed_offender_may_shrink_but_not_grow(tmp_path):
    package = tmp_path / "pkg"
    _write(package / "old.py", "x = 0\n" * 600 + _function("slow", 90))
    assert size_offenders(package, {"old.py": 690}, {("old.py", "slow"): 90}) == []
    assert size_offenders(package, {"old.py": 700}, {("old.py", "slow"): 100}) == []
    assert size_offenders(package, {"old.py": 689}, {("old.py", "slow"): 89}) == [
        "old.py: 690 lines (at most 689)",
        "old.py slow: 90 lines (at most 89)",
    ]
