"""The hard-tick battery: starts that leave the constrained QP no easy answer, for every solver.

``python -m dr_qp_bench.hard_ticks`` prints the table, ``--out docs/generated/hard_ticks_table.md``
writes it for the docs (the tests in ``tests/test_hard_ticks.py`` assert what it shows).  Each case is one tick of the constrained formulation on a 6 x 6 cloth (5 cm spacing) held
at two opposite corners, the defaults of :class:`dr_qp.ControllerConfig` otherwise:

* ``over-stretched``: the cloth 25 % longer along x than at rest (every x pair over the 1.15
  limit) and the targets pulling it further apart;
* ``inside d_min``: gripper 1 is 2 mm above a box (d_min 5 mm) and driven down into it;
* ``inside d_min at speed``: the same, with targets pulling along the box at the speed limit and
  down into it: the twist that holds the row is at the speed limit, where a clamp after the QP
  would undo the row's retreat;
* ``penetrating``: gripper 1 is sunk 10 mm into the box;
* ``contradictory``: gripper 1 is 2 mm from a box below and 2 mm from a box above: the two
  collision rows ask it to leave up and down at once (no twist holds both);
* ``zero weights``: no point has a target (all weights 0), gripper 1 inside d_min.

For each case and solver the battery records whether the step raised, whether the twists are
finite and within the speed limit, the largest row violation ``max(G q - h)`` (m/s, rows
normalised), which rows gave way (``Command.relaxed_rows``), and whether the rows can hold at
all within the speed limit (:func:`slowest_speed`, a second-order cone program).
"""

from __future__ import annotations

import argparse
import time
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

import dr_qp

CASES = ("over-stretched", "inside d_min", "inside d_min at speed", "penetrating", "contradictory", "zero weights")
SPACING = 0.05  # m


@dataclass(frozen=True)
class Case:
    """One hard tick: the controller's inputs."""

    name: str
    rest: np.ndarray
    points: np.ndarray
    poses: np.ndarray
    velocity: np.ndarray
    weights: np.ndarray
    obstacles: tuple[dr_qp.Obstacle, ...]


def _grid(n: int = 6) -> np.ndarray:
    r, c = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return np.stack([c.ravel() * SPACING, r.ravel() * SPACING, np.zeros(n * n)], axis=1)


def _box_below(top_of: np.ndarray, gap: float) -> dr_qp.Box:
    """A 10 cm box whose top face is ``gap`` (m) below the bottom of a default gripper at ``top_of``."""
    return dr_qp.Box(position=top_of + [0.0, 0.0, -0.005 - gap - 0.05], half_extents=[0.05, 0.05, 0.05])


def make_case(name: str) -> Case:
    """The inputs of the battery case ``name`` (one of :data:`CASES`)."""
    if name not in CASES:
        raise dr_qp.InvalidInputError("name", "one of " + ", ".join(CASES), repr(name))
    rest = _grid()
    points = rest.copy()
    velocity = np.zeros_like(rest)
    weights = np.ones(len(rest))
    obstacles: tuple[dr_qp.Obstacle, ...] = ()
    if name == "over-stretched":
        points = rest * [1.25, 1.0, 1.0]
        velocity[:, 0] = np.where(rest[:, 0] > rest[:, 0].mean(), 0.1, -0.1)
    grip = points[[0, 35]] + [0.0, 0.0, 0.005]
    poses = np.hstack([grip, np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))])
    if name in ("inside d_min", "inside d_min at speed", "penetrating", "contradictory", "zero weights"):
        velocity[:, 2] = -0.1  # down, into the box
        if name == "inside d_min at speed":
            velocity[:, :2] = 0.5  # and along it, faster than the grippers may go
        gap = -0.010 if name == "penetrating" else 0.002
        obstacles = (_box_below(grip[1], gap),)
    if name == "contradictory":
        above = dr_qp.Box(position=grip[1] + [0.0, 0.0, 0.005 + 0.002 + 0.05], half_extents=[0.05, 0.05, 0.05])
        obstacles = (*obstacles, above)
    if name == "zero weights":
        weights = np.zeros(len(rest))
    return Case(name, rest, points, poses, velocity, weights, obstacles)


def _speeds(twists: np.ndarray, config: dr_qp.ControllerConfig) -> np.ndarray:
    return np.hypot(
        np.linalg.norm(twists[:, :3], axis=1), config.rotation_speed_weight * np.linalg.norm(twists[:, 3:], axis=1)
    )


def _dense(m: Any) -> np.ndarray:
    return m.toarray() if hasattr(m, "toarray") else np.asarray(m)


