"""The harness's camera: what a real one gives of the cloth, fault by fault.

Each control tick :meth:`Sensor.read` turns the true node positions into what the controller is
given, in this order:

1. Gaussian noise per coordinate (``FoldConfig.noise``, Box-Muller from the run's generator, as
   before: the noise draws do not change when a fault is added);
2. ``outliers``: each node, with this probability, jumps ``outlier_distance`` (10 cm) in a random
   direction for that frame (a depth camera's flying pixels);
3. ``dropout``: each node, with this probability, is not seen (a NaN row);
4. ``occlusion="camera"``: the nodes that the camera (:func:`dr_qp_sim.camera.default_camera`)
   does not see, behind a layer of cloth, a gripper or an obstacle, are NaN rows
   (:func:`dr_qp_sim.camera.visible_nodes`, pybullet ray tests and the cloth's own triangles);
5. ``latency``: the frame given is the one taken this many ticks ago;
6. ``stale``: with this probability the tracker repeats the last frame it gave.

``undeclared`` keeps the noise from the controller (``ControllerConfig.sensing_noise`` stays 0),
as a pipeline that does not know its camera's noise.  The faults draw from a generator of their
own, seeded from the run's seed, so that the noise of a run is the same with and without them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dr_qp import InvalidInputError, add_sensing_noise

__all__ = ["SensingConfig", "Sensor", "OCCLUSIONS"]

#: The occlusion models: none, or the camera in front of the cloth.
OCCLUSIONS = (None, "camera")


@dataclass(frozen=True)
class SensingConfig:
    """What is wrong with the harness's camera (all off by default).

    Attributes:
        undeclared: the controller is not told the noise (it estimates it).
        outliers: probability per node and tick of a jump of ``outlier_distance``, in [0, 1].
        outlier_distance: the jump, m (default 0.1).
        dropout: probability per node and tick of not being seen, in [0, 1].
        occlusion: None or ``"camera"``.
        latency: age of a frame when the controller gets it, control ticks (>= 0).  The
            controller is told it (``ControllerConfig.sensing_latency``), as a pipeline knows
            its camera's delay.
        stale: probability per tick that the last frame is given again, in [0, 1].
    """

    undeclared: bool = False
    outliers: float = 0.0
    outlier_distance: float = 0.1
    dropout: float = 0.0
    occlusion: str | None = None
    latency: int = 0
    stale: float = 0.0

    def __post_init__(self) -> None:
        for name in ("outliers", "dropout", "stale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise InvalidInputError(name, "a probability in [0, 1]", repr(value))
        value = self.outlier_distance
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise InvalidInputError("outlier_distance", "a positive distance (m)", repr(value))
        if isinstance(self.latency, bool) or not isinstance(self.latency, int) or self.latency < 0:
            raise InvalidInputError("latency", "a whole number of control ticks >= 0", repr(self.latency))
        if self.occlusion not in OCCLUSIONS:
            raise InvalidInputError("occlusion", "None or 'camera'", repr(self.occlusion))
        if not isinstance(self.undeclared, bool):
            raise InvalidInputError("undeclared", "True or False", repr(self.undeclared))

    @classmethod
    def from_any(cls, value: Any) -> SensingConfig:
        """A SensingConfig from itself, None (no fault) or a dict of its fields."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            unknown = sorted(set(value) - set(cls.__dataclass_fields__))
            if unknown:
                raise InvalidInputError(
                    unknown[0], "a sensing option: " + ", ".join(cls.__dataclass_fields__), "unknown name"
                )
            return cls(**value)
        raise InvalidInputError("sensing", "a SensingConfig or a dict of its fields", type(value).__name__)

    @property
    def faulty(self) -> bool:
        """Whether any fault beyond the declared noise is on."""
        return self != SensingConfig()

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (the ``sensing`` block of metrics.json)."""
        return asdict(self)


class Sensor:
    """The harness's camera for one run (see the module's docstring).

    Args:
        config: the faults.
        noise: Gaussian noise per coordinate, m.
        rng: the run's generator (the noise draws).
        seed: seeds the faults' own generator.
        faces: (F, 3) the cloth's triangles (for ``occlusion="camera"``).
        camera: a :class:`dr_qp_sim.camera.CameraModel`, or None for the default in front of
            the cloth at rest (``rest_points``).
        rest_points: (N, 3) the cloth at rest, m.
        client: the pybullet client (the rigid bodies' ray tests).
    """

    def __init__(
        self,
        config: SensingConfig,
        noise: float,
        rng: np.random.Generator,
        seed: int,
        *,
        faces: Any = None,
        camera: Any = None,
        rest_points: Any = None,
        client: int | None = None,
    ) -> None:
        self.config = config
        self.noise = noise
        self.rng = rng
        self.faults = np.random.default_rng([int(seed), 0x5E45])
        self.faces = faces
        self.client = client
        self.camera = camera
        if config.occlusion == "camera" and camera is None:
            from .camera import default_camera

            self.camera = default_camera(rest_points)
        self._frames: deque[np.ndarray] = deque(maxlen=config.latency + 1)
        self._last: np.ndarray | None = None
        self.counts = {"ticks": 0, "outliers": 0, "dropped": 0, "occluded": 0, "stale": 0}

    def read(self, x_true: np.ndarray) -> np.ndarray:
        """What the controller is given this tick (N, 3), m: NaN rows for unseen nodes."""
        cfg = self.config
        sensed = add_sensing_noise(x_true, self.noise, self.rng)
        self.counts["ticks"] += 1
        if not cfg.faulty or (cfg.undeclared and cfg == SensingConfig(undeclared=True)):
            return sensed
        n = len(sensed)
        if cfg.outliers > 0:
            jump = self.faults.random(n) < cfg.outliers
            k = int(jump.sum())
            if k:
                direction = self.faults.normal(size=(k, 3))
                direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                sensed[jump] += cfg.outlier_distance * direction
                self.counts["outliers"] += k
        if cfg.dropout > 0:
            lost = self.faults.random(n) < cfg.dropout
            sensed[lost] = np.nan
            self.counts["dropped"] += int(lost.sum())
        if cfg.occlusion == "camera":
            from .camera import visible_nodes

            seen = visible_nodes(x_true, self.faces, self.camera, client=self.client)
            hidden = ~seen & ~np.isnan(sensed[:, 0])
            sensed[~seen] = np.nan
            self.counts["occluded"] += int(hidden.sum())
        self._frames.append(sensed)
        frame = self._frames[0]
        if cfg.stale > 0 and self._last is not None and self.faults.random() < cfg.stale:
            self.counts["stale"] += 1
            return self._last.copy()
        self._last = frame
        return frame.copy()

    def summary(self) -> dict[str, Any]:
        """The ``sensing`` block of metrics.json: the options and what they did."""
        ticks = max(1, self.counts["ticks"])
        return {
            **self.config.to_dict(),
            "noise": self.noise,
            "declared_noise": 0.0 if self.config.undeclared else self.noise,
            "latency_s": None,
            "counts": dict(self.counts),
            "unseen_fraction": (self.counts["dropped"] + self.counts["occluded"]) / (ticks * max(1, self._n())),
        }

    def _n(self) -> int:
        return 0 if self._last is None else len(self._last)
