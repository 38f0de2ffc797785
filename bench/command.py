"""``dr-qp bench``: the subcommand's options and entry point."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .common import (
    DEFAULT_SIZES,
    DOCS_DIR,
    MEMORY_N,
    QUICK_SIZES,
)
from .measure import run_benchmark
from .tables import _clean, _json_default, render_tables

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
        description="The controller tick against the pybullet step and a straightforward implementation.",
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
    p.add_argument(
        "--floor",
        action="store_true",
        help="instead: every tick against its arithmetic floor, with the targets (dr_qp_bench.floor; --sizes: one size)",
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
    if args.floor:
        from .floor import main as floor_main

        floor_argv = ["--quick"] if quick else []
        if args.sizes:
            floor_argv += ["--nodes", str(args.sizes[0])]
        if args.ticks is not None:
            floor_argv += ["--ticks", str(args.ticks)]
        floor_main(floor_argv)
        return 0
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
