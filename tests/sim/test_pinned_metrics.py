"""A refactoring changes no result: three fold runs give bit-identical metrics to the pinned ones.

``tests/data/pinned/<name>.json`` holds the metrics of each run as main wrote them before the
controller was split into tick, model, limits and formulations (issue 11).  Every measured
value must be equal to the last bit; only the wall-clock timings, the versions and the echo of
the configuration (which gains fields as the library grows) are left out.  A change that is
meant to change results regenerates the files (``python tests/sim/test_pinned_metrics.py``) and
says so in its commit.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import pytest
from dr_qp_sim.experiment import FoldConfig, run_fold

PINNED = Path(__file__).resolve().parents[1] / "data" / "pinned"
RUNS: dict[str, dict[str, Any]] = {
    "pinv-noise-obstacle": {"mode": "pinv", "noise": 0.00125, "seed": 3, "obstacle": True},
    "qp-paper-osqp": {"mode": "qp", "formulation": "paper", "solver": "osqp"},
    "qp-constrained-daqp-obstacle": {"mode": "qp", "formulation": "constrained", "solver": "daqp", "obstacle": True},
}
LEFT_OUT = {"config", "versions", "controller_tick_ms", "sim_step_ms", "wall_time_s", "controller_tick_ms_p95"}


def _metrics(name: str) -> dict[str, Any]:
    cfg = FoldConfig(nodes=9, gif=False, **RUNS[name])
    metrics = run_fold(cfg, None, progress=False).metrics
    return json.loads(json.dumps({k: v for k, v in metrics.items() if k not in LEFT_OUT}, default=_plain))


def _plain(value: Any) -> Any:
    return value.tolist() if hasattr(value, "tolist") else str(value)


@pytest.mark.parametrize("name", list(RUNS))
def test_the_fold_gives_the_pinned_metrics(name: str) -> None:
    pinned = json.loads((PINNED / f"{name}.json").read_text(encoding="utf-8"))
    now = _metrics(name)
    assert set(now) == set(pinned), set(now) ^ set(pinned)
    different = [k for k in pinned if now[k] != pinned[k]]
    assert not different, f"{name}: {different}"


if __name__ == "__main__":  # regenerate the pinned metrics
    PINNED.mkdir(parents=True, exist_ok=True)
    for run in sys.argv[1:] or RUNS:
        (PINNED / f"{run}.json").write_text(
            json.dumps(_metrics(run), indent=1, sort_keys=True) + "\n", encoding="utf-8"
        )
        print("wrote", PINNED / f"{run}.json")
