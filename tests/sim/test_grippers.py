"""Grippers: pose, twist integration, speed-limited motion, grasp, release, re-grasp, filtering."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest
from dr_qp_sim.cloth import Cloth, ClothSpec, make_cloth, required_substeps
from dr_qp_sim.grippers import (
    AUTONOMOUS_RGBA,
    DEFAULT_HALF_EXTENTS,
    FACING_CLOTH,
    USER_RGBA,
    Gripper,
    move_towards,
)
from dr_qp_sim.world import DEFAULT_DT, close_world, make_world
from scipy.spatial.transform import Rotation

DT = DEFAULT_DT
SPEC = ClothSpec(n=15)


@pytest.fixture
def client() -> Iterator[int]:
    cid = make_world(dt=DT, substeps=required_substeps(SPEC, DT))
    yield cid
    close_world(cid)


@pytest.fixture
def cloth(client: int) -> Cloth:
    return make_cloth(client, SPEC)


def _step(client: int, k: int = 1) -> None:
    for _ in range(k):
        p.stepSimulation(physicsClientId=client)


def _constraint_ids(client: int) -> set[int]:
    count = p.getNumConstraints(physicsClientId=client)
    return {p.getConstraintUniqueId(i, physicsClientId=client) for i in range(count)}


def _hang(client: int, cloth: Cloth) -> dict[str, Gripper]:
    grippers = {}
    for name, node in cloth.corner_nodes.items():
        role = "user" if name.endswith("left") else "autonomous"
        g = Gripper(client, cloth.rest_points[node], role=role, name=name)
        g.grasp(cloth)
        grippers[name] = g
    return grippers


# ----------------------------------------------------------------------------- pose and twist


def test_pose_round_trip_and_default_orientation(client: int) -> None:
    g = Gripper(client, (0.1, 0.2, 0.3))
    np.testing.assert_allclose(g.pose, [0.1, 0.2, 0.3, *FACING_CLOTH])
    # the thin local z side points along world y, normal to the cloth
    np.testing.assert_allclose(np.abs(g.rotation.apply([0.0, 0.0, 1.0])), [0, 1, 0], atol=1e-12)
    pose = np.array([0.3, -0.1, 0.7, *Rotation.from_euler("xyz", [0.2, -0.4, 1.0]).as_quat()])
    g.set_pose(pose)
    np.testing.assert_allclose(g.pose, pose, atol=1e-12)
    np.testing.assert_allclose(g.simulator_pose(), pose, atol=1e-7)


def test_pure_rotation_about_z_integrates_to_the_angle(client: int) -> None:
    g = Gripper(client, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    steps = int(round(1.0 / DT))
    for _ in range(steps):
        g.apply_twist([0, 0, 0, 0, 0, 0.5], DT)
    rotvec = g.rotation.as_rotvec()
    np.testing.assert_allclose(rotvec, [0.0, 0.0, 0.5], atol=1e-9)
    np.testing.assert_allclose(g.position, [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(g.simulator_pose()[3:], Rotation.from_rotvec([0, 0, 0.5]).as_quat(), atol=1e-7)


def test_twist_is_in_the_world_frame(client: int) -> None:
    g = Gripper(client, (0.0, 0.0, 1.0))  # turned by FACING_CLOTH: local and world axes differ
    start = g.rotation
    g.apply_twist([0.1, -0.2, 0.3, 0.0, 0.0, 0.4], 0.5)
    np.testing.assert_allclose(g.position, [0.05, -0.1, 1.15], atol=1e-12)
    expected = Rotation.from_rotvec([0, 0, 0.2]) * start  # world-frame rotation applied on the left
    assert (g.rotation * expected.inv()).magnitude() < 1e-9


def test_bad_twist_is_refused(client: int) -> None:
    g = Gripper(client, (0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="twist"):
        g.apply_twist([0.0, 0.0, 1.0], DT)
    with pytest.raises(ValueError, match="twist"):
        g.apply_twist([0.0, 0.0, np.nan, 0, 0, 0], DT)


def test_move_towards_is_speed_limited_and_arrives(client: int) -> None:
    g = Gripper(client, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    target = np.array([0.1, 0.05, 0.9, *Rotation.from_rotvec([0.0, 0.0, 0.3]).as_quat()])
    speed, turn = 0.2, 1.0
    prev, reached, steps = g.pose, False, 0
    while not reached:
        reached = move_towards(g, target, speed, DT, max_angular_speed=turn)
        now = g.pose
        assert np.linalg.norm(now[:3] - prev[:3]) <= speed * DT + 1e-12
        dq = Rotation.from_quat(now[3:]) * Rotation.from_quat(prev[3:]).inv()
        assert dq.magnitude() <= turn * DT + 1e-9
        prev, steps = now, steps + 1
        assert steps < 1000
    np.testing.assert_allclose(g.position, target[:3], atol=1e-9)
    assert (g.rotation * Rotation.from_quat(target[3:]).inv()).magnitude() < 1e-9
    assert steps >= int(np.linalg.norm(target[:3] - [0, 0, 1]) / (speed * DT))  # no one-step jump


def test_shape_and_colours(client: int) -> None:
    from dr_qp.collision import GripperShape

    shape = GripperShape(half_extents=(0.02, 0.01, 0.004))
    g = Gripper(client, (0, 0, 1), shape=shape, role="user")
    data = p.getCollisionShapeData(g.body_id, -1, physicsClientId=client)[0]
    np.testing.assert_allclose(np.array(data[3]) / 2.0, shape.half_extents, atol=1e-9)  # full sides
    vis = p.getVisualShapeData(g.body_id, physicsClientId=client)[0]
    np.testing.assert_allclose(vis[7], USER_RGBA)
    auto = Gripper(client, (0, 0, 1))
    np.testing.assert_allclose(auto.half_extents, DEFAULT_HALF_EXTENTS)
    auto_rgba = p.getVisualShapeData(auto.body_id, physicsClientId=client)[0][7]
    np.testing.assert_allclose(auto_rgba, AUTONOMOUS_RGBA)
    assert AUTONOMOUS_RGBA[2] > max(AUTONOMOUS_RGBA[:2])  # blue
    assert len(set(USER_RGBA[:3])) == 1  # grey
    with pytest.raises(ValueError, match="role"):
        Gripper(client, (0, 0, 1), role="robot")


# ----------------------------------------------------------------------------- grasping


def test_grasp_takes_the_nodes_within_the_radius(client: int, cloth: Cloth) -> None:
    corner = cloth.corner_nodes["top_left"]
    g = Gripper(client, cloth.rest_points[corner])
    n = cloth.n
    nodes = g.grasp(cloth, radius=1.01 * cloth.spec.spacing)
    assert sorted(nodes.tolist()) == [0, 1, n]
    assert len(g.anchor_ids) == 3 and g.is_grasping
    np.testing.assert_array_equal(g.grasped_nodes, nodes)
    with pytest.raises(ValueError, match="radius"):
        Gripper(client, (0.0, 0.5, 0.0)).grasp(cloth, radius=0.01)


def test_grasped_node_follows_the_gripper(client: int, cloth: Cloth) -> None:
    node = (cloth.n // 2) * cloth.n + cloth.n // 2  # the centre node: nothing else holds the cloth
    g = Gripper(client, cloth.rest_points[node])
    g.grasp(cloth, nodes=[node])
    local = g.rotation.inv().apply(cloth.positions()[node] - g.position)  # frozen in the gripper frame
    target = g.position + np.array([0.06, -0.04, 0.05])
    worst = 0.0
    for _ in range(int(1.0 / DT)):
        move_towards(g, target, 0.2, DT)
        g.apply_twist([0, 0, 0, 0.0, 0.3, 0.2], DT)  # and turn: the frozen offset turns with it
        _step(client)
        expected = g.position + g.rotation.apply(local)
        worst = max(worst, float(np.linalg.norm(cloth.positions()[node] - expected)))
    assert worst < 1e-3


def test_grasped_node_keeps_its_offset_under_rotation(client: int, cloth: Cloth) -> None:
    node = cloth.corner_nodes["top_right"]
    g = Gripper(client, cloth.rest_points[node] + np.array([-0.01, 0.0, 0.0]))
    g.grasp(cloth, nodes=[node])
    local = g.rotation.inv().apply(cloth.positions()[node] - g.position)
    worst = 0.0
    for _ in range(int(0.5 / DT)):
        g.apply_twist([0.0, 0.0, 0.0, 0.0, 1.0, 0.0], DT)
        _step(client)
        expected = g.position + g.rotation.apply(local)
        worst = max(worst, float(np.linalg.norm(cloth.positions()[node] - expected)))
    assert worst < 1e-3


def test_release_removes_exactly_its_anchors_and_the_corner_falls(client: int, cloth: Cloth) -> None:
    before = _constraint_ids(client)
    grippers = _hang(client, cloth)
    ours = {a for g in grippers.values() for a in g.anchor_ids}
    assert _constraint_ids(client) == before | ours
    # lift the bottom-left corner 10 cm (and 3 cm out of the plane), then let it go
    bl = grippers["bottom_left"]
    lifted = bl.position + np.array([0.0, -0.03, 0.10])
    while not move_towards(bl, lifted, 0.2, DT):
        _step(client)
    _step(client, int(0.2 / DT))
    corner = cloth.corner_nodes["bottom_left"]
    z_held = cloth.positions()[corner, 2]
    assert z_held == pytest.approx(lifted[2], abs=0.02)
    released_ids = set(bl.anchor_ids)
    released = bl.release()
    assert corner in released.tolist()
    assert not bl.is_grasping and bl.anchor_ids == [] and len(bl.grasped_nodes) == 0
    # the other grippers' anchors may be re-created under new ids (see dr_qp_sim.grippers._remove_anchors)
    remaining = {a for g in grippers.values() for a in g.anchor_ids}
    assert _constraint_ids(client) == before | remaining
    assert len(remaining) == len(ours) - len(released_ids)
    assert bl.release().size == 0  # releasing twice is harmless
    _step(client, int(0.5 / DT))
    assert cloth.positions()[corner, 2] < z_held - 0.05  # the free corner falls back
    for name in ("top_left", "top_right", "bottom_right"):  # the others still hold
        g = grippers[name]
        x = cloth.positions()[g.grasped_nodes]
        assert np.max(np.linalg.norm(x - cloth.rest_points[g.grasped_nodes], axis=1)) < 1e-3


def test_regrasp_at_a_new_place(client: int, cloth: Cloth) -> None:
    grippers = _hang(client, cloth)
    _step(client, int(0.3 / DT))
    g = grippers["bottom_left"]
    old_ids = set(g.anchor_ids)
    # re-grasp further up the left edge, a single node, moving there smoothly after release
    g.release()
    target_node = (cloth.n // 2) * cloth.n
    target = cloth.positions()[target_node]
    while not move_towards(g, target, 0.2, DT):
        _step(client)
        target = cloth.positions()[target_node]
    nodes = g.grasp(cloth, radius=0.5 * cloth.spec.spacing)
    assert target_node in nodes.tolist()
    assert not (set(g.anchor_ids) & old_ids) and len(g.anchor_ids) == len(nodes)
    # grasping again without releasing first is a re-grasp: the old anchors go
    again = set(g.anchor_ids)
    g.grasp(cloth, nodes=[target_node])
    assert not (set(g.anchor_ids) & again) and len(g.anchor_ids) == 1
    assert not (_constraint_ids(client) & again)
    start = g.position
    for _ in range(int(0.3 / DT)):
        g.apply_twist([0.0, -0.1, 0.0, 0, 0, 0], DT)
        _step(client)
    assert np.linalg.norm(cloth.positions()[target_node] - (start + [0.0, -0.03, 0.0])) < 2e-3


def test_gripper_does_not_push_the_cloth(client: int) -> None:
    """A filtered gripper box inside the cloth leaves it exactly as without the box (unfiltered: 7.5 mm)."""

    def run(with_box: bool) -> np.ndarray:
        cid = make_world(dt=DT, substeps=required_substeps(SPEC, DT))
        try:
            c = make_cloth(cid, SPEC)
            _hang(cid, c)
            if with_box:
                centre = (c.n // 2) * c.n + c.n // 2
                Gripper(cid, c.rest_points[centre] + [0.0, 0.002, 0.0], cloth=c)
            _step(cid, int(0.5 / DT))
            return c.positions()
        finally:
            close_world(cid)

    np.testing.assert_allclose(run(True), run(False), atol=1e-9)


def test_release_keeps_a_node_another_gripper_also_holds(client: int, cloth: Cloth) -> None:
    """pybullet removes anchors by a stale index; releasing two grippers must not free a third's node.

    Measured with plain removeConstraint: grippers 1, 2, 3 anchor nodes in that order (3 on the
    same node as 1); after 1 and 2 release, the node held by 3 fell.  This is what happens at
    the fold's last re-grasp, where the user takes the corners the autonomous grippers hold.
    """
    n = SPEC.n
    g1 = Gripper(client, cloth.rest_points[0], cloth=cloth)
    g2 = Gripper(client, cloth.rest_points[n - 1], cloth=cloth)
    g3 = Gripper(client, cloth.rest_points[0], cloth=cloth)
    g1.grasp(cloth, nodes=[0])
    g2.grasp(cloth, nodes=[n - 1])
    g3.grasp(cloth, nodes=[0])
    g1.release()
    g2.release()
    for _ in range(240):
        g3.set_pose(np.concatenate([g3.position + [0.0, 0.0, 0.1 / 240], g3.quaternion]))
        _step(client)
    assert np.linalg.norm(cloth.positions()[0] - g3.position) < 1e-3
    assert cloth.positions()[n - 1][2] < cloth.rest_points[n - 1][2] - 0.05  # g2's corner fell
    assert len(g3.anchor_ids) == 1 and g3.is_grasping


def test_settled_cloth_does_not_fall_asleep(client: int, cloth: Cloth) -> None:
    """A cloth left still for seconds must still follow when a gripper moves again."""
    grippers = _hang(client, cloth)
    _step(client, int(4.0 / DT))  # settle long enough for Bullet's sleeping to kick in
    x0 = cloth.positions()
    bl = grippers["bottom_left"]
    target = bl.position + np.array([0.1, 0.0, 0.1])
    while not move_towards(bl, target, 0.2, DT):
        _step(client)
    _step(client, int(0.2 / DT))
    moved = np.linalg.norm(cloth.positions() - x0, axis=1)
    held = np.concatenate([g.grasped_nodes for g in grippers.values()])
    free = np.setdiff1d(np.arange(cloth.num_nodes), held)
    assert np.mean(moved[free] > 1e-4) > 0.5  # most free nodes moved with the cloth


def test_grasping_a_held_node_takes_it_from_the_other_gripper(client: int, cloth: Cloth) -> None:
    a = Gripper(client, cloth.rest_points[0], cloth=cloth)
    b = Gripper(client, cloth.rest_points[0], cloth=cloth)
    a.grasp(cloth, nodes=[0, 1])
    b.grasp(cloth, nodes=[1])
    assert a.grasped_nodes.tolist() == [0] and len(a.anchor_ids) == 1
    assert b.grasped_nodes.tolist() == [1] and len(b.anchor_ids) == 1
    assert len(_constraint_ids(client)) == 2
