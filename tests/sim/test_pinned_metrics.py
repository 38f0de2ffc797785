"""A refactoring changes no result: three fold runs give the pinned metrics, on any machine.

``tests/data/pinned/<name>.json`` holds the metrics of each run.  Only the wall-clock timings,
the versions and the echo of the configuration (which gains fields as the library grows) are
left out.  A change that is meant to change results regenerates the files
(``python tests/sim/test_pinned_metrics.py``) and says so in its commit.

Bit-identical metrics are not portable: another machine (another CPU, OpenBLAS kernel or
build) gave a relative difference of 3e-11 in the QP runs, and 7e-4 on one late value of the
noisy run, where the noise makes the closed loop amplify a last-bit difference over 17 s.  So:

* integers, strings, booleans and the event list are compared exactly;
* floats of the noise-free runs within a relative 1e-7 (3000 times the measured spread, and
  far below what a change of behaviour moves: the smallest such change seen moved a phase end
  by 1e-4 relative);
* the noisy run: every float within 1e-7 up to the end of its first phase (4.5 s: perturbing every
  sensed point by a relative 1e-14 moved the symmetry error by 2e-13 up to there, and by 4e-6
  at the end), and within a
  relative 1e-2 after it (14 times the measured 7e-4);
* the constrained run with the obstacle: within 1e-7 up to 9.7 s, the first tick with the ball
  within the influence distance, and within a relative 3e-2 after it.  FCL's distances (GJK)
  differ in their last bits between CPUs, and the collision rows and gamma amplify them: an
  AMD EPYC machine (OpenBLAS 0.3.31, Haswell kernels) matched the pinned file to 1e-7 up to
  9.89 s and then moved by up to 1.6e-2 (gamma, near d_min, where it is steep); scaling every
  FCL distance by 1 + 1e-13 on one machine moves the late values by up to 1e-2.
"""

from __future__ import annotations

import json
import math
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
#: relative tolerance on floats, and (noisy runs) the time up to which it holds, then the later one
TOLERANCE: dict[str, tuple[float, float, float]] = {
    "pinv-noise-obstacle": (1e-7, 4.5, 1e-2),
    "qp-paper-osqp": (1e-7, math.inf, 1e-7),
    "qp-constrained-daqp-obstacle": (1e-7, 9.7, 3e-2),
}
#: floats this small are compared absolutely (a symmetry error of 1e-15 m is zero)
ABSOLUTE = 1e-12
LEFT_OUT = {"config", "versions", "controller_tick_ms", "sim_step_ms", "wall_time_s", "controller_tick_ms_p95"}


def _metrics(name: str) -> dict[str, Any]:
    cfg = FoldConfig(nodes=9, gif=False, **RUNS[name])
    metrics = run_fold(cfg, None, progress=False).metrics
    return json.loads(json.dumps({k: v for k, v in metrics.items() if k not in LEFT_OUT}, default=_plain))


def _plain(value: Any) -> Any:
    return value.tolist() if hasattr(value, "tolist") else str(value)


def _differences(now: Any, pinned: Any, rtol: float, path: str, out: list[str]) -> None:
    """Append to ``out`` the paths where ``now`` and ``pinned`` differ beyond ``rtol``."""
    if isinstance(pinned, bool) or isinstance(now, bool) or pinned is None or isinstance(pinned, (str, int)):
        if type(now) is not type(pinned) or now != pinned:
            if not (isinstance(pinned, int) and isinstance(now, float) and not isinstance(pinned, bool)):
                out.append(f"{path}: {now!r} != {pinned!r}")
                return
    if isinstance(pinned, float) or (isinstance(pinned, int) and isinstance(now, float)):
        if not isinstance(now, (int, float)) or not math.isclose(now, pinned, rel_tol=rtol, abs_tol=ABSOLUTE):
            out.append(f"{path}: {now!r} != {pinned!r} (rtol {rtol:g})")
    elif isinstance(pinned, dict):
        if not isinstance(now, dict) or set(now) != set(pinned):
            out.append(f"{path}: keys {sorted(now) if isinstance(now, dict) else now!r} != {sorted(pinned)}")
            return
        for key in pinned:
            _differences(now[key], pinned[key], rtol, f"{path}.{key}", out)
    elif isinstance(pinned, list):
        if not isinstance(now, list) or len(now) != len(pinned):
            out.append(f"{path}: length {len(now) if isinstance(now, list) else now!r} != {len(pinned)}")
            return
        for i, (a, b) in enumerate(zip(now, pinned)):
            _differences(a, b, rtol, f"{path}[{i}]", out)


