"""xacro expansion as untrusted code: in a child process with bounded CPU, memory and
output, reading only inside the allowed folders, evaluating only checked expressions.

:func:`expand` runs the ``xacro`` package in a fresh Python process (``python -I``) that
first lowers its own limits (:data:`CPU_S` seconds of CPU, :data:`MEMORY_BYTES` of address
space, output at most :data:`urdfcal.robot.document.MAX_BYTES`); the parent also stops it after
:data:`WALL_S` seconds. Inside, xacro's evaluation is replaced:

- every ``${...}``, ``$(eval ...)`` and unit tag (``!degrees 90``) is parsed with
  :mod:`ast` and refused unless it uses only literals, arithmetic, comparisons, calls,
  subscripts, comprehensions and attribute names that reach no interpreter internals
  (no ``_name``, no frame, code or generator attributes, no ``format``); its names are
  xacro's documented ones (``math``, ``xacro.*``, the few builtins xacro exposes
  directly), never ``python.*`` (``type``, ``vars``...) or the real builtins;
- ``xacro:include``, ``xacro.load_yaml`` and ``$(find NAME)`` read only regular files whose
  resolved path (symbolic links followed) is inside the xacro file's folder or a
  ``--package-dir`` folder; included files may declare no XML entities;
- YAML is read with PyYAML's safe loader (the unit tags evaluated as above), at most
  :data:`MAX_YAML_BYTES` and :data:`MAX_YAML_NODES` nodes with aliases expanded;
- ``$(env NAME)`` and ``$(optenv NAME)`` are errors unless ``env`` is set (``--xacro-env``).

A failure is one line, raised as :class:`urdfcal.errors.UrdfError`.
"""

from __future__ import annotations

import ast
import base64
import json
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

from urdfcal.errors import UrdfError

#: CPU seconds and address space of the expansion process; wall-clock seconds before it is
#: stopped. Real descriptions (UR, Franka, KUKA) expand in well under a second and 100 MB.
CPU_S = 3
WALL_S = 10
MEMORY_BYTES = 1 << 30
#: Largest YAML file ``xacro.load_yaml`` reads (bytes), and most nodes with aliases expanded.
MAX_YAML_BYTES = 10 * 2**20
MAX_YAML_NODES = 1_000_000
#: Exit status of the child for a one-line error written on its stdout.
_FAILED = 3

_NODES = (
    ast.Expression, ast.Constant, ast.Name, ast.Load, ast.Store, ast.Attribute,
    ast.Subscript, ast.Slice, ast.BinOp, ast.UnaryOp, ast.BoolOp, ast.Compare, ast.IfExp,
    ast.Call, ast.keyword, ast.List, ast.Tuple, ast.Dict, ast.Set, ast.ListComp,
    ast.SetComp, ast.DictComp, ast.GeneratorExp, ast.comprehension, ast.Starred,
    ast.JoinedStr, ast.FormattedValue, ast.operator, ast.unaryop, ast.boolop, ast.cmpop,
)  # fmt: skip
#: Attribute names that reach frames, code, globals or format strings (which read attributes).
_DENIED_ATTRIBUTES = ("format", "format_map", "mro")
_DENIED_PREFIXES = ("_", "gi_", "cr_", "ag_", "f_", "tb_", "co_", "func_", "im_")


