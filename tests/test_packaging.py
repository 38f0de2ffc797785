"""The installed distribution puts no generic top-level name into site-packages."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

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
