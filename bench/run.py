"""``dr-qp bench``: the controller tick against the pybullet step and a straightforward implementation.

One run, one machine, identical inputs (:func:`dr_qp_bench.scenes.make_scene`) for every measurement:

* the controller tick, total and parts (``Command.timings``: jacobian, stretching, collision,
  build, solve, total), in pinv mode, as the paper QP and as the constrained QP with every
  installed solver, for each cloth size;
* the straightforward NumPy implementation of pinv mode (:mod:`dr_qp_bench.naive`), checked to give
  the same twists as pinv mode;
* one ``stepSimulation`` of the same cloth hanging from four grippers (``dt = 1/240`` s, the
  substeps of ``dr_qp_sim.cloth.required_substeps``);
* the peak memory of a process that runs only the controller (:mod:`dr_qp_bench.memory`).

Controller times are medians over ``--ticks`` ticks after a warm-up; the configurations of a
size are measured in interleaved rounds, so that a slow spell of the machine hits all of them
alike.  The straightforward implementation and the pybullet step are slow at large sizes: they
are measured for a time budget (``--budget`` seconds, at least 3 ticks or steps), and the
number measured is recorded.  The tick time that the targets use is the wall time of the
``Controller.step`` call as the caller sees it ("tick"); ``Command.timings["total"]`` is
reported beside it.

Writes JSON (``--out``, default ``bench/results.json``), prints the tables and, with ``--docs``,
writes them to ``docs/generated/bench_table.md`` and ``docs/generated/solver_table.md``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import dr_qp

from .blas import blas_threads, set_blas_threads
from .naive import NaiveController
from .scenes import STRETCH, Scene, make_scene

__all__ = ["add_parser", "run", "run_benchmark", "DEFAULT_SIZES", "QUICK_SIZES", "REFERENCE_N"]

DEFAULT_SIZES = (15, 25, 45, 70, 100)
QUICK_SIZES = (7, 9)
REFERENCE_N = 45  # the reference scene of DESIGN.md 2
DT = 1.0 / 240.0  # simulator step, s
ROOT = Path(__file__).resolve().parents[1]
DOCS_DIR = ROOT / "docs" / "generated"

PINV_LIMIT_MS = 0.5
CONSTRAINED_LIMIT_MS = 1.0
SIM_FRACTION_LIMIT = 0.10
NAIVE_SPEEDUP_LIMIT = 5.0
AGREEMENT_LIMIT = 1e-9
LINEAR_SIZES = (25, 100)
MEMORY_LIMIT_MB = 300.0
MEMORY_N = 100
REFERENCE_SOLVERS = ("quadprog", "daqp")  # exact active-set solvers: the constrained QP's reference answer


# --------------------------------------------------------------------------- command line


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values or any(v < 5 for v in values):
        raise argparse.ArgumentTypeError(f"expected sizes of at least 5 nodes per side, got {text!r}")
    return values


def _name_list(text: str) -> list[str]:
    return [v.strip() for v in text.split(",") if v.strip()]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``bench`` subcommand to the ``dr-qp`` parser."""
    p = sub.add_parser(
        "bench",
        help="time the controller tick (every mode and solver), the pybullet step and a naive implementation",
        description=__doc__.splitlines()[0],
    )
    p.add_argument(
        "--sizes",
        type=_int_list,
        default=None,
        help="nodes per cloth side, comma-separated (default 15,25,45,70,100; --quick 7,9)",
    )
    p.add_argument(
        "--ticks", type=int, default=None, help="measured ticks per controller and size (default 400; --quick 10)"
    )
    p.add_argument(
        "--warmup", type=int, default=None, help="warm-up ticks per controller (default ticks/10, at least 5)"
    )
    p.add_argument(
        "--solvers", type=_name_list, default=None, help="QP solvers, comma-separated (default every installed one)"
    )
    p.add_argument(
        "--budget",
        type=float,
        default=None,
        help="seconds per size for the naive implementation and for the pybullet steps (default 3; --quick 0.2)",
    )
    p.add_argument("--quick", action="store_true", help="tiny sizes and few ticks (a smoke test, used by the tests)")
    p.add_argument("--out", type=Path, default=Path("bench/results.json"), help="JSON output (default %(default)s)")
    p.add_argument("--docs", action="store_true", help="also write docs/generated/bench_table.md and solver_table.md")
    p.add_argument(
        "--blas-threads",
        type=int,
        default=1,
        help="OpenBLAS threads during the run (default 1: stable numbers on a shared machine; 0 keeps what is set)",
    )
    p.add_argument("--no-sim", action="store_true", help="skip the pybullet step")
    p.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocess")
    p.add_argument(
        "--memory-n",
        type=int,
        default=None,
        help="cloth size of the memory check (default 100; --quick the largest size)",
    )
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``dr-qp bench`` from parsed arguments; 0 when it ran (whatever the targets say)."""
    quick = bool(args.quick)
    sizes = list(args.sizes) if args.sizes else list(QUICK_SIZES if quick else DEFAULT_SIZES)
    ticks = args.ticks if args.ticks is not None else (10 if quick else 400)
    warmup = args.warmup if args.warmup is not None else (2 if quick else max(5, ticks // 10))
    budget = args.budget if args.budget is not None else (0.2 if quick else 3.0)
    memory_n = None if args.no_memory else (args.memory_n or (max(sizes) if quick else MEMORY_N))
    results = run_benchmark(
        sizes,
        ticks=ticks,
        warmup=warmup,
        solvers=args.solvers,
        budget=budget,
        sim=not args.no_sim,
        memory_n=memory_n,
        quick=quick,
        progress=True,
        threads=args.blas_threads or None,
    )
    tables = render_tables(results)
    print()
    print(tables["bench"])
    print(tables["solvers"])
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", encoding="utf-8") as f:
        json.dump(_clean(results), f, indent=1, default=_json_default)
        f.write("\n")
    print(f"wrote {out}")
    if args.docs:
        DOCS_DIR.mkdir(parents=True, exist_ok=True)
        for key, name in (("bench", "bench_table.md"), ("solvers", "solver_table.md")):
            path = DOCS_DIR / name
            path.write_text(tables[key], encoding="utf-8")
            print(f"wrote {path}")
    return 0


# --------------------------------------------------------------------------- measurements


@dataclass
class _Config:
    """One controller configuration being measured."""

    label: str
    mode: str
    solver: str | None
    formulation: str
    controller: Any = None
    setup_s: float = 0.0
    calls: list[float] = field(default_factory=list)
    timings: dict[str, list[float]] = field(default_factory=dict)
    twists: list[np.ndarray] = field(default_factory=list)
    failures: int = 0
    warmup_failures: int = 0
    last: Any = None  # last Command

    def tick(self, scene: Scene, record: bool) -> None:
        t0 = time.perf_counter()
        try:
            cmd = self.controller.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
        except dr_qp.NoSolutionFound:
            if record:
                self.failures += 1
            else:
                self.warmup_failures += 1
            return
        elapsed = time.perf_counter() - t0
        self.last = cmd
        if record:
            self.calls.append(elapsed)
            for key, value in cmd.timings.items():
                self.timings.setdefault(key, []).append(value)
            self.twists.append(cmd.twists)


def _configs(solvers: list[str]) -> list[_Config]:
    out = [_Config("pinv", "pinv", None, "paper")]
    out += [_Config(f"qp-paper/{s}", "qp", s, "paper") for s in solvers]
    out += [_Config(f"qp-constrained/{s}", "qp", s, "constrained") for s in solvers]
    return out


def _ms(values: list[float]) -> float | None:
    return 1e3 * float(np.median(values)) if values else None


def _measure_controllers(scene: Scene, solvers: list[str], ticks: int, warmup: int) -> list[_Config]:
    configs = _configs(solvers)
    for c in configs:
        t0 = time.perf_counter()
        c.controller = dr_qp.Controller(
            scene.rest, scene.gripper_nodes, mode=c.mode, solver=c.solver, formulation=c.formulation
        )
        c.setup_s = time.perf_counter() - t0
    for c in configs:
        for _ in range(warmup):
            c.tick(scene, record=False)
    rounds = 4 if ticks >= 40 else 1
    per_round = [ticks // rounds + (1 if r < ticks % rounds else 0) for r in range(rounds)]
    for count in per_round:  # interleaved: each round runs every configuration
        for c in configs:
            for _ in range(count):
                c.tick(scene, record=True)
    return configs


def _config_record(c: _Config, pinv: np.ndarray | None, constrained_ref: np.ndarray | None) -> dict[str, Any]:
    calls = np.array(c.calls)
    rec: dict[str, Any] = {
        "mode": c.mode,
        "solver": c.solver,
        "formulation": None if c.mode == "pinv" else c.formulation,
        "ticks": len(c.calls),
        "failures": c.failures,
        "warmup_failures": c.warmup_failures,
        "setup_ms": 1e3 * c.setup_s,
        "tick_ms": _ms(c.calls),
        "tick_p10_ms": 1e3 * float(np.percentile(calls, 10)) if len(calls) else None,
        "tick_p90_ms": 1e3 * float(np.percentile(calls, 90)) if len(calls) else None,
        "median_ms": {k: _ms(v) for k, v in c.timings.items()},
        "max_twist_diff_to_pinv": None,
        "max_twist_diff_to_reference": None,
    }
    if c.twists and pinv is not None:
        rec["max_twist_diff_to_pinv"] = max(float(np.abs(t - pinv).max()) for t in c.twists)
    if c.twists and constrained_ref is not None and c.formulation == "constrained" and c.mode == "qp":
        rec["max_twist_diff_to_reference"] = max(float(np.abs(t - constrained_ref).max()) for t in c.twists)
    if c.last is not None:
        rec["last_command"] = {
            "gamma": c.last.gamma.tolist(),
            "obstacle_distance": c.last.obstacle_distance.tolist(),
            "n_rows": c.last.n_rows,
            "active_rows": list(c.last.active_rows),
            "damped": bool(c.last.damped),
            "clamped": np.asarray(c.last.clamped).tolist(),
            "max_stretch_ratio": c.last.max_stretch_ratio,
        }
    return rec


def _measure_naive(scene: Scene, pairs: np.ndarray, pinv: np.ndarray, budget: float, max_ticks: int) -> dict[str, Any]:
    naive = NaiveController(scene.rest, scene.gripper_nodes, pairs)
    naive.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)  # warm-up
    calls: list[float] = []
    parts: dict[str, list[float]] = {}
    diff = 0.0
    start = time.perf_counter()
    while len(calls) < max_ticks and (len(calls) < 3 or time.perf_counter() - start < budget):
        t0 = time.perf_counter()
        twists = naive.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
        calls.append(time.perf_counter() - t0)
        for key, value in naive.timings.items():
            parts.setdefault(key, []).append(value)
        diff = max(diff, float(np.abs(twists - pinv).max()))
    return {
        "ticks": len(calls),
        "warmup_ticks": 1,
        "tick_ms": _ms(calls),
        "median_ms": {k: _ms(v) for k, v in parts.items()},
        "max_twist_diff_to_pinv": diff,
    }


def _measure_sim(n: int, budget: float, max_steps: int) -> dict[str, Any]:
    try:
        import pybullet as p
        from dr_qp_sim.cloth import ClothSpec, default_grasp_radius, make_cloth, required_substeps
        from dr_qp_sim.grippers import Gripper
        from dr_qp_sim.world import close_world, make_world
    except ImportError as exc:  # the harness is optional for the controller's benchmark
        return {"skipped": f"pybullet harness not importable: {exc}"}
    spec = ClothSpec(n=n)
    substeps = required_substeps(spec, DT)
    t0 = time.perf_counter()
    client = make_world(DT, substeps)
    try:
        cloth = make_cloth(client, spec)
        rest = cloth.rest_points
        corners = cloth.corner_nodes
        radius = default_grasp_radius(spec)
        grippers = [
            Gripper(client, rest[corners[name]], role=role, cloth=cloth, name=name)
            for name, role in (
                ("top_left", "user"),
                ("bottom_left", "user"),
                ("top_right", "autonomous"),
                ("bottom_right", "autonomous"),
            )
        ]
        for g in grippers:
            g.grasp(cloth, radius)
        load_s = time.perf_counter() - t0
        warm = 10 if n <= 45 else 2
        for _ in range(warm):
            p.stepSimulation(physicsClientId=client)
        steps: list[float] = []
        start = time.perf_counter()
        while len(steps) < max_steps and (len(steps) < 3 or time.perf_counter() - start < budget):
            t1 = time.perf_counter()
            p.stepSimulation(physicsClientId=client)
            steps.append(time.perf_counter() - t1)
        grasped = [len(g.grasped_nodes) for g in grippers]
    finally:
        close_world(client)
    return {
        "dt": DT,
        "substeps": substeps,
        "warmup_steps": warm,
        "steps": len(steps),
        "step_ms": _ms(steps),
        "step_mean_ms": 1e3 * float(np.mean(steps)),
        "setup_s": load_s,
        "grasped_nodes": grasped,
    }


def _measure_memory(n: int, ticks: int, solvers: list[str]) -> dict[str, Any]:
    from .memory import peak_rss_mb

    parent = peak_rss_mb()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, "-m", "bench.memory", "--n", str(n), "--ticks", str(ticks), "--solvers", ",".join(solvers)]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip()[-2000:] or f"exit status {proc.returncode}"}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["parent_peak_rss_mb"] = parent
    return out


def _machine() -> dict[str, Any]:
    from importlib.metadata import PackageNotFoundError, version

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in (
        "numpy",
        "scipy",
        "qpsolvers",
        "osqp",
        "quadprog",
        "daqp",
        "proxsuite",
        "clarabel",
        "piqp",
        "python-fcl",
        "pybullet",
    ):
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = None
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "versions": versions,
        "dr_qp": dr_qp.__version__,
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
        "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
    }


def _load() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - not on Linux
        return None


def run_benchmark(
    sizes: list[int],
    *,
    ticks: int = 400,
    warmup: int = 40,
    solvers: list[str] | None = None,
    budget: float = 3.0,
    sim: bool = True,
    memory_n: int | None = MEMORY_N,
    quick: bool = False,
    progress: bool = False,
    threads: int | None = 1,
) -> dict[str, Any]:
    """Measure everything and evaluate the targets; returns the JSON-ready results.

    ``threads``: OpenBLAS thread count during the run (restored afterwards; None leaves it).
    """
    installed = dr_qp.available_solvers()
    solvers = list(installed if solvers is None else solvers)
    missing = [s for s in solvers if dr_qp.qp.resolve_solver(s) not in installed]
    if missing:  # resolve_solver raises with the list of installed solvers
        raise dr_qp.SolverNotAvailableError(missing[0], installed)
    solvers = [dr_qp.qp.resolve_solver(s) for s in solvers]
    results: dict[str, Any] = {
        "schema": 1,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": _machine(),
        "load_average_start": _load(),
        "settings": {
            "sizes": sizes,
            "ticks": ticks,
            "warmup": warmup,
            "solvers": solvers,
            "budget_s": budget,
            "quick": quick,
            "dt": DT,
            "scene": "bench.scenes.make_scene: 2 autonomous grippers, 3 obstacles, 6 pairs at "
            f"{STRETCH:.2f} x rest length, SymmetryTask velocities; Controller defaults",
        },
        "sizes": [],
    }
    found_threads = blas_threads()
    if threads is not None:
        set_blas_threads(threads)
    results["settings"]["blas_threads_found"] = found_threads
    results["settings"]["blas_threads"] = blas_threads()
    try:
        _measure_all(results, sizes, solvers, ticks, warmup, budget, sim, memory_n, quick, progress)
    finally:
        if threads is not None:
            set_blas_threads(found_threads)
    _derive(results)
    results["targets"] = evaluate_targets(results)
    return results


def _measure_all(
    results: dict[str, Any],
    sizes: list[int],
    solvers: list[str],
    ticks: int,
    warmup: int,
    budget: float,
    sim: bool,
    memory_n: int | None,
    quick: bool,
    progress: bool,
) -> None:
    wall0 = time.perf_counter()
    # first, while this process is small: a child inherits its parent's ru_maxrss (bench.memory)
    if memory_n is not None:
        if progress:
            print(f"memory: a controller-only process at {memory_n} x {memory_n} ...", flush=True)
        results["memory"] = _measure_memory(memory_n, 5 if quick else 20, solvers)
    else:
        results["memory"] = {"skipped": "--no-memory"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solver status warnings: failures are counted instead
        for n in sizes:
            t_size = time.perf_counter()
            scene = make_scene(n)
            configs = _measure_controllers(scene, solvers, ticks, warmup)
            pinv_cfg = configs[0]
            pinv = pinv_cfg.twists[0] if pinv_cfg.twists else None
            ref_name = next((s for s in REFERENCE_SOLVERS if s in solvers), solvers[0] if solvers else None)
            ref_cfg = next((c for c in configs if c.formulation == "constrained" and c.solver == ref_name), None)
            constrained_ref = ref_cfg.twists[0] if ref_cfg is not None and ref_cfg.twists else None
            entry: dict[str, Any] = {
                "n": n,
                "nodes": scene.n_points,
                "pairs": len(pinv_cfg.controller.pairs),
                "grasped_nodes": [len(a) for a in scene.gripper_nodes],
                "overstretched_pairs": int(
                    np.sum(_ratios(scene, pinv_cfg.controller) > pinv_cfg.controller.config.stretching_threshold)
                ),
                "constrained_reference_solver": ref_name,
                "controller": {c.label: _config_record(c, pinv, constrained_ref) for c in configs},
            }
            if pinv is not None:
                # the naive code is the paper's equations: it must agree with the paper preset
                paper = dr_qp.Controller(scene.rest, scene.gripper_nodes, config=dr_qp.ControllerConfig.paper())
                paper_twists = paper.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
                entry["naive"] = _measure_naive(scene, paper.pairs, paper_twists.twists, budget, max(3, ticks))
            entry["sim"] = _measure_sim(n, budget, max(3, ticks)) if sim else {"skipped": "--no-sim"}
            entry["seconds"] = time.perf_counter() - t_size
            results["sizes"].append(entry)
            if progress:
                print(_progress_line(entry), flush=True)
    results["load_average_end"] = _load()
    results["seconds"] = time.perf_counter() - wall0


def _ratios(scene: Scene, ctrl: dr_qp.Controller) -> np.ndarray:
    x = scene.points
    return np.linalg.norm(x[ctrl.pairs[:, 1]] - x[ctrl.pairs[:, 0]], axis=1) / ctrl.rest_lengths


def _progress_line(entry: dict[str, Any]) -> str:
    c = entry["controller"]
    fastest = _fastest(entry, "constrained")
    sim = entry.get("sim", {}).get("step_ms")
    naive = entry.get("naive", {}).get("tick_ms")
    parts = [f"{entry['n']:>3} x {entry['n']:<3}", f"pinv {_fmt(c['pinv']['tick_ms'])} ms"]
    if fastest:
        parts.append(f"constrained/{fastest} {_fmt(c['qp-constrained/' + fastest]['tick_ms'])} ms")
    parts += [f"naive {_fmt(naive)} ms", f"pybullet step {_fmt(sim)} ms", f"({entry['seconds']:.0f} s)"]
    return "  ".join(parts)


# --------------------------------------------------------------------------- derived numbers and targets


def _fastest(entry: dict[str, Any], formulation: str) -> str | None:
    """Solver with the smallest median tick (without failures) for a formulation at one size."""
    best, best_ms = None, math.inf
    for rec in entry["controller"].values():
        if rec["mode"] == "qp" and rec["formulation"] == formulation and rec["tick_ms"] is not None:
            if rec["failures"] == 0 and rec["tick_ms"] < best_ms:
                best, best_ms = rec["solver"], rec["tick_ms"]
    return best


def _derive(results: dict[str, Any]) -> None:
    """Per size: fastest solvers, per-node costs, fractions of the pybullet step, speed-up."""
    for entry in results["sizes"]:
        d: dict[str, Any] = {
            "fastest_paper_solver": _fastest(entry, "paper"),
            "fastest_constrained_solver": _fastest(entry, "constrained"),
        }
        sim_ms = entry.get("sim", {}).get("step_ms")
        per_node = {}
        fraction = {}
        for label, rec in entry["controller"].items():
            if rec["tick_ms"] is not None:
                per_node[label] = 1e3 * rec["tick_ms"] / entry["nodes"]  # us per node
                if sim_ms:
                    fraction[label] = rec["tick_ms"] / sim_ms
        d["us_per_node"] = per_node
        d["fraction_of_sim_step"] = fraction
        naive = entry.get("naive", {})
        pinv_ms = entry["controller"]["pinv"]["tick_ms"]
        d["naive_speedup"] = naive["tick_ms"] / pinv_ms if naive.get("tick_ms") and pinv_ms else None
        entry["derived"] = d
    by_n = {e["n"]: e for e in results["sizes"]}
    lo, hi = LINEAR_SIZES
    scaling = {}
    if lo in by_n and hi in by_n:
        for label in by_n[lo]["derived"]["us_per_node"]:
            a = by_n[lo]["derived"]["us_per_node"].get(label)
            b = by_n[hi]["derived"]["us_per_node"].get(label)
            if a and b:
                scaling[label] = b / a
    results["per_node_cost_ratio"] = {"sizes": [lo, hi], "ratio": scaling}


def _target(name: str, status: str, value: Any, limit: Any, detail: str) -> dict[str, Any]:
    return {"target": name, "status": status, "value": value, "limit": limit, "detail": detail}


def evaluate_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    """PASS / FAIL (or SKIP when the size it needs was not measured) for every speed target."""
    by_n = {e["n"]: e for e in results["sizes"]}
    out: list[dict[str, Any]] = []
    ref = by_n.get(REFERENCE_N)
    skip = f"not measured: needs the {REFERENCE_N} x {REFERENCE_N} cloth (--sizes)"

    def status(ok: bool) -> str:
        return "PASS" if ok else "FAIL"

    if ref is None:
        for name in (
            "pinv tick",
            "constrained QP tick",
            "tick vs pybullet step",
            "speed-up over the naive implementation",
        ):
            out.append(_target(name, "SKIP", None, None, skip))
    else:
        c = ref["controller"]
        pinv_ms = c["pinv"]["tick_ms"]
        out.append(
            _target(
                "pinv tick",
                status(pinv_ms is not None and pinv_ms <= PINV_LIMIT_MS),
                pinv_ms,
                PINV_LIMIT_MS,
                f"median pinv tick at {REFERENCE_N} x {REFERENCE_N}: {_fmt(pinv_ms)} ms (limit {PINV_LIMIT_MS} ms)",
            )
        )
        fastest = ref["derived"]["fastest_constrained_solver"]
        con_ms = c[f"qp-constrained/{fastest}"]["tick_ms"] if fastest else None
        out.append(
            _target(
                "constrained QP tick",
                status(con_ms is not None and con_ms <= CONSTRAINED_LIMIT_MS),
                con_ms,
                CONSTRAINED_LIMIT_MS,
                f"median constrained QP tick with the fastest solver ({fastest}) at {REFERENCE_N} x {REFERENCE_N}: "
                f"{_fmt(con_ms)} ms (limit {CONSTRAINED_LIMIT_MS} ms)",
            )
        )
        sim_ms = ref.get("sim", {}).get("step_ms")
        if sim_ms is None:
            out.append(_target("tick vs pybullet step", "SKIP", None, SIM_FRACTION_LIMIT, "pybullet step not measured"))
        else:
            fr_pinv = pinv_ms / sim_ms if pinv_ms else None
            fr_con = con_ms / sim_ms if con_ms else None
            ok = fr_pinv is not None and fr_con is not None and max(fr_pinv, fr_con) <= SIM_FRACTION_LIMIT
            out.append(
                _target(
                    "tick vs pybullet step",
                    status(ok),
                    {"pinv": fr_pinv, "constrained": fr_con},
                    SIM_FRACTION_LIMIT,
                    f"pinv {_pct(fr_pinv)} and constrained QP {_pct(fr_con)} of one pybullet step "
                    f"({_fmt(sim_ms)} ms, {ref['sim']['substeps']} substeps) at {REFERENCE_N} x {REFERENCE_N} "
                    f"(limit {_pct(SIM_FRACTION_LIMIT)})",
                )
            )
        naive = ref.get("naive", {})
        speedup = ref["derived"]["naive_speedup"]
        agree = naive.get("max_twist_diff_to_pinv")
        ok = speedup is not None and speedup >= NAIVE_SPEEDUP_LIMIT and agree is not None and agree <= AGREEMENT_LIMIT
        out.append(
            _target(
                "speed-up over the naive implementation",
                status(ok),
                {"speedup": speedup, "max_twist_diff": agree},
                {"speedup": NAIVE_SPEEDUP_LIMIT, "max_twist_diff": AGREEMENT_LIMIT},
                f"pinv is {_fmt(speedup, 1)} x faster than the straightforward implementation "
                f"({_fmt(naive.get('tick_ms'))} ms) at {REFERENCE_N} x {REFERENCE_N}, largest twist difference to the paper preset "
                f"{_sci(agree)} (limits: {NAIVE_SPEEDUP_LIMIT:g} x, {AGREEMENT_LIMIT:g})",
            )
        )
    # agreement with the naive implementation at every size
    diffs = [e.get("naive", {}).get("max_twist_diff_to_pinv") for e in results["sizes"]]
    diffs = [d for d in diffs if d is not None]
    if diffs:
        out.append(
            _target(
                "naive implementation agrees with pinv (paper preset) at every size",
                status(max(diffs) <= AGREEMENT_LIMIT),
                max(diffs),
                AGREEMENT_LIMIT,
                f"largest twist difference over sizes {', '.join(str(e['n']) for e in results['sizes'])}: "
                f"{_sci(max(diffs))} (limit {AGREEMENT_LIMIT:g})",
            )
        )
    lo, hi = LINEAR_SIZES
    ratio = results["per_node_cost_ratio"]["ratio"]
    if not ratio:
        out.append(
            _target("linear scaling", "SKIP", None, 1.0, f"needs the {lo} x {lo} and {hi} x {hi} cloths (--sizes)")
        )
    else:
        fastest = by_n[hi]["derived"]["fastest_constrained_solver"]
        keys = ["pinv"] + ([f"qp-constrained/{fastest}"] if fastest else [])
        values = {k: ratio.get(k) for k in keys}
        worst = max((v for v in ratio.values() if v is not None), default=None)
        ok = all(v is not None and v <= 1.0 for v in values.values())
        out.append(
            _target(
                "linear scaling",
                status(ok),
                values,
                1.0,
                f"cost per node at {hi} x {hi} over cost per node at {lo} x {lo}: "
                + ", ".join(f"{k} {_fmt(v, 2)}" for k, v in values.items())
                + f" (at most 1 = linear; worst of all modes and solvers {_fmt(worst, 2)})",
            )
        )
    mem = results.get("memory", {})
    if "maxrss_mb" not in mem:
        out.append(_target("peak memory", "SKIP", None, MEMORY_LIMIT_MB, str(mem.get("skipped") or mem.get("error"))))
    else:
        peak = max(v for v in (mem["maxrss_mb"], mem.get("peak_rss_mb"), mem["traced_peak_mb"]) if v is not None)
        n_by_n_bool = mem["n_by_n_float64_mb"] / 8.0
        # at small sizes an N x N array is too small to show; from 50 MB on it must not be there
        ok = peak < MEMORY_LIMIT_MB and (n_by_n_bool < 50.0 or mem["traced_peak_mb"] < n_by_n_bool)
        where = "" if mem["n"] == MEMORY_N else f" (at {mem['n']} x {mem['n']}, not {MEMORY_N} x {MEMORY_N})"
        hwm = mem.get("peak_rss_mb")
        hwm0 = mem.get("peak_rss_after_imports_mb")
        parent = mem.get("parent_peak_rss_mb")
        out.append(
            _target(
                "peak memory",
                status(ok) + where,
                {"maxrss_mb": mem["maxrss_mb"], "peak_rss_mb": hwm, "traced_peak_mb": mem["traced_peak_mb"]},
                MEMORY_LIMIT_MB,
                f"controller-only process at {mem['n']} x {mem['n']} ({mem['controllers']} controllers, "
                f"{mem['ticks_per_controller']} ticks each): `ru_maxrss` {mem['maxrss_mb']:.0f} MB, own peak RSS "
                f"(`VmHWM`) {_fmt(hwm, 0)} MB ({_fmt(hwm0, 0)} MB after the imports; the parent was at "
                f"{_fmt(parent, 0)} MB when it started the process), tracemalloc peak of the builds and ticks "
                f"{mem['traced_peak_mb']:.1f} MB; one N x N float64 array would be {mem['n_by_n_float64_mb']:.0f} MB, "
                f"an N x N bool {n_by_n_bool:.0f} MB (limit {MEMORY_LIMIT_MB:.0f} MB for each, and the traced peak "
                "below one N x N bool array)",
            )
        )
    return out


# --------------------------------------------------------------------------- tables


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _sci(value: float | None) -> str:
    return "-" if value is None else f"{value:.1e}"


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.2f} %"


def _header(results: dict[str, Any]) -> str:
    m = results["machine"]
    s = results["settings"]
    v = m["versions"]
    quick = " **(quick run: tiny sizes and few ticks, not a measurement)**" if s["quick"] else ""
    return (
        f"Measured by `dr-qp bench` on {results['created'][:10]}{quick}: {m['cpu']}, {m['cpu_count']} cores, "
        f"Python {m['python']}, NumPy {v['numpy']}, pybullet {v['pybullet']}; load average "
        f"{_load_text(results.get('load_average_start'))} at the start and {_load_text(results.get('load_average_end'))} "
        f"at the end (the machine is shared); OpenBLAS threads {_threads_text(s)}. Times in ms. Controller ticks: medians over {s['ticks']} ticks after {s['warmup']} "
        f"warm-up ticks, every configuration on the same input (`bench/scenes.py`: the cloth hanging in front of "
        f"three obstacles, two autonomous grippers, six pairs over-stretched to {STRETCH:.2f} times their rest "
        f'length, desired velocities from `SymmetryTask`, the library\'s default configuration). "tick" is the wall '
        f"time of the `Controller.step` call; the parts are `Command.timings`.\n"
    )


def _threads_text(settings: dict[str, Any]) -> str:
    used = sorted(set(settings.get("blas_threads", {}).values()))
    found = sorted(set(settings.get("blas_threads_found", {}).values()))
    if not used:
        return "unknown"
    text = "/".join(str(v) for v in used)
    return text if used == found else f"{text} (`--blas-threads`; {'/'.join(str(v) for v in found)} by default)"


def _load_text(load: list[float] | None) -> str:
    return "-" if not load else " / ".join(f"{x:.2f}" for x in load)


def render_tables(results: dict[str, Any]) -> dict[str, str]:
    """The markdown of ``bench_table.md`` and ``solver_table.md``."""
    return {"bench": _bench_table(results), "solvers": _solver_table(results)}


def _bench_table(results: dict[str, Any]) -> str:
    lines = [_header(results)]
    lines.append(
        "| cloth | implementation | tick (ms) | total | Jacobian | stretching | collision | build | solve "
        "| µs per node | % of a pybullet step | ticks |"
    )
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for e in results["sizes"]:
        cloth = f"{e['n']} x {e['n']}"
        d = e["derived"]
        sim = e.get("sim", {})
        rows = [("pinv", "pinv")]
        for form in ("paper", "constrained"):
            fastest = d[f"fastest_{form}_solver"]
            if fastest:
                rows.append((f"qp-{form}/{fastest}", f"{form} QP, {fastest} (fastest)"))
        for label, name in rows:
            rec = e["controller"][label]
            m = rec["median_ms"]
            lines.append(
                f"| {cloth} | {name} | **{_fmt(rec['tick_ms'])}** | {_fmt(m.get('total'))} | {_fmt(m.get('jacobian'))} "
                f"| {_fmt(m.get('stretching'))} | {_fmt(m.get('collision'))} | {_fmt(m.get('build'))} "
                f"| {_fmt(m.get('solve'))} | {_fmt(d['us_per_node'].get(label), 3)} "
                f"| {_pct(d['fraction_of_sim_step'].get(label))} | {rec['ticks']} |"
            )
        naive = e.get("naive")
        if naive:
            m = naive["median_ms"]
            lines.append(
                f"| {cloth} | straightforward NumPy (pinv) | **{_fmt(naive['tick_ms'], 2)}** | {_fmt(m.get('total'), 2)} "
                f"| {_fmt(m.get('jacobian'), 2)} | {_fmt(m.get('stretching'), 2)} | {_fmt(m.get('collision'), 2)} | - "
                f"| {_fmt(m.get('solve'), 2)} | {_fmt(1e3 * naive['tick_ms'] / e['nodes'], 3)} "
                f"| {_pct(naive['tick_ms'] / sim['step_ms'] if sim.get('step_ms') else None)} | {naive['ticks']} |"
            )
        if sim.get("step_ms"):
            lines.append(
                f"| {cloth} | pybullet step ({sim['substeps']} substeps) | **{_fmt(sim['step_ms'], 2)}** | - | - | - | - "
                f"| - | - | {_fmt(1e3 * sim['step_ms'] / e['nodes'], 3)} | 100 % | {sim['steps']} steps |"
            )
    lines.append("")
    lines.append(
        "The straightforward implementation (`bench/naive.py`) assembles the dense 3N x 6G Jacobian block by block "
        "in Python loops, takes `numpy.linalg.pinv` of it, computes the stretching term over the same pairs in "
        'plain NumPy and equation (2) with `numpy.linalg.pinv` (its "collision" includes equation (2)); it is '
        "timed for a budget of "
        f"{results['settings']['budget_s']:g} s per size (at least 3 ticks), the pybullet step likewise after a few "
        "warm-up steps (10 up to 45 x 45, 2 above): at 70 x 70 and 100 x 100 one step takes about half a second "
        'and two seconds, so only a few steps are measured there (column "ticks").\n'
    )
    lines.append(_ratio_table(results))
    lines.append(_target_table(results))
    return "\n".join(lines)


def _ratio_table(results: dict[str, Any]) -> str:
    sizes = results["sizes"]
    head = "| ratio | " + " | ".join(f"{e['n']} x {e['n']}" for e in sizes) + " |"
    sep = "|---|" + "---:|" * len(sizes)
    rows = [head, sep]

    def row(name: str, values: list[str]) -> None:
        rows.append(f"| {name} | " + " | ".join(values) + " |")

    row(
        "pinv speed-up over the straightforward implementation",
        [_fmt(e["derived"]["naive_speedup"], 1) + " x" if e["derived"]["naive_speedup"] else "-" for e in sizes],
    )
    row(
        "largest twist difference, straightforward vs pinv",
        [_sci(e.get("naive", {}).get("max_twist_diff_to_pinv")) for e in sizes],
    )
    row("pinv tick / pybullet step", [_pct(e["derived"]["fraction_of_sim_step"].get("pinv")) for e in sizes])
    con = []
    for e in sizes:
        f = e["derived"]["fastest_constrained_solver"]
        con.append(_pct(e["derived"]["fraction_of_sim_step"].get(f"qp-constrained/{f}")) if f else "-")
    row("constrained QP tick (fastest solver) / pybullet step", con)
    row("µs per node, pinv", [_fmt(e["derived"]["us_per_node"].get("pinv"), 3) for e in sizes])
    out = "\n".join(rows) + "\n"
    scaling = results["per_node_cost_ratio"]
    if scaling["ratio"]:
        lo, hi = scaling["sizes"]
        out += (
            f"\nCost per node at {hi} x {hi} divided by cost per node at {lo} x {lo} (at most 1: the tick grows at "
            "most linearly with the number of nodes): "
            + ", ".join(f"{k} {v:.2f}" for k, v in scaling["ratio"].items())
            + ".\n"
        )
    return out


def _target_table(results: dict[str, Any]) -> str:
    rows = ["| target | result | measured |", "|---|---|---|"]
    for t in results["targets"]:
        rows.append(f"| {t['target']} | **{t['status']}** | {t['detail']} |")
    return "\n".join(rows) + "\n"


def _solver_table(results: dict[str, Any]) -> str:
    sizes = results["sizes"]
    solvers = results["settings"]["solvers"]
    lines = [_header(results)]
    by_n = {e["n"]: e for e in sizes}
    ref = by_n.get(REFERENCE_N) or (sizes[-1] if sizes else None)
    if ref is None:
        return "\n".join(lines)
    refname = ref["constrained_reference_solver"]
    lines.append(
        f"At {ref['n']} x {ref['n']} nodes (pinv mode: {_fmt(ref['controller']['pinv']['tick_ms'])} ms). Twist "
        "differences are the largest absolute component difference over the measured ticks (m/s and rad/s); "
        "the paper QP should equal pinv mode to solver tolerance, the constrained QP differs from it by design "
        f"(speed bounds and stretching rows bind) and is compared with the exact active-set answer of {refname}. "
        "Failures: ticks that raised `NoSolutionFound`.\n"
    )
    lines.append(
        "| solver | paper QP (ms) | constrained QP (ms) | paper QP vs pinv | constrained QP vs pinv "
        f"| constrained QP vs {refname} | failures (paper / constrained) | setup (ms) |"
    )
    lines.append("|---|---:|---:|---:|---:|---:|---:|---:|")
    for s in solvers:
        paper = ref["controller"][f"qp-paper/{s}"]
        con = ref["controller"][f"qp-constrained/{s}"]
        lines.append(
            f"| {s} | {_fmt(paper['tick_ms'])} | {_fmt(con['tick_ms'])} | {_sci(paper['max_twist_diff_to_pinv'])} "
            f"| {_sci(con['max_twist_diff_to_pinv'])} | {_sci(con['max_twist_diff_to_reference'])} "
            f"| {paper['failures'] + paper['warmup_failures']} / {con['failures'] + con['warmup_failures']} "
            f"| {_fmt(con['setup_ms'], 1)} |"
        )
    last = ref["controller"].get(f"qp-constrained/{refname}", {}).get("last_command")
    if last:
        lines.append(
            f"\nThe constrained QP has {last['n_rows']} inequality rows here (collision and stretching) besides the "
            f"speed bounds; active at the answer: {', '.join(last['active_rows']) or 'none'}.\n"
        )
    for form in ("paper", "constrained"):
        lines.append(f"\n{form.capitalize()} QP tick by cloth size (ms, median):\n")
        lines.append("| solver | " + " | ".join(f"{e['n']} x {e['n']}" for e in sizes) + " |")
        lines.append("|---|" + "---:|" * len(sizes))
        for s in solvers:
            cells = []
            for e in sizes:
                rec = e["controller"][f"qp-{form}/{s}"]
                cell = _fmt(rec["tick_ms"])
                if rec["failures"]:
                    cell += f" ({rec['failures']} failed)"
                cells.append(cell)
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("| *pinv mode* | " + " | ".join(_fmt(e["controller"]["pinv"]["tick_ms"]) for e in sizes) + " |")
    return "\n".join(lines) + "\n"


def _clean(value: Any) -> Any:
    """``value`` with non-finite floats as None (strict JSON has no inf or nan)."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    return str(value)
