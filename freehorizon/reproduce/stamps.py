"""The code a part's stored results come from: ``code_stamp(part)`` and the source hash under it.

``code_fingerprint(*code)`` is the sha256 of the source code ``code`` runs: each function or
class in ``code`` by its own source, each named module by its whole file, and every module of
the same top-level package they import (at module level or inside functions, relative imports
resolved), transitively, with each one's parent packages. A module counts as its syntax tree
without docstrings and positions (``ast.dump``), so comments, docstrings, blank lines, the
checkout's folder, file times and ``.pyc`` files leave the digest unchanged; any other edit
changes it. Modules outside the package (jax, numpy, mujoco) are not read: their versions pin
them.

``code_stamp(part) = {"freehorizon": version, "code": code_fingerprint(part.run, Steps,
"freehorizon.report.serialize", *part.code)}``: a part's ``run`` function, the step runner, the
serializer and the helpers the part names, with every freehorizon module they import (the
experiment, its plots, the system, the solver, ``freehorizon/__init__``). Each part has its own
stamp, so a fix in the MuJoCo backend leaves the car's parts current and a fix in the iLQR
solver makes every part stale (:mod:`freehorizon.reproduce.plan`). The references and the
verdict rules are not in a stamp: a stored part's rows are derived again from its step data
with the references as they are now.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib
import importlib.util
import inspect
import struct
import textwrap
from pathlib import Path

from freehorizon.reproduce.steps import Part, Steps


class Unstampable(ValueError):
    """Code whose source cannot be read or parsed (a module without a ``.py`` file, a builtin)."""


_STAMPS: dict[str, dict] = {}  # part name -> its code_stamp, computed once per process


def code_stamp(part: Part) -> dict:
    """The code a part's stored results come from: ``{"freehorizon": version, "code": sha256 hex}``
    (module docstring: what ``code`` covers). The same in every process for the same source.

    Computed once per process, at the first call (a run stamps every part it selects before it
    computes anything), and every module it hashes is imported then: a source file edited while
    a long run goes on neither changes the stamp nor the code the run executes.
    """
    if part.name not in _STAMPS:
        import freehorizon

        code = (part.run, Steps, "freehorizon.report.serialize", *part.code)
        for name in code_modules(*code):
            importlib.import_module(name)
        _STAMPS[part.name] = {"freehorizon": freehorizon.__version__, "code": code_fingerprint(*code)}
    return dict(_STAMPS[part.name])


def stamp_text(stamp: dict | None) -> str:
    """``"freehorizon 0.1.0, code 8d971f5a4b35"`` (12 hex digits), or ``"no code recorded"``."""
    if not isinstance(stamp, dict) or "code" not in stamp:
        return "no code recorded"
    return f"freehorizon {stamp.get('freehorizon')}, code {str(stamp['code'])[:12]}"


# ----------------------------------------------------------------------------- the source hash


def _put(h, tag: str, data: bytes = b"") -> None:
    """One tagged, length-prefixed token into the sha256 ``h``."""
    h.update(tag.encode() + b"\0" + struct.pack("<Q", len(data)) + data)


def _qualname(obj) -> str:
    return f"{getattr(obj, '__module__', None)}.{getattr(obj, '__qualname__', getattr(obj, '__name__', '?'))}"


def code_fingerprint(*code) -> str:
    """The sha256 hex digest of the source code that ``code`` (module names, functions, classes)
    runs, the same in every process (module docstring). A module reached only through
    ``importlib.import_module`` of a computed name is not found: name it in ``code``. Code without a
    readable ``.py`` source raises :class:`Unstampable`."""
    h = hashlib.sha256()
    objects, modules = _code_parts(code)
    for name, tree in objects:
        _put(h, "object", name.encode())
        _put(h, "ast", ast.dump(tree).encode())
    for name in modules:
        _put(h, "module", name.encode())
        _put(h, "ast", _module_ast(name).encode())
    return h.hexdigest()


def code_modules(*code) -> tuple[str, ...]:
    """The package modules :func:`code_fingerprint` of ``code`` reads, sorted: what a caller imports
    when it stamps results, so that the code it runs is the code it hashed."""
    return _code_parts(code)[1]


def _code_parts(code) -> tuple[list[tuple[str, ast.AST]], tuple[str, ...]]:
    """(name, syntax tree) of each function or class in ``code``, sorted by name, and the sorted
    closure of the package modules they and the named modules import."""
    objects, modules = [], set()
    for item in sorted(code, key=_code_name):
        if isinstance(item, str):
            modules.add(item)
            continue
        module = getattr(item, "__module__", None)
        try:
            source = textwrap.dedent(inspect.getsource(item))
        except (OSError, TypeError) as exc:
            raise Unstampable(f"code {_code_name(item)}: its source cannot be read ({exc})") from exc
        tree = _without_docstrings(ast.parse(source))
        objects.append((_code_name(item), tree))
        modules |= _imports(tree, module, _is_package(module))
    return objects, tuple(sorted(_module_closure(modules)))


def _code_name(item) -> str:
    return item if isinstance(item, str) else _qualname(item)


def _without_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(
                    first.value.value, str):
                node.body = node.body[1:] or [ast.Pass()]
    return tree


def _source_file(module: str) -> Path:
    """The ``.py`` file of ``module``, found from its top-level package's folder (nothing is imported)."""
    top, *rest = module.split(".")
    spec = importlib.util.find_spec(top)
    if spec is None or not spec.submodule_search_locations:
        raise Unstampable(f"code {module}: {top} is not a package with a source folder")
    base = Path(next(iter(spec.submodule_search_locations))).joinpath(*rest)
    for path in (base / "__init__.py", base.with_suffix(".py")):
        if path.is_file():
            return path
    raise Unstampable(f"code {module}: no source file {base}.py or {base}/__init__.py")


