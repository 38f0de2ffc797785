"""How well the diminishing-rigidity model predicts what the cloth does: probed gains.

The fold is replayed (deterministic, without noise) up to a probe time ``t``.  Then, for one
control window of ``duration``, one autonomous gripper gets an extra twist ``delta`` along one
axis on top of the twists the baseline replay applied, and the run stops.  The cloth's response
is the difference of the node positions at ``t + duration`` between the probed replay and the
baseline; the model's prediction is ``J(t) delta duration`` (:meth:`dr_qp.Controller.predict`).
The *gain* of a probe is the least-squares factor between the two over the nodes no gripper
holds:

    gain = <actual, predicted> / <predicted, predicted>

1 means that the model is right on average, 0 that the cloth does not follow the predicted
motion at all, above 1 that it follows more than predicted.  The cloth hangs in the x-z plane
at rest, so at early probe times x and z are in-plane and y is the cloth's normal.

``dr-qp probe`` prints the table; the docs' folding page gives measured values.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import FoldConfig

if TYPE_CHECKING:  # pragma: no cover
    from dr_qp import Controller

    from .grippers import Gripper

__all__ = ["ProbeResult", "probe_model", "AXES", "add_parser"]

#: The twist components probed: ``v`` translation, ``w`` rotation, about world x, y, z.
AXES = ("vx", "vy", "vz", "wx", "wy", "wz")


@dataclass
class ProbeResult:
    """Gains of the probes of one run.

    Attributes:
        config: the replayed fold's configuration (as a dict).
        times: probe times, s.  duration: probe window, s.
        gains: ``{time: {gripper: {axis: gain}}}``.
        predicted_mm: the RMS predicted displacement of the free nodes, mm, same layout: a probe
            whose prediction is tiny carries little information.
    """

    config: dict[str, Any]
    times: list[float]
    duration: float
    gains: dict[float, dict[int, dict[str, float]]] = field(default_factory=dict)
    predicted_mm: dict[float, dict[int, dict[str, float]]] = field(default_factory=dict)

    def summary(self) -> dict[str, float]:
        """Median gain per kind of probe over grippers and times.

        ``translation in-plane`` (vx, vz), ``translation normal`` (vy), ``rotation in-plane
        axes`` (wx, wz) and ``rotation normal axis`` (wy).
        """
        groups = {
            "translation in-plane": ("vx", "vz"),
            "translation normal": ("vy",),
            "rotation in-plane axes": ("wx", "wz"),
            "rotation normal axis": ("wy",),
        }
        out = {}
        for name, axes in groups.items():
            vals = [g[a] for per in self.gains.values() for g in per.values() for a in axes if a in g]
            out[name] = float(np.median(vals)) if vals else float("nan")
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON keys as strings)."""
        d = asdict(self)
        d["summary"] = self.summary()
        return json.loads(json.dumps(d, default=float))


def _replay(
    cfg: FoldConfig, start: float, duration: float, apply: dict[float, np.ndarray] | None, extra: np.ndarray
) -> tuple[np.ndarray, dict[float, np.ndarray], dict[str, Any]]:
    """Replay to ``start + duration``; in ``[start, start + duration)`` apply ``apply`` + ``extra``.

    Returns the final positions, the twists applied in the window (baseline: the controller's)
    and the state at ``start`` (sensed points, poses, the grasped nodes, the controller).
    """
    from .experiment import StopRun, run_fold  # the simulator, once a probe runs (not for --help)

    record: dict[float, np.ndarray] = {}
    at_start: dict[str, Any] = {}
    end = start + duration - 1e-9

    def hook(t: float, sensed: np.ndarray, robot: list[Gripper], twists: np.ndarray, ctrl: Controller) -> np.ndarray:
        if t >= end:
            raise StopRun
        if t < start - 1e-9:
            return twists
        key = round(t, 6)
        if not at_start:
            at_start.update(
                points=sensed.copy(),
                poses=np.stack([g.pose for g in robot]),
                grasped=np.concatenate([g.grasped_nodes for g in robot]),
                controller=ctrl,
            )
        base = twists if apply is None else apply[key]
        record[key] = base.copy()
        return base + extra

    result = run_fold(cfg, None, progress=False, hook=hook)
    return np.asarray(result.positions), record, at_start


