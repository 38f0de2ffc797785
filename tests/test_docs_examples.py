"""Every ```python example of the documentation runs.

The test collects the fenced ``python`` blocks of every Markdown page under ``docs/`` and of
``README.md``, and runs each page's blocks in order in one namespace (``exec``), so a later
block may use the names of an earlier one.  Any exception fails the page's test, and the
traceback points at the line of the Markdown file.

A page whose examples need the Bullet harness carries the marker comment
``<!-- docs-test: requires pybullet -->``; its test is skipped when pybullet is not installed.
Every other page must run with the core dependencies.

Printed outputs are compared, doctest-style: a ``print(...)`` whose line ends with
``# -> EXPECTED`` must print EXPECTED.  Whitespace is ignored; a number matches within one unit
of its last written digit (``0.42`` matches 0.4213, ``0.`` matches 0.3); ``...`` stands for any
text; `` -- `` ends the expectation and starts a remark.  A ``# ->`` line that never runs fails
the page, and so does one that runs several times with different outputs.

Output blocks are compared by the same rules: a fenced ``text`` block whose nearest fenced block
before it (with only prose between) is a ``python`` block must be what that block prints, all of
it, in order (``...`` skips what the page does not show).  A ``text`` block after a block of
another language (a shell command) cannot be checked and fails the page: write such a transcript
as ``console``.
"""

from __future__ import annotations

import ast
import io
import re
import sys
import textwrap
import tokenize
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


_SNIPPET = re.compile(r'^--8<-- "(?P<path>[^"]+)"[ \t]*$', re.MULTILINE)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """``(first line number of the code, dedented code)`` of every python block of a page.

    A block that includes a file (``--8<-- "examples/x.py"``, as the docs build does) runs that
    file's code.
    """
    blocks = []
    for match in _BLOCK.finditer(text):
        line = text.count("\n", 0, match.start("body")) + 1
        body = textwrap.dedent(match.group("body"))
        body = _SNIPPET.sub(lambda m: (ROOT / m.group("path")).read_text(encoding="utf-8"), body)
        blocks.append((line, body))
    return blocks