def slowest_speed(
    G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray, config: dr_qp.ControllerConfig
) -> float:
    """The least, over twists that hold ``G q <= h`` and the box, of the fastest gripper's speed.

    ``min t  s.t.  G q <= h,  lb <= q <= ub,  |[v_g, rotation_speed_weight w_g]| <= t`` for
    every gripper: a second-order cone program, solved with clarabel's own interface (the
    oracle of the battery and the property tests; qpsolvers takes no cones).  ``inf`` when the
    rows and the box have no common point.
    """
    import clarabel
    import scipy.sparse as sp

    n = len(lb)
    n_grippers = n // 6
    blocks = [np.hstack([G, np.zeros((len(h), 1))]), np.hstack([np.eye(n), np.zeros((n, 1))])]
    blocks.append(np.hstack([-np.eye(n), np.zeros((n, 1))]))
    b = [np.asarray(h, float), np.asarray(ub, float), -np.asarray(lb, float)]
    cones: list[Any] = [clarabel.NonnegativeConeT(len(h) + 2 * n)]
    scale = np.array([1.0] * 3 + [config.rotation_speed_weight] * 3)
    for g in range(n_grippers):
        cone = np.zeros((7, n + 1))
        cone[0, n] = -1.0
        cone[1:, 6 * g : 6 * g + 6] = -np.diag(scale)
        blocks.append(cone)
        b.append(np.zeros(7))
        cones.append(clarabel.SecondOrderConeT(7))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    c = np.zeros(n + 1)
    c[n] = 1.0
    solver = clarabel.DefaultSolver(
        sp.csc_matrix((n + 1, n + 1)), c, sp.csc_matrix(np.vstack(blocks)), np.concatenate(b), cones, settings
    )
    result = solver.solve()
    if result.status != clarabel.SolverStatus.Solved:
        return float("inf")
    return float(result.x[n])


def rows_can_hold(G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray, config: dr_qp.ControllerConfig) -> bool:
    """Whether some twist holds every row ``G q <= h`` within the speed limit (:func:`slowest_speed`)."""
    if len(h) == 0:
        return True
    return slowest_speed(G, h, lb, ub, config) <= config.max_speed * (1 + 1e-6)


def run_case(case: Case, solver: str, config: dr_qp.ControllerConfig | None = None) -> dict[str, Any]:
    """One tick of ``case`` with ``solver`` (constrained formulation) and what it gave."""
    config = config or dr_qp.ControllerConfig()
    ctrl = dr_qp.Controller(case.rest, [[0], [35]], mode="qp", solver=solver, formulation="constrained", config=config)
    row: dict[str, Any] = {"case": case.name, "solver": solver}
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # some solvers warn about the infeasible first attempt
            cmd = ctrl.step(case.points, case.poses, case.velocity, case.weights, obstacles=case.obstacles)
    except Exception as exc:  # noqa: BLE001 - the battery records whatever happened
        row.update(error=f"{type(exc).__name__}: {exc}"[:200], seconds=time.perf_counter() - start)
        return row
    row["seconds"] = time.perf_counter() - start
    problem = cmd.twist_problem("constrained") if "constrained" in cmd.problems else None
    q = cmd.twists.ravel()
    if problem is not None and problem.G is not None:
        G, h = _dense(problem.G), np.asarray(problem.h)
        violation = float(np.max(G @ q - h))
        feasible = rows_can_hold(G, h, np.asarray(problem.lb), np.asarray(problem.ub), config)
    else:
        violation, feasible = -np.inf, True
    row.update(
        error=None,
        finite=bool(np.all(np.isfinite(cmd.twists))),
        speed=float(_speeds(cmd.twists, config).max()),
        max_speed=config.max_speed,
        n_rows=cmd.n_rows,
        violation=violation,
        feasible=feasible,
        relaxed=dict(cmd.relaxed_rows),
        fallback=cmd.fallback_used,
    )
    return row


def run(solvers: list[str] | None = None) -> list[dict[str, Any]]:
    """Every case with every solver (default: all installed)."""
    solvers = solvers or dr_qp.available_solvers()
    return [run_case(make_case(name), s) for name in CASES for s in solvers]


def markdown(rows: list[dict[str, Any]]) -> str:
    """The battery as a table: one line per case and solver."""
    lines = [
        "| case | solver | rows | rows can hold | raised | finite | speed / limit | worst row (m/s) | rows that gave way | tick (ms) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.get("error"):
            lines.append(f"| {r['case']} | {r['solver']} | | | {r['error']} | | | | | {1e3 * r['seconds']:.2f} |")
            continue
        gave = ", ".join(f"{k} by {v:.3g}" for k, v in r["relaxed"].items()) or "none"
        worst = "-" if not np.isfinite(r["violation"]) else f"{r['violation']:.1e}"
        lines.append(
            f"| {r['case']} | {r['solver']} | {r['n_rows']} | {'yes' if r['feasible'] else 'no'} | no | "
            f"{'yes' if r['finite'] else 'NO'} | {r['speed'] / r['max_speed']:.3f} | {worst} | {gave} | "
            f"{1e3 * r['seconds']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m dr_qp_bench.hard_ticks``: print (and with ``--out`` write) the battery's table."""
    parser = argparse.ArgumentParser(prog="python -m dr_qp_bench.hard_ticks", description=__doc__.splitlines()[0])
    parser.add_argument("--solver", action="append", help="a solver (repeatable; default: all installed)")
    parser.add_argument("--out", help="also write the table to this file")
    args = parser.parse_args(argv)
    table = markdown(run(args.solver))
    print(table)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(table + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
