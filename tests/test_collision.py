"""Collision geometry: FCL proximity against analytic distances, equation (2), gamma, the push."""

from __future__ import annotations

import fcl
import numpy as np
import pytest
from scipy.optimize import minimize, minimize_scalar
from scipy.spatial.transform import Rotation

import dr_qp

from .conftest import make_grid, poses_at

HALF = np.array([0.015, 0.015, 0.005])  # the default GripperShape half extents, m
ORIENTATIONS = 40  # seeded random configurations per case
SHAPES = ["box", "sphere", "cylinder", "capsule"]

# Largest |FCL distance - exact distance| (m) per obstacle shape.  Measured over the seeded
# configurations of the two tests below (structured analytic cases, separated and penetrating,
# and generic random poses against a convex minimisation of the exact point-to-shape distance):
#   box      1e-15   (box-box is exact)
#   sphere   1.3e-4  (GJK stops early when the nearest gripper feature is a vertex; EPA depth 1e-5)
#   capsule  8.3e-5  (same; EPA depth 2e-7)
#   cylinder 3.4e-6  here, but 2.2e-4 over 60 other random poses (GJK near the rim)
# FCL's errors are all on the far side (it reports the gripper farther away than it is).
DISTANCE_TOL = {
    "box": 1e-9,
    "sphere": 5e-4,
    "capsule": 5e-4,
    "cylinder": 2e-3,
}
# Largest angle (rad) between FCL's push normal and the exact one, measured: box 5e-7 (round-off
# of the finite-difference gradient), sphere 0.059, capsule 0.032, cylinder 0.009.
NORMAL_TOL = {"box": 1e-4, "sphere": 0.2, "capsule": 0.15, "cylinder": 0.1}


def _gripper(position, rotation: Rotation):
    obj = dr_qp.GripperShape().fcl_object()
    x, y, z, w = rotation.as_quat()
    obj.setTransform(fcl.Transform(np.array([w, x, y, z]), np.asarray(position, dtype=float)))  # fcl: (w, x, y, z)
    return obj


def _box_vertices(position, rotation: Rotation):
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * HALF
    return position + rotation.apply(corners)


def _point_box_distance(point, position, rotation: Rotation):
    """Distance from a point to the gripper box and the nearest box point (world)."""
    local = rotation.inv().apply(point - position)
    nearest = np.clip(local, -HALF, HALF)
    return float(np.linalg.norm(local - nearest)), position + rotation.apply(nearest)


