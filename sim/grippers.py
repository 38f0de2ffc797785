"""Free-floating rigid grippers: kinematic boxes that grasp cloth nodes with soft-body anchors.

A gripper is a mass-0 (static, kinematically driven) pybullet box body.  Its pose is set with
``resetBasePositionAndOrientation`` each step; anchored cloth nodes follow it exactly (one-way
coupling: the cloth never pushes the gripper back).  Move it smoothly (:meth:`Gripper.apply_twist`
or :func:`move_towards`), never by large one-step jumps: the anchors pull the grasped nodes
across the jump in a single step and the cloth around them rings.

Conventions (docs/theory.md): poses ``[x, y, z, qx, qy, qz, qw]`` (m, quaternion ``(x, y, z, w)``),
twists ``[vx, vy, vz, wx, wy, wz]`` in the world frame: linear velocity of the gripper origin
(m/s) and angular velocity (rad/s).

Shape.  The box has the controller's half-extents in the gripper's own frame (the same
``dr_qp.shapes.GripperShape`` is passed to both worlds), 15 x 15 x 5 mm by default with the
thin side along local z.  A gripper holding the hanging cloth is turned by :data:`FACING_CLOTH`
(90 degrees about x), which puts local z along world y: the thin side normal to the cloth.

Gripper-vs-cloth collision is switched off (``setCollisionFilterPair``): the box sits inside the
cloth it holds.  (Unfiltered, a box overlapping a hanging cloth pushes it by about 7 mm.)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as p
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dr_qp.errors import InvalidInputError

if TYPE_CHECKING:
    from .cloth import Cloth

__all__ = [
    "Gripper",
    "move_towards",
    "DEFAULT_HALF_EXTENTS",
    "FACING_CLOTH",
    "AUTONOMOUS_RGBA",
    "USER_RGBA",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

DEFAULT_HALF_EXTENTS: tuple[float, float, float] = (0.015, 0.015, 0.005)
"""Half-extents (x, y, z) of the gripper box in its own frame, m: the reference's 15 x 15 x 5 mm
(the reference scene, docs/folding.md), equal to ``dr_qp.shapes.GripperShape()``; thin side along local z."""

FACING_CLOTH: tuple[float, float, float, float] = (float(np.sqrt(0.5)), 0.0, 0.0, float(np.sqrt(0.5)))
"""Orientation ``(x, y, z, w)`` that turns the box's thin local z onto world -y, the normal of the
cloth hanging in the x-z plane (90 degrees about x; its own mirror image across x = 0).  The
default orientation of a gripper created from a position."""

AUTONOMOUS_RGBA: tuple[float, float, float, float] = (0.15, 0.35, 0.95, 1.0)
"""Blue: the autonomous (robot) grippers, as in the paper's figure."""

USER_RGBA: tuple[float, float, float, float] = (0.55, 0.55, 0.55, 1.0)
"""Grey: the user's grippers."""

_ROLE_RGBA = {"autonomous": AUTONOMOUS_RGBA, "user": USER_RGBA}


