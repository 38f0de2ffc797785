"""Obstacles: pybullet bodies built from dr_qp descriptions measure the same distances as FCL.

Tolerance.  pybullet's convex shapes carry a collision margin that rounds edges and corners
(1 mm; boxes and cylinders: inside the shape; convex hulls: outside, which
``dr_qp_sim.obstacles.shrink_convex`` takes back).  Faces, spheres and capsules agree to a few
micrometres; towards an edge or a corner pybullet's distance is longer, by at most
``(sqrt(3) - 1) x 1 mm = 0.73 mm`` at a corner.  FCL's own capsule distance (GJK) is off by up to
0.1 mm.  The test allows 1 mm for a sphere probe everywhere and 0.05 mm where the nearest feature
is a face, a sphere or a capsule.
"""

from __future__ import annotations

from collections.abc import Iterator

import fcl
import numpy as np
import pybullet as p
import pytest
from dr_qp_sim.cloth import ClothSpec, make_cloth, required_substeps
from dr_qp_sim.grippers import Gripper
from dr_qp_sim.obstacles import CONVEX_MARGIN, create_obstacle, shrink_convex
from dr_qp_sim.world import DEFAULT_DT, close_world, make_world
from scipy.spatial.transform import Rotation

from dr_qp.collision import Box, Capsule, ConvexMesh, Cylinder, GripperShape, Sphere, proximity

PROBE_RADIUS = 0.01  # m
CENTRE = np.array([0.1, 0.2, 0.3])
Q = Rotation.from_euler("xyz", [0.3, -0.5, 0.8]).as_quat()
BLOB = np.random.default_rng(0).normal(size=(20, 3)) * 0.05  # a convex hull of 20 random points

OBSTACLES = {
    "box": Box(position=CENTRE, quaternion=Q, half_extents=(0.05, 0.1, 0.02)),
    "sphere": Sphere(position=CENTRE, radius=0.05),
    "cylinder": Cylinder(position=CENTRE, quaternion=Q, radius=0.04, length=0.2),
    "capsule": Capsule(position=CENTRE, quaternion=Q, radius=0.04, length=0.2),
    "convex": ConvexMesh(position=CENTRE, quaternion=Q, vertices=BLOB),
}


@pytest.fixture
def client() -> Iterator[int]:
    cid = make_world()
    yield cid
    close_world(cid)


def _probe(client: int) -> int:
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=PROBE_RADIUS, physicsClientId=client)
    return p.createMultiBody(0.0, shape, -1, [0.0, 0.0, 0.0], physicsClientId=client)


def _pybullet_distance(client: int, probe: int, body: int, at: np.ndarray) -> float:
    p.resetBasePositionAndOrientation(probe, at.tolist(), [0, 0, 0, 1], physicsClientId=client)
    points = p.getClosestPoints(probe, body, 10.0, physicsClientId=client)
    return min(pt[8] for pt in points)


def _fcl_distance(obstacle, at: np.ndarray) -> float:
    probe = fcl.CollisionObject(fcl.Sphere(PROBE_RADIUS), fcl.Transform(np.array([1.0, 0.0, 0.0, 0.0]), at))
    return proximity(probe, obstacle).distance


def _probe_points(obstacle) -> np.ndarray:
    """Random points around the obstacle, outside it, plus points along local axes and diagonals."""
    rng = np.random.default_rng(1)
    rot = Rotation.from_quat(obstacle.quaternion)
    directions = np.array([(0, 0, 1), (1, 0, 0), (0, 1, 0), (0, 0, -1), (1, 1, 1), (1, 1, 0), (0, 1, 1)])
    directions = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    along_axes = obstacle.position + rot.apply(directions) * 0.2
    scattered = obstacle.position + rng.normal(size=(30, 3)) * 0.1
    return np.concatenate([along_axes, scattered])


@pytest.mark.parametrize("name", sorted(OBSTACLES))
def test_distance_agrees_with_fcl(client: int, name: str) -> None:
    obstacle = OBSTACLES[name]
    body = create_obstacle(client, obstacle)
    probe = _probe(client)
    checked = 0
    for at in _probe_points(obstacle):
        d_fcl = _fcl_distance(obstacle, at)
        if d_fcl <= 0.0:  # penetration depth is not what this test compares
            continue
        d_pb = _pybullet_distance(client, probe, body, at)
        assert d_pb == pytest.approx(d_fcl, abs=1e-3), (name, at)
        checked += 1
    assert checked >= 25


def _exact_distance(obstacle, at: np.ndarray) -> float:
    """Closed-form probe distance to a sphere or a capsule (segment along local z)."""
    local = Rotation.from_quat(obstacle.quaternion).inv().apply(at - obstacle.position)
    half = 0.5 * getattr(obstacle, "length", 0.0)
    nearest = np.array([0.0, 0.0, np.clip(local[2], -half, half)])
    return float(np.linalg.norm(local - nearest) - obstacle.radius - PROBE_RADIUS)


@pytest.mark.parametrize("name", ["sphere", "capsule"])
def test_round_shapes_are_exact(client: int, name: str) -> None:
    """pybullet is exact for spheres and capsules; FCL's capsule (GJK) is within 0.2 mm."""
    obstacle = OBSTACLES[name]
    body = create_obstacle(client, obstacle)
    probe = _probe(client)
    for at in _probe_points(obstacle):
        exact = _exact_distance(obstacle, at)
        if exact > 0:
            assert _pybullet_distance(client, probe, body, at) == pytest.approx(exact, abs=5e-5)
            assert _fcl_distance(obstacle, at) == pytest.approx(exact, abs=2e-4)


