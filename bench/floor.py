"""Every tick against its arithmetic floor, in one run: the ratios and targets of the performance work.

    python -m dr_qp_bench.floor                 # 45 x 45, 200 ticks per cell
    python -m dr_qp_bench.floor --nodes 15 --ticks 20

The floor is the kernel every tick must do: the dense ``J^T W J`` and ``J^T W b`` products of
the diminishing-rigidity Jacobian (3N x 12) and the 12 x 12 solve.  Each other cell is a full
``Controller.step`` on the same cloth (a square in the x-z plane, two grippers holding two top
nodes each, a random desired velocity on the autonomous half), at rest (no pair over the
trigger) or stretched (the cloth's bottom row of nodes 25 % wider, so that its pairs are over the
1.1 trigger and, in the constrained QP, over the 1.15 limit while the task pulls them further
apart: rows that must be relaxed).  The cells of a run are measured in interleaved rounds, so
that a slow spell of a shared machine hits them alike, and each figure is a median ratio to the
floor measured in the same rounds; the warm ratio beside it times each tick right after an
untimed one of the same cell (:func:`measure`), so that the two show what the caches cost.  The bandit's tick is compared with one model's (pinv, the
defaults), the evaluation of the 60 reference arms (:func:`dr_qp.arms.arm_answers`) with the
floor.  ``import dr_qp`` and ``dr-qp --help`` are timed as processes (median of 5).

Each row prints its target and PASS or FAIL.  No test asserts a timing; ``tests/test_bench.py``
runs this with ``--quick`` to check that it runs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

import dr_qp

#: (label, what it is, target ratio, what the ratio is against)
TARGETS: tuple[tuple[str, float, str], ...] = (
    ("pinv, defaults, at rest", 1.0, "floor"),
    ("pinv, defaults, stretched pairs", 1.3, "floor"),
    ("pinv, paper preset", 1.0, "floor"),
    ("paper QP, daqp", 2.0, "floor"),
    ("constrained QP, daqp, rows that hold", 2.0, "floor"),
    ("constrained QP, daqp, rows relaxed", 4.0, "floor"),
    ("bandit (60 arms, KF-MANB)", 2.0, "one model's tick"),
    ("60 arms evaluated", 10.0, "floor"),
)
IMPORT_LIMIT_S = 0.25
HELP_LIMIT_S = 0.5


def scene(n: int, seed: int = 0) -> dict[str, Any]:
    """The cloth at rest and stretched, its grippers, the desired velocity and weights (module docstring).

    :func:`dr_qp_bench.against.scene`'s cloth, grippers and desired velocity, with the stretched
    cloth, the velocity pulling it apart, and a weight of 0.1 on the user's half too.
    """
    from .against import scene as hanging

    sc = hanging(n, seed)
    rest, velocity = sc["rest"], sc["velocity"]
    stretched = rest.copy()
    low = rest[:, 2] < 0.5 + 0.5 / (n - 1)  # the bottom row of nodes
    stretched[low, 0] = 0.25 + 1.25 * (rest[low, 0] - 0.25)  # 25 % wider: its pairs over the 1.15 limit
    apart = np.zeros_like(rest)
    apart[:, 0] = np.sign(rest[:, 0] - 0.25) * 0.05  # and pulled further apart
    return {**sc, "stretched": stretched, "apart": apart + velocity, "weights": sc["weights"] + 0.1}


def floor_kernel(ctrl: dr_qp.Controller, x: np.ndarray, poses: np.ndarray, w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The floor: dense ``J^T W J``, ``J^T W b`` and the 12 x 12 solve."""
    jac = ctrl.jacobian(x, poses)
    w3 = np.repeat(w, 3)
    jw = jac.T * w3
    return np.linalg.solve(jw @ jac + 1e-9 * np.eye(jac.shape[1]), jw @ v.reshape(-1))


def _cells(sc: dict[str, Any]) -> dict[str, Callable[[], Any]]:
    """label -> a callable that does one tick of that cell."""
    rest, nodes, poses, w = sc["rest"], sc["nodes"], sc["poses"], sc["weights"]
    qp = {"mode": "qp", "solver": "daqp", "solver_time_limit": None}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = {
            "pinv": dr_qp.Controller(rest, nodes),
            "pinv-stretched": dr_qp.Controller(rest, nodes),
            "paper-preset": dr_qp.Controller(rest, nodes, config=dr_qp.ControllerConfig.paper()),
            "paper-qp": dr_qp.Controller(rest, nodes, formulation="paper", **qp),
            "constrained": dr_qp.Controller(rest, nodes, formulation="constrained", **qp),
            "constrained-relaxed": dr_qp.Controller(rest, nodes, formulation="constrained", **qp),
            "bandit": dr_qp.Controller(rest, nodes, model="bandit"),
        }
    arms = dr_qp.reference_arms()
    for arm in arms:
        arm.bind(ctrl["pinv"].distances)
    from dr_qp.arms import arm_answers

    x, xs = rest, sc["stretched"]
    v, apart = sc["velocity"], sc["apart"]
    floor_ctrl = ctrl["pinv"]
    return {
        "floor": lambda: floor_kernel(floor_ctrl, x, poses, w, v),
        "pinv, defaults, at rest": lambda: ctrl["pinv"].step(x, poses, v, w),
        "pinv, defaults, stretched pairs": lambda: ctrl["pinv-stretched"].step(xs, poses, v, w),
        "pinv, paper preset": lambda: ctrl["paper-preset"].step(x, poses, v, w),
        "paper QP, daqp": lambda: ctrl["paper-qp"].step(x, poses, v, w),
        "constrained QP, daqp, rows that hold": lambda: ctrl["constrained"].step(x, poses, v, w),
        "constrained QP, daqp, rows relaxed": lambda: ctrl["constrained-relaxed"].step(xs, poses, apart, w),
        "bandit (60 arms, KF-MANB)": lambda: ctrl["bandit"].step(x, poses, v, w),
        "60 arms evaluated": lambda: arm_answers(arms, x, poses[:, :3], w, v, ctrl["pinv"].config),
    }