def _half_extents(shape: Any) -> FloatArray:
    """Half-extents (3,) from a ``dr_qp.shapes.GripperShape``, a 3-sequence or ``None``."""
    if shape is None:
        he = DEFAULT_HALF_EXTENTS
    elif hasattr(shape, "half_extents"):
        he = shape.half_extents
    else:
        he = shape
    arr = np.asarray(he, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InvalidInputError("shape", "three positive half-extents (m)", f"{he!r}")
    return arr


def _as_pose(pose: Any, default_quaternion: Sequence[float] = (0.0, 0.0, 0.0, 1.0)) -> FloatArray:
    arr = np.asarray(pose, dtype=np.float64)
    if arr.shape == (3,):
        arr = np.concatenate([arr, np.asarray(default_quaternion, dtype=np.float64)])
    if arr.shape != (7,) or not np.all(np.isfinite(arr)):
        raise InvalidInputError("pose", "[x, y, z, qx, qy, qz, qw] (7,) or a position (3,)", f"{pose!r}")
    norm = np.linalg.norm(arr[3:])
    if norm < 1e-9:
        raise InvalidInputError("pose", "a non-zero quaternion", f"{pose!r}")
    arr[3:] /= norm
    return arr


class Gripper:
    """A free-floating box gripper.

    Parameters
    ----------
    client : int
        pybullet client id.
    pose : array_like, shape (7,) or (3,)
        Initial ``[x, y, z, qx, qy, qz, qw]`` (m, unit quaternion) or a position (then the
        orientation is :data:`FACING_CLOTH`).
    shape : GripperShape or sequence of 3 float, optional
        ``dr_qp.shapes.GripperShape`` (its ``half_extents`` are used) or half-extents in m;
        default :data:`DEFAULT_HALF_EXTENTS`.
    role : {"autonomous", "user"}
        Sets the colour (blue or grey) unless ``rgba`` is given.
    rgba : sequence of 4 float, optional
    cloth : Cloth, optional
        Switch off collision with this cloth now (:meth:`ignore_collisions_with` does it later;
        :meth:`grasp` does it for the cloth it grasps).
    name : str
        Label for reports.

    Attributes:
    ----------
    body_id : int
        pybullet body id.
    half_extents : ndarray, shape (3,)
        m.
    anchor_ids : list of int
        Constraint ids of the current anchors (empty when not grasping).
    """

    def __init__(
        self,
        client: int,
        pose: Any = (0.0, 0.0, 0.0),
        shape: Any = None,
        role: str = "autonomous",
        rgba: Sequence[float] | None = None,
        cloth: Cloth | None = None,
        name: str = "",
    ) -> None:
        if role not in _ROLE_RGBA:
            raise InvalidInputError("role", "'autonomous' or 'user'", f"{role!r}")
        self.client = client
        self.role = role
        self.name = name or role
        self.half_extents = _half_extents(shape)
        colour = list(rgba) if rgba is not None else list(_ROLE_RGBA[role])
        start = _as_pose(pose, FACING_CLOTH)
        he = self.half_extents.tolist()
        collision = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, physicsClientId=client)
        visual = p.createVisualShape(p.GEOM_BOX, halfExtents=he, rgbaColor=colour, physicsClientId=client)
        self.body_id: int = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=start[:3].tolist(),
            baseOrientation=start[3:].tolist(),
            physicsClientId=client,
        )
        self._pose = start
        self.anchor_ids: list[int] = []
        self._nodes: IntArray = np.zeros(0, dtype=np.intp)
        self._cloth: Cloth | None = None
        self._ignored: set[int] = set()
        if cloth is not None:
            self.ignore_collisions_with(cloth.body_id)

    # ----------------------------------------------------------------- pose

    @property
    def pose(self) -> FloatArray:
        """(7,) ``[x, y, z, qx, qy, qz, qw]``, m and unit quaternion (a copy)."""
        return self._pose.copy()

    @property
    def position(self) -> FloatArray:
        """(3,) origin, m."""
        return self._pose[:3].copy()

    @property
    def quaternion(self) -> FloatArray:
        """(4,) orientation ``(x, y, z, w)``."""
        return self._pose[3:].copy()

    @property
    def rotation(self) -> Rotation:
        """Orientation as a scipy ``Rotation``."""
        return Rotation.from_quat(self._pose[3:])

    def set_pose(self, pose: Any) -> None:
        """Place the gripper (kinematic: ``resetBasePositionAndOrientation``).

        Parameters
        ----------
        pose : array_like, shape (7,) or (3,)
            ``[x, y, z, qx, qy, qz, qw]`` or a position (keeps the orientation).
        """
        arr = np.asarray(pose, dtype=np.float64)
        if arr.shape == (3,):
            arr = np.concatenate([arr, self._pose[3:]])
        new = _as_pose(arr)
        position, orientation = new[:3].tolist(), new[3:].tolist()
        p.resetBasePositionAndOrientation(self.body_id, position, orientation, physicsClientId=self.client)
        self._pose = new

    def simulator_pose(self) -> FloatArray:
        """(7,) pose as pybullet reports it (equals :attr:`pose` up to rounding)."""
        pos, orn = p.getBasePositionAndOrientation(self.body_id, physicsClientId=self.client)
        return np.array([*pos, *orn], dtype=np.float64)

    def apply_twist(self, twist: Any, dt: float) -> None:
        """Integrate a world-frame twist over ``dt``.

        ``position += v dt`` and ``R <- Rot(w dt) R`` (the rotation vector ``w dt`` applied in
        the world frame, about the gripper origin).  Exact for constant ``w`` over ``dt``.

        Parameters
        ----------
        twist : array_like, shape (6,)
            ``[vx, vy, vz, wx, wy, wz]``, m/s and rad/s, world frame.
        dt : float
            Time step, s.
        """
        tw = np.asarray(twist, dtype=np.float64)
        if tw.shape != (6,) or not np.all(np.isfinite(tw)):
            raise InvalidInputError("twist", "[vx, vy, vz, wx, wy, wz] (6,) finite", f"{twist!r}")
        position = self._pose[:3] + tw[:3] * dt
        rotation = Rotation.from_rotvec(tw[3:] * dt) * self.rotation
        self.set_pose(np.concatenate([position, rotation.as_quat()]))

    # ----------------------------------------------------------------- collision filter

    def ignore_collisions_with(self, body_id: int) -> None:
        """Switch off contact between this gripper and a body (e.g. the cloth)."""
        if body_id in self._ignored:
            return
        p.setCollisionFilterPair(self.body_id, body_id, -1, -1, 0, physicsClientId=self.client)
        self._ignored.add(body_id)

    # ----------------------------------------------------------------- grasping

    @property
    def grasped_nodes(self) -> IntArray:
        """(K,) grid indices of the anchored nodes (empty when not grasping)."""
        return self._nodes.copy()

    @property
    def is_grasping(self) -> bool:
        """Whether the gripper holds any node."""
        return bool(self.anchor_ids)

    def grasp(self, cloth: Cloth, radius: float | None = None, nodes: Any = None) -> IntArray:
        """Anchor the cloth nodes near the gripper origin to the gripper.

        A gripper that already holds nodes releases them first (a re-grasp).  Each node is
        anchored where it is now: its offset from the gripper is frozen, so place the gripper
        before grasping.

        Parameters
        ----------
        cloth : Cloth
        radius : float, optional
            Grasp every node within this distance (m) of the gripper origin, on the cloth's
            current positions.  Default :func:`dr_qp_sim.cloth.default_grasp_radius`.
        nodes : array_like of int, optional
            Grasp exactly these grid nodes instead.

        Returns:
        -------
        ndarray of int, shape (K,)
            The grasped grid nodes.

        Raises:
        ------
        ValueError
            No node within ``radius``.
        """
        from .cloth import default_grasp_radius

        self.release()
        if nodes is None:
            r = default_grasp_radius(cloth.spec) if radius is None else float(radius)
            x = cloth.positions()
            d = np.linalg.norm(x - self._pose[:3], axis=1)
            chosen = np.flatnonzero(d <= r)
            if len(chosen) == 0:
                raise InvalidInputError(
                    "radius",
                    f"a radius that reaches a cloth node from the gripper at {self._pose[:3].round(4).tolist()}",
                    f"{r:.4f} m (nearest node {d.min():.4f} m away)",
                )
        else:
            chosen = np.unique(np.asarray(nodes, dtype=np.intp).ravel())
            if len(chosen) == 0 or chosen.min() < 0 or chosen.max() >= cloth.num_nodes:
                expected = f"grid node indices in [0, {cloth.num_nodes})"
                raise InvalidInputError("nodes", f"{expected}", f"{nodes!r}")
        self.ignore_collisions_with(cloth.body_id)
        sim_nodes = chosen if cloth.index_map is None else cloth.index_map[chosen]
        # a node is held by one gripper at a time: taking it releases it from any other gripper
        # (a node anchored to two bodies and then released by one of them ended up pinned in
        # place in pybullet 3.2.7, measured at the fold's last re-grasp)
        _remove_anchors(cloth, None, sim_nodes)
        self.anchor_ids = [_anchor(cloth, int(k), self) for k in sim_nodes]
        self._nodes = chosen.astype(np.intp)
        self._cloth = cloth
        return self.grasped_nodes

    def release(self) -> IntArray:
        """Remove exactly the anchors this gripper created.

        Returns:
        -------
        ndarray of int, shape (K,)
            The nodes that were released (empty if none).
        """
        if self._cloth is not None and self.anchor_ids:
            _remove_anchors(self._cloth, self)
        released = self._nodes
        self.anchor_ids = []
        self._nodes = np.zeros(0, dtype=np.intp)
        self._cloth = None
        return released

    def _drop_nodes(self, sim_nodes: set[int]) -> None:
        """Forget nodes another gripper has taken (their anchors are already gone)."""
        cloth = self._cloth
        if cloth is None:
            return
        sim = self._nodes if cloth.index_map is None else cloth.index_map[self._nodes]
        keep = np.array([k not in sim_nodes for k in sim.tolist()], dtype=bool)
        self._nodes = self._nodes[keep] if len(self._nodes) else self._nodes
        if len(self._nodes) == 0:
            self._cloth = None

    def remove(self) -> None:
        """Release and delete the body from the world."""
        self.release()
        p.removeBody(self.body_id, physicsClientId=self.client)

    def __repr__(self) -> str:
        return (
            f"Gripper({self.name!r}, body={self.body_id}, position={self._pose[:3].round(4).tolist()}, "
            f"grasping={len(self._nodes)} nodes)"
        )


