"""MkDocs hook: the docstrings' Sphinx roles (:func:`name`, :class:`~gpom.core.scan.Scan`...)
shown as the code they name, as Sphinx would (``~`` keeps the last part of the name)."""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:func|class|meth|mod|data|attr|exc|obj):<code>(~?)([^<]*)</code>")


def _code(match: re.Match) -> str:
    tilde, name = match.groups()
    return f"<code>{name.rsplit('.', 1)[-1] if tilde else name}</code>"


def on_page_content(html: str, **kwargs) -> str:
    return _ROLE.sub(_code, html)