def _is_package(module: str | None) -> bool:
    return bool(module) and _source_file(module).name == "__init__.py"


def _imports(tree: ast.AST, module: str | None, is_package: bool) -> set[str]:
    """The modules of ``module``'s top-level package that ``tree`` imports (submodules named by
    ``from X import name`` included)."""
    if not module:
        return set()
    top = module.split(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                here = module.split(".") if is_package else module.split(".")[:-1]
                base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.add(base)
            for alias in node.names:
                try:
                    _source_file(f"{base}.{alias.name}")
                    found.add(f"{base}.{alias.name}")
                except Unstampable:
                    pass  # a name defined in ``base``, not a submodule
    return {m for m in found if m == top or m.startswith(top + ".")}


def _module_closure(modules: set[str]) -> set[str]:
    seen: set[str] = set()
    todo = list(modules)
    while todo:
        name = todo.pop()
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            parent = ".".join(parts[:k])
            if parent not in seen:
                seen.add(parent)
                todo += sorted(_module_imports(parent))
    return seen


def _module_imports(module: str) -> set[str]:
    return _parsed(module)[1]


def _module_ast(module: str) -> str:
    return _parsed(module)[0]


def _parsed(module: str) -> tuple[str, set[str]]:
    path = _source_file(module)
    stat = path.stat()
    return _parse_file(module, str(path), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=None)
def _parse_file(module: str, path: str, mtime_ns: int, size: int) -> tuple[str, frozenset[str]]:
    """A module's syntax tree (no docstrings, no positions) and its imports; the file's time and
    size only key this cache, they are not hashed."""
    try:
        tree = _without_docstrings(ast.parse(Path(path).read_bytes(), filename=path))
    except (OSError, SyntaxError, ValueError) as exc:
        raise Unstampable(f"code {module}: {path} cannot be parsed ({exc})") from exc
    return ast.dump(tree), frozenset(_imports(tree, module, Path(path).name == "__init__.py"))
