"""The controller tick now against the tick of an earlier commit, alternated in one run.

    python -m dr_qp_bench.against 0e63a98            # 45 x 45, 300 ticks per cell
    python -m dr_qp_bench.against 0e63a98 --nodes 25 --ticks 200

The earlier ``dr_qp/`` is taken from the repository with ``git archive`` into a temporary folder
and imported under another name (its imports are relative), so both controllers run in the same
process on the same inputs: a 45 x 45 cloth hanging in the x-z plane, two grippers holding two
top nodes each, a random desired velocity on the autonomous half (weights 1 there, 0 elsewhere),
the points drifting 0.1 mm per tick.  Each tick calls the two controllers in alternating order,
so that a slow spell of a shared machine hits both alike; the cell's figure is the ratio of the
medians after a warm-up.  BLAS runs on one thread.

Cells: pinv and the constrained QP (daqp), each without noise (the online noise estimate on and
finding none) and with 1.25 mm of noise, declared to both controllers or (``undeclared``) left for
the new one to estimate.
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tarfile
import tempfile
import time
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

import dr_qp

ROOT = Path(__file__).resolve().parent.parent
NOISE = 0.00125


def load_commit(rev: str, into: Path, name: str = "dr_qp_then") -> Any:
    """The package ``dr_qp`` of commit ``rev``, imported as ``name`` from a copy under ``into``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "dr_qp"], capture_output=True, check=False)
    if archive.returncode != 0:
        raise dr_qp.InvalidInputError(
            "rev", "a commit of this repository", f"{rev!r}: {archive.stderr.decode().strip()}"
        )
    with tarfile.open(fileobj=BytesIO(archive.stdout)) as tar:
        tar.extractall(into, filter="data")
    (into / "dr_qp").rename(into / name)
    sys.path.insert(0, str(into))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(into))


def scene(n: int, seed: int = 0) -> dict[str, Any]:
    """The hanging cloth, its grippers, the desired velocity and weights (see the module docstring)."""
    s = np.linspace(0.0, 0.5, n)
    rest = np.stack([np.tile(s, n), np.zeros(n * n), np.repeat(s, n) + 0.5], axis=1)
    nodes = [[n * (n - 1), n * (n - 1) + 1], [n * n - 2, n * n - 1]]
    poses = np.array([[*rest[k[0]], 0, 0, 0, 1] for k in nodes])
    rng = np.random.default_rng(seed)
    half = rest[:, 0] > 0.25
    velocity = np.zeros_like(rest)
    velocity[half] = rng.normal(0.0, 0.05, (int(half.sum()), 3))
    return {"rest": rest, "nodes": nodes, "poses": poses, "velocity": velocity, "weights": half.astype(float)}


def measure(then: Any, n: int, ticks: int, seed: int = 0) -> list[dict[str, Any]]:
    """Every cell: the median tick of both controllers (ms) and their ratio."""
    from dr_qp_sim.blas import set_blas_threads

    set_blas_threads(1)
    sc = scene(n, seed)
    rng = np.random.default_rng(seed + 1)
    cells = []
    qp = {"solver": "daqp", "formulation": "constrained", "solver_time_limit": None}
    for mode, kw in (("pinv", {}), ("qp-constrained", qp)):
        for label, noise, told_now in (
            ("none", 0.0, 0.0),
            ("1.25 mm", NOISE, NOISE),
            ("1.25 mm undeclared", NOISE, 0.0),
        ):
            common = {"mode": "pinv" if mode == "pinv" else "qp", **kw}
            now = dr_qp.Controller(sc["rest"], sc["nodes"], sensing_noise=told_now, **common)
            before = then.Controller(sc["rest"], sc["nodes"], sensing_noise=noise, **common)
            times: dict[str, list[float]] = {"now": [], "then": []}
            for k in range(ticks + 50):
                x = sc["rest"] + noise * rng.standard_normal(sc["rest"].shape) + [0.0001 * k, 0.0, 0.0]
                order = (("now", now), ("then", before)) if k % 2 else (("then", before), ("now", now))
                for key, ctrl in order:
                    t0 = time.perf_counter()
                    ctrl.step(x, sc["poses"], sc["velocity"], sc["weights"])
                    times[key].append(time.perf_counter() - t0)
            a, b = (1e3 * float(np.median(times[key][50:])) for key in ("now", "then"))
            cells.append({"mode": mode, "noise": label, "now_ms": a, "then_ms": b, "ratio": a / b})
    return cells


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the earlier commit")
    parser.add_argument("--nodes", type=int, default=45)
    parser.add_argument("--ticks", type=int, default=300)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        then = load_commit(args.rev, Path(tmp))
        cells = measure(then, args.nodes, args.ticks)
    print(f"tick at {args.nodes} x {args.nodes}, median of {args.ticks}: now against {args.rev}")
    print("| mode | noise | now (ms) | then (ms) | ratio |\n|---|---|---|---|---|")
    for c in cells:
        print(f"| {c['mode']} | {c['noise']} | {c['now_ms']:.3f} | {c['then_ms']:.3f} | {c['ratio']:.2f} |")
    return cells


if __name__ == "__main__":
    main()
