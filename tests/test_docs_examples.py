"""Every ```python example of the documentation runs.

The test collects the fenced ``python`` blocks of every Markdown page under ``docs/`` and of
``README.md``, and runs each page's blocks in order in one namespace (``exec``), so a later
block may use the names of an earlier one.  Any exception fails the page's test, and the
traceback points at the line of the Markdown file.

A page whose examples need the Bullet harness carries the marker comment
``<!-- docs-test: requires pybullet -->``; its test is skipped when pybullet is not installed.
Every other page must run with the core dependencies.
"""

from __future__ import annotations

import re
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PYBULLET_MARKER = "<!-- docs-test: requires pybullet -->"

# An opening fence (``` or ~~~, optionally indented, e.g. inside an admonition) whose info
# string starts with "python" or "py", up to the closing fence of the same kind and indent.
_BLOCK = re.compile(
    r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*\{?\.?(?:python|py)\b[^\n]*\n"
    r"(?P<body>.*?)"
    r"^(?P=indent)(?P=fence)[ \t]*$",
    re.MULTILINE | re.DOTALL,
)


def _pages() -> list[Path]:
    pages = sorted((ROOT / "docs").rglob("*.md"))
    readme = ROOT / "README.md"
    if readme.exists():
        pages.append(readme)
    return pages


def python_blocks(text: str) -> list[tuple[int, str]]:
    """``(first line number of the code, dedented code)`` of every python block of a page."""
    blocks = []
    for match in _BLOCK.finditer(text):
        line = text.count("\n", 0, match.start("body")) + 1
        blocks.append((line, textwrap.dedent(match.group("body"))))
    return blocks


PAGES_WITH_CODE = [page for page in _pages() if python_blocks(page.read_text(encoding="utf-8"))]


@pytest.mark.parametrize("page", PAGES_WITH_CODE, ids=[str(p.relative_to(ROOT)) for p in PAGES_WITH_CODE])
def test_page_examples_run(page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    text = page.read_text(encoding="utf-8")
    if PYBULLET_MARKER in text:
        pytest.importorskip("pybullet")
    # the examples import dr_qp from the checkout even when it is not installed
    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.chdir(tmp_path)  # examples that write files write them here
    name = str(page.relative_to(ROOT))
    # a real module, so that classes and dataclasses defined by an example behave normally
    module = types.ModuleType("docs_example")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    namespace = module.__dict__
    with np.printoptions():  # a page's np.set_printoptions must not leak into the next page
        for line, code in python_blocks(text):
            # pad with blank lines so that tracebacks give the line number in the Markdown file
            exec(compile("\n" * (line - 1) + code, name, "exec"), namespace)


def test_examples_are_found() -> None:
    """The block parser sees the examples of the pages that are known to have some."""
    for page in ("quickstart.md", "pipeline.md", "qp.md"):
        assert python_blocks((ROOT / "docs" / page).read_text(encoding="utf-8")), page
    sample = "text\n\n    ```python\n    x = 1\n    ```\n\n```py title='t'\ny = x\n```\n\n```bash\nz\n```\n"
    assert python_blocks(sample) == [(4, "x = 1\n"), (8, "y = x\n")]
