"""The field's coverage tasks: a rope over a cylinder, a cloth around a cylinder and over a table.

The tasks of the diminishing-rigidity and model-utility-bandit papers, from the Berenson group's
reference code (UM-ARM-Lab's smmap, ``include/smmap/task_specification_implementions.hpp``):

==================  ====  =====  ====================  ========  ===============
task                k     beta   stretching threshold  max time  error threshold
==================  ====  =====  ====================  ========  ===============
rope over cylinder  10    200    1.2 (5 mm / 2.5 cm)   15 s      0.01 m
cloth, cylinder     14    1000   1.167 (2 mm / 1.2 cm) 12 s      0.002 m
cloth, table        14    1000   1.167                 2 s       0.002 m
==================  ====  =====  ====================  ========  ===============

k, beta and the stretching threshold are the controller's defaults in these scenarios
(:data:`dr_qp_sim.scenarios.ROPE_CONTROLLER`, ``CLOTH_CONTROLLER``); the reference's threshold is
a length over rest (5 mm over its 2.5 cm rope segment, 2 mm over its 1.2 cm cloth spacing),
taken here as that ratio.  There is no user: the autonomous grippers hold the object and the task
is :class:`dr_qp.CoverageTask` on the scenario's cover points, with the error threshold as its
threshold.  The obstacles go through the same description as the fold's ball, so FCL's
distances feed gamma and the constrained QP's collision rows; here the object also touches them
(``cloth_contact=True``), which is what the task is about.

The scenes (the harness's own; the reference's geometry lives in its simulator and is not copied):

* ``cloth-table``: the cloth lies flat, 10 cm above a table smaller than itself, held by the two
  corners of its near edge, beside the table's near edge; the cover points are a grid on the
  table's top.
* ``cloth-cylinder``: the same cloth 15 cm above a horizontal cylinder (axis x) under its
  middle; the cover points are a grid on the cylinder's upper surface, 100 degrees either side
  of the top.
* ``rope-cylinder``: a rope held straight by its two ends 10 cm above a horizontal cylinder
  (axis y) under its middle; the cover points are an arc 135 degrees either side of the
  cylinder's top, so the rope must go around it, under its sides.

Cover points sit on the surface raised by the object's collision margin (where its nodes rest).

Success (:meth:`CoverageScenario.checks`): the run completed, no structural pair past
``cfg.allowed_stretch``, no gripper inside an obstacle, and the task error at the task's maximum
time, per cover point, at most the *success level*: the error per cover point of the object's
ideal placement (:meth:`CoverageScenario.ideal_shape`: the cloth laid without stretch on the
table or wrapped on the cylinder, the rope along the arc, centred) plus the error threshold.  The
reference's error is a sum over cover points of the distances to the nearest *node*, so even an
ideal placement leaves each cover point up to half a node spacing from a node (4.7 mm per point
on the 15 x 15 table); taken literally, "below the threshold" (2 mm in all, for the cloth) could
not be met by any placement of a 15 x 15 or 25 x 25 cloth.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

import dr_qp

from ..user import Phase
from .base import Outcome, Scenario

if TYPE_CHECKING:  # pragma: no cover
    from ..config import FoldConfig
    from ..engine import Session
    from ..scene import FoldScene

__all__ = ["CoverageScenario", "ClothTable", "ClothCylinder", "RopeCylinder", "TaskScript", "axis_quaternion"]

#: The autonomous grippers lie flat over a flat object (their thin side along z).
FLAT = (0.0, 0.0, 0.0, 1.0)


def axis_quaternion(axis: str) -> tuple[float, float, float, float]:
    """The quaternion that turns a shape's local z axis (a cylinder's) onto world ``"x"`` or ``"y"``."""
    h = math.sqrt(0.5)
    return (0.0, h, 0.0, h) if axis == "x" else (-h, 0.0, 0.0, h)


class TaskScript:
    """The script of a task without a user: one controlled phase, ``"task"``, of the task's maximum time."""

    def __init__(self, duration: float) -> None:
        self.duration = duration

    def phases(self) -> list[Phase]:
        """The one phase."""
        return [Phase("task", self.duration)]

    def plan_dynamic(
        self, phase: Phase, positions: Callable[[], np.ndarray], user_side: np.ndarray, grippers: dict[str, Any]
    ) -> None:
        """Nothing depends on the object: no user."""


