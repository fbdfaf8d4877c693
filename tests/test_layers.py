"""Imports flow one way: a module may import only modules of its own layer or of lower layers.

The layers, lowest first (a package's modules share its layer):

    0  _checks, progress, cache,    validation, the progress protocol, the compile cache,
       fingerprint                  the hash of what defines a system
    1  problem                      Problem and the System protocol
    2  costs, integrators
    3  ilqr                         the one iLQR/DDP solver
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
excluded) and fails on an import that goes up. ``ALLOWED_UP`` lists the exceptions, each with
its reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "freehorizon"

LAYERS = {
    "_checks": 0, "_files": 0, "_xla": 0, "progress": 0, "cache": 0, "fingerprint": 0,
    "problem": 1,
    "costs": 2, "integrators": 2,
    "ilqr": 3,
    "horizon": 4,
    "lqr": 5,
    "simulate": 6,
    "policy": 7, "mpc": 7, "certify": 7, "batch": 7,
    "systems": 8,
    "experiments": 9,
    "report": 10,
    "commands": 11,
    "cli": 12, "__main__": 12,
}

ALLOWED_UP = {
    # Problem.solve (the System protocol) delegates to the solver, which is built on Problem:
    # a deferred import inside the method, so importing problem never imports the solver.
    ("problem", "ilqr"): "Problem.solve delegates to freehorizon.ilqr.solve",
}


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


def _imports(tree: ast.AST, parts: tuple[str, ...]):
    """(line, top-level freehorizon module) for every import in ``tree``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                top = _top(alias.name)
                if top:
                    yield node.lineno, top
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against the importing module's package
                base = ("freehorizon",) + parts[: len(parts) - node.level]
                module = ".".join(base + ((node.module,) if node.module else ()))
            else:
                module = node.module or ""
            if module == "freehorizon":  # from freehorizon import ilqr, horizon, ...
                for alias in node.names:
                    if alias.name in LAYERS:
                        yield node.lineno, alias.name
            else:
                top = _top(module)
                if top:
                    yield node.lineno, top
        stack.extend(ast.iter_child_nodes(node))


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