# --------------------------------------------------------------------------- anchor bookkeeping
# pybullet 3.2.7 keeps a soft body's anchors in an array and each anchor constraint remembers its
# index in it; removing one anchor shifts the later ones, so removing a second one by its id then
# removes the wrong anchor (measured: grippers 1, 2, 3 anchor nodes in that order; after 1 and 2
# release, the node that gripper 3 holds falls).  Anchors are therefore kept in one list per
# cloth in creation order and removed last-first, which never shifts an anchor still in use;
# the anchors of the other grippers are then created again where their nodes are now (their
# offsets to their grippers are unchanged, so nothing moves).


def _anchor(cloth: Cloth, sim_node: int, gripper: Gripper) -> int:
    """Create one anchor and record it in the cloth's list."""
    anchor = p.createSoftBodyAnchor(cloth.body_id, sim_node, gripper.body_id, -1, physicsClientId=gripper.client)
    registry: list[tuple[int, int, Gripper]] = cloth.__dict__.setdefault("_anchors", [])
    registry.append((anchor, sim_node, gripper))
    return anchor


def _remove_anchors(cloth: Cloth, gripper: Gripper | None, nodes: Any = ()) -> None:
    """Remove ``gripper``'s anchors and every anchor on ``nodes``, keeping all others.

    Removes the anchors from the first one concerned to the last, last-first, and creates the
    ones to keep again (see the comment above).  Afterwards every gripper's ``anchor_ids`` and
    grasped nodes match what pybullet holds.
    """
    registry: list[tuple[int, int, Gripper]] = cloth.__dict__.setdefault("_anchors", [])
    taken = set(int(k) for k in np.asarray(nodes, dtype=np.intp).ravel())

    def drop(node: int, owner: Gripper) -> bool:
        return owner is gripper or node in taken

    first = next((k for k, (_, node, owner) in enumerate(registry) if drop(node, owner)), len(registry))
    tail = registry[first:]
    for anchor, _, _ in reversed(tail):
        p.removeConstraint(anchor, physicsClientId=cloth.client)
    del registry[first:]
    keep = [(node, owner) for _, node, owner in tail if not drop(node, owner)]
    removed = {anchor for anchor, _, _ in tail}
    for owner in {id(o): o for _, _, o in tail}.values():
        if owner is not gripper:
            owner.anchor_ids = [a for a in owner.anchor_ids if a not in removed]
    for node, owner in keep:
        owner.anchor_ids.append(_anchor(cloth, node, owner))
    for owner in {id(o): o for _, _, o in tail}.values():
        if owner is not gripper and taken:
            owner._drop_nodes(taken)


