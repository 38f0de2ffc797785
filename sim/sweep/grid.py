"""The sweep's grid: cells, runs and their ids, from the command line or a TOML file."""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from dr_qp import MODEL_NAMES
from dr_qp.named_models import SEEDED_MODELS

from ..config import MODE_CHOICES, FoldConfig
from ..scenarios import SCENARIO_NAMES, controller_defaults
from .backends import SweepError

#: FoldConfig fields that change only what is drawn, not what is measured: not part of run_id.
_OUTPUT_ONLY = ("gif", "gui")
#: FoldConfig fields the grid sets itself (a ``[fold]`` table may not override them).
_GRID_FIELDS = (
    "scenario",
    "mode",
    "formulation",
    "solver",
    "model",
    "noise",
    "obstacle",
    "nodes",
    "seed",
    "phase_time",
    "gif",
)


# --------------------------------------------------------------------------- grid


#: The sweep's sensing axes (:class:`dr_qp_sim.sensing.SensingConfig` fields) and the random ones.
SENSING_AXES = ("undeclared", "outliers", "dropout", "occlusion", "latency", "stale")
RANDOM_FAULTS = ("outliers", "dropout", "stale")


def _fault_label(name: str, value: Any) -> str:
    """``undeclared-noise``, ``occlusion=camera``, ``latency=3``, ``outliers=0.01``."""
    if name == "undeclared":
        return "undeclared-noise"
    return f"{name}={value:g}" if isinstance(value, float) else f"{name}={value}"


@dataclass(frozen=True)
class Cell:
    """One combination of the grid's factors; ``solver`` is None for pinv.  noise: m.

    ``model`` is the controller's model by name and ``params`` the controller parameters the
    grid sets, as ``((name, value), ...)``; ``scenario`` the registered scenario's name.
    """

    mode: str
    solver: str | None
    noise: float
    obstacle: bool
    nodes: int
    model: str = "dr"
    params: tuple[tuple[str, float], ...] = ()
    sensing: tuple[tuple[str, Any], ...] = ()
    scenario: str = "fold"

    @property
    def deterministic(self) -> bool:
        """Whether every seed gives the same run: no sensing noise, no random camera fault, a model that draws nothing."""
        random_fault = any(k in RANDOM_FAULTS and v for k, v in self.sensing)
        return self.noise == 0.0 and self.model not in SEEDED_MODELS and not random_fault

    @property
    def variant(self) -> str:
        """The scenario, the model, the set parameters and the camera's faults, e.g. ``adaptive k_trans=10 outliers=0.01``."""
        parts = [] if self.scenario == "fold" else [self.scenario]
        parts += [] if self.model == "dr" else [self.model]
        parts += [f"{k}={v:g}" for k, v in self.params]
        parts += [_fault_label(k, v) for k, v in self.sensing if v not in (None, 0, 0.0, False)]
        return " ".join(parts)

    @property
    def series(self) -> str:
        """The line a plot draws this cell on: ``pinv``, ``qp-paper/osqp``, ``pinv bandit``."""
        base = self.mode if self.solver is None else f"{self.mode}/{self.solver}"
        return f"{base} {self.variant}" if self.variant else base


@dataclass(frozen=True)
class RunSpec:
    """One run: its cell, its seed, the FoldConfig it runs and its stable id."""

    cell: Cell
    seed: int
    config: FoldConfig
    run_id: str


def run_id_for(config: FoldConfig) -> str:
    """Stable id of a run.

    A readable slug and 10 hex digits of a hash of every FoldConfig field that affects the result
    (all but ``gif`` and ``gui``), e.g. ``qp-paper-osqp-noise0.00125-obs1-n15-s3-1a2b3c4d5e``.
    """
    params = {k: v for k, v in asdict(config).items() if k not in _OUTPUT_ONLY}
    digest = hashlib.sha1(json.dumps(params, sort_keys=True, default=repr).encode()).hexdigest()[:10]
    solver = config.solver if config.mode == "qp" else None
    model = "" if config.model == "dr" else f"-{config.model}"
    scenario = "" if config.scenario == "fold" else f"{config.scenario}-"
    slug = f"{scenario}{config.label}-{solver or 'nosolver'}{model}-noise{config.noise:g}-obs{int(config.obstacle)}"
    return f"{slug}-n{config.nodes}-s{config.seed}-{digest}"