def expand(
    data: bytes,
    path: Path,
    packages: Mapping[str, Path],
    args: Mapping[str, str],
    *,
    env: bool = False,
) -> bytes:
    """The xacro expansion of ``data`` (UTF-8 bytes, xacro's pretty printing) read from
    ``path`` (includes and relative ``load_yaml`` paths are relative to its folder):
    ``$(find NAME)`` is ``packages[NAME]``, ``$(arg NAME)`` is ``args[NAME]``; ``env``
    allows ``$(env)`` and ``$(optenv)``. Raises UrdfError with one line."""
    from urdfcal.robot.document import MAX_BYTES

    request = {
        "data": base64.b64encode(data).decode("ascii"),
        "path": str(path),
        # the folder as given (a link to the file: includes are relative to it) and the real one
        "roots": sorted({os.path.realpath(path.parent), str(Path(os.path.realpath(path)).parent)})
        + [os.path.realpath(folder) for folder in packages.values()],
        "packages": {name: os.path.realpath(folder) for name, folder in packages.items()},
        "args": dict(args),
        "env": env,
        "limits": [CPU_S, MEMORY_BYTES, MAX_BYTES],
    }
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); "
        "from urdfcal.robot.xacro_sandbox import _child; _child()"
    )
    here = str(Path(__file__).resolve().parents[2])
    with tempfile.TemporaryFile() as stdin, tempfile.TemporaryFile() as stdout:
        stdin.write(json.dumps(request).encode("utf-8"))
        stdin.seek(0)
        try:
            status = subprocess.run(
                [sys.executable, "-I", "-c", code, here],
                stdin=stdin,
                stdout=stdout,
                stderr=subprocess.DEVNULL,
                timeout=WALL_S,
                check=False,
            ).returncode
        except subprocess.TimeoutExpired:
            raise UrdfError(
                f"{path.name}: xacro expansion took more than {WALL_S:g} s, the most urdfcal "
                "allows (a macro that recurses without end?)"
            ) from None
        stdout.seek(0)
        out = stdout.read(MAX_BYTES + 1)
    if status == 0 and len(out) <= MAX_BYTES:
        return out
    lines = out.decode("utf-8", "replace").strip().splitlines()
    if status == _FAILED and lines:
        raise UrdfError(lines[0])
    if status in (-signal.SIGXCPU, -signal.SIGKILL):
        raise UrdfError(
            f"{path.name}: xacro expansion needed more than {CPU_S} s of CPU, the most urdfcal "
            "allows (a macro that recurses or multiplies without end, or a huge number?)"
        )
    if status == -signal.SIGXFSZ or len(out) > MAX_BYTES:
        raise UrdfError(
            f"{path.name}: xacro expansion is larger than {MAX_BYTES / 2**20:g} MB, the most "
            "urdfcal reads (a macro that multiplies without end?)"
        )
    raise UrdfError(f"{path.name}: xacro expansion failed (exit status {status})")


class _Refused(Exception):
    """What the sandbox refuses (its message is shown as it is)."""


def check_expression(text: str) -> ast.Expression:
    """The parsed ``text`` if it is an expression the sandbox evaluates (see the module
    docstring); raises _Refused naming what is not allowed."""
    try:
        tree = ast.parse(text.strip(), "<expression>", "eval")
    except SyntaxError as exc:
        raise SyntaxError(f"invalid expression {text.strip()!r} ({exc.msg})") from None
    for node in ast.walk(tree):
        if not isinstance(node, _NODES):
            raise _Refused(
                f"${{{text.strip()}}}: {type(node).__name__} is not allowed in urdfcal's xacro "
                "(arithmetic, math, xacro's functions and literals only)"
            )
        name = node.attr if isinstance(node, ast.Attribute) else None
        if isinstance(node, ast.Name):
            name = node.id
            if name == "python":
                raise _Refused(
                    f"${{{text.strip()}}}: python.* is not allowed in urdfcal's xacro "
                    "(arithmetic, math, xacro's functions and literals only)"
                )
        if name is not None and (name.startswith(_DENIED_PREFIXES) or name in _DENIED_ATTRIBUTES):
            raise _Refused(
                f"${{{text.strip()}}}: the name {name!r} is not allowed in urdfcal's xacro "
                "(it could reach Python's internals)"
            )
    return tree


class _GuardPowers(ast.NodeTransformer):
    """``a ** b`` and ``a << b`` become calls of :func:`_power` (bounded integers)."""

    def visit_BinOp(self, node: ast.BinOp) -> ast.AST:
        self.generic_visit(node)
        if not isinstance(node.op, ast.Pow | ast.LShift):
            return node
        operator = ast.Constant("**" if isinstance(node.op, ast.Pow) else "<<")
        call = ast.Call(ast.Name(_POWER, ast.Load()), [node.left, operator, node.right], [])
        return ast.copy_location(call, node)


_POWER = "_urdfcal_power"
#: Most bits of an integer that ``**`` or ``<<`` may make.
MAX_INT_BITS = 100_000


def _power(base, operator: str, exponent):
    """``base ** exponent`` or ``base << exponent``, refused when the integer result would
    have more than :data:`MAX_INT_BITS` bits."""
    import math

    if isinstance(base, int) and isinstance(exponent, int) and exponent > 0:
        if operator == "<<":
            bits = base.bit_length() + exponent
        else:
            bits = exponent * math.log2(abs(base)) if abs(base) > 1 else 0.0
        if bits > MAX_INT_BITS:
            raise _Refused(
                f"{base} {operator} {exponent} has more than {MAX_INT_BITS:,} bits, the largest "
                "integer urdfcal's xacro makes"
            )
    return base**exponent if operator == "**" else base << exponent


def _safe_eval(text: str, symbols, local=None):
    """xacro's safe_eval, with the expression checked first, powers bounded and no
    builtins."""
    tree = ast.fix_missing_locations(_GuardPowers().visit(check_expression(text)))
    code = compile(tree, "<expression>", "eval")
    symbols.update({"__builtins__": {}, _POWER: _power})
    return eval(code, symbols, local)  # noqa: S307 - checked by check_expression