def _rect_distance_2d(centre, yaw, point):
    """Distance in the plane from ``point`` to the rectangle of half sides HALF[:2] at ``centre``, ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    rel = np.asarray(point) - centre
    local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
    return float(np.linalg.norm(local - np.clip(local, -HALF[:2], HALF[:2])))


def _axis_box_distance(position, rotation: Rotation):
    """Distance from the z axis to the gripper box: the line-to-convex-set distance is convex in
    the line parameter t, so a bounded scalar minimisation gives it to round-off.
    """
    res = minimize_scalar(
        lambda t: _point_box_distance(np.array([0.0, 0.0, t]), position, rotation)[0],
        bounds=(position[2] - 0.1, position[2] + 0.1),
        method="bounded",
        options={"xatol": 1e-12},
    )
    return float(res.fun)


def _angle(a, b):
    return float(np.arccos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)))


def _cases(shape, seed):
    """(obstacle, gripper position, gripper rotation, analytic distance, analytic normal) cases.

    Each case is built in the obstacle's frame and then moved by a random obstacle pose, so the
    quaternion conventions at the FCL boundary are exercised too.
    """
    rng = np.random.default_rng(seed)
    out = []
    for k in range(ORIENTATIONS):
        obs_rot = Rotation.random(random_state=rng)
        obs_pos = rng.uniform(-0.5, 0.5, 3)
        penetrate = k % 4 == 3
        gap = -rng.uniform(0.001, 0.003) if penetrate else rng.uniform(0.0005, 0.03)
        if shape == "box":
            he = np.array([0.1, 0.08, 0.05])
            ob = dr_qp.Box(position=obs_pos, quaternion=obs_rot.as_quat(), half_extents=he)
            yaw = rng.uniform(-np.pi, np.pi)
            axis = k % 3
            local_rot = Rotation.from_euler("z", yaw)
            if axis == 2:  # above the top face, footprint inside it
                centre = np.array([*rng.uniform(-0.05, 0.05, 2), he[2] + HALF[2] + gap])
                normal = np.array([0.0, 0.0, 1.0])
            else:  # beside a side face, lying flat on its side: rotate the gripper's z onto x or y
                local_rot = Rotation.from_euler("x", yaw) * Rotation.from_euler("y", np.pi / 2)
                if axis == 1:
                    local_rot = Rotation.from_euler("y", yaw) * Rotation.from_euler("x", np.pi / 2)
                centre = rng.uniform(-0.02, 0.02, 3)
                centre[axis] = he[axis] + HALF[2] + gap
                normal = np.eye(3)[axis]
            distance = gap
        elif shape == "sphere":
            radius = 0.03
            ob = dr_qp.Sphere(position=obs_pos, quaternion=obs_rot.as_quat(), radius=radius)
            local_rot = Rotation.random(random_state=rng)
            if penetrate:  # flat, sunk into the top of the sphere
                local_rot = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
                centre = np.array([0.0, 0.0, radius + HALF[2] + gap])
                distance, normal = gap, np.array([0.0, 0.0, 1.0])
            else:
                direction = rng.normal(size=3)
                direction /= np.linalg.norm(direction)
                centre = direction * rng.uniform(0.04, 0.08)
                distance, nearest = _point_box_distance(np.zeros(3), centre, local_rot)
                distance -= radius
                normal = nearest
        elif shape in ("cylinder", "capsule"):
            radius, length = 0.04, 0.2
            cls = dr_qp.Cylinder if shape == "cylinder" else dr_qp.Capsule
            ob = cls(position=obs_pos, quaternion=obs_rot.as_quat(), radius=radius, length=length)
            top = length / 2 + (radius if shape == "capsule" else 0.0)
            if k % 4 in (0, 3):  # above the top, any orientation (3: penetrating, flat)
                local_rot = Rotation.random(random_state=rng)
                if penetrate:
                    local_rot = Rotation.from_euler("z", rng.uniform(-np.pi, np.pi))
                verts = _box_vertices(np.zeros(3), local_rot)
                lift = top - verts[:, 2].min() + gap
                centre = np.array([*rng.uniform(-0.005, 0.005, 2), lift])
                if shape == "cylinder" or penetrate:
                    distance, normal = gap, np.array([0.0, 0.0, 1.0])
                    if shape == "capsule":
                        centre[:2] = 0.0  # flat on the dome's apex
                else:  # the dome: nearest to its centre point (0, 0, length / 2)
                    distance, nearest = _point_box_distance(np.array([0, 0, length / 2]), centre, local_rot)
                    distance -= radius
                    normal = nearest - [0, 0, length / 2]
            elif k % 4 == 1:  # beside the curved side, any orientation
                local_rot = Rotation.random(random_state=rng)
                direction = rng.uniform(-np.pi, np.pi)
                u = np.array([np.cos(direction), np.sin(direction), 0.0])
                centre = (radius + 0.0 + rng.uniform(0.022, 0.05)) * u + [0.0, 0.0, rng.uniform(-0.05, 0.05)]
                distance = _axis_box_distance(centre, local_rot) - radius
                normal = None
            else:  # beside the curved side, rotated about the axis only (z ranges overlap)
                yaw = rng.uniform(-np.pi, np.pi)
                local_rot = Rotation.from_euler("z", yaw)
                direction = rng.uniform(-np.pi, np.pi)
                u = np.array([np.cos(direction), np.sin(direction), 0.0])
                # push the rectangle out along u until its 2-D distance to the axis is radius + gap
                lo, hi = 0.0, 1.0
                for _ in range(100):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if _rect_distance_2d(mid * u[:2], yaw, np.zeros(2)) < radius + gap else (lo, mid)
                centre = np.array([*(hi * u[:2]), rng.uniform(-0.05, 0.05)])
                distance = _rect_distance_2d(centre[:2], yaw, np.zeros(2)) - radius
                normal = None  # checked against the radial direction below
        else:
            raise ValueError(shape)
        world_centre = obs_pos + obs_rot.apply(centre)
        world_rot = obs_rot * local_rot
        world_normal = None if normal is None else obs_rot.apply(normal)
        out.append((ob, world_centre, world_rot, distance, world_normal, obs_rot, obs_pos))
    return out


@pytest.mark.parametrize("shape", SHAPES)
def test_proximity_matches_analytic_distance(shape):
    worst_d = worst_pen = worst_n = 0.0
    n_pen = 0
    for ob, centre, rot, distance, normal, obs_rot, obs_pos in _cases(shape, seed=SHAPES.index(shape)):
        prox = dr_qp.proximity(_gripper(centre, rot), ob)
        err = abs(prox.distance - distance)
        if distance < 0:
            n_pen += 1
            assert prox.distance < 0
            worst_pen = max(worst_pen, err)
        else:
            worst_d = max(worst_d, err)
        if normal is None:  # beside the curved side: the normal is radial and horizontal
            local = obs_rot.inv().apply(prox.normal)
            radial = obs_rot.inv().apply(prox.point_on_gripper - obs_pos)
            radial[2] = 0.0
            worst_n = max(worst_n, _angle(local, radial))
        else:
            worst_n = max(worst_n, _angle(prox.normal, normal))
        assert np.isclose(np.linalg.norm(prox.normal), 1.0)
        # moving the gripper a little along the normal opens the gap
        step = 1e-3 * prox.normal
        assert dr_qp.proximity(_gripper(centre + step, rot), ob).distance > prox.distance
    assert n_pen >= ORIENTATIONS // 5
    tol = DISTANCE_TOL[shape]
    assert worst_d <= tol, f"{shape}: largest distance error {worst_d:.3g} m"
    assert worst_pen <= tol, f"{shape}: largest penetration error {worst_pen:.3g} m"
    assert worst_n <= NORMAL_TOL[shape], f"{shape}: largest normal error {worst_n:.3g} rad"


def _shape_distance(ob):
    """Exact distance (m) from a point in the obstacle's frame to the (solid) obstacle, outside it."""
    if isinstance(ob, dr_qp.Box):
        return lambda p: float(np.linalg.norm(p - np.clip(p, -ob.half_extents, ob.half_extents)))
    if isinstance(ob, dr_qp.Sphere):
        return lambda p: float(np.linalg.norm(p)) - ob.radius
    if isinstance(ob, dr_qp.Cylinder):
        return lambda p: float(
            np.hypot(max(np.hypot(p[0], p[1]) - ob.radius, 0.0), max(abs(p[2]) - ob.length / 2, 0.0))
        )
    if isinstance(ob, dr_qp.Capsule):
        return lambda p: float(np.linalg.norm(p - [0.0, 0.0, np.clip(p[2], -ob.length / 2, ob.length / 2)])) - ob.radius
    raise TypeError(ob)