def probe_model(
    config: FoldConfig | None = None,
    times: tuple[float, ...] = (0.5, 2.5),
    *,
    duration: float = 0.1,
    speed: float = 0.02,
    angular_speed: float = 0.4,
    grippers: tuple[int, ...] = (0, 1),
    axes: tuple[str, ...] = AXES,
    progress: bool = False,
) -> ProbeResult:
    """Probe the model's prediction against the simulated cloth.

    Args:
        config: the fold to replay (noise is set to 0; default ``FoldConfig()``).
        times: probe times, s (within the first fold for the default storyboard).
        duration: probe window, s (a multiple of the control period).
        speed: size of a translation probe, m/s.
        angular_speed: size of a rotation probe, rad/s.
        grippers: which autonomous grippers to probe.
        axes: which components (:data:`AXES`).
        progress: print a line per probe.

    Returns:
        A :class:`ProbeResult`.
    """
    cfg = replace(config or FoldConfig(), noise=0.0, gif=False)
    result = ProbeResult(asdict(cfg), list(times), duration)
    for t in times:
        base_x, applied, state = _replay(cfg, t, duration, None, np.zeros((2, 6)))
        ctrl: Controller = state["controller"]
        free = np.setdiff1d(np.arange(len(base_x)), state["grasped"])
        result.gains[t], result.predicted_mm[t] = {}, {}
        for g in grippers:
            result.gains[t][g], result.predicted_mm[t][g] = {}, {}
            for axis in axes:
                k = AXES.index(axis)
                extra = np.zeros((ctrl.n_grippers, 6))
                extra[g, k] = speed if k < 3 else angular_speed
                x, _, _ = _replay(cfg, t, duration, applied, extra)
                actual = (x - base_x)[free]
                predicted = duration * ctrl.predict(state["points"], state["poses"], extra)[free]
                denom = float(np.sum(predicted * predicted))
                gain = float(np.sum(actual * predicted)) / denom if denom > 0 else float("nan")
                result.gains[t][g][axis] = gain
                result.predicted_mm[t][g][axis] = 1e3 * float(np.sqrt(denom / len(free)))
                if progress:
                    print(f"t = {t:.2f} s, gripper {g}, {axis}: gain {gain:.3f}", file=sys.stderr, flush=True)
    return result


def format_table(result: ProbeResult) -> str:
    """Markdown table: one row per probe time and gripper, one column per axis."""
    axes = [a for a in AXES if any(a in g for per in result.gains.values() for g in per.values())]
    lines = ["| t (s) | gripper | " + " | ".join(axes) + " |", "| --- | --- |" + " --- |" * len(axes)]
    for t, per in result.gains.items():
        for g, gains in per.items():
            lines.append(f"| {t:g} | R{g} | " + " | ".join(f"{gains.get(a, float('nan')):.2f}" for a in axes) + " |")
    summary = result.summary()
    lines.append("")
    lines.append("median gain: " + ", ".join(f"{k} {v:.2f}" for k, v in summary.items()))
    return "\n".join(lines)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``dr-qp probe``."""
    d = FoldConfig()
    probe = sub.add_parser("probe", help="measure the model's prediction gain against the simulated cloth")
    probe.add_argument("--nodes", type=int, default=d.nodes, help="nodes per cloth side (default %(default)s)")
    probe.add_argument("--times", default="0.5,2.5", help="probe times, s, comma-separated (default %(default)s)")
    probe.add_argument("--duration", type=float, default=0.1, help="probe window, s (default %(default)s)")
    probe.add_argument("--bending", type=float, default=None, help="cloth bending stiffness, N/m (default: 0)")
    probe.add_argument("--radius-grasp", action="store_true", help="grasp every node within 2.5 cm (old grasp)")
    probe.add_argument("--out", type=Path, default=None, help="write the result as JSON to this file")
    probe.set_defaults(func=_run_probe)


def _run_probe(args: argparse.Namespace) -> int:
    cloth = {} if args.bending is None else {"bending_stiffness": args.bending}
    cfg = FoldConfig(nodes=args.nodes, cloth=cloth, corner_grasp="radius" if args.radius_grasp else "jaw")
    times = tuple(float(t) for t in args.times.split(","))
    result = probe_model(cfg, times, duration=args.duration, progress=True)
    print(format_table(result))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result.to_dict(), indent=1))
    return 0