def _child() -> None:
    """The expansion process: read the request (JSON on stdin), lower the limits, expand,
    write the URDF bytes on stdout (exit 0) or one line (exit :data:`_FAILED`)."""
    import resource

    request = json.loads(sys.stdin.buffer.read())
    cpu, memory, output = request["limits"]
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    resource.setrlimit(resource.RLIMIT_FSIZE, (output + 2**20, output + 2**20))
    out = sys.stdout.buffer
    path = Path(request["path"])
    sys.stdout = sys.stderr  # xacro's own messages (stderr goes nowhere)
    try:
        result = _expand_here(request, path, output)
        status = 0
    except MemoryError:
        result = (
            f"{path.name}: xacro expansion needed more than {memory // 2**20} MB of memory, the "
            "most urdfcal allows (a macro or YAML file that multiplies without end?)"
        ).encode()
        status = _FAILED
    except UrdfError as exc:
        result, status = str(exc).encode("utf-8", "replace"), _FAILED
    out.write(result)
    out.flush()
    os._exit(status)


def _expand_here(request: dict, path: Path, limit: int) -> bytes:
    """The expansion in this process (the child): xacro patched as the module says; at
    most ``limit`` bytes."""
    import io

    import xacro

    sandbox = _Sandbox(request)
    sandbox.install()
    try:
        xacro.init_stacks(str(path))
        doc = sandbox.xacro_parse(io.BytesIO(base64.b64decode(request["data"])))
        xacro.process_doc(doc, mappings=request["args"])
        data = doc.toprettyxml(indent="  ", encoding="utf-8")
    except Exception as exc:  # xacro raises its own and assorted Python errors
        raise UrdfError(f"{path.name}: xacro cannot expand it ({_message(exc)})") from None
    if len(data) > limit:
        raise UrdfError(
            f"{path.name}: xacro expansion is larger than {limit / 2**20:g} MB, the most "
            "urdfcal reads (a macro that multiplies without end?)"
        )
    return data


class _Sandbox:
    """The child's replacements for xacro's file reading (only regular files inside the
    request's ``roots``), ``$(find)``, ``$(env)``/``$(optenv)``, ``load_yaml`` and
    ``$(eval)``; :meth:`install` patches them into the ``xacro`` modules."""

    def __init__(self, request: dict) -> None:
        import xacro
        from xacro import substitution_args

        self.roots = [Path(root) for root in request["roots"]]
        self.packages: dict[str, str] = request["packages"]
        self.env = bool(request["env"])
        self.xacro_parse = xacro.parse  # xacro's own, for the main document
        self.env_value = substitution_args._eval_env if self.env else self.no_env
        self.optenv_value = substitution_args._eval_optenv if self.env else self.no_env
        self.loader = _yaml_loader()

    def install(self) -> None:
        """Patch xacro and its substitution_args to use this sandbox (the main document is
        then parsed by :attr:`xacro_parse`, unchanged)."""
        import xacro
        from xacro import substitution_args

        substitution_args._eval_find = self.find
        substitution_args._eval = self.eval_substitution
        if not self.env:
            substitution_args._env = substitution_args._optenv = self.no_env
        xacro.safe_eval = _safe_eval
        xacro.parse = self.parse
        xacro.load_yaml = self.load_yaml
        symbols = xacro.create_global_symbols()  # picks up the load_yaml above
        symbols.pop("python", None)
        xacro._global_symbols = symbols

    def confine(self, filename: str, what: str) -> Path:
        """``filename`` resolved (links followed), if inside the allowed folders."""
        real = Path(os.path.realpath(filename))
        if not any(real.is_relative_to(root) for root in self.roots):
            raise _Refused(
                f"{what}: {filename} is outside the xacro file's folder and the --package-dir "
                "folders, the only places urdfcal's xacro reads"
            )
        return real

    def read(self, filename: str, limit: int, what: str) -> bytes:
        """The bytes of a regular file inside the allowed folders, at most ``limit``."""
        real = self.confine(filename, what)
        if not real.exists():
            raise _Refused(f"{what}: {filename}: no such file")
        if not real.is_file():
            raise _Refused(f"{what}: {filename} is not a regular file")
        with open(real, "rb") as file:
            data = file.read(limit + 1)
        if len(data) > limit:
            raise _Refused(f"{what}: {filename} is larger than {limit // 2**20} MB")
        return data

    def find(self, package: str) -> str:
        if package not in self.packages:
            raise _Refused(
                f"$(find {package}): package '{package}' is unknown; pass "
                f"--package-dir {package}=DIR"
            )
        return self.packages[package]

    @staticmethod
    def no_env(*_args, **_kwargs) -> str:
        raise _Refused("$(env ...) and $(optenv ...) are off; pass --xacro-env to read them")

    def parse(self, inp, filename=None):
        """xacro.parse: an included file is read inside the roots, entities refused."""
        from xml.dom import minidom

        import xacro

        from urdfcal.robot.document import MAX_BYTES, _parse

        if inp is None:
            if not self.confine(filename, "xacro:include").exists():  # optional includes skip it
                xacro.filestack.pop()
                error = FileNotFoundError(2, "No such file or directory", filename)
                raise xacro.XacroException(f"No such file or directory: {filename}", exc=error)
            data = self.read(filename, MAX_BYTES, "xacro:include")
            try:
                _parse(data, Path(filename))
            except UrdfError as exc:
                raise _Refused(f"xacro:include: {exc}") from None
            return minidom.parseString(data)
        return self.xacro_parse(inp, filename)

    def load_yaml(self, filename: str):
        import xacro

        filename = xacro.abs_filename_spec(filename)
        text = self.read(filename, MAX_YAML_BYTES, f"load_yaml('{filename}')")
        loader = self.loader(text)
        xacro.filestack.append(filename)
        try:
            node = loader.get_single_node()
            if node is not None and _yaml_size(node) > MAX_YAML_NODES:
                raise _Refused(
                    f"load_yaml('{filename}'): has more than {MAX_YAML_NODES:,} values with its "
                    "aliases expanded (a YAML alias bomb?)"
                )
            data = None if node is None else loader.construct_document(node)
            return xacro.YamlListWrapper.wrap(data)
        finally:
            loader.dispose()
            xacro.filestack.pop()
            xacro.all_includes.append(filename)

    def eval_substitution(self, text: str, context: dict) -> str:
        """$(eval ...): checked like ${...}, with roslaunch's names."""
        from xacro import substitution_args

        names = {k: v for k, v in substitution_args._eval_dict.items() if k != "__builtins__"}
        names.update(list=list, dict=dict, map=map, str=str, float=float, int=int)
        names.update(find=self.find, env=self.env_value, optenv=self.optenv_value)
        args = context.setdefault("arg", {})
        names["arg"] = lambda name: substitution_args.convert_value(
            substitution_args._eval_arg(name, args=args), "auto"
        )
        local = substitution_args._DictWrapper(args, names)
        return str(_safe_eval(text, {}, local))