def _reference_distance(ob, centre_local, rot_local, rng):
    """min over the gripper box of the exact point-to-obstacle distance: a convex function
    minimised over box coordinates (L-BFGS-B from the centre and from a random start).

    Returns the distance and the nearest gripper point (obstacle frame).
    """
    f = _shape_distance(ob)
    runs = [
        minimize(
            lambda y: f(centre_local + rot_local.apply(y)),
            x0,
            method="L-BFGS-B",
            bounds=list(zip(-HALF, HALF)),
            options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 500},
        )
        for x0 in (np.zeros(3), rng.uniform(-HALF, HALF))
    ]
    best = min(runs, key=lambda r: r.fun)
    return float(best.fun), centre_local + rot_local.apply(best.x)


@pytest.mark.parametrize("shape", SHAPES)
def test_proximity_at_generic_poses(shape):
    """Random obstacle and gripper orientations, gaps of 1 to 20 mm in a random direction."""
    rng = np.random.default_rng(100 + SHAPES.index(shape))
    make = {
        "box": lambda **kw: dr_qp.Box(half_extents=[0.1, 0.08, 0.05], **kw),
        "sphere": lambda **kw: dr_qp.Sphere(radius=0.03, **kw),
        "cylinder": lambda **kw: dr_qp.Cylinder(radius=0.04, length=0.2, **kw),
        "capsule": lambda **kw: dr_qp.Capsule(radius=0.04, length=0.2, **kw),
    }[shape]
    bounding = float(np.linalg.norm(HALF))
    worst_d = worst_n = 0.0
    for _ in range(ORIENTATIONS):
        obs_rot, obs_pos = Rotation.random(random_state=rng), rng.uniform(-0.5, 0.5, 3)
        ob = make(position=obs_pos, quaternion=obs_rot.as_quat())
        f = _shape_distance(ob)
        rot_local = Rotation.random(random_state=rng)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        clearance = bounding + rng.uniform(0.001, 0.02)  # the gripper cannot touch the obstacle
        lo, hi = 0.0, 1.0
        for _ in range(80):  # the point along u at that distance from the obstacle
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if f(mid * u) < clearance else (lo, mid)
        centre_local = hi * u
        distance, nearest = _reference_distance(ob, centre_local, rot_local, rng)
        centre, rot = obs_pos + obs_rot.apply(centre_local), obs_rot * rot_local
        prox = dr_qp.proximity(_gripper(centre, rot), ob)
        worst_d = max(worst_d, abs(prox.distance - distance))
        # the exact normal is the gradient of the point distance at the nearest gripper point
        h = 1e-7
        grad = np.array([f(nearest + h * e) - f(nearest - h * e) for e in np.eye(3)]) / (2 * h)
        worst_n = max(worst_n, _angle(obs_rot.inv().apply(prox.normal), grad))
    tol = DISTANCE_TOL[shape]
    assert worst_d <= tol, f"{shape}: largest distance error {worst_d:.3g} m"
    assert worst_n <= NORMAL_TOL[shape], f"{shape}: largest normal error {worst_n:.3g} rad"


