"""The scripted run of a scenario (the paper's fold by default), end to end in pybullet.

:func:`run_fold` runs a :class:`~dr_qp_sim.engine.Session` of ``config.scenario`` to its end,
with a progress bar, and returns a :class:`FoldResult`; given a folder, it writes
``metrics.json``, ``fold.png``, ``symmetry.png`` and ``fold.gif`` there, also when the run fails
(the metrics then carry the error and what was recorded up to it).  The control tick itself is
:meth:`dr_qp_sim.engine.Session.tick`, the same for every front end.

This module also gathers the names the harness's users import from it (the configuration, the
scene, the outputs), so ``from dr_qp_sim.experiment import FoldConfig, run_fold`` keeps working.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import IO, Any

from .config import MODE_CHOICES, ROBOTS, FoldConfig, SimulationBlowUp
from .engine import Observer, Session, StopRun, TickHook, build_controller
from .metrics import run_metrics
from .outputs import (
    FoldResult,
    incomplete_metrics_path,
    write_incomplete_metrics,
    write_outputs,
    write_outputs_atomically,
)
from .scenarios import SCENARIO_NAMES
from .scene import FoldScene, build_scene, default_obstacle

__all__ = [
    "FoldConfig",
    "FoldResult",
    "SimulationBlowUp",
    "StopRun",
    "TickHook",
    "Observer",
    "run_fold",
    "build_controller",
    "build_scene",
    "FoldScene",
    "default_obstacle",
    "write_outputs",
    "write_outputs_atomically",
    "write_incomplete_metrics",
    "incomplete_metrics_path",
    "MODE_CHOICES",
    "SCENARIOS",
    "ROBOTS",
]

#: The registered scenarios' names (:data:`dr_qp_sim.scenarios.SCENARIO_NAMES`).
SCENARIOS = SCENARIO_NAMES


def run_fold(
    config: FoldConfig | None = None,
    out: str | Path | None = None,
    *,
    progress: bool | IO[str] = True,
    hook: TickHook | None = None,
    keep_previous: bool = True,
    observer: Observer | None = None,
) -> FoldResult:
    """Run the scenario of ``config`` (the collaborative fold by default) once.

    Args:
        config: the run's :class:`FoldConfig` (default: ``FoldConfig()``).
        out: folder for ``metrics.json``, ``fold.png``, ``symmetry.png`` and ``fold.gif``
            (created); None writes nothing.
        progress: show a progress bar on the terminal (or on this text stream).
        keep_previous: write through a temporary folder beside ``out`` and put it in place only
            when the run completed (:func:`write_outputs_atomically`); a failed or interrupted
            run leaves ``out`` as it was and writes its metrics to
            :func:`incomplete_metrics_path`.  False writes straight into ``out``, a failed run's
            metrics and figures included (a sweep worker's fresh folder).
        hook: optional :data:`TickHook`, called every control tick (used by :mod:`dr_qp_sim.probe`);
            raising :class:`StopRun` ends the run early, which is recorded (``stopped``) and
            not an error.
        observer: optional :data:`Observer`, called once before the first tick and after every
            tick with the true cloth and the grippers (used by :mod:`dr_qp_sim.web` to show the run).

    Returns:
        A :class:`FoldResult`.  A blow-up or a controller error is recorded in the metrics
        (``error``), written to ``out``, and then raised.
    """
    cfg = config or FoldConfig()
    wall0 = time.perf_counter()
    session = Session(cfg, hook=hook, observer=observer, start=False)
    error: BaseException | None = None
    bar: Any = None
    try:
        session.start()
        who = cfg.label if cfg.robot == "controller" else f"{cfg.robot} baseline"
        bar = _progress(session.total_time, progress, f"{cfg.scenario} {who}")
        while not session.done:
            tick = session.state.tick_in_phase
            session.tick()
            bar.update(cfg.control_period)
            if tick % 20 == 0 and session.state.series.error:
                bar.set_postfix(phase=session.phase.name, err=_error_text(session), refresh=False)
        bar.finish()
    except StopRun:
        session.state.stopped = True
    except BaseException as exc:  # record, write, then raise
        error = exc
    finally:
        if bar is not None:  # before anything says why the run ended
            bar.close()
        session.close()
    st = session.state
    mirror = _mirror_reference(cfg, session, error, progress)
    metrics = run_metrics(session, time.perf_counter() - wall0, error, mirror)
    positions = st.positions if len(st.positions) else None
    result = FoldResult(metrics, st.frames, Path(out) if out is not None else None, positions)
    if out is not None and not keep_previous:
        write_outputs(result, Path(out), gif=cfg.gif)
    elif out is not None and error is None:
        write_outputs_atomically(result, Path(out), gif=cfg.gif)
    elif out is not None:  # the previous outputs stay; what this run recorded goes beside them
        write_incomplete_metrics(result.metrics, Path(out))
    if error is not None:
        raise error
    return result


def _error_text(session: Session) -> str:
    """The last task error for the progress bar: % of the side (symmetry), mm per cover point (coverage)."""
    error = session.state.series.error[-1][1]
    cover = getattr(session.scene.task, "cover_points", None)
    if cover is not None:
        return f"{1e3 * error / len(cover):.1f}mm"
    return f"{100 * error / session.cfg.side:.1f}%"


def _mirror_reference(
    cfg: FoldConfig, session: Session, error: BaseException | None, progress: bool | IO[str]
) -> dict[str, Any] | None:
    """The mirror baseline's fold quality on this run's scene, when the run is judged against it."""
    judged = cfg.mirror_reference and cfg.robot != "mirror" and error is None and not session.state.stopped
    if not judged or not any(ph.name == "display" for ph in session.phases):
        return None
    from .reference import mirror_fold_quality

    return mirror_fold_quality(cfg, progress=progress)


class _NoBar:
    def update(self, _: float) -> None: ...
    def set_postfix(self, **_: Any) -> None: ...
    def finish(self) -> None: ...
    def close(self) -> None: ...


class _Bar:
    """A tqdm bar in simulated seconds whose count ends exactly at its total (:meth:`finish`)."""

    def __init__(self, total: float, label: str, file: IO[str] | None) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=round(total, 3),
            unit="sim s",
            desc=label,
            mininterval=0.5,
            file=file,
            bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]{postfix}",
        )

    def update(self, seconds: float) -> None:
        self.bar.update(seconds)

    def set_postfix(self, **kwargs: Any) -> None:
        self.bar.set_postfix(**kwargs)

    def finish(self) -> None:
        """The run is over: the count is the total (a sum of control periods falls short of it by rounding)."""
        self.bar.n = self.bar.total  # close() draws it

    def close(self) -> None:
        self.bar.close()


def _progress(total: float, enabled: bool | IO[str], label: str) -> _Bar | _NoBar:
    if enabled is False:
        return _NoBar()
    return _Bar(total, label, None if enabled is True else enabled)
