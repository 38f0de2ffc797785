"""Repository hygiene: the code and docs cite only what the repository contains."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE = "DESIGN" + ".md"  # a design note that is not part of the repository


def _tracked_text_files() -> list[Path]:
    try:
        names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):  # not a git checkout: every file
        return [p for p in ROOT.rglob("*") if p.suffix in {".py", ".md", ".toml", ".yml"}]
    return [ROOT / n for n in names.splitlines() if n.endswith((".py", ".md", ".toml", ".yml", ".cff"))]


def test_nothing_cites_a_file_outside_the_repository():
    citing = [
        str(p.relative_to(ROOT))
        for p in _tracked_text_files()
        if p.exists() and OUTSIDE in p.read_text(encoding="utf-8")
    ]
    assert not citing, citing


LIBRARY = ROOT / "dr_qp"
#: issue 23's sizes: lines per library module (controller.py: fewer), per function
MODULE_LINES, CONTROLLER_LINES, FUNCTION_LINES = 450, 300, 70


def _library() -> list[tuple[Path, str]]:
    return [(p, p.read_text(encoding="utf-8")) for p in sorted(LIBRARY.glob("*.py"))]


def test_library_modules_and_functions_keep_their_sizes():
    import ast

    too_long = []
    for path, text in _library():
        limit = CONTROLLER_LINES if path.name == "controller.py" else MODULE_LINES
        if len(text.splitlines()) > limit:
            too_long.append(f"{path.name}: {len(text.splitlines())} lines (at most {limit})")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno is not None:
                length = node.end_lineno - node.lineno + 1
                if length > FUNCTION_LINES:
                    too_long.append(f"{path.name}:{node.lineno} {node.name}: {length} lines (at most {FUNCTION_LINES})")
    assert not too_long, too_long


def test_library_imports_no_private_name_and_ignores_no_type():
    import ast

    found = []
    for path, text in _library():
        if "type: ignore" in text:
            found.append(f"{path.name}: type: ignore")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom) and node.level:  # from .module import name
                found += [f"{path.name}:{node.lineno} {a.name}" for a in node.names if a.name.startswith("_")]
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                found += [f"{path.name}:{node.lineno} {n}" for n in names if n.split(".")[0] == "pybullet"]
    assert not found, found