def test_obstacle_set_query_sorts_culls_and_indexes():
    rot = Rotation.identity()
    centre = np.array([0.0, 0.0, 0.0])
    obstacles = [
        dr_qp.Sphere(position=[0.0, 0.0, 0.005 + 0.03 + 0.02], radius=0.02),  # 30 mm above
        dr_qp.Box(position=[0.0, 0.0, -0.005 - 0.01 - 0.05], half_extents=[0.2, 0.2, 0.05]),  # 10 mm below
        dr_qp.Sphere(position=[0.015 + 0.5 + 0.1, 0.0, 0.0], radius=0.1),  # 500 mm away
        dr_qp.Capsule(position=[-0.015 - 0.02 - 0.01, 0.0, 0.0], radius=0.01, length=0.05),  # 20 mm to -x
    ]
    oset = dr_qp.ObstacleSet(obstacles)
    assert len(oset) == 4
    grip = _gripper(centre, rot)
    radius = float(np.linalg.norm(HALF))
    found = oset.query(grip, centre, radius)
    assert [p.obstacle for p in found] == [1, 3, 0, 2]
    np.testing.assert_allclose([p.distance for p in found], [0.01, 0.02, 0.03, 0.5], atol=DISTANCE_TOL["sphere"])
    np.testing.assert_allclose(found[0].normal, [0.0, 0.0, 1.0], atol=1e-9)  # away from the box below
    np.testing.assert_allclose(found[1].normal, [1.0, 0.0, 0.0], atol=1e-3)
    near = oset.query(grip, centre, radius, max_distance=0.025)
    assert [p.obstacle for p in near] == [1, 3]
    assert 2 not in oset.candidates(centre, radius, 0.05)
    assert oset.nearest(grip) == pytest.approx(0.01, abs=1e-9)
    assert dr_qp.ObstacleSet(()).query(grip, centre, radius) == []
    assert dr_qp.ObstacleSet(()).nearest(grip) == np.inf


def test_obstacle_set_rejects_non_obstacles():
    with pytest.raises(dr_qp.InvalidInputError, match=r"obstacles\[1\]"):
        dr_qp.ObstacleSet([dr_qp.Sphere(), "a sphere"])