class CoverageScenario(Scenario):
    """A coverage task (module docstring): the object, its grasps, the obstacles and the cover points.

    Subclasses set :attr:`max_time` and :attr:`error_threshold` (the reference's) and implement
    :meth:`make_object`, :meth:`grasps`, :meth:`obstacles` and :meth:`cover_points`.
    """

    #: The task's maximum time, s (the reference's); the run is one phase of it.
    max_time: ClassVar[float] = 1.0
    #: The coverage threshold, m (the reference's error threshold).
    error_threshold: ClassVar[float] = 0.002

    # ------------------------------------------------------------------ what a subclass gives

    def make_object(self, client: int, spec: Any) -> Any:
        """The deformable object in the world ``client`` (a cloth or a rope)."""
        raise NotImplementedError

    def grasps(self, obj: Any) -> list[np.ndarray]:
        """The nodes each autonomous gripper holds at the start (G arrays of node indices)."""
        raise NotImplementedError

    def cover_points(self, cfg: FoldConfig, spec: Any) -> np.ndarray:
        """(C, 3) the points to cover, m."""
        raise NotImplementedError

    def ideal_shape(self, cfg: FoldConfig, spec: Any, rest: np.ndarray) -> np.ndarray:
        """(N, 3) the object's ideal placement, without stretch, from its rest points (N, 3), m."""
        raise NotImplementedError

    def ideal_error(self, cfg: FoldConfig, spec: Any, rest: np.ndarray) -> float:
        """The task error of :meth:`ideal_shape`, m (the success level's part that is not the threshold)."""
        return self.task(cfg, spec).error(self.ideal_shape(cfg, spec, rest))

    def success_level(self, cfg: FoldConfig, spec: Any, rest: np.ndarray) -> float:
        """The largest task error per cover point that succeeds, m (module docstring)."""
        return self.ideal_error(cfg, spec, rest) / len(self.cover_points(cfg, spec)) + self.error_threshold

    # ------------------------------------------------------------------ the scenario

    def script(self, cfg: FoldConfig, spec: Any) -> TaskScript:
        """One controlled phase of :attr:`max_time`."""
        return TaskScript(self.max_time)

    def task(self, cfg: FoldConfig, spec: Any) -> dr_qp.CoverageTask:
        """The run's :class:`dr_qp.CoverageTask` (the symmetry gain ``cfg.gain`` as its gain)."""
        return dr_qp.CoverageTask(self.cover_points(cfg, spec), self.error_threshold, gain=cfg.gain)

    def build_scene(self, cfg: FoldConfig, client: int, spec: Any) -> FoldScene:
        """The object held by the autonomous grippers, the obstacles (touching the object) and the task."""
        from ..grippers import Gripper
        from ..obstacles import create_obstacle
        from ..scene import FoldScene

        if cfg.robot not in ("controller", "still"):
            raise dr_qp.InvalidInputError(
                "robot", "'controller' or 'still' (a coverage task has no user to mirror)", repr(cfg.robot)
            )
        obj = self.make_object(client, spec)
        robot = []
        for k, nodes in enumerate(self.grasps(obj)):
            centre = obj.rest_points[nodes].mean(axis=0)
            g = Gripper(client, np.concatenate([centre, FLAT]), role="autonomous", cloth=obj, name=f"R{k}")
            g.grasp(obj, nodes=nodes)
            robot.append(g)
        obstacles = tuple(self.obstacles(cfg, spec))
        bodies = [create_obstacle(client, ob, cloth=obj, cloth_contact=True) for ob in obstacles]
        return FoldScene(
            cloth=obj,
            user={},
            robot=robot,
            plane=None,
            task=self.task(cfg, spec),
            obstacles=obstacles,
            obstacle_set=dr_qp.ObstacleSet(obstacles),
            user_side=np.zeros(0, dtype=np.intp),
            corners={},
            user_start={},
            robot_start=[g.position for g in robot],
            obstacle_bodies=bodies,
            picture=self.picture(cfg, spec, obj, obstacles, robot[0].half_extents),
        )

    def picture(self, cfg: FoldConfig, spec: Any, obj: Any, obstacles: Any, half_extents: Any) -> Any:
        """What every frame's figure shares (:class:`dr_qp_sim.figures_task.TaskPicture`)."""
        from ..figures_task import TaskPicture
        from ..meshes import obstacle_mesh

        sections = getattr(obj, "sections", None)
        return TaskPicture(
            faces=None if sections is not None else obj.faces,
            sections=sections,
            cover_points=self.cover_points(cfg, spec),
            threshold=self.error_threshold,
            obstacles=obstacle_mesh(obstacles),
            half_extents=np.asarray(half_extents, dtype=float),
            success_level=self.success_level(cfg, spec, obj.rest_points),
        )

    def task_metrics(self, session: Session) -> dict[str, Any]:
        """The task's part of ``metrics.json``.

        ``task_error`` ([t, m] rows), ``final_task_error`` (m, at the run's end), its value per
        cover point, ``covered_fraction``, ``cover_points``, ``error_threshold``, ``collisions``
        (ticks with a gripper inside an obstacle), ``success_level`` and ``time_to_threshold``
        (the first time the error per cover point was at most the success level, s); None where
        a run that failed at its start has no object.
        """
        st, task = session.state, self.task(session.cfg, session.spec)
        seen = session.scene is not None and len(st.positions) > 0
        count = len(task.cover_points)
        final = task.error(st.positions) if seen else None
        dist = task.nearest(st.positions)[0] if seen else np.full(count, np.inf)
        collisions = sum(1 for _, d in st.series.obstacle if d < 0.0)
        level = self.success_level(session.cfg, session.spec, session.scene.cloth.rest_points) if seen else None
        return {
            "task": type(self).__name__,
            "task_error": [[round(t, 4), e] for t, e in st.series.error],
            "final_task_error": final,
            "final_task_error_per_point": None if final is None else final / count,
            "covered_fraction": float(np.mean(dist < self.error_threshold)),
            "cover_points": count,
            "error_threshold": self.error_threshold,
            "max_time": self.max_time,
            "collisions": collisions,
            "success_level": level,
            "time_to_threshold": None if level is None else _time_below(st.series.error, level * count),
        }

    def checks(self, cfg: FoldConfig, outcome: Outcome) -> dict[str, bool]:
        """``completed``, ``stretch_within_limit``, ``no_collision`` and ``covered`` (module docstring)."""
        checks = super().checks(cfg, outcome)
        checks["no_collision"] = outcome.task.get("collisions") == 0
        per_point, level = outcome.task.get("final_task_error_per_point"), outcome.task.get("success_level")
        checks["covered"] = per_point is not None and level is not None and per_point <= level
        return checks


