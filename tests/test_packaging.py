"""The installed distribution: no generic top-level name in site-packages, and extras that each work alone."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_installed_package_is_named_after_dr_qp():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    assert all(name == "dr_qp" or name.startswith("dr_qp_") for name in config["packages"])
    assert config["package-dir"] == {"dr_qp": "dr_qp", "dr_qp_sim": "sim", "dr_qp_bench": "bench", "dr_qp_cli": "cli"}
    for folder in config["package-dir"].values():  # every listed folder is a package of the repository
        assert (ROOT / folder / "__init__.py").exists()


def test_the_command_is_the_cli_package():
    (script,) = [e for e in importlib.metadata.entry_points(group="console_scripts") if e.name == "dr-qp"]
    assert script.value == "dr_qp_cli:main"
    import dr_qp_cli

    assert script.load() is dr_qp_cli.main


def _extras() -> dict[str, list[str]]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["optional-dependencies"]


def _closure(name: str, extras: dict[str, list[str]]) -> set[str]:
    """Every requirement an extra installs, its nested ``dr_qp[...]`` extras resolved."""
    out: set[str] = set()
    for req in extras[name]:
        nested = re.fullmatch(r"dr_qp\[(.*)\]", req)
        if nested:
            for inner in nested.group(1).split(","):
                out |= _closure(inner.strip(), extras)
        else:
            out.add(req)
    return out


@pytest.mark.parametrize("extra", ["gym", "web"])
def test_an_extra_whose_code_runs_the_harness_brings_the_sim_extra(extra):
    extras = _extras()
    assert set(extras["sim"]) <= _closure(extra, extras), f"pip install -e '.[{extra}]' alone lacks pybullet"


def test_the_readme_names_only_extras_that_exist():
    named = set(re.findall(r'pip install -e "\.\[([\w,]+)\]"', (ROOT / "README.md").read_text(encoding="utf-8")))
    extras = _extras()
    for group in named:
        assert set(group.split(",")) <= set(extras), group


def test_import_dr_qp_leaves_scipy_and_the_solvers_for_later():
    """scipy and qpsolvers took most of ``import dr_qp``'s time; they are imported on first use (dr_qp.lazy)."""
    code = (
        "import sys, dr_qp; "
        "print(sorted(m for m in ('scipy.sparse', 'scipy.spatial', 'osqp', 'qpsolvers.solvers') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    # and a QP controller still gets them when it needs them
    code = (
        "import numpy as np, dr_qp; s = np.linspace(0, 0.2, 3); "
        "rest = np.stack([np.tile(s, 3), np.zeros(9), np.repeat(s, 3)], 1); "
        "c = dr_qp.Controller(rest, [[6], [8]], mode='qp', solver='osqp'); "
        "print(c.step(rest, np.array([[*rest[6], 0, 0, 0, 1], [*rest[8], 0, 0, 0, 1]]), np.ones_like(rest) * 0.01).twists.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "(2, 6)"