def test_controller_reports_obstacle_distance_per_gripper():
    rest = make_grid(6, 6)
    nodes = [[0], [35]]
    positions = rest[[0, 35]] + [0.0, 0.0, 0.005]
    sphere = dr_qp.Sphere(position=positions[1] + [0.0, 0.0, 0.005 + 0.004 + 0.02], radius=0.02)
    cmd = dr_qp.Controller(rest, nodes).step(rest, poses_at(positions), np.zeros((36, 3)), obstacles=[sphere])
    assert cmd.obstacle_distance[0] == np.inf and cmd.gamma[0] == 0.0
    assert cmd.obstacle_distance[1] == pytest.approx(0.004, abs=DISTANCE_TOL["sphere"])
    assert cmd.gamma[1] == 1.0  # 4 mm is inside d_min = 5 mm


# -- equation (2) -------------------------------------------------------------------------------


def test_collision_gamma_values():
    beta, dmin = 1000.0, 0.005
    assert dr_qp.collision_gamma(dmin, beta, dmin) == 1.0
    for d in (0.0, 0.004, -0.01):  # at and below d_min, and penetrating
        assert dr_qp.collision_gamma(d, beta, dmin) == 1.0
    for d in (0.006, 0.01, 0.02):
        assert dr_qp.collision_gamma(d, beta, dmin) == pytest.approx(np.exp(-beta * (d - dmin)), rel=1e-14)
    assert dr_qp.collision_gamma(0.006, 200.0, dmin) == pytest.approx(np.exp(-0.2), rel=1e-14)
    assert dr_qp.collision_gamma(np.inf, beta, dmin) == 0.0
    assert dr_qp.collision_gamma(0.006, 0.0, dmin) == 1.0  # beta 0: always fully avoiding
    g = [dr_qp.collision_gamma(d, beta, dmin) for d in np.linspace(0.005, 0.05, 50)]
    assert np.all(np.diff(g) < 0) and 0 < g[-1] < 1e-19


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"distance": np.nan}, "distance"),
        ({"beta": -1.0}, "beta"),
        ({"min_distance": np.inf}, "min_distance"),
    ],
)
def test_collision_gamma_rejects_bad_values(kwargs, name):
    args = {"distance": 0.01, "beta": 1000.0, "min_distance": 0.005} | kwargs
    with pytest.raises(dr_qp.InvalidInputError, match=name) as info:
        dr_qp.collision_gamma(**args)
    assert info.value.argument == name


def _eq2_case(seed):
    rng = np.random.default_rng(seed)
    qdot = rng.normal(size=6)
    point, origin = rng.normal(size=3) * 0.02, rng.normal(size=3) * 0.02
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    return qdot, dr_qp.point_jacobian(point, origin), 0.2 * normal


@pytest.mark.parametrize("seed", range(5))
def test_avoid_obstacle_gamma_zero_and_one(seed):
    qdot, jp, push = _eq2_case(seed)
    np.testing.assert_array_equal(dr_qp.avoid_obstacle(qdot, jp, push, 0.0), qdot)
    full = dr_qp.avoid_obstacle(qdot, jp, push, 1.0)
    np.testing.assert_allclose(jp @ full, push, atol=1e-14)
    # the smallest change of the twist that does it: the change lies in the row space of J_p
    change = full - qdot
    np.testing.assert_allclose(change, np.linalg.pinv(jp) @ (push - jp @ qdot), atol=1e-14)
    null = np.eye(6) - np.linalg.pinv(jp) @ jp
    np.testing.assert_allclose(null @ full, null @ qdot, atol=1e-14)
    # in between: the linear blend
    half = dr_qp.avoid_obstacle(qdot, jp, push, 0.3)
    np.testing.assert_allclose(half, 0.3 * full + 0.7 * qdot, atol=1e-14)


def test_avoid_obstacle_rejects_gamma_outside_unit_interval():
    qdot, jp, push = _eq2_case(0)
    for gamma in (-0.1, 1.5):
        with pytest.raises(dr_qp.InvalidInputError, match="gamma"):
            dr_qp.avoid_obstacle(qdot, jp, push, gamma)
    with pytest.raises(dr_qp.InvalidInputError, match=r"point_jac: expected an array of shape \(3, 6\)"):
        dr_qp.avoid_obstacle(qdot, jp[:, :5], push, 0.5)


