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
