"""Griffe extension: the docstrings read as the Markdown that mkdocstrings renders.

The package's docstrings cross-reference with reST roles (``:class:`Problem` ``,
``:mod:`.riccati` ``), which Markdown would show as literal text: each role becomes inline
code of its target (a leading ``~`` or ``.`` dropped). The ``*`` of ``T*`` is escaped as on
the pages (``escape_stars`` of docs/_hooks.py), so ``[T*+1, n], us [T*, m]`` is not emphasis.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|attr|data|exc|obj|const)?:`~?\.?([^`]+)`")

_spec = importlib.util.spec_from_file_location("freehorizon_docs_hooks", Path(__file__).with_name("_hooks.py"))
_hooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_hooks)


class DocstringMarkdown(griffe.Extension):
    def on_instance(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = _hooks.escape_stars(ROLE.sub(r"`\1`", obj.docstring.value))