def _time_below(series: list[list[float]], level: float) -> float | None:
    """The first time (s) the ``[t, error]`` series is below ``level``; None if never."""
    return next((t for t, e in series if e < level), None)


def _cloth_grasps(cloth: Any) -> list[np.ndarray]:
    """The two corners of the near edge (row 0), each with the jaw's square of nodes."""
    from ..cloth import jaw_width
    from ..grippers import DEFAULT_HALF_EXTENTS

    jaw = jaw_width(cloth.spec, DEFAULT_HALF_EXTENTS)
    return [cloth.jaw_nodes(cloth.corner_nodes[c], jaw) for c in ("top_left", "top_right")]


def _around(centre: np.ndarray, r: float, angle: np.ndarray, along: np.ndarray, axis: str) -> np.ndarray:
    """(K, 3) points ``r`` (m) from a horizontal cylinder's axis (``"x"`` or ``"y"``) through ``centre`` (3,).

    At ``angle`` (K,) rad from the top, and ``along`` (K,) m along the axis.
    """
    across, up = r * np.sin(angle), centre[2] + r * np.cos(angle)
    if axis == "x":
        return np.column_stack([along, centre[1] + across, up])
    return np.column_stack([centre[0] + across, along, up])


def _grid(lo: np.ndarray, hi: np.ndarray, count: int) -> np.ndarray:
    """(count^2, 2) a square grid of points between the corners ``lo`` and ``hi`` (2,)."""
    u = np.linspace(0.0, 1.0, count)
    a, b = np.meshgrid(u, u, indexing="ij")
    return lo + np.column_stack([a.ravel(), b.ravel()]) * (hi - lo)


