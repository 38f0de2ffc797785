"""The ``dr-qp`` command line: ``dr-qp run SCENARIO``, ``dr-qp fold``, ``dr-qp bench``, ``dr-qp sweep``, ``dr-qp probe``.

``dr-qp run SCENARIO`` runs a registered scenario (:data:`dr_qp_sim.scenarios.REGISTRY`);
``dr-qp fold`` is the same command with the fold as its scenario (``--scenario`` picks another).
The benchmarks' options live in ``dr_qp_bench.run``, the sweeps' in ``dr_qp_sim.sweep``, the
probe's in ``dr_qp_sim.probe``; this module only dispatches.

Exit status: 0 done (for ``run`` and ``fold``: the run succeeded), 1 the run failed, 2 a bad
argument or a missing extra (one line on stderr, nothing run), 3 the run completed without
meeting every check, 130 interrupted.  Ctrl-C (SIGINT) and SIGTERM end a command the same way
whenever they come: 130 while something runs; after a ``--web`` run, while its page shows the
end state, the run's own status.  A run that fails or is interrupted leaves the previous outputs
in ``--out`` as they were and writes what it recorded to ``<out>.incomplete-metrics.json``
beside the folder.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

__all__ = ["main", "build_parser", "fold_config_from_args", "UsageError", "EXIT_USAGE", "EXIT_NOT_SUCCESSFUL"]

EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_NOT_SUCCESSFUL = 3
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """A bad command-line argument, found before anything runs (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad argument reported on one line (and exit status 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _add_run(sub: argparse._SubParsersAction) -> None:
    """``dr-qp run SCENARIO`` and ``dr-qp fold`` (the fold's name for it, with ``--scenario``)."""
    from dr_qp_sim.scenarios import REGISTRY

    names = ", ".join(f"{e.name} ({e.summary})" for e in REGISTRY.values())
    run = sub.add_parser(
        "run", help="run a scenario: " + ", ".join(REGISTRY), description=f"Run a scenario once. Scenarios: {names}."
    )
    run.add_argument("scenario", choices=tuple(REGISTRY), help="the scenario")
    _add_run_options(run)
    fold = sub.add_parser("fold", help="run the collaborative cloth fold of the paper (Fig. 1)")
    fold.add_argument(
        "--scenario",
        choices=tuple(REGISTRY),
        default="fold",
        help="the scenario (default %(default)s): " + names,
    )
    _add_run_options(fold)


def _add_run_options(fold: argparse.ArgumentParser) -> None:
    """The options of a scenario's run (``dr-qp run`` and ``dr-qp fold``)."""
    from dr_qp_sim.config import ROBOTS, STRETCHING_LIMITS, FoldConfig

    import dr_qp

    d = FoldConfig()
    fold.add_argument("--mode", choices=dr_qp.MODES, default=d.mode, help="controller mode (default %(default)s)")
    fold.add_argument(
        "--formulation",
        choices=dr_qp.FORMULATIONS,
        default=d.formulation,
        help="QP formulation (default %(default)s)",
    )
    fold.add_argument("--solver", default=None, help="QP solver known to qpsolvers (default osqp)")
    fold.add_argument(
        "--model",
        choices=dr_qp.MODEL_NAMES,
        default=d.model,
        help="the controller's model: diminishing rigidity, adaptive (Broyden), least squares over recent "
        "motion, or a bandit over the reference 60 arms (default %(default)s)",
    )
    fold.add_argument(
        "--noise", type=float, default=d.noise, help="sensing noise std per coordinate, m (paper: 0.00125)"
    )
    fold.add_argument(
        "--seed", type=int, default=d.seed, help="seed of the noise and of the bandit's draws (default %(default)s)"
    )
    fold.add_argument(
        "--nodes", type=int, default=d.nodes, help="nodes per cloth side, odd (default %(default)s; reference 45)"
    )
    fold.add_argument("--side", type=float, default=d.side, help="cloth side, m (default %(default)s)")
    fold.add_argument(
        "--obstacle", action="store_true", help="put an obstacle on the autonomous grippers' mirrored path"
    )
    fold.add_argument(
        "--no-stretching",
        action="store_true",
        help="ablation: no stretching term and no stretching rows (ControllerConfig.stretching_avoidance=False)",
    )
    fold.add_argument(
        "--stretching-limit",
        choices=STRETCHING_LIMITS,
        default=d.stretching_limit,
        help="the constrained QP's stretching limit: the library's rows, smmap's stretching cone, or both "
        "(default %(default)s)",
    )
    fold.add_argument(
        "--no-avoidance",
        action="store_true",
        help="ablation: gamma forced to 0 and no collision rows (ControllerConfig.collision_avoidance=False)",
    )
    fold.add_argument(
        "--robot",
        choices=ROBOTS,
        default=d.robot,
        help="controller: dr_qp drives the autonomous grippers; baselines that know the user's grippers: mirror "
        "their mirror image, follow their motion, or stand still (default %(default)s)",
    )
    fold.add_argument("--gui", action="store_true", help="show the Bullet window")
    fold.add_argument(
        "--interactive",
        action="store_true",
        help="with --gui: you are the user (keyboard and mouse); with --web: in the browser (gizmos and buttons)",
    )
    fold.add_argument(
        "--web", action="store_true", help="serve a live 3D view in the browser (needs the web extra: viser)"
    )
    fold.add_argument("--port", type=int, default=8080, help="with --web: the page's TCP port (default %(default)s)")
    fold.add_argument(
        "--host",
        default="127.0.0.1",
        help="with --web: the address to listen on (default %(default)s, this machine only; 0.0.0.0: every "
        "interface, anyone who can reach it can drive the user's grippers)",
    )
    add_sensing_arguments(fold)
    fold.add_argument("--no-gif", action="store_true", help="do not write fold.gif")
    fold.add_argument("--out", type=Path, default=Path("runs/fold"), help="output folder (default %(default)s)")
    fold.add_argument("--quiet", action="store_true", help="no progress bar")
    fold.set_defaults(func=_run_fold)


def probability(text: str) -> float:
    """An argparse type: a probability in [0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text}")
    return value


def ticks(text: str) -> int:
    """An argparse type: a whole number of control ticks >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of control ticks >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number of control ticks >= 0, got {text}")
    return value


def add_sensing_arguments(parser: argparse.ArgumentParser) -> None:
    """The camera's faults (:class:`dr_qp_sim.sensing.SensingConfig`) as options of ``parser``."""
    from dr_qp_sim.sensing import OCCLUSIONS

    group = parser.add_argument_group("sensing (what is wrong with the camera; docs' Sensing page)")
    group.add_argument(
        "--undeclared-noise", action="store_true", help="do not tell the controller the noise (it estimates it)"
    )
    group.add_argument(
        "--outliers", type=probability, default=0.0, metavar="P", help="probability per point and tick of a 10 cm jump"
    )
    group.add_argument(
        "--dropout", type=probability, default=0.0, metavar="P", help="probability per point and tick of being unseen"
    )
    group.add_argument(
        "--occlusion",
        choices=tuple(o for o in OCCLUSIONS if o),
        default=None,
        help="hide the points a camera in front cannot see",
    )
    group.add_argument("--latency", type=ticks, default=0, metavar="TICKS", help="age of a frame, control ticks")
    group.add_argument(
        "--stale", type=probability, default=0.0, metavar="P", help="probability per tick of a repeated frame"
    )


def sensing_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The ``FoldConfig.sensing`` fields that the options set (only those that differ from no fault)."""
    out: dict[str, Any] = {}
    if args.undeclared_noise:
        out["undeclared"] = True
    for name in ("outliers", "dropout", "stale"):
        if getattr(args, name):
            out[name] = getattr(args, name)
    if args.occlusion:
        out["occlusion"] = args.occlusion
    if args.latency:
        out["latency"] = args.latency
    return out


def fold_config_from_args(args: argparse.Namespace) -> Any:
    """The :class:`dr_qp_sim.experiment.FoldConfig` of ``dr-qp fold``'s arguments.

    The scenario's own controller settings (:func:`dr_qp_sim.scenarios.controller_defaults`)
    are kept; the ablation flags add to them.
    """
    from dr_qp_sim.config import FoldConfig
    from dr_qp_sim.scenarios import controller_defaults

    controller: dict[str, Any] = controller_defaults(args.scenario)
    if args.no_stretching:
        controller["stretching_avoidance"] = False
    if args.no_avoidance:
        controller["collision_avoidance"] = False
    return FoldConfig(
        scenario=args.scenario,
        robot=args.robot,
        stretching_limit=args.stretching_limit,
        controller=controller,
        nodes=args.nodes,
        side=args.side,
        mode=args.mode,
        formulation=args.formulation,
        solver=args.solver,
        model=args.model,
        noise=args.noise,
        seed=args.seed,
        obstacle=args.obstacle,
        gui=args.gui,
        gif=not args.no_gif,
        sensing=sensing_from_args(args),
    )


def check_out(out: Path) -> None:
    """Raise :class:`UsageError` unless results can be written to the folder ``out``.

    The parent folder is created, and a temporary folder is made and removed in it: a run writes
    its outputs there first (see :func:`dr_qp_sim.experiment.write_outputs_atomically`).
    """
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=f".{out.name}.check-", dir=out.parent)
        shutil.rmtree(probe)
    except OSError as exc:
        raise UsageError(f"--out: cannot write results beside {out} ({exc.strerror or exc})") from None


def _fold_preflight(args: argparse.Namespace) -> Any:
    """The run's FoldConfig, with everything that can be checked before the run checked."""
    import dr_qp

    if args.solver is not None and args.mode != "qp":
        raise UsageError("--solver chooses a QP solver: it needs --mode qp (pinv mode solves no QP)")
    try:
        cfg = fold_config_from_args(args)
        dr_qp.ControllerConfig(**(cfg.controller or {}))
        if cfg.mode == "qp":
            dr_qp.qp.resolve_solver(cfg.solver)
    except dr_qp.DrQPError as exc:
        raise UsageError(str(exc)) from None
    check_out(args.out)
    return cfg


def _web_preflight(args: argparse.Namespace) -> None:
    """Check the web options: --port and --host need --web, --web needs viser and excludes --gui."""
    if not args.web:
        for option, default in (("port", 8080), ("host", "127.0.0.1")):
            if getattr(args, option) != default:
                raise UsageError(f"--{option} sets where the browser view is served: it needs --web")
        return
    if args.gui:
        raise UsageError("--web and --gui: choose one view (the browser or the Bullet window)")
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port: expected a TCP port 0 to 65535 (0: any free port), got {args.port}")
    try:
        import viser  # noqa: F401
    except ImportError:
        raise UsageError('--web needs viser: pip install -e ".[web]"') from None


def _run_fold(args: argparse.Namespace) -> int:
    from dr_qp_sim.experiment import incomplete_metrics_path, run_fold

    cfg = _fold_preflight(args)
    _web_preflight(args)
    if args.web:
        return _run_web_fold(args, cfg)
    if args.interactive:
        from dr_qp_sim.interactive import run_interactive

        return run_interactive(cfg, args.out)
    kept = f"{args.out} is as it was; what was recorded is in {incomplete_metrics_path(args.out)}"
    try:
        result = run_fold(cfg, args.out, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"dr-qp {args.command}: interrupted; {kept}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # the metrics were written; say where and why
        print(f"dr-qp {args.command}: run failed: {type(exc).__name__}: {exc}\n  {kept}", file=sys.stderr)
        return EXIT_FAILED
    return _report_fold(args, result)


def _run_web_fold(args: argparse.Namespace, cfg: Any) -> int:
    """``dr-qp fold --web [--interactive]``: the fold with its browser view.

    Scripted: the fold runs while the page shows it, its outputs are written as without
    ``--web``, and the page stays up with the end state until Ctrl-C (the exit status is the
    fold's).  Interactive: the run goes on until Ctrl-C (exit status 130) and writes
    ``metrics.json``.
    """
    from dr_qp_sim.experiment import incomplete_metrics_path
    from dr_qp_sim.web import run_web_fold, run_web_interactive

    if args.interactive:
        try:
            run_web_interactive(cfg, args.out, host=args.host, port=args.port)
        except KeyboardInterrupt:
            print(f"dr-qp {args.command}: interrupted; wrote {args.out}/metrics.json", file=sys.stderr)
            return EXIT_INTERRUPTED
        return 0
    kept = f"{args.out} is as it was; what was recorded is in {incomplete_metrics_path(args.out)}"
    try:
        result, viewer = run_web_fold(cfg, args.out, host=args.host, port=args.port, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"dr-qp {args.command}: interrupted; {kept}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        from dr_qp import InvalidInputError

        if isinstance(exc, InvalidInputError):
            raise
        print(f"dr-qp {args.command}: run failed: {type(exc).__name__}: {exc}\n  {kept}", file=sys.stderr)
        return EXIT_FAILED
    # the run is over and its outputs are written: from here on an interrupt (Ctrl-C or SIGTERM,
    # whenever it comes) only closes the page, and the exit status is the run's
    status = 0 if result.success else EXIT_NOT_SUCCESSFUL
    try:
        _report_fold(args, result)
        rate = viewer.rate()
        print(
            f"viewer: {viewer.updates} updates"
            + ("" if rate is None else f" at {rate:.1f} Hz")
            + f"; the page {viewer.url} shows the end state until Ctrl-C",
            flush=True,
        )
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            viewer.close()
        except KeyboardInterrupt:  # a second interrupt while the page closes
            viewer.close()
    return status


def _report_fold(args: argparse.Namespace, result: Any) -> int:
    """Print a completed fold's summary; its exit status (0 success, 3 a check not met)."""
    m = result.metrics
    task = "final_task_error" in m  # a coverage task: its error, not the symmetry
    shown = ("final_task_error", "final_task_error_per_point", "success_level") if task else ("phase_symmetry",)
    summary = {
        k: m[k]
        for k in (
            "success",
            "success_checks",
            *shown,
            "max_stretch_ratio",
            "min_obstacle_distance",
            "max_gamma",
            "controller_tick_ms",
            "sim_step_ms",
            "wall_time_s",
            "sim_time_s",
        )
    }
    print(json.dumps(summary, indent=1))
    figures = ("task.png", "task_error.png", "task.gif") if task else ("fold.png", "symmetry.png", "fold.gif")
    print(f"wrote {args.out}/metrics.json, " + ", ".join(figures[:2] if args.no_gif else figures))
    return 0 if result.success else EXIT_NOT_SUCCESSFUL


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``dr-qp`` with every subcommand."""
    parser = _Parser(prog="dr-qp", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    try:
        from dr_qp_bench.run import add_parser as add_bench
    except ImportError:  # pragma: no cover - bench/ is part of the source tree
        add_bench = None
    if add_bench is not None:
        add_bench(sub)
    from dr_qp_sim.probe import add_parser as add_probe

    add_probe(sub)
    try:
        from dr_qp_sim.sweep import add_parser as add_sweep
    except ImportError:
        add_sweep = None
    if add_sweep is not None:
        add_sweep(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``dr-qp``: the exit status (see the module's docstring)."""
    previous = _terminate_as_interrupt()  # first: SIGTERM is Ctrl-C from the start
    args = argparse.Namespace(command="")
    try:
        missing = _missing_sim()
        if missing:
            print(missing, file=sys.stderr)
            return EXIT_USAGE
        parser = build_parser()
        args, extra = parser.parse_known_args(argv)
        if extra:  # said by the subcommand's own parser, which points to its own --help
            sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
            sub.choices[args.command].error("unrecognized arguments: " + " ".join(extra))
        _mute_pybullet()
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"dr-qp {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # a subcommand's own bad-input error (dr_qp.InvalidInputError)
        from dr_qp import InvalidInputError

        if not isinstance(exc, InvalidInputError):
            raise
        print(f"dr-qp {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # before or after a run's own handling: no traceback
        print(f"dr-qp {args.command}: interrupted".replace("dr-qp :", "dr-qp:"), file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _missing_sim() -> str | None:
    """One line naming the extra to install when the harness cannot be imported (pybullet missing), else None.

    Only looked up (``importlib.util.find_spec``), not imported: ``--help`` stays fast.
    """
    import importlib.util

    if importlib.util.find_spec("pybullet") is None:
        return 'dr-qp: the simulator (pybullet) is not installed: pip install -e ".[sim]" (the sim extra)'
    return None


def _mute_pybullet() -> None:
    """Import pybullet muted before a command runs (:func:`dr_qp_sim._quiet.import_pybullet_muted`).

    Every subcommand but ``bench`` runs the simulator, whose C library prints a banner when first
    imported; a progress bar or an error line should not come after it.
    """
    from dr_qp_sim._quiet import import_pybullet_muted

    import_pybullet_muted()


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def _terminate_as_interrupt() -> Any:
    """SIGTERM (a scheduler's or ``kill``'s stop) ends a command as Ctrl-C does; the old handler.

    The outputs are kept, a sweep stops its workers, and the exit status is 130.  Without this,
    SIGTERM killed the parent at once and left a sweep's workers running as orphans.
    """
    try:
        return signal.signal(signal.SIGTERM, _interrupt)
    except ValueError:  # pragma: no cover - not the main thread (main() called from a thread)
        return None


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