def test_capsule_length_is_the_segment(client: int) -> None:
    """A point on the axis ``length/2 + radius + d`` from the centre is ``d`` from the capsule."""
    capsule = Capsule(position=(0.0, 0.0, 0.0), radius=0.03, length=0.2)
    body = create_obstacle(client, capsule)
    probe = _probe(client)
    gap = 0.02
    at = np.array([0.0, 0.0, 0.1 + 0.03 + gap + PROBE_RADIUS])
    assert _pybullet_distance(client, probe, body, at) == pytest.approx(gap, abs=5e-5)
    assert _fcl_distance(capsule, at) == pytest.approx(gap, abs=1e-6)


def test_faces_of_box_cylinder_and_convex_are_exact(client: int) -> None:
    probe = _probe(client)
    rot = Rotation.from_quat(Q)
    box = OBSTACLES["box"]
    body = create_obstacle(client, box)
    for axis, he in enumerate(box.half_extents):
        at = CENTRE + rot.apply(np.eye(3)[axis]) * (he + 0.03)
        assert _pybullet_distance(client, probe, body, at) == pytest.approx(_fcl_distance(box, at), abs=5e-5)
    cyl = OBSTACLES["cylinder"]
    body = create_obstacle(client, cyl)
    for direction, extent in (((0, 0, 1), 0.1), ((1, 0, 0), 0.04)):
        at = CENTRE + rot.apply(direction) * (extent + 0.03)
        assert _pybullet_distance(client, probe, body, at) == pytest.approx(_fcl_distance(cyl, at), abs=5e-5)
    cube = ConvexMesh(
        position=CENTRE, quaternion=Q, vertices=np.array(np.meshgrid(*[[-0.04, 0.04]] * 3)).reshape(3, -1).T
    )
    body = create_obstacle(client, cube)
    at = CENTRE + rot.apply([0.0, 0.0, 0.07])
    assert _pybullet_distance(client, probe, body, at) == pytest.approx(0.03 - PROBE_RADIUS, abs=5e-5)


def test_shrink_convex_moves_faces_inwards() -> None:
    cube = np.array(np.meshgrid(*[[-0.05, 0.05]] * 3)).reshape(3, -1).T
    shrunk = shrink_convex(cube, CONVEX_MARGIN)
    np.testing.assert_allclose(np.sort(np.unique(np.abs(shrunk))), [0.05 - CONVEX_MARGIN], atol=1e-12)
    tiny = cube * 0.001  # thinner than twice the margin: left as it is
    np.testing.assert_allclose(np.abs(shrink_convex(tiny, CONVEX_MARGIN)), 5e-5)


def test_gripper_box_distance_agrees_with_fcl(client: int) -> None:
    """The controller's gripper shape at a gripper's pose: pybullet and FCL see the same box.

    Both pybullet boxes have edges and corners rounded by the 1 mm margin, so near an edge or a
    corner of each the distance can be up to 2 x 0.73 mm longer than FCL's: 1.5 mm tolerance.
    """
    shape = GripperShape()
    gripper = Gripper(client, (0.0, 0.0, 0.0), shape=shape)
    box = OBSTACLES["box"]
    body = create_obstacle(client, box)
    obj = shape.fcl_object()
    for at in ([0.1, 0.05, 0.3], [0.2, 0.2, 0.45], [0.0, 0.3, 0.3]):
        pose = np.array([*at, *Rotation.from_euler("xyz", [0.4, 0.1, -0.3]).as_quat()])
        gripper.set_pose(pose)
        qx, qy, qz, qw = pose[3:]
        obj.setTransform(fcl.Transform(np.array([qw, qx, qy, qz]), pose[:3]))
        d_fcl = proximity(obj, box).distance
        d_pb = min(pt[8] for pt in p.getClosestPoints(gripper.body_id, body, 10.0, physicsClientId=client))
        assert d_fcl > 0
        assert d_pb == pytest.approx(d_fcl, abs=1.5e-3)
        assert d_pb >= d_fcl - 5e-5  # the margin only ever rounds corners inwards


def test_obstacle_is_static_and_unknown_types_are_refused(client: int) -> None:
    body = create_obstacle(client, OBSTACLES["box"])
    assert p.getDynamicsInfo(body, -1, physicsClientId=client)[0] == 0.0
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    np.testing.assert_allclose(pos, CENTRE, atol=1e-12)
    assert abs(abs(float(np.dot(orn, Q))) - 1.0) < 1e-9
    with pytest.raises(TypeError, match="obstacle"):
        create_obstacle(client, object())


def test_cloth_passes_through_unless_contact_is_on() -> None:
    spec = ClothSpec(n=15)
    sphere = Sphere(position=(0.0, 0.04, 0.75), radius=0.05)  # 1 cm into the hanging cloth

    def hang(contact: bool) -> np.ndarray:
        cid = make_world(dt=DEFAULT_DT, substeps=required_substeps(spec, DEFAULT_DT))
        try:
            cloth = make_cloth(cid, spec)
            for node in cloth.corner_nodes.values():
                Gripper(cid, cloth.rest_points[node]).grasp(cloth)
            create_obstacle(cid, sphere, cloth=cloth, cloth_contact=contact)
            for _ in range(int(1.0 / DEFAULT_DT)):
                p.stepSimulation(physicsClientId=cid)
            return cloth.positions()
        finally:
            close_world(cid)

    free, touching = hang(False), hang(True)
    assert np.abs(free[:, 1]).max() < 1e-9  # no contact: the cloth stays in its plane
    assert np.all(np.isfinite(touching))
    gap = np.linalg.norm(touching - sphere.position, axis=1) - sphere.radius
    assert gap.min() > -1e-3  # contact: pushed out of the sphere
    assert touching[:, 1].min() < -0.005