def _yaml_loader():
    """PyYAML's safe loader with xacro's unit tags (``!degrees 90``), evaluated by the
    sandbox."""
    import xacro

    class Loader(_yaml().SafeLoader):
        """PyYAML's safe loader with xacro's unit tags, evaluated by the sandbox."""

    for unit in xacro.ConstructUnits:

        def construct(loader, node, factor=unit.value.conversion_constant):
            value = loader.construct_scalar(node)
            return float(_safe_eval(value, xacro._global_symbols)) * factor

        Loader.add_constructor(unit.value.tag, construct)
    return Loader


def _yaml():
    import yaml

    return yaml


def _yaml_size(root) -> int:
    """Nodes of a composed YAML document with every alias expanded (shared nodes counted
    at each use; a node inside itself once)."""
    yaml = _yaml()
    sizes: dict[int, int] = {}
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in sizes and not done:
            continue
        children = (
            node.value
            if isinstance(node, yaml.SequenceNode)
            else [n for pair in node.value for n in pair]
            if isinstance(node, yaml.MappingNode)
            else []
        )
        if done:
            sizes[id(node)] = 1 + sum(sizes.get(id(child), 1) for child in children)
            continue
        sizes[id(node)] = 1  # while open: a node reached from inside itself counts once
        stack.append((node, True))
        stack.extend((child, False) for child in children if id(child) not in sizes)
        if len(sizes) > MAX_YAML_NODES:
            return len(sizes)
    return sizes[id(root)]


def _message(exc: BaseException) -> str:
    """xacro's error as one line: a sandbox refusal or an undefined argument as itself."""
    from xacro import substitution_args

    seen: list[BaseException] = []
    error: BaseException | None = exc
    while error is not None and error not in seen:
        seen.append(error)
        if isinstance(error, _Refused):
            return str(error)
        if isinstance(error, substitution_args.ArgException):
            return f"undefined argument {error}; pass --xacro-arg {error}:=VALUE"
        if isinstance(error, MemoryError):
            raise MemoryError from None  # said by the caller, with the limit
        if isinstance(error, RecursionError):
            return "nested too deeply (a macro or include that recurses?)"
        error = getattr(error, "exc", None) or error.__cause__ or error.__context__
    return " ".join(str(exc).split()) or type(exc).__name__
