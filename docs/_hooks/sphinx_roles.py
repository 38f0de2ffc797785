"""MkDocs hook: turn the Sphinx roles of dr_qp's docstrings into cross-references.

The docstrings are Google style but name other objects with Sphinx roles
(``:func:`dr_qp.rest_distances```, ``:class:`~dr_qp.NoSolutionFound```), which Markdown renders
literally as ``:func:<code>...</code>``.  This hook rewrites each of them into an optional
autorefs link: the role disappears, and the name links to its API entry when one exists
(a name without a module is looked up in the page's module, then at the package root).
"""

from __future__ import annotations

import re
from typing import Any

_ROLE = re.compile(r":(?:func|class|meth|data|attr|mod|exc|obj):<code>(?P<tilde>~?)(?P<name>[\w.]+)</code>")


def _module_of(src_uri: str) -> str | None:
    """``api/collision.md`` -> ``dr_qp.collision``; other pages have no module."""
    match = re.fullmatch(r"api/(\w+)\.md", src_uri)
    return None if match is None or match.group(1) == "index" else f"dr_qp.{match.group(1)}"


def on_page_content(html: str, page: Any, **kwargs: Any) -> str:
    module = _module_of(page.file.src_uri)

    def link(match: re.Match[str]) -> str:
        name = match["name"]
        shown = name.rsplit(".", 1)[-1] if match["tilde"] else name
        if name.startswith("dr_qp"):
            identifier, slug = name, None
        else:
            identifier = f"{module}.{name}" if module else f"dr_qp.{name}"
            slug = f"dr_qp.{name}" if module else None
        slug_attr = f' slug="{slug}"' if slug else ""
        return f'<autoref identifier="{identifier}"{slug_attr} optional><code>{shown}</code></autoref>'

    return _ROLE.sub(link, html)