@pytest.mark.parametrize("mode, formulation", [("pinv", "paper"), ("qp", "paper"), ("qp", "constrained")])
@pytest.mark.parametrize("gap", [0.003, 0.007], ids=["inside-dmin", "outside-dmin"])
def test_obstacle_pushes_gripper_away(mode, formulation, gap):
    """A box just below gripper 1 and a task that drives the cloth down into it.

    Equation (2) and the damper row act on the gripper's point nearest to the obstacle (FCL's
    witness point p) along the normal n: n^T J_p q is what must rise.
    """
    rest = make_grid(6, 6)
    nodes = [[0], [35]]
    positions = rest[[0, 35]] + [0.0, 0.0, 0.005]
    top = positions[1, 2] - 0.005 - gap
    box = dr_qp.Box(position=[positions[1, 0], positions[1, 1], top - 0.05], half_extents=[0.05, 0.05, 0.05])
    velocity = np.tile([0.0, 0.0, -0.05], (36, 1))
    ctrl = dr_qp.Controller(rest, nodes, mode=mode, formulation=formulation)
    free = ctrl.step(rest, poses_at(positions), velocity)
    cmd = ctrl.step(rest, poses_at(positions), velocity, obstacles=[box])
    assert cmd.obstacle_distance[1] == pytest.approx(gap, abs=1e-9)
    gamma = min(1.0, np.exp(-1000 * (gap - 0.005)))
    assert cmd.gamma[1] == pytest.approx(gamma)
    prox = dr_qp.proximity(_gripper(positions[1], Rotation.identity()), box)
    np.testing.assert_allclose(prox.normal, [0.0, 0.0, 1.0], atol=1e-12)  # out of the box
    jp = dr_qp.point_jacobian(prox.point_on_gripper, positions[1])
    before, after = prox.normal @ jp @ free.twists[1], prox.normal @ jp @ cmd.twists[1]
    assert before < -0.003  # without the obstacle the gripper goes down
    assert after > before + 0.003
    if formulation == "constrained":  # the damper: approach at most (d - d_min) / T
        assert after >= -(gap - 0.005) / 0.1 - 1e-7
        assert "collision[1,0]" in cmd.active_rows
    else:  # equation (2): gamma * push speed + (1 - gamma) * before, then the clamp's scaling
        expected = gamma * 0.2 + (1 - gamma) * before
        if cmd.clamped[1]:
            assert 0.0 < after / expected < 1.0
        else:
            assert after == pytest.approx(expected, abs=1e-6)
        if gamma == 1.0:
            assert after > 0.0
    assert np.all(cmd.gamma[0] == 0.0)


def test_gamma_is_defined_for_beta_zero_and_has_no_jump_at_the_influence_distance() -> None:
    assert dr_qp.collision_gamma(float("inf"), 0.0, 0.005) == 0.0  # was NaN
    assert dr_qp.collision_gamma(0.3, 0.0, 0.005) == 1.0  # no decay: 1 wherever there is an obstacle
    cfg = dr_qp.ControllerConfig()
    reach = cfg.influence_distance()
    # gamma has faded to 1e-6 by then, and the collision row allows the full speed there
    assert dr_qp.collision_gamma(reach, cfg.beta, cfg.min_distance) <= 1e-6
    assert (reach - cfg.min_distance) / cfg.collision_horizon >= cfg.max_speed - 1e-12
    # a small beta reaches further: no jump from 0.4 to 0 at a fixed 5 cm
    soft = dr_qp.ControllerConfig(beta=20.0)
    assert dr_qp.collision_gamma(soft.influence_distance(), 20.0, 0.005) == pytest.approx(1e-6)
    assert dr_qp.ControllerConfig(beta=0.0).influence_distance() == float("inf")
    assert dr_qp.ControllerConfig(collision_influence=0.05).influence_distance() == 0.05
    with pytest.raises(dr_qp.InvalidInputError, match="collision_influence"):
        dr_qp.ControllerConfig(collision_influence=-1.0)
    # the tick's gamma is the same kernel: no NaN with beta = 0 and no obstacle near
    rest = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.1, 0.0, 0.0]])
    cmd = dr_qp.Controller(rest, [[0]], beta=0.0).step(rest, [[0, 0, 0, 0, 0, 0, 1]], np.zeros((3, 3)))
    assert np.all(np.isfinite(cmd.gamma)) and np.all(cmd.gamma == 0.0)
