"""Imports flow one way: a module may import only modules of its own layer or of lower layers.

The layers, lowest first (a package's modules share its layer):

    0  _checks, _xla, progress,     validation, XLA's flags, the progress protocol, the compile
       cache, fingerprint           cache, the hash of what defines a system
    1  costs, integrators
    2  ilqr                         the one iLQR/DDP solver, typed against its JaxProblem protocol
    3  problem                      Problem (a JaxProblem) and the System protocol
    4  horizon                      AC-OCP: the first-hitting-time search
    5  lqr
    6  simulate
    7  policy, mpc, certify, batch
    8  systems                      the registry and the models (MuJoCo included)
    9  experiments                  the paper's experiments, returning frozen results
    10 report                       serialization, figures, video
    11 commands                     the command line's commands
    12 cli, __main__

The test walks every module's ``ast`` (function bodies included, ``if TYPE_CHECKING:`` blocks
excluded) and fails on an import that goes up. There is no exception: ``ALLOWED_UP`` is empty,
and an entry added to it must say why the import cannot go the other way. The solver sits
below ``problem`` because it reads a problem through the :class:`freehorizon.ilqr.JaxProblem`
protocol, which ``Problem`` implements. Within a layer, modules import each other without an
import circle (``test_no_import_circles``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "freehorizon"

LAYERS = {
    "_checks": 0, "_files": 0, "_xla": 0, "progress": 0, "cache": 0, "fingerprint": 0,
    "_fingerprint_names": 0,
    "costs": 1, "integrators": 1,
    "ilqr": 2,
    "problem": 3,
    "horizon": 4,
    "lqr": 5,
    "simulate": 6,
    "policy": 7, "mpc": 7, "certify": 7, "batch": 7,
    "systems": 8,
    "experiments": 9,
    "report": 10, "reproduce": 10,
    "commands": 11,
    "cli": 12, "__main__": 12,
}

ALLOWED_UP: dict[tuple[str, str], str] = {}  # (importer, imported) -> why it cannot go the other way


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).with_suffix("")
        if rel.parts == ("__init__",):
            continue  # the package root re-exports the public API from every layer
        yield rel.parts, path


def _top(name: str) -> str | None:
    """The top-level freehorizon module an absolute import names, or None for other packages."""
    parts = name.split(".")
    if parts[0] != "freehorizon" or len(parts) < 2:
        return None
    return parts[1]


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imported(tree: ast.AST, parts: tuple[str, ...]):
    """(line, module, names) for every import of freehorizon in ``tree``: ``module`` dotted below
    freehorizon (``"horizon.check"``; ``""`` for the package root), ``names`` what a ``from``
    import takes from it (empty for ``import``)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if _top(alias.name):
                    yield node.lineno, alias.name.partition(".")[2], ()
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the importing module's package
                base = ("freehorizon",) + parts[: len(parts) - node.level]
                module = ".".join(base + ((node.module,) if node.module else ()))
            else:
                module = node.module or ""
            if module == "freehorizon" or _top(module):
                yield node.lineno, module.partition(".")[2], tuple(alias.name for alias in node.names)
        stack.extend(ast.iter_child_nodes(node))


def _imports(tree: ast.AST, parts: tuple[str, ...]):
    """(line, top-level freehorizon module) for every import in ``tree``."""
    for line, module, names in _imported(tree, parts):
        if module:
            yield line, module.split(".")[0]
        else:  # from freehorizon import ilqr, horizon, ...
            yield from ((line, name) for name in names if name in LAYERS)


def _import_graph(sources) -> dict[str, set[str]]:
    """Module -> the modules it imports, over ``sources`` = (parts, source text) pairs; a package
    is named by its folder (``"ilqr"`` for ilqr/__init__.py), a ``from`` import of a submodule
    (``from freehorizon.horizon import check``) is an import of that submodule."""
    trees = {
        ".".join(parts[:-1] if parts[-1] == "__init__" else parts): (parts, ast.parse(text))
        for parts, text in sources
    }
    graph: dict[str, set[str]] = {}
    for me, (parts, tree) in trees.items():
        targets = set()
        for _, module, names in _imported(tree, parts):
            targets.add(module)
            targets.update(f"{module}.{name}" if module else name for name in names)
        graph[me] = (targets & trees.keys()) - {me}
    return graph


def _circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (a list of modules, the first repeated at the end), or None."""
    done: set[str] = set()
    for root in sorted(graph):
        path, on_path, stack = [], set(), [(root, iter(sorted(graph[root])))]
        if root in done:
            continue
        path.append(root)
        on_path.add(root)
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                stack.pop()
                done.add(path.pop())
                on_path.discard(node)
            elif child in on_path:
                return path[path.index(child):] + [child]
            elif child not in done:
                path.append(child)
                on_path.add(child)
                stack.append((child, iter(sorted(graph[child]))))
    return None


def test_every_module_has_a_layer():
    unknown = sorted({parts[0] for parts, _ in _modules()} - set(LAYERS))
    assert not unknown, f"modules without a layer in tests/test_layers.py: {unknown}"


_ALL = list(_modules())


@pytest.mark.parametrize("parts, path", _ALL, ids=["/".join(parts) for parts, _ in _ALL])
def test_imports_flow_downwards(parts, path):
    me = parts[0]
    tree = ast.parse(path.read_text(), filename=str(path))
    bad = [
        f"{path.relative_to(PACKAGE.parent)}:{line} imports freehorizon.{top} (layer {LAYERS[top]}) "
        f"from layer {LAYERS[me]}"
        for line, top in _imports(tree, parts)
        if top in LAYERS and LAYERS[top] > LAYERS[me] and (me, top) not in ALLOWED_UP
    ]
    assert not bad, "\n".join(bad)


def test_the_walker_sees_an_upward_import(tmp_path):
    """The check itself can fail: a planted upward import (inside a function) is found."""
    tree = ast.parse("def f():\n    from freehorizon.cli import app\n")
    assert [top for _, top in _imports(tree, ("ilqr", "solve"))] == ["cli"]
    guarded = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from freehorizon.cli import app\n")
    assert list(_imports(guarded, ("ilqr",))) == []


def test_no_import_circles():
    """No module imports itself through others (function bodies included), within a layer too."""
    circle = _circle(_import_graph((parts, path.read_text()) for parts, path in _ALL))
    assert circle is None, "import circle: " + " -> ".join(circle)


def test_the_circle_finder_sees_a_planted_circle():
    """The check itself can fail: a circle through a package's __init__ and a deferred import is found."""
    sources = [
        (("horizon", "__init__"), "from freehorizon.horizon.result import HorizonResult\n"),
        (("horizon", "result"), "from freehorizon.horizon.check import CHECK_RTOL\n"),
        (("horizon", "check"), "def f():\n    from freehorizon.horizon import HorizonResult\n"),
        (("ilqr", "solve"), "from freehorizon.horizon import check\n"),
    ]
    assert _circle(_import_graph(sources)) == ["horizon", "horizon.result", "horizon.check", "horizon"]
    without = sources[:2] + [(("horizon", "check"), "def f():\n    import numpy\n")] + sources[3:]
    assert _circle(_import_graph(without)) is None