def measure(n: int, ticks: int, warmup: int, warm: bool = False) -> dict[str, float]:
    """Median seconds per cell, the cells interleaved tick by tick (in a rotating order).

    Interleaved, each cell runs after another one, whose arrays (the bandit's 6.4 MB at 45 x 45)
    have taken the caches, as a control loop's tick runs after the simulator or the camera.
    With ``warm`` each timed tick follows an untimed one of the same cell: its own arrays and
    code are in the caches, which is the arithmetic alone.
    """
    from dr_qp_sim.blas import set_blas_threads

    set_blas_threads(1)
    cells = _cells(scene(n))
    names = list(cells)
    times: dict[str, list[float]] = {k: [] for k in names}
    for k in range(warmup + ticks):
        shift = k % len(names)
        for name in names[shift:] + names[:shift]:
            if warm:
                cells[name]()
            t0 = time.perf_counter()
            cells[name]()
            if k >= warmup:
                times[name].append(time.perf_counter() - t0)
    return {k: float(np.median(v)) for k, v in times.items()}


def process_seconds(argv: list[str], repeats: int = 5) -> float:
    """Median wall time of a fresh process running ``argv``, s, with Python's bytecode cache.

    A user's Python writes the cache on the first import; a machine with
    ``PYTHONDONTWRITEBYTECODE`` set never does, and every import of an editable install then
    compiles dr_qp from source (290 ms against 200 ms here).  So the variable is left out and one
    untimed run writes the cache first.
    """
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    subprocess.run(argv, capture_output=True, check=True, env=env)
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=True, env=env)
        out.append(time.perf_counter() - t0)
    return float(np.median(out))


def _ratio(med: dict[str, float], label: str, against: str) -> float:
    return med[label] / med["pinv, defaults, at rest" if against == "one model's tick" else "floor"]


def table(
    med: dict[str, float], import_s: float | None, help_s: float | None, warm: dict[str, float] | None = None
) -> str:
    """The markdown table: each cell's median, its ratio, the target and PASS or FAIL.

    The verdict is on the interleaved ratio; ``warm`` (:func:`measure`'s) adds its ratio beside it.
    """
    floor = med["floor"]
    extra = " warm ratio |" if warm else ""
    lines = [
        "| tick | ms | ratio |" + extra + " target | |",
        "|---|---|---|" + ("---|" if warm else "") + "---|---|",
        f"| floor: dense J^T W J, J^T W b and the 12 x 12 solve | {1e3 * floor:.3f} | 1.00 |"
        + (" 1.00 |" if warm else "")
        + " | |",
    ]
    for label, target, against in TARGETS:
        ratio = _ratio(med, label, against)
        verdict = "PASS" if ratio <= target else "FAIL"
        beside = f" {_ratio(warm, label, against):.2f} |" if warm else ""
        lines.append(
            f"| {label} | {1e3 * med[label]:.3f} | {ratio:.2f} |{beside} <= {target:g}x {against} | {verdict} |"
        )
    for label, value, limit in (("import dr_qp", import_s, IMPORT_LIMIT_S), ("dr-qp --help", help_s, HELP_LIMIT_S)):
        if value is not None:
            verdict = "PASS" if value <= limit else "FAIL"
            lines.append(
                f"| {label} (process) | {1e3 * value:.0f} | |"
                + (" |" if warm else "")
                + f" <= {1e3 * limit:.0f} ms | {verdict} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> str:
    """Measure, print and return the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=45)
    parser.add_argument("--ticks", type=int, default=200)
    parser.add_argument("--quick", action="store_true", help="9 x 9, 5 ticks, no process timings (a smoke test)")
    parser.add_argument("--out", help="also write the table, under a line saying where it was measured, to this file")
    args = parser.parse_args(argv)
    n, ticks = (9, 5) if args.quick else (args.nodes, args.ticks)
    med = measure(n, ticks, warmup=2 if args.quick else 20)
    warm = measure(n, ticks, warmup=2 if args.quick else 20, warm=True)
    import_s = help_s = None
    if not args.quick:
        import_s = process_seconds([sys.executable, "-c", "import dr_qp"])
        help_s = process_seconds([sys.executable, "-m", "dr_qp_cli", "--help"])
    out = table(med, import_s, help_s, warm)
    head = f"Tick at {n} x {n}, medians of {ticks} interleaved rounds, {_machine()}.\n"
    print(head)
    print(out)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(head + "\n" + out)
    return out


def _machine() -> str:
    """Where it ran: the processor count, Python and numpy, and the commit when there is one."""
    import platform

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False)
    at = f", commit {commit.stdout.strip()}" if commit.returncode == 0 and commit.stdout.strip() else ""
    return f"{os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}{at}"


if __name__ == "__main__":
    main()