def compare(name: str, now: dict[str, Any], pinned: dict[str, Any]) -> list[str]:
    """Where ``now`` differs from ``pinned`` beyond the run's tolerances (``TOLERANCE``)."""
    early, horizon, late = TOLERANCE[name]
    out: list[str] = []
    if set(now) != set(pinned):
        return [f"keys differ: {sorted(set(now) ^ set(pinned))}"]
    for key in pinned:
        series = pinned[key]
        if horizon < math.inf and isinstance(series, list) and series and isinstance(series[0], list):
            # a time series [[t, value, ...], ...]: the early tolerance up to the horizon
            if not isinstance(now[key], list) or len(now[key]) != len(series):
                out.append(f"{key}: length differs")
                continue
            for i, (a, b) in enumerate(zip(now[key], series)):
                _differences(a, b, early if b[0] <= horizon else late, f"{key}[{i}]", out)
        else:
            rtol = early if horizon == math.inf or key in ("events", "phases") else late
            _differences(now[key], series, rtol, key, out)
    return out


def test_the_comparison_sees_a_change_and_forgives_the_last_bits() -> None:
    pinned = {"a": 1.0, "n": 3, "s": [[0.0, 1.0], [5.0, 2.0]], "ok": True}
    assert compare("qp-paper-osqp", {"a": 1.0 + 3e-11, "n": 3, "s": [[0.0, 1.0], [5.0, 2.0]], "ok": True}, pinned) == []
    assert compare("qp-paper-osqp", {"a": 1.0 + 1e-4, "n": 3, "s": [[0.0, 1.0], [5.0, 2.0]], "ok": True}, pinned)
    assert compare("qp-paper-osqp", {"a": 1.0, "n": 4, "s": [[0.0, 1.0], [5.0, 2.0]], "ok": True}, pinned)
    assert compare("qp-paper-osqp", {"a": 1.0, "n": 3, "s": [[0.0, 1.0], [5.0, 2.0]], "ok": False}, pinned)
    noisy = "pinv-noise-obstacle"  # late values forgive 7e-4, early ones do not
    assert (
        compare(noisy, {"a": 1.0 + 7e-4, "n": 3, "s": [[0.0, 1.0], [5.0, 2.0 * (1 + 7e-4)]], "ok": True}, pinned) == []
    )
    assert compare(noisy, {"a": 1.0, "n": 3, "s": [[0.0, 1.0 + 1e-5], [5.0, 2.0]], "ok": True}, pinned)
    obstacle = "qp-constrained-daqp-obstacle"  # after the ball comes near: 1.6e-2 forgiven, not before
    late = {"a": 1.0 + 1.6e-2, "n": 3, "s": [[0.0, 1.0], [10.0, 2.0 * (1 + 1.6e-2)]], "ok": True}
    assert compare(obstacle, late, {**pinned, "s": [[0.0, 1.0], [10.0, 2.0]]}) == []
    assert compare(
        obstacle, {**late, "s": [[0.0, 1.0 + 1e-5], [10.0, 2.0]]}, {**pinned, "s": [[0.0, 1.0], [10.0, 2.0]]}
    )


@pytest.mark.parametrize("name", list(RUNS))
def test_the_fold_gives_the_pinned_metrics(name: str) -> None:
    pinned = json.loads((PINNED / f"{name}.json").read_text(encoding="utf-8"))
    different = compare(name, _metrics(name), pinned)
    assert not different, f"{name}: {len(different)} differences, first: {different[:5]}"


if __name__ == "__main__":  # regenerate the pinned metrics
    PINNED.mkdir(parents=True, exist_ok=True)
    for run in sys.argv[1:] or RUNS:
        (PINNED / f"{run}.json").write_text(
            json.dumps(_metrics(run), indent=1, sort_keys=True) + "\n", encoding="utf-8"
        )
        print("wrote", PINNED / f"{run}.json")
