"""The mirror baseline a fold is judged against: how folded the grasps themselves let the cloth end.

The fold succeeds only if its ``quarter_error`` is at most ``FoldConfig.mirror_ratio`` times
that of the ``mirror`` baseline on the same scene (docs' folding page, "When is the cloth
folded").  The mirror baseline puts each autonomous gripper at the mirror image of the user
gripper holding the mirror corner: it senses nothing, so the sensing noise, the faults, the seed
and the controller do not change it, and one run per scene serves every run on that scene.

:func:`mirror_fold_quality` runs it once and keeps its ``fold_quality`` in a cache folder
(``$DR_QP_CACHE``, default ``~/.cache/dr_qp``), under a key made of the scene's configuration and
a hash of this package's source: a change to the harness measures the baseline again.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import asdict, replace
from functools import cache
from pathlib import Path
from typing import IO, Any

from .config import FoldConfig

__all__ = ["mirror_config", "mirror_fold_quality", "cache_folder"]

#: FoldConfig fields that cannot change a mirror run (it senses nothing and runs no controller).
_IRRELEVANT = {
    "mode": "pinv",
    "formulation": "paper",
    "solver": None,
    "model": "dr",
    "noise": 0.0,
    "seed": 0,
    "gain": FoldConfig.gain,
    "controller": {},
    "weighting": "error",
    "gif": False,
    "gui": False,
    "sensing": None,
    "symmetry_limits": None,
    "mirror_reference": False,
    "allowed_stretch": FoldConfig.allowed_stretch,
    "corner_tolerance": FoldConfig.corner_tolerance,
    "quarter_limit": FoldConfig.quarter_limit,
    "mirror_ratio": FoldConfig.mirror_ratio,
}


def mirror_config(cfg: FoldConfig) -> FoldConfig:
    """The mirror baseline's configuration on the scene of ``cfg`` (the fields a mirror run does not read at their defaults)."""
    return replace(cfg, robot="mirror", **_IRRELEVANT)


def cache_folder() -> Path:
    """Where mirror baselines are kept: ``$DR_QP_CACHE/mirror``, default ``~/.cache/dr_qp/mirror``."""
    root = os.environ.get("DR_QP_CACHE") or Path.home() / ".cache" / "dr_qp"
    return Path(root) / "mirror"


@cache
def _source_hash() -> str:
    """sha256 of this package's Python source (the harness that makes the baseline)."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.rglob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _key(cfg: FoldConfig) -> str:
    fields = asdict(mirror_config(cfg))
    text = json.dumps(fields, sort_keys=True, default=str) + _source_hash()
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def mirror_fold_quality(cfg: FoldConfig, *, use_cache: bool = True, progress: bool | IO[str] = False) -> dict[str, Any]:
    """``fold_quality`` of the mirror baseline on the scene of ``cfg`` (run once, then cached).

    Args:
        cfg: the run to judge; only its scene counts (:func:`mirror_config`).
        use_cache: read and write the cache folder (:func:`cache_folder`); False always runs.
        progress: show the baseline's progress bar when it runs (on the terminal or this stream).

    Returns:
        The baseline's ``fold_quality`` dict (:func:`dr_qp_sim.metrics.fold_quality`) with
        ``"cached"`` (whether it was read from the cache).

    Raises:
        Whatever the baseline's run raises (a scene that blows up without a controller).
    """
    from .experiment import run_fold

    path = cache_folder() / f"{_key(cfg)}.json"
    if use_cache and path.is_file():
        try:
            return {**json.loads(path.read_text())["fold_quality"], "cached": True}
        except (OSError, ValueError, KeyError):
            pass  # a damaged entry is measured again
    result = run_fold(mirror_config(cfg), None, progress=progress)
    quality = result.metrics["fold_quality"]
    if quality is None:
        raise ValueError(f"scenario {cfg.scenario!r} has no display phase: no fold quality to compare")
    if use_cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        entry = {"fold_quality": quality, "config": asdict(mirror_config(cfg))}
        with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".tmp", delete=False) as f:
            json.dump(entry, f, default=str)
        os.replace(f.name, path)  # atomic: workers of a sweep may measure the same scene at once
    return {**quality, "cached": False}