class _ClothTask(CoverageScenario):
    """A flat cloth held by the two corners of its near edge (``cfg.nodes``, ``cfg.side``)."""

    #: Height of the cloth above the cover surface's top at the start, m.
    clearance: ClassVar[float] = 0.1
    #: Height of the cover surface's top, m.
    surface: ClassVar[float] = 0.8

    def object_spec(self, cfg: FoldConfig) -> Any:
        """The run's cloth, flat (``plane="xy"``) at :attr:`surface` + :attr:`clearance`."""
        from ..cloth import ClothSpec

        options = {"top": self.surface + self.clearance, "plane": "xy", **cfg.cloth}
        return ClothSpec(side=cfg.side, n=cfg.nodes, **options)

    def make_object(self, client: int, spec: Any) -> Any:
        """:func:`dr_qp_sim.cloth.make_cloth` of the flat cloth."""
        from ..cloth import make_cloth

        return make_cloth(client, spec)

    def grasps(self, obj: Any) -> list[np.ndarray]:
        return _cloth_grasps(obj)


class ClothTable(_ClothTask):
    """``cloth-table``: lay the cloth over a table 0.8 times its side (module docstring)."""

    name: ClassVar[str] = "cloth-table"
    max_time: ClassVar[float] = 2.0
    error_threshold: ClassVar[float] = 0.002
    #: The table's side as a fraction of the cloth's, and its thickness, m.
    table_fraction: ClassVar[float] = 0.8
    table_thickness: ClassVar[float] = 0.05

    def _table(self, side: float) -> tuple[np.ndarray, np.ndarray]:
        """The table top's corners (x, y) (2,), m: centred in x, from 10 % of the side to 90 % in y."""
        half = 0.5 * self.table_fraction * side
        centre_y = 0.5 * side
        return np.array([-half, centre_y - half]), np.array([half, centre_y + half])

    def obstacles(self, cfg: FoldConfig, spec: Any) -> tuple[dr_qp.Obstacle, ...]:
        """The table: a :class:`dr_qp.Box` :attr:`table_thickness` thick under the cover points."""
        lo, hi = self._table(spec.side)
        centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), self.surface - 0.5 * self.table_thickness]
        half = [0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.5 * self.table_thickness]
        return (dr_qp.Box(position=centre, half_extents=half),)

    def ideal_shape(self, cfg: FoldConfig, spec: Any, rest: np.ndarray) -> np.ndarray:
        """The flat cloth lowered onto the table's top (it overhangs the table's edges in the air)."""
        return np.column_stack([rest[:, :2], np.full(len(rest), self.surface + spec.collision_margin)])

    def cover_points(self, cfg: FoldConfig, spec: Any) -> np.ndarray:
        """A 9 x 9 grid on the table's top, raised by the cloth's collision margin."""
        lo, hi = self._table(spec.side)
        xy = _grid(lo, hi, 9)
        return np.column_stack([xy, np.full(len(xy), self.surface + spec.collision_margin)])


class ClothCylinder(_ClothTask):
    """``cloth-cylinder``: drape the cloth around a horizontal cylinder under its middle (module docstring)."""

    name: ClassVar[str] = "cloth-cylinder"
    max_time: ClassVar[float] = 12.0
    error_threshold: ClassVar[float] = 0.002
    clearance: ClassVar[float] = 0.15
    #: The cylinder's radius as a fraction of the cloth's side; its length is 1.2 sides.
    radius_fraction: ClassVar[float] = 0.16
    #: The cover points' angular reach either side of the top, degrees.
    reach: ClassVar[float] = 100.0

    def _cylinder(self, side: float) -> tuple[np.ndarray, float]:
        radius = self.radius_fraction * side
        return np.array([0.0, 0.5 * side, self.surface - radius]), radius

    def obstacles(self, cfg: FoldConfig, spec: Any) -> tuple[dr_qp.Obstacle, ...]:
        """The cylinder: axis x, 1.2 sides long, under the cloth's middle."""
        centre, radius = self._cylinder(spec.side)
        return (
            dr_qp.Cylinder(position=centre, quaternion=axis_quaternion("x"), radius=radius, length=1.2 * spec.side),
        )

    def ideal_shape(self, cfg: FoldConfig, spec: Any, rest: np.ndarray) -> np.ndarray:
        """The cloth wrapped on the cylinder, its middle row on the top, each row at its arc length from it."""
        centre, radius = self._cylinder(spec.side)
        r = radius + spec.collision_margin
        return _around(centre, r, (rest[:, 1] - 0.5 * spec.side) / r, rest[:, 0], "x")

    def cover_points(self, cfg: FoldConfig, spec: Any) -> np.ndarray:
        """A 9 x 9 grid on the cylinder's surface: 80 % of the cloth's width, :attr:`reach` either side of the top."""
        centre, radius = self._cylinder(spec.side)
        r = radius + spec.collision_margin
        half = 0.4 * spec.side
        grid = _grid(np.array([-half, -math.radians(self.reach)]), np.array([half, math.radians(self.reach)]), 9)
        return _around(centre, r, grid[:, 1], grid[:, 0], "x")