def move_towards(
    gripper: Gripper,
    target_pose: Any,
    max_speed: float,
    dt: float,
    max_angular_speed: float = 1.0,
    tolerance: float = 1e-6,
) -> bool:
    """Move a gripper one step towards a pose at bounded linear and angular speed.

    The origin moves along the straight line to the target by at most ``max_speed * dt``; the
    orientation turns about the fixed axis of the remaining rotation by at most
    ``max_angular_speed * dt``.  Call it once per simulator step.

    Parameters
    ----------
    gripper : Gripper
    target_pose : array_like, shape (7,) or (3,)
        Goal ``[x, y, z, qx, qy, qz, qw]``, or a position (keep the current orientation).
    max_speed : float
        m/s, > 0.
    dt : float
        s, > 0.
    max_angular_speed : float
        rad/s, > 0.
    tolerance : float
        Distance (m) and angle (rad) under which the target counts as reached.

    Returns:
    -------
    bool
        Whether the gripper is at the target after this step.
    """
    if not (max_speed > 0 and dt > 0 and max_angular_speed > 0):
        raise InvalidInputError(
            "max_speed, dt, max_angular_speed", "positive numbers", f"{max_speed!r}, {dt!r}, {max_angular_speed!r}"
        )
    target = np.asarray(target_pose, dtype=np.float64)
    if target.shape == (3,):
        target = np.concatenate([target, gripper.quaternion])
    target = _as_pose(target)
    here = gripper.pose
    delta = target[:3] - here[:3]
    dist = float(np.linalg.norm(delta))
    step = max_speed * dt
    position = target[:3] if dist <= step else here[:3] + delta * (step / dist)
    rot_here = Rotation.from_quat(here[3:])
    remaining = (Rotation.from_quat(target[3:]) * rot_here.inv()).as_rotvec()
    angle = float(np.linalg.norm(remaining))
    turn = max_angular_speed * dt
    if angle <= turn:
        orientation = Rotation.from_quat(target[3:])
    else:
        orientation = Rotation.from_rotvec(remaining * (turn / angle)) * rot_here
    gripper.set_pose(np.concatenate([position, orientation.as_quat()]))
    return dist <= step + tolerance and angle <= turn + tolerance