# Any fenced block: its info string's first word (the language) and its body.
_FENCED = re.compile(
    r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*\{?\.?(?P<lang>[\w+-]*)[^\n]*\n"
    r"(?P<body>.*?)"
    r"^(?P=indent)(?P=fence)[ \t]*$",
    re.MULTILINE | re.DOTALL,
)


def output_blocks(text: str) -> dict[int, tuple[int, str]]:
    """``{index of a python block: (line of the output block, its text)}`` for a page.

    An output block is a fenced ``text`` block whose nearest fenced block before it is the python
    block (the index counts the page's python blocks in order, as :func:`python_blocks` does).
    """
    found: dict[int, tuple[int, str]] = {}
    previous: str | None = None
    n_python = 0
    for match in _FENCED.finditer(text):
        lang = match.group("lang").lower()
        line = text.count("\n", 0, match.start("body")) + 1
        if lang == "text" and previous is not None:
            if previous not in ("python", "py"):
                raise AssertionError(
                    f"line {line}: a text block after a {previous} block cannot be checked (write it as console)"
                )
            found[n_python - 1] = (line, textwrap.dedent(match.group("body")))
        if lang in ("python", "py"):
            n_python += 1
        previous = lang or "plain"
    return found


PAGES_WITH_CODE = [page for page in _pages() if python_blocks(page.read_text(encoding="utf-8"))]

_NUMBER = r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?"
_TOKEN = re.compile(rf"(?P<num>{_NUMBER})|(?P<dots>\.\.\.)|(?P<word>[A-Za-z_][A-Za-z_0-9]*)|(?P<other>\S)")


def tokens(text: str) -> list[tuple[str, str]]:
    """``(kind, text)`` tokens of a printed output: numbers, ``...``, words, single characters."""
    return [(m.lastgroup or "", m.group()) for m in _TOKEN.finditer(text)]


def _unit(literal: str) -> float:
    """One unit of the last written digit of a number literal (``0.42`` -> 0.01, ``3`` -> 1)."""
    mantissa, _, exponent = literal.lower().partition("e")
    decimals = len(mantissa.split(".", 1)[1]) if "." in mantissa else 0
    return 10.0 ** (-decimals + (int(exponent) if exponent else 0))


def output_matches(actual: str, expected: str) -> bool:
    """Whether ``actual`` printed output matches the ``expected`` text of a ``# ->`` comment."""
    got, want = tokens(actual), tokens(expected)

    def match(i: int, j: int) -> bool:
        if j == len(want):
            return i == len(got)
        kind, text = want[j]
        if kind == "dots":
            return any(match(k, j + 1) for k in range(i, len(got) + 1))
        if i == len(got):
            return False
        gkind, gtext = got[i]
        if kind == "num" and gkind == "num":
            ok = abs(float(gtext) - float(text)) <= _unit(text) * (1 + 1e-9)
        else:
            ok = gtext == text
        return ok and match(i + 1, j + 1)

    return match(0, 0)


def expectations(code: str, first_line: int) -> dict[tuple[int, int], str]:
    """``{(first, last line of a print call): expected}`` for the ``# ->`` comments of a block."""
    comments = {}
    for tok in tokenize.generate_tokens(io.StringIO(code).readline):
        if tok.type == tokenize.COMMENT and tok.string.startswith("# ->"):
            text = tok.string[4:].split(" -- ", 1)[0].strip()
            comments[tok.start[0]] = text
    found = {}
    for node in ast.walk(ast.parse(code)):
        is_print = isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print"
        if is_print and node.end_lineno in comments:
            found[(node.lineno + first_line - 1, node.end_lineno + first_line - 1)] = comments.pop(node.end_lineno)
    assert not comments, (
        f"'# ->' comments not at the end of a print call: lines {[first_line - 1 + k for k in comments]}"
    )
    return found


class _Recorder:
    """A ``print`` that also records each call's output with the line it was called from."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.calls: list[tuple[int, str]] = []
        self.printed: list[str] = []  # every output to stdout, in order, wherever print was called

    def __call__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003 - print's signature
        buffer = io.StringIO()
        print(*args, **{**kwargs, "file": buffer})
        frame = sys._getframe(1)
        while frame is not None and frame.f_code.co_filename != self.name:
            frame = frame.f_back
        if frame is not None and "file" not in kwargs:
            self.calls.append((frame.f_lineno, buffer.getvalue()))
        if kwargs.get("file") in (None, sys.stdout):
            self.printed.append(buffer.getvalue())
        print(*args, **kwargs)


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
    recorder = _Recorder(name)
    namespace["print"] = recorder
    expected: dict[tuple[int, int], str] = {}
    shown = output_blocks(text)
    printed: dict[int, str] = {}
    with np.printoptions():  # a page's np.set_printoptions must not leak into the next page
        for index, (line, code) in enumerate(python_blocks(text)):
            expected.update(expectations(code, line))
            before = len(recorder.printed)
            # pad with blank lines so that tracebacks give the line number in the Markdown file
            exec(compile("\n" * (line - 1) + code, name, "exec"), namespace)
            printed[index] = "".join(recorder.printed[before:])
    outputs: dict[tuple[int, int], set[str]] = {}
    for lineno, out in recorder.calls:
        for span in expected:
            if span[0] <= lineno <= span[1]:
                outputs.setdefault(span, set()).add(out.rstrip("\n"))
    problems = []
    for span, want in sorted(expected.items()):
        got = outputs.get(span)
        if got is None:
            problems.append(f"{name}:{span[1]}: never printed (expected {want!r})")
        elif len(got) > 1 or not output_matches(next(iter(got)), want):
            problems.append(f"{name}:{span[1]}: printed {sorted(got)!r}, expected {want!r}")
    for index, (line, block) in sorted(shown.items()):
        if not output_matches(printed[index], block):
            problems.append(f"{name}:{line}: the output block is not what the code above it prints:\n{printed[index]}")
    assert not problems, "\n".join(problems)


def test_examples_are_found() -> None:
    """The block parser sees the examples of the pages that are known to have some."""
    for page in ("quickstart.md", "pipeline.md", "qp.md"):
        assert python_blocks((ROOT / "docs" / page).read_text(encoding="utf-8")), page
    sample = "text\n\n    ```python\n    x = 1\n    ```\n\n```py title='t'\ny = x\n```\n\n```bash\nz\n```\n"
    assert python_blocks(sample) == [(4, "x = 1\n"), (8, "y = x\n")]


def test_output_blocks_are_found() -> None:
    """A text block is the output of the python block right before it, and only of that one."""
    sample = (
        "```text\ndiagram\n```\n\n```python\nprint(1)\n```\n\nprints\n\n```text\n1\n```\n\n"
        "```python\nx = 2\n```\n\n    ```python\n    print(x)\n    ```\n\n    ```text\n    2\n    ```\n"
    )
    assert output_blocks(sample) == {0: (12, "1\n"), 2: (24, "2\n")}
    with pytest.raises(AssertionError, match="after a bash block"):
        output_blocks("```bash\nls\n```\n\n```text\nfile\n```\n")


def test_every_output_block_is_checked() -> None:
    """The pages known to show an output block are found to have one."""
    for page in ("README.md", "docs/quickstart.md", "docs/pipeline.md"):
        assert output_blocks((ROOT / page).read_text(encoding="utf-8")), page


@pytest.mark.parametrize(
    "actual, expected, ok",
    [
        ("0.4213", "0.42", True),
        ("0.4313", "0.42", False),
        ("[0.     0.3679] [  inf 0.006]", "[0. 0.3679] [inf 0.006]", True),
        ("1 ('collision[1,0]',)", "1 ('collision[1,0]',)", True),
        ("1", "1 ('collision[1,0]',)", False),
        ("1 ('collision[1,0]',)", "1", False),
        ("points | an array of shape (81, 3) | got (80, 3)", "points | an array of shape (81, 3) | ...", True),
        ("True [False False]", "True [False True]", False),
        ("1.0e-05", "1e-5", True),
        ("-0.2", "0.2", False),
    ],
)
def test_output_matching(actual: str, expected: str, ok: bool) -> None:
    assert output_matches(actual, expected) is ok


def test_expectations_are_read_from_print_calls() -> None:
    code = "x = 1\nprint(x)  # -> 1 -- a remark\nprint(\n    x + 1,\n)  # -> 2\nprint(x)  # a plain comment\n"
    assert expectations(code, 10) == {(11, 11): "1", (12, 14): "2"}