@dataclass(frozen=True)
class Grid:
    """A sweep's grid.  Units: noise m, phase_time s.

    Attributes:
        scenarios: registered scenarios' names (:data:`dr_qp_sim.scenarios.SCENARIO_NAMES`).
        modes: command-line mode names (:data:`dr_qp_sim.experiment.MODE_CHOICES`).
        solvers: QP solver names (qp modes only; pinv runs once per cell).
        noise: sensing-noise standard deviations per coordinate, m.
        obstacle: obstacle off (False) / on (True).
        nodes: nodes per cloth side (odd).
        seeds: runs per cell, seeds ``seed_start .. seed_start + seeds - 1``.  A cell without
            sensing noise and with a model that draws nothing (not the bandit, whose draws the
            seed also seeds) is deterministic: it runs once.
        seed_start: the first seed (report on seeds that were not used to tune: the fold's
            parameters were chosen on seeds 1 to 3, the committed sweeps use 100 and up).
        phase_time: FoldConfig.phase_time, s (None: FoldConfig's default).
        fold: further FoldConfig fields for every run (e.g. ``{"side": 0.5}``).
        gif: write each run's fold.gif (off by default in sweeps: it is the slow part).
        models: the controller's models by name (:data:`dr_qp.MODEL_NAMES`).
        set: controller parameters to sweep, ``{name: values}`` (``dr_qp.ControllerConfig``
            fields, e.g. ``{"k_trans": (10, 14, 20)}``): every combination is a cell, on top
            of the fold's own controller settings.
        sensing: the camera's faults to sweep, ``{name: values}`` of :data:`SENSING_AXES`
            (e.g. ``{"outliers": (0.0, 0.01), "latency": (0, 3)}``): every combination is a cell.
    """

    modes: tuple[str, ...] = MODE_CHOICES
    scenarios: tuple[str, ...] = ("fold",)
    solvers: tuple[str, ...] = ("osqp",)
    noise: tuple[float, ...] = (0.0,)
    obstacle: tuple[bool, ...] = (False,)
    nodes: tuple[int, ...] = (FoldConfig.nodes,)
    seeds: int = 10
    seed_start: int = 0
    phase_time: float | None = None
    fold: Mapping[str, Any] = field(default_factory=dict)
    gif: bool = False
    models: tuple[str, ...] = ("dr",)
    set: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    sensing: Mapping[str, tuple[Any, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("scenarios", "modes", "solvers", "noise", "obstacle", "nodes", "models"):
            values = tuple(dict.fromkeys(getattr(self, name)))  # drop repeats, keep order
            if not values:
                raise SweepError(f"{name}: the grid needs at least one value")
            object.__setattr__(self, name, values)
        bad = [m for m in self.scenarios if m not in SCENARIO_NAMES]
        if bad:
            raise SweepError(
                f"scenarios: expected some of {', '.join(SCENARIO_NAMES)}, got {', '.join(map(repr, bad))}"
            )
        bad = [m for m in self.modes if m not in MODE_CHOICES]
        if bad:
            raise SweepError(f"modes: expected some of {', '.join(MODE_CHOICES)}, got {', '.join(map(repr, bad))}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise SweepError(f"seeds: expected a number of seeds >= 1, got {self.seeds!r}")
        if isinstance(self.seed_start, bool) or not isinstance(self.seed_start, int) or self.seed_start < 0:
            raise SweepError(f"seed_start: expected a seed >= 0, got {self.seed_start!r}")
        clash = sorted(set(self.fold) & set(_GRID_FIELDS))
        if clash:
            raise SweepError(f"[fold] may not set {', '.join(clash)}: the grid sets them (use the grid's own keys)")
        known = {f.name for f in fields(FoldConfig)}
        unknown = sorted(set(self.fold) - known)
        if unknown:
            raise SweepError(f"[fold]: unknown FoldConfig fields {', '.join(unknown)}")
        object.__setattr__(self, "fold", dict(self.fold))
        bad = [m for m in self.models if m not in MODEL_NAMES]
        if bad:
            raise SweepError(f"models: expected some of {', '.join(MODEL_NAMES)}, got {', '.join(map(repr, bad))}")
        import dr_qp

        names = set(dr_qp.ControllerConfig.field_names())
        unknown = sorted(set(self.set) - names)
        if unknown:
            raise SweepError(f"set: unknown ControllerConfig parameters {', '.join(unknown)}")
        values = {k: tuple(dict.fromkeys(v)) for k, v in self.set.items()}
        if any(not v for v in values.values()):
            raise SweepError("set: every parameter needs at least one value")
        object.__setattr__(self, "set", values)
        unknown = sorted(set(self.sensing) - set(SENSING_AXES))
        if unknown:
            raise SweepError(f"sensing: unknown axes {', '.join(unknown)} (known: {', '.join(SENSING_AXES)})")
        faults = {k: tuple(dict.fromkeys(v)) for k, v in self.sensing.items()}
        if any(not v for v in faults.values()):
            raise SweepError("sensing: every axis needs at least one value")
        object.__setattr__(self, "sensing", faults)

    def cells(self) -> list[Cell]:
        """Every cell, in the order of the grid's values."""
        out = []
        names = list(self.set)
        combos = [tuple(zip(names, combo)) for combo in itertools.product(*(self.set[k] for k in names))]
        axes = list(self.sensing)
        faults = [tuple(zip(axes, combo)) for combo in itertools.product(*(self.sensing[k] for k in axes))]
        for scenario, mode, model, noise, obstacle, nodes in itertools.product(
            self.scenarios, self.modes, self.models, self.noise, self.obstacle, self.nodes
        ):
            for solver in (None,) if mode == "pinv" else self.solvers:
                for params in combos:
                    for fault in faults:
                        cell = Cell(
                            mode, solver, float(noise), bool(obstacle), int(nodes), model, params, fault, scenario
                        )
                        out.append(cell)
        return out

    def config(self, cell: Cell, seed: int) -> FoldConfig:
        """The FoldConfig of one run."""
        kwargs: dict[str, Any] = {**self.fold, "noise": cell.noise, "obstacle": cell.obstacle, "nodes": cell.nodes}
        if cell.scenario != "fold":
            kwargs["scenario"] = cell.scenario
        kwargs.update(seed=seed, gif=self.gif)
        if self.phase_time is not None:
            kwargs["phase_time"] = self.phase_time
        if cell.solver is not None:
            kwargs["solver"] = cell.solver
        if cell.model != "dr":
            kwargs["model"] = cell.model
        if cell.params:
            base = self.fold.get("controller") or controller_defaults(cell.scenario)
            kwargs["controller"] = {**base, **dict(cell.params)}
        if cell.sensing:
            base_sensing = dict(self.fold.get("sensing") or {})
            kwargs["sensing"] = {**base_sensing, **dict(cell.sensing)}
        return FoldConfig.from_mode(cell.mode, **kwargs)

    def runs(self) -> list[RunSpec]:
        """Every run, seed by seed over all cells (an interrupted sweep has every cell started)."""
        cells = self.cells()
        specs = []
        for k, seed in enumerate(range(self.seed_start, self.seed_start + self.seeds)):
            for cell in cells:
                if k > 0 and cell.deterministic:  # one run is the cell
                    continue
                cfg = self.config(cell, seed)
                specs.append(RunSpec(cell, seed, cfg, run_id_for(cfg)))
        return specs

    def to_dict(self) -> dict[str, Any]:
        """The grid as JSON data (the keys of a grid file)."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _split(value: Any) -> list[Any]:
    """A list from a TOML list, a scalar, or a comma-separated string."""
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    if isinstance(value, (list, tuple)):
        return list(value)
    return [value]


def _floats(value: Any, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in _split(value))
    except (TypeError, ValueError):
        raise SweepError(f"{name}: expected numbers, got {value!r}") from None
    if any(not math.isfinite(v) or v < 0 for v in out):
        raise SweepError(f"{name}: expected finite numbers >= 0, got {value!r}")
    return out


def _ints(value: Any, name: str) -> tuple[int, ...]:
    out = []
    for v in _split(value):
        try:
            number = float(v) if not isinstance(v, bool) else math.nan
        except (TypeError, ValueError):
            number = math.nan
        if not math.isfinite(number) or number != int(number):
            raise SweepError(f"{name}: expected integers, got {value!r}")
        out.append(int(number))
    return tuple(out)


_TRUE = {"on", "true", "yes", "1", "y"}
_FALSE = {"off", "false", "no", "0", "n"}


def _bools(value: Any, name: str) -> tuple[bool, ...]:
    out = []
    for v in _split(value):
        if isinstance(v, bool):
            out.append(v)
        elif str(v).strip().lower() in _TRUE:
            out.append(True)
        elif str(v).strip().lower() in _FALSE:
            out.append(False)
        else:
            raise SweepError(f"{name}: expected off/on (or false/true), got {v!r}")
    return tuple(out)


def _strs(value: Any, name: str) -> tuple[str, ...]:
    out = tuple(str(v).strip() for v in _split(value))
    if not all(out):
        raise SweepError(f"{name}: expected names, got {value!r}")
    return out


def _parameter_values(value: Any) -> dict[str, tuple[float, ...]]:
    """``{name: values}`` from a TOML table or from ``--set`` strings ``name=v1,v2``."""
    items: list[tuple[str, Any]]
    if isinstance(value, Mapping):
        items = list(value.items())
    else:
        items = []
        for text in _split(value) if isinstance(value, str) else list(value):
            name, sep, values = str(text).partition("=")
            if not sep or not name.strip():
                raise SweepError(f"set: expected name=value[,value...], got {text!r}")
            items.append((name.strip(), values))
    out: dict[str, tuple[float, ...]] = {}
    for name, values in items:
        try:
            out[name] = tuple(float(v) for v in _split(values))
        except (TypeError, ValueError):
            raise SweepError(f"set: {name}: expected numbers, got {values!r}") from None
    return out


#: Keys of a grid file besides the grid's own: the sweep options they set.
_FILE_OPTIONS = ("out", "backend", "workers", "address", "retry_failed")
_GRID_KEYS = (
    "scenarios",
    "modes",
    "solvers",
    "models",
    "noise",
    "obstacle",
    "nodes",
    "seeds",
    "seed_start",
    "phase_time",
    "gif",
    "fold",
    "set",
    *SENSING_AXES,
)


def load_grid_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML grid file (Python >= 3.11's ``tomllib``).

    Returns the raw table; :func:`grid_from_settings` turns it into a :class:`Grid`.
    """
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python 3.10
        raise SweepError(
            "--grid needs Python >= 3.11 (tomllib); on 3.10 give the grid as command-line options"
        ) from None
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise SweepError(f"--grid: no such file: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"--grid: {path} is not valid TOML: {exc}") from None
    data = {k.replace("-", "_"): v for k, v in data.items()}
    unknown = sorted(set(data) - set(_GRID_KEYS) - set(_FILE_OPTIONS))
    if unknown:
        raise SweepError(
            f"--grid: {path}: unknown keys {', '.join(unknown)} (known: {', '.join(_GRID_KEYS + _FILE_OPTIONS)})"
        )
    if "fold" in data and not isinstance(data["fold"], dict):
        raise SweepError(f"--grid: {path}: [fold] must be a table of FoldConfig fields")
    if "set" in data and not isinstance(data["set"], dict):
        raise SweepError(f"--grid: {path}: [set] must be a table of ControllerConfig parameters and their values")
    return data


def grid_from_settings(settings: Mapping[str, Any]) -> Grid:
    """A :class:`Grid` from grid-file keys (lists, scalars or comma-separated strings)."""
    kwargs: dict[str, Any] = {}
    if settings.get("scenarios") is not None:
        kwargs["scenarios"] = _strs(settings["scenarios"], "scenarios")
    if settings.get("modes") is not None:
        kwargs["modes"] = _strs(settings["modes"], "modes")
    if settings.get("solvers") is not None:
        kwargs["solvers"] = _strs(settings["solvers"], "solvers")
    if settings.get("noise") is not None:
        kwargs["noise"] = _floats(settings["noise"], "noise")
    if settings.get("obstacle") is not None:
        kwargs["obstacle"] = _bools(settings["obstacle"], "obstacle")
    if settings.get("nodes") is not None:
        kwargs["nodes"] = _ints(settings["nodes"], "nodes")
    if settings.get("seeds") is not None:
        seeds = _ints(settings["seeds"], "seeds")
        if len(seeds) != 1:
            raise SweepError(f"seeds: expected one number of seeds, got {settings['seeds']!r}")
        kwargs["seeds"] = seeds[0]
    if settings.get("seed_start") is not None:
        (start,) = _ints(settings["seed_start"], "seed_start")
        kwargs["seed_start"] = start
    if settings.get("phase_time") is not None:
        (phase_time,) = _floats(settings["phase_time"], "phase_time")
        kwargs["phase_time"] = phase_time
    if settings.get("gif") is not None:
        kwargs["gif"] = bool(_bools(settings["gif"], "gif")[0])
    if settings.get("fold") is not None:
        kwargs["fold"] = dict(settings["fold"])
    if settings.get("models") is not None:
        kwargs["models"] = _strs(settings["models"], "models")
    if settings.get("set") is not None:
        kwargs["set"] = _parameter_values(settings["set"])
    sensing: dict[str, tuple[Any, ...]] = {}
    for name in ("outliers", "dropout", "stale"):
        if settings.get(name) is not None:
            sensing[name] = _floats(settings[name], name)
    if settings.get("latency") is not None:
        sensing["latency"] = _ints(settings["latency"], "latency")
    if settings.get("undeclared") is not None:
        sensing["undeclared"] = _bools(settings["undeclared"], "undeclared")
    if settings.get("occlusion") is not None:
        sensing["occlusion"] = tuple(
            None if v in ("none", "off") else v for v in _strs(settings["occlusion"], "occlusion")
        )
    if sensing:
        kwargs["sensing"] = sensing
    grid = Grid(**kwargs)
    for cell in grid.cells():  # FoldConfig's own checks (odd nodes >= 5, ...), before anything starts
        grid.config(cell, 0)
    return grid
