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

from .command import add_parser, run
from .common import DEFAULT_SIZES, QUICK_SIZES, REFERENCE_N
from .measure import run_benchmark
from .tables import render_tables
from .targets import evaluate_targets

__all__ = [
    "add_parser",
    "run",
    "run_benchmark",
    "render_tables",
    "evaluate_targets",
    "DEFAULT_SIZES",
    "QUICK_SIZES",
    "REFERENCE_N",
]
