"""The browser view's camera (:mod:`dr_qp_sim.web`): a pinhole as three.js draws it, and the fold's view."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .cloth import ClothSpec

__all__ = ["Camera", "fold_camera"]


@dataclass(frozen=True)
class Camera:
    """The viewer's initial (and, in the tests, fixed) camera.

    Attributes:
        position: (3,) eye, m.  look_at: (3,) the point looked at, m.  up: (3,) up direction.
        fov: vertical field of view, rad.
    """

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = float(np.deg2rad(50.0))

    def project(self, point: Any, width: float, height: float) -> tuple[float, float]:
        """Pixel ``(u, v)`` of a world point (m) on a ``width x height`` canvas (pinhole, as three.js)."""
        eye, target = np.asarray(self.position, float), np.asarray(self.look_at, float)
        forward = (target - eye) / np.linalg.norm(target - eye)
        right = np.cross(forward, np.asarray(self.up, float))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        d = np.asarray(point, float) - eye
        depth = float(d @ forward)
        f = 0.5 * height / np.tan(0.5 * self.fov)
        return 0.5 * width + f * float(d @ right) / depth, 0.5 * height - f * float(d @ up) / depth


def fold_camera(spec: ClothSpec) -> Camera:
    """A view of the hanging cloth from the side it folds towards (+y), a little from the side and above.

    The user's grippers (x < 0) are on the right of the picture, the autonomous ones on the left.
    """
    centre = (0.0, 0.0, spec.top - 0.5 * spec.side)
    eye = (-0.8 * spec.side, 2.2 * spec.side, centre[2] + 0.5 * spec.side)
    return Camera(eye, centre)
