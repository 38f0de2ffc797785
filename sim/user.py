"""The user of the collaboration: a scripted storyboard, or a person at the Bullet window.

Scripted user (reproducible; tests and benchmarks use it).  The cloth hangs in the x-z plane,
the user holds the two left corners (x < 0) with grippers ``A`` (top-left) and ``B``
(bottom-left), the autonomous grippers the two right corners.  The storyboard of the paper's
Fig. 1 (the reference scene, docs/folding.md):

1. ``fold``: B carries the bottom-left corner up onto the top-left corner along a half ellipse
   that bulges a quarter of the side towards +y (the cloth folds towards the viewer), then holds.
2. ``regrasp_1``: A re-grasps the top (both corners, now together); B lets go, travels to the
   bottom-most part of the user's side of the cloth and grasps it there.
3. ``to_plane``: both user grippers travel to the plane of symmetry (x = 0).
4. ``regrasp_2``: A and B grasp everything within their grasp radius at the plane, including
   the layers that the autonomous grippers have brought there; the autonomous grippers release
   and leave.
5. ``display``: the user lifts the cloth, folded twice, and holds it.

Every motion is smooth and speed-limited: a path is followed by arc length with a trapezoidal
speed profile whose ramps are cosine blends, and the cruise speed never exceeds ``speed``.

Interactive user.  :func:`interactive_input` maps keyboard and mouse events of the Bullet GUI
to a motion of the selected user gripper; it is a pure function (tested without a window).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "Event",
    "Phase",
    "UserScript",
    "PathMotion",
    "smooth_profile",
    "UserInput",
    "interactive_input",
    "HELP_LINE",
    "PHASE_NAMES",
    "OVERSTRETCH_PHASES",
    "OverstretchScript",
]

PHASE_NAMES = ("fold", "regrasp_1", "to_plane", "regrasp_2", "display")

#: Phases of the over-stretch scenario (:class:`OverstretchScript`).
OVERSTRETCH_PHASES = ("pull", "hold")

FloatArray = np.ndarray


def smooth_profile(length: float, duration: float, ramp: float) -> Callable[[float], float]:
    """Arc length travelled at time t: trapezoidal speed with cosine ramps.

    Args:
        length: path length, m.
        duration: time to travel it, s.
        ramp: ramp time, s
            (clipped to half the duration).

    Returns:
        ``s(t)`` in m, 0 at t <= 0 and ``length`` at t >= duration, with continuous speed
        that peaks at ``length / (duration - ramp)``.
    """
    ramp = min(ramp, 0.5 * duration)
    cruise = length / (duration - ramp) if duration > 0 else 0.0

    def s(t: float) -> float:
        if t <= 0 or length == 0:
            return 0.0
        if t >= duration:
            return length
        if t < ramp:  # speed rises as cruise (1 - cos(pi t / ramp)) / 2
            return cruise * 0.5 * (t - ramp / np.pi * np.sin(np.pi * t / ramp))
        start = cruise * 0.5 * ramp
        if t <= duration - ramp:
            return start + cruise * (t - ramp)
        u = duration - t
        return length - cruise * 0.5 * (u - ramp / np.pi * np.sin(np.pi * u / ramp))

    return s


@dataclass
class PathMotion:
    """A gripper following a polyline (dense samples of a curve) by arc length.

    Attributes:
        points: (K, 3) samples of the path, m.
        start: time the motion starts, s (phase-relative).
        duration: travel time, s.
        ramp: speed ramp time, s.
    """

    points: FloatArray
    start: float
    duration: float
    ramp: float = 0.5

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64)
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])
        self._s = smooth_profile(float(self._cum[-1]), self.duration, self.ramp)

    @property
    def length(self) -> float:
        """Path length, m."""
        return float(self._cum[-1])

    @property
    def peak_speed(self) -> float:
        """Largest speed along the path, m/s."""
        ramp = min(self.ramp, 0.5 * self.duration)
        return self.length / (self.duration - ramp) if self.duration > 0 else 0.0

    def position(self, t: float) -> FloatArray:
        """(3,) position at phase time t, m."""
        s = self._s(t - self.start)
        return np.array([np.interp(s, self._cum, self.points[:, k]) for k in range(3)])


@dataclass(frozen=True)
class Event:
    """Something that happens at a time of a phase.

    Attributes:
        time: phase-relative time, s.
        kind: ``"grasp"``, ``"release"`` or ``"leave"`` (autonomous grippers stop being
            controlled and move away).
        who: ``"A"``, ``"B"`` (user grippers) or ``"robot"`` (all autonomous grippers).
        radius: grasp radius, m (grasp only).
    """

    time: float
    kind: str
    who: str
    radius: float = 0.0


@dataclass
class Phase:
    """One phase of the storyboard.

    Attributes:
        name: one of :data:`PHASE_NAMES`.
        duration: s.
        motions: user gripper name -> path (phase-relative times); a gripper without a motion
            holds still.  Paths that depend on the cloth (``regrasp_1``'s trip to the
            bottom-most part) are filled in by :meth:`UserScript.plan_dynamic` when the phase
            starts.
        events: events of the phase, in time order.
        control: whether the autonomous grippers are controlled during the phase.
    """

    name: str
    duration: float
    motions: dict[str, PathMotion] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    control: bool = True


class UserScript:
    """The scripted user of the collaborative fold (see the module docstring).

    Args:
        side: cloth side L, m.
        top: height of the cloth's top edge, m.
        phase_time: duration of the moving phases, s (the paper's 4.5 s).
        speed: largest user gripper speed, m/s (below the autonomous grippers' 0.2 m/s so that
            mirroring them is possible; the fold's half ellipse, 0.61 m long for a 0.5 m cloth,
            peaks at 0.164 m/s in 4.2 s).
        layer_offset: y offset between the two user grippers when their corners meet, m (the
            boxes are 1 cm thick along y).
        plane_gap: distance from the plane at which the user grippers stop, m.
        grasp_radius: radius of the user's re-grasps, m.
        final_grasp_radius: radius of the last re-grasp at the plane, m.
        lift: how far the user lifts the cloth in the display phase, m.
    """

    def __init__(
        self,
        side: float = 0.5,
        top: float = 1.0,
        *,
        phase_time: float = 4.5,
        speed: float = 0.18,
        layer_offset: float = 0.012,
        plane_gap: float = 0.01,
        grasp_radius: float = 0.035,
        final_grasp_radius: float = 0.035,
        regrasp_time: float = 2.0,
        lift: float = 0.1,
    ) -> None:
        self.side, self.top = float(side), float(top)
        self.phase_time, self.speed = float(phase_time), float(speed)
        self.layer_offset, self.plane_gap = float(layer_offset), float(plane_gap)
        self.grasp_radius, self.regrasp_time, self.lift = float(grasp_radius), float(regrasp_time), float(lift)
        self.final_grasp_radius = float(final_grasp_radius)
        self.start_positions = {
            "A": np.array([-side / 2, 0.0, top]),
            "B": np.array([-side / 2, 0.0, top - side]),
        }

    def _straight(self, a: FloatArray, b: FloatArray, start: float, latest_end: float) -> PathMotion:
        """A straight move a -> b at the script's speed, ending no later than ``latest_end``."""
        length = float(np.linalg.norm(b - a))
        ramp = 0.4
        duration = max(length / self.speed + ramp, 2 * ramp)
        duration = min(duration, max(latest_end - start, 2 * ramp))
        return PathMotion(np.stack([a, b]), start, duration, ramp)

    def phases(self) -> list[Phase]:
        """The five phases, with every motion that does not depend on the cloth."""
        L, T, r = self.side, self.top, self.grasp_radius
        a0 = self.start_positions["A"]
        # 1. fold: half ellipse in the y-z plane from the bottom-left corner to beside the top one
        theta = np.linspace(0.0, np.pi, 200)
        centre = np.array([-L / 2, 0.0, T - L / 2])
        arc = centre + np.stack(
            [
                np.zeros_like(theta),
                0.25 * L * np.sin(theta) + self.layer_offset * theta / np.pi,
                -0.5 * L * np.cos(theta),
            ],
            axis=1,
        )
        fold_time = self.phase_time - 0.3  # then hold, so the error is measured at rest
        fold = Phase("fold", self.phase_time, {"B": PathMotion(arc, 0.0, fold_time, 0.5)})
        b_top = arc[-1]
        # 2. A takes both corners, B travels to the bottom-most part (planned when the phase starts)
        regrasp = Phase(
            "regrasp_1",
            self.phase_time,
            events=[
                Event(0.2, "grasp", "A", self.layer_offset + r),
                Event(0.4, "release", "B"),
                Event(self.phase_time - 0.3, "grasp", "B", r),
            ],
        )
        # 3. both user grippers to the plane of symmetry
        a_plane = np.array([-self.plane_gap, 0.0, T])
        to_plane = Phase("to_plane", self.phase_time, {"A": self._straight(a0, a_plane, 0.0, self.phase_time - 0.5)})
        # 4. take the cloth at the plane, the autonomous grippers release and leave
        regrasp_2 = Phase(
            "regrasp_2",
            self.regrasp_time,
            events=[
                Event(0.2, "grasp", "A", self.final_grasp_radius),
                Event(0.3, "grasp", "B", self.final_grasp_radius),
                Event(0.5, "release", "robot"),
                Event(0.6, "leave", "robot"),
            ],
            control=False,
        )
        up = np.array([0.0, 0.0, self.lift])
        display = Phase(
            "display",
            self.phase_time * 0.5,
            {
                "A": self._straight(a_plane, a_plane + up, 0.2, self.phase_time * 0.5 - 0.8),
            },
            control=False,
        )
        self._b_top = b_top
        return [fold, regrasp, to_plane, regrasp_2, display]

    def plan_dynamic(
        self, phase: Phase, positions: Callable[[], FloatArray], user_side: FloatArray, grippers: dict[str, FloatArray]
    ) -> None:
        """Fill in the motions of ``phase`` that depend on the cloth, when it starts.

        Args:
            phase: the phase about to start.
            positions: returns the current cloth node positions (N, 3): the user sees the cloth.
            user_side: (K,) indices of the user-side nodes.
            grippers: current positions of the user grippers by name.
        """
        if phase.name == "regrasp_1":
            x = positions()
            lowest = x[user_side[np.argmin(x[user_side, 2])]]
            start = 0.5
            phase.motions["B"] = self._straight(grippers["B"], lowest, start, phase.duration - 0.4)
        elif phase.name == "to_plane":
            b = grippers["B"]
            target = np.array([-self.plane_gap, 0.0, b[2]])
            phase.motions["B"] = self._straight(b, target, 0.0, self.phase_time - 0.5)
        elif phase.name == "display":
            b = grippers["B"]
            phase.motions["B"] = self._straight(b, b + np.array([0.0, 0.0, self.lift]), 0.2, phase.duration - 0.8)


class OverstretchScript:
    """The user pulls its side of the cloth further from the plane than the cloth allows.

    Both user grippers move straight away from the plane (towards -x) by ``distance`` (default
    30 % of the side) at the script's speed, then hold.  Symmetry alone would send the
    autonomous grippers as far the other way, and the cloth (0.5 m wide) would have to stretch
    to 1 + 2 distance / side = 1.6 times its width; the autonomous grippers must give way for it
    to stay within the allowed stretch.  It is the same in every mode.

    Args:
        side: cloth side L, m.  top: height of its top edge, m.
        distance: how far the user pulls, m (default 0.3 L).
        speed: largest user gripper speed, m/s.
        pull_time: duration of the pull phase, s.  hold_time: of the hold phase, s.
    """

    def __init__(
        self,
        side: float = 0.5,
        top: float = 1.0,
        *,
        distance: float | None = None,
        speed: float = 0.18,
        pull_time: float = 3.0,
        hold_time: float = 2.0,
    ) -> None:
        self.side, self.top, self.speed = float(side), float(top), float(speed)
        self.distance = 0.3 * self.side if distance is None else float(distance)
        self.pull_time, self.hold_time = float(pull_time), float(hold_time)

    def phases(self) -> list[Phase]:
        """The pull and the hold."""
        L, T = self.side, self.top
        away = np.array([-self.distance, 0.0, 0.0])
        motions = {}
        for name, start in (("A", np.array([-L / 2, 0.0, T])), ("B", np.array([-L / 2, 0.0, T - L]))):
            ramp = 0.5
            duration = min(max(self.distance / self.speed + ramp, 2 * ramp), self.pull_time - 0.2)
            motions[name] = PathMotion(np.stack([start, start + away]), 0.0, duration, ramp)
        return [Phase("pull", self.pull_time, motions), Phase("hold", self.hold_time)]

    def plan_dynamic(self, phase: Phase, *args: Any) -> None:
        """Nothing in this scenario depends on the cloth."""


# --------------------------------------------------------------------------- interactive user
HELP_LINE = (
    "user: [1]/[2] select gripper, drag with the left mouse button to move it in the cloth plane, "
    "[w/s] [a/d] [q/e] rotate about x / z / y, [g] grasp or release, [n] next phase, [esc] quit"
)

# pybullet's key and event codes (pybullet.B3G_* and event constants), kept here so that the
# mapping below is a pure function of plain integers and testable without pybullet.
KEY_IS_DOWN = 1
KEY_WAS_TRIGGERED = 2
MOUSE_MOVE_EVENT = 1
MOUSE_BUTTON_EVENT = 2


@dataclass(frozen=True)
class UserInput:
    """What the person asked for in one frame.

    Attributes:
        select: index of the user gripper selected (0 or 1), or None to keep the selection.
        linear: (3,) linear velocity of the selected gripper, m/s (world frame).
        angular: (3,) angular velocity, rad/s (world frame).
        toggle_grasp: grasp (or release, if grasping) with the selected gripper.
        next_phase: advance the storyboard's phase counter.
        quit: end the run.
        drag_position: the mouse position while dragging, to diff against next frame.
    """

    select: int | None = None
    linear: Any = field(default_factory=lambda: np.zeros(3))
    angular: Any = field(default_factory=lambda: np.zeros(3))
    toggle_grasp: bool = False
    next_phase: bool = False
    quit: bool = False
    drag_position: tuple[float, float] | None = None


def interactive_input(
    keys: dict[int, int],
    mouse_events: Sequence[tuple[int, float, float, int, int]],
    *,
    dragging_from: tuple[float, float] | None,
    dt: float,
    metres_per_pixel: float = 0.001,
    angular_speed: float = 1.0,
) -> UserInput:
    """Map one frame of Bullet GUI input to a user-gripper motion.

    The camera looks along +y at the cloth (x to the right, z up on screen), so a mouse drag of
    ``(dx, dy)`` pixels moves the gripper by ``(dx, 0, -dy) * metres_per_pixel``: the motion is
    returned as a velocity over the frame's ``dt``.

    Args:
        keys: ``pybullet.getKeyboardEvents()``: key code -> state bits.
        mouse_events: ``pybullet.getMouseEvents()``: tuples
            ``(event_type, x, y, button_index, button_state)``.
        dragging_from: mouse position of the previous frame while the left button is down.
        dt: frame duration, s.
        metres_per_pixel: drag scale, m/pixel.
        angular_speed: rotation speed while a rotation key is held, rad/s.

    Returns:
        A :class:`UserInput`.
    """
    triggered = {k for k, v in keys.items() if v & KEY_WAS_TRIGGERED}
    down = {k for k, v in keys.items() if v & KEY_IS_DOWN}
    select = 0 if ord("1") in triggered else 1 if ord("2") in triggered else None
    angular = np.zeros(3)
    for key, axis, sign in (
        (ord("w"), 0, 1),
        (ord("s"), 0, -1),
        (ord("q"), 1, 1),
        (ord("e"), 1, -1),
        (ord("a"), 2, 1),
        (ord("d"), 2, -1),
    ):
        if key in down:
            angular[axis] += sign * angular_speed
    linear = np.zeros(3)
    drag = dragging_from
    for event_type, mx, my, button, state in mouse_events:
        if event_type == MOUSE_BUTTON_EVENT and button == 0:
            drag = (mx, my) if state & KEY_IS_DOWN else None
        elif event_type == MOUSE_MOVE_EVENT and drag is not None:
            dx, dy = mx - drag[0], my - drag[1]
            linear += np.array([dx, 0.0, -dy]) * metres_per_pixel / dt
            drag = (mx, my)
    return UserInput(
        select=select,
        linear=linear,
        angular=angular,
        toggle_grasp=ord("g") in triggered,
        next_phase=ord("n") in triggered,
        quit=27 in triggered,
        drag_position=drag,
    )
