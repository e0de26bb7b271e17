"""Griffe extension for the API reference: Sphinx cross-reference roles in docstrings as code.

helilab's docstrings name other objects as ``:func:`designs.design``` or ``:class:`~designs.Topology```
(Sphinx roles); mkdocstrings renders Markdown, where those would show as literal text. This turns each
role into inline code: the full dotted name, or its last part when the name starts with ``~``.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|exc|obj|const|ref|term):`(~?)([^`]+)`")


def plain(text: str) -> str:
    """``text`` with every Sphinx role replaced by inline code of the name it refers to."""
    return ROLE.sub(lambda m: f"`{m.group(2).rsplit('.', 1)[-1] if m.group(1) else m.group(2)}`", text)


class SphinxRoles(griffe.Extension):
    """Rewrite the roles of every docstring griffe loads."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = plain(obj.docstring.value)
