"""Peak memory of a process that runs only the controller (``python -m dr_qp_bench.memory --n 100``).

Run as a subprocess by ``dr-qp bench``: it imports dr_qp and the benchmark scene (no pybullet),
builds the scene's inputs, then, with ``tracemalloc`` on, builds one controller per mode and
solver and runs a few ticks with each (all controllers stay alive, so the traced peak is the
peak of all of them together).  It prints one JSON object:

* ``traced_peak_mb``: tracemalloc's peak over the controller builds and ticks (NumPy's arrays
  are traced; the solvers' own C allocations are not);
* ``maxrss_mb``: ``resource.getrusage(RUSAGE_SELF).ru_maxrss`` at the end, the whole process
  (interpreter, libraries, solvers) at its largest.  On Linux this value survives ``execve``: a
  child starts with its parent's peak, so ``dr-qp bench`` starts this process first, while it
  is itself still small (``parent_peak_rss_mb`` in its JSON says how small);
* ``peak_rss_mb``: the kernel's ``VmHWM`` of this process (``/proc/self/status``), its own peak
  resident set, which ``execve`` resets (None where there is no ``/proc``);
* ``maxrss_after_imports_mb`` and ``peak_rss_after_imports_mb``: the same right after the
  imports, for comparison;
* ``n_by_n_float64_mb``: what a single N x N float64 array would take, for comparison.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tracemalloc
import warnings


def _maxrss_mb() -> float:
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 1024.0 if sys.platform != "darwin" else rss / 2**20  # KiB on Linux, bytes on macOS


def peak_rss_mb() -> float | None:
    """``VmHWM`` of this process from ``/proc/self/status``, MB (None without ``/proc``)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return None


def main(argv: list[str] | None = None) -> int:
    """Run the controller-only process and print its peak memory as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100, help="nodes per cloth side")
    parser.add_argument("--ticks", type=int, default=20, help="ticks per controller")
    parser.add_argument("--solvers", default="", help="comma-separated solvers (default: every installed one)")
    args = parser.parse_args(argv)

    import dr_qp

    from .scenes import make_scene

    after_imports = _maxrss_mb()
    hwm_after_imports = peak_rss_mb()
    solvers = [s for s in args.solvers.split(",") if s] or dr_qp.available_solvers()
    scene = make_scene(args.n)
    configs = [("pinv", None, "paper")]
    configs += [("qp", s, "paper") for s in solvers] + [("qp", s, "constrained") for s in solvers]
    controllers = []
    failures = 0
    tracemalloc.start()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for mode, solver, formulation in configs:
            ctrl = dr_qp.Controller(scene.rest, scene.gripper_nodes, mode=mode, solver=solver, formulation=formulation)
            controllers.append(ctrl)
            for _ in range(args.ticks):
                try:
                    ctrl.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
                except dr_qp.NoSolutionFound:
                    failures += 1
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    n_points = args.n * args.n
    print(
        json.dumps(
            {
                "n": args.n,
                "nodes": n_points,
                "controllers": len(controllers),
                "ticks_per_controller": args.ticks,
                "failures": failures,
                "traced_peak_mb": peak / 2**20,
                "maxrss_mb": _maxrss_mb(),
                "maxrss_after_imports_mb": after_imports,
                "peak_rss_mb": peak_rss_mb(),
                "peak_rss_after_imports_mb": hwm_after_imports,
                "n_by_n_float64_mb": 8.0 * n_points * n_points / 2**20,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