class RopeCylinder(CoverageScenario):
    """``rope-cylinder``: lay a rope held by its two ends over a horizontal cylinder (module docstring)."""

    name: ClassVar[str] = "rope-cylinder"
    max_time: ClassVar[float] = 15.0
    error_threshold: ClassVar[float] = 0.01
    #: Height of the cylinder's top, m; the rope starts :attr:`clearance` above it.
    surface: ClassVar[float] = 0.8
    clearance: ClassVar[float] = 0.1
    #: The cylinder's radius as a fraction of the rope's length, and its length, m.
    radius_fraction: ClassVar[float] = 0.1
    cylinder_length: ClassVar[float] = 0.2
    #: The cover arc's reach either side of the top, degrees: past the sides, so the rope goes around.
    reach: ClassVar[float] = 135.0
    cone_cos: ClassVar[float] = 0.55
    #: The rope's segments (4.2 cm each): the default rope's 24 cost 33 ms a simulator step once it
    #: lies around the cylinder, 12 cost 3.5 ms (measured, dt = 5 ms; ``cfg.cloth`` may set others).
    segments: ClassVar[int] = 12

    def object_spec(self, cfg: FoldConfig) -> Any:
        """The rope (:class:`dr_qp_sim.rope.RopeSpec` with :attr:`segments`, ``cfg.cloth`` on top), :attr:`clearance` above the cylinder."""
        from ..rope import RopeSpec

        return RopeSpec(**{"height": self.surface + self.clearance, "segments": self.segments, **cfg.cloth})

    def make_object(self, client: int, spec: Any) -> Any:
        """:func:`dr_qp_sim.rope.make_rope`."""
        from ..rope import make_rope

        return make_rope(client, spec)

    def substeps(self, spec: Any, dt: float) -> int:
        """:func:`dr_qp_sim.rope.rope_substeps` (the rope's own, stricter stability limit)."""
        from ..rope import rope_substeps

        return rope_substeps(spec, dt)

    def grasps(self, obj: Any) -> list[np.ndarray]:
        """Each end's cross-section."""
        return [obj.end_nodes["left"], obj.end_nodes["right"]]

    def _cylinder(self, length: float) -> tuple[np.ndarray, float]:
        radius = self.radius_fraction * length
        return np.array([0.0, 0.0, self.surface - radius]), radius

    def obstacles(self, cfg: FoldConfig, spec: Any) -> tuple[dr_qp.Obstacle, ...]:
        """The cylinder: axis y, :attr:`cylinder_length` long, under the rope's middle."""
        centre, radius = self._cylinder(spec.length)
        return (
            dr_qp.Cylinder(
                position=centre, quaternion=axis_quaternion("y"), radius=radius, length=self.cylinder_length
            ),
        )

    def ideal_shape(self, cfg: FoldConfig, spec: Any, rest: np.ndarray) -> np.ndarray:
        """The rope along the arc, its middle on the top, each node at its arc length from it (its width kept)."""
        centre, radius = self._cylinder(spec.length)
        r = radius + 0.5 * spec.width + spec.collision_margin
        return _around(centre, r, rest[:, 0] / r, rest[:, 1], "y")

    def cover_points(self, cfg: FoldConfig, spec: Any) -> np.ndarray:
        """15 points on the arc :attr:`reach` either side of the cylinder's top (in the x-z plane), raised by the rope's half width."""
        centre, radius = self._cylinder(spec.length)
        r = radius + 0.5 * spec.width + spec.collision_margin
        angle = np.linspace(-math.radians(self.reach), math.radians(self.reach), 15)
        return _around(centre, r, angle, np.zeros_like(angle), "y")
