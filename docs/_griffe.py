"""Griffe extension: the docstrings' Sphinx roles (``:func:`x` ``) read as Markdown code.

The package's docstrings cross-reference with reST roles (``:class:`Problem` ``,
``:mod:`.riccati` ``); mkdocstrings renders Markdown, where a role would show as literal
text. Each role becomes inline code of its target (a leading ``~`` or ``.`` dropped).
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|attr|data|exc|obj|const)?:`~?\.?([^`]+)`")


class SphinxRoles(griffe.Extension):
    def on_instance(self, *, obj, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = ROLE.sub(r"`\1`", obj.docstring.value)
