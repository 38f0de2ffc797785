"""The benchmark's measurements: controller ticks, the straightforward implementation, the pybullet step, memory."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from dr_qp_sim.blas import blas_threads, set_blas_threads

import dr_qp

from .common import (
    DT,
    MEMORY_N,
    REFERENCE_SOLVERS,
    ROOT,
    _fmt,
)
from .naive import NaiveController
from .scenes import STRETCH, Scene, make_scene
from .targets import _derive, _fastest, evaluate_targets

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


GYM_MAX_N = 45
"""Largest cloth of the Gymnasium step's row (the fold needs an odd node count)."""


def _measure_gym(n: int, budget: float, max_steps: int) -> dict[str, Any]:
    """Time ``CollabFoldEnv.step`` (``agent="user"``, the storyboard policy) and its two parts.

    From the start of the fold, after 5 warm-up steps, for ``budget`` seconds (at least 3 steps):
    the wall time of ``step``, the dr_qp tick in it and its pybullet steps (``env.timings``).
    """
    if n % 2 == 0 or n > GYM_MAX_N:
        return {"skipped": f"the fold needs an odd node count up to {GYM_MAX_N}"}
    try:
        from dr_qp_sim.gym_env import CollabFoldEnv, StoryboardPolicy
    except ImportError as exc:  # gymnasium is optional for the controller's benchmark
        return {"skipped": f"Gymnasium environment not importable: {exc}"}
    env = CollabFoldEnv(nodes=n)
    try:
        t0 = time.perf_counter()
        obs, _ = env.reset(seed=0)
        reset_s = time.perf_counter() - t0
        policy = StoryboardPolicy(env)
        warm = 5
        for _ in range(warm):
            obs, *_ = env.step(policy(obs))
        steps: list[float] = []
        controller: list[float] = []
        simulation: list[float] = []
        start = time.perf_counter()
        while len(steps) < max_steps and (len(steps) < 3 or time.perf_counter() - start < budget):
            action = policy(obs)
            t1 = time.perf_counter()
            obs, _, terminated, truncated, _ = env.step(action)
            steps.append(time.perf_counter() - t1)
            controller.append(env.timings["controller_s"])
            simulation.append(env.timings["simulation_s"])
            if terminated or truncated:
                obs, _ = env.reset(seed=0)
                policy = StoryboardPolicy(env)
    finally:
        env.close()
    cfg = env.config
    return {
        "dt": cfg.dt,
        "control_period": cfg.control_period,
        "substeps": int(env.substeps),
        "warmup_steps": warm,
        "steps": len(steps),
        "step_ms": _ms(steps),
        "controller_ms": _ms(controller),
        "simulation_ms": _ms(simulation),
        "reset_s": reset_s,
    }


def _measure_memory(n: int, ticks: int, solvers: list[str]) -> dict[str, Any]:
    from .memory import peak_rss_mb

    parent = peak_rss_mb()
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [
        sys.executable,
        "-m",
        "dr_qp_bench.memory",
        "--n",
        str(n),
        "--ticks",
        str(ticks),
        "--solvers",
        ",".join(solvers),
    ]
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
    # first, while this process is small: a child inherits its parent's ru_maxrss (dr_qp_bench.memory)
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
            entry["arms"] = _measure_arms(scene, max(3, ticks // 10))
            entry["sim"] = _measure_sim(n, budget, max(3, ticks)) if sim else {"skipped": "--no-sim"}
            entry["gym"] = _measure_gym(n, budget, max(3, ticks)) if sim else {"skipped": "--no-sim"}
            entry["seconds"] = time.perf_counter() - t_size
            results["sizes"].append(entry)
            if progress:
                print(_progress_line(entry), flush=True)
    results["load_average_end"] = _load()
    results["seconds"] = time.perf_counter() - wall0


def _measure_arms(scene: Scene, repeats: int) -> dict[str, Any]:
    """Time the reference 60 arms' answers on the scene's tick.

    Batched (``arm_answers``), against 60 separate controller ticks (one Controller per arm),
    medians over ``repeats`` rounds.
    """
    from dr_qp.arms import arm_answers, reference_arms

    arms = reference_arms()
    distances = dr_qp.rest_distances(scene.rest, [np.asarray(a) for a in scene.gripper_nodes])
    for arm in arms:
        arm.bind(distances)
    origins = scene.poses[:, :3]
    weights = np.ones(len(scene.rest)) if scene.weights is None else np.asarray(scene.weights, float)
    controllers = [dr_qp.Controller(scene.rest, scene.gripper_nodes, model=m) for m in reference_arms()]
    batched, separate = [], []
    for _ in range(repeats + 1):  # the first round warms up
        t0 = time.perf_counter()
        arm_answers(arms, scene.points, origins, weights, scene.velocity)
        t1 = time.perf_counter()
        for c in controllers:
            c.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
        t2 = time.perf_counter()
        batched.append(t1 - t0)
        separate.append(t2 - t1)
    # the bandit's tick (pick an arm, every arm observes: the 11 Broyden arms learn) against one
    # model's, alternated tick by tick so that both see the same machine
    single = dr_qp.Controller(scene.rest, scene.gripper_nodes, model="dr")
    bandit = dr_qp.Controller(scene.rest, scene.gripper_nodes, model="bandit")
    ticks: dict[str, list[float]] = {"dr": [], "bandit": []}
    for _ in range(10 * repeats + 5):
        for name, c in (("dr", single), ("bandit", bandit)):
            t0 = time.perf_counter()
            c.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
            ticks[name].append(time.perf_counter() - t0)
    dr_ms, bandit_ms = (1e3 * float(np.median(ticks[k][5:])) for k in ("dr", "bandit"))
    return {
        "arms": len(arms),
        "batched_ms": 1e3 * float(np.median(batched[1:])),
        "separate_ms": 1e3 * float(np.median(separate[1:])),
        "rounds": repeats,
        "single_tick_ms": dr_ms,
        "bandit_tick_ms": bandit_ms,
        "bandit_ticks": 10 * repeats,
    }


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
    gym = entry.get("gym", {}).get("step_ms")
    parts += [f"naive {_fmt(naive)} ms", f"pybullet step {_fmt(sim)} ms"]
    if gym:
        parts.append(f"Gymnasium step {_fmt(gym)} ms")
    parts.append(f"({entry['seconds']:.0f} s)")
    return "  ".join(parts)
