"""Bad input and failing QPs: the exception type and a message that names the argument."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import qpsolvers

import dr_qp

from .conftest import make_grid, poses_at

SOLVERS = dr_qp.available_solvers()
N = 36


@pytest.fixture
def setup():
    rest = make_grid(6, 6)
    nodes = [[0, 1], [35]]
    poses = poses_at(rest[[0, 35]] + [0.0, 0.0, 0.005])
    return rest, nodes, poses, np.zeros((N, 3))


def _raises(exc_type, argument, call, *fragments):
    with pytest.raises(exc_type) as info:
        call()
    message = str(info.value)
    if argument is not None:
        assert info.value.argument == argument
        assert message.startswith(f"{argument}: expected"), message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return info.value


def test_invalid_input_error_is_a_value_error_and_a_drqp_error():
    assert issubclass(dr_qp.InvalidInputError, ValueError)
    assert issubclass(dr_qp.InvalidInputError, dr_qp.DrQPError)
    assert issubclass(dr_qp.SolverNotAvailableError, dr_qp.DrQPError)
    assert issubclass(dr_qp.NoSolutionFound, dr_qp.DrQPError)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("argument", ["points", "gripper_poses", "point_velocity", "weights"])
def test_non_finite_step_input(setup, argument, bad):
    rest, nodes, poses, velocity = setup
    args = {"points": rest.copy(), "gripper_poses": poses.copy(), "point_velocity": velocity.copy()}
    args["weights"] = np.ones(N)
    target = args[argument]
    target.flat[4] = bad
    ctrl = dr_qp.Controller(rest, nodes)
    # points: a NaN row is an unseen point; a partly NaN row or an infinite entry is refused
    got = ("infinite" if np.isinf(bad) else "partly NaN") if argument == "points" else "NaN or infinite"
    err = _raises(dr_qp.InvalidInputError, argument, lambda: ctrl.step(**args), "finite", got)
    assert isinstance(err, ValueError)
    assert "first at index" in err.got


@pytest.mark.parametrize(
    "argument, value, shape",
    [
        ("points", np.zeros((N - 1, 3)), "(36, 3)"),
        ("points", np.zeros((N, 2)), "(36, 3)"),
        ("points", np.zeros(3 * N), "(36, 3)"),
        ("gripper_poses", np.zeros((2, 6)), "(2, 7)"),
        ("gripper_poses", np.zeros((3, 7)), "(2, 7)"),
        ("point_velocity", np.zeros((N + 1, 3)), "(36, 3)"),
        ("weights", np.ones(N - 1), "(36,)"),
        ("weights", np.ones((N, 1)), "(36,)"),
    ],
)
def test_wrong_shape_names_argument_expected_shape_and_what_came(setup, argument, value, shape):
    rest, nodes, poses, velocity = setup
    args = {"points": rest, "gripper_poses": poses, "point_velocity": velocity, "weights": None, argument: value}
    ctrl = dr_qp.Controller(rest, nodes)
    _raises(
        dr_qp.InvalidInputError,
        argument,
        lambda: ctrl.step(**args),
        f"expected an array of shape {shape}",
        f"got array of shape {value.shape}",
    )


def test_other_step_values(setup):
    rest, nodes, poses, velocity = setup
    ctrl = dr_qp.Controller(rest, nodes)
    weights = np.ones(N)
    weights[3] = -0.5
    _raises(dr_qp.InvalidInputError, "weights", lambda: ctrl.step(rest, poses, velocity, weights), "non-negative")
    zero_q = poses.copy()
    zero_q[1, 3:] = 0.0
    _raises(dr_qp.InvalidInputError, "gripper_poses", lambda: ctrl.step(rest, zero_q, velocity), "quaternion", "row 1")
    _raises(dr_qp.InvalidInputError, "points", lambda: ctrl.step("cloth", poses, velocity), "numeric")
    _raises(dr_qp.InvalidInputError, "obstacles", lambda: ctrl.step(rest, poses, velocity, obstacles=3), "obstacles")
    _raises(dr_qp.InvalidInputError, "obstacles[0]", lambda: ctrl.step(rest, poses, velocity, obstacles=["box"]), "str")


@pytest.mark.parametrize(
    "nodes, argument, fragment",
    [
        ([[0, 1], [36]], "gripper_nodes[1]", "node indices in [0, 36)"),
        ([[-1], [35]], "gripper_nodes[0]", "node indices in [0, 36)"),
        ([[0, 1], []], "gripper_nodes[1]", "non-empty"),
        ([[0, 1, 1], [35]], "gripper_nodes[0]", "distinct"),
        ([[0.5], [35]], "gripper_nodes[0]", "integer"),
        ([], "gripper_nodes", "non-empty"),
        ("0, 35", "gripper_nodes", "sequence"),
    ],
)
def test_bad_gripper_nodes(nodes, argument, fragment):
    _raises(dr_qp.InvalidInputError, argument, lambda: dr_qp.Controller(make_grid(6, 6), nodes), fragment)


@pytest.mark.parametrize(
    "params, argument",
    [
        ({"k_trans": -1.0}, "k_trans"),
        ({"k_rot": -1.0}, "k_rot"),
        ({"beta": -1.0}, "beta"),
        ({"min_distance": -0.001}, "min_distance"),
        ({"max_speed": 0.0}, "max_speed"),
        ({"max_speed": np.nan}, "max_speed"),
        ({"collision_horizon": -0.1}, "collision_horizon"),
        ({"stretching_threshold": 0.9}, "stretching_threshold"),
        ({"stretch_limit": 0.5}, "stretch_limit"),
        ({"rotation": "half"}, "rotation"),
        ({"fallback": "lstsq"}, "fallback"),
        ({"solver_options": "fast"}, "solver_options"),
        ({"k_transl": 3.0}, "k_transl"),
    ],
)
def test_bad_parameters(params, argument):
    err = _raises(dr_qp.InvalidInputError, argument, lambda: dr_qp.Controller(make_grid(6, 6), [[0], [35]], **params))
    if argument not in ("rotation", "fallback", "solver_options", "k_transl"):
        assert repr(next(iter(params.values()))) in err.got


def test_bad_config_directly():
    _raises(dr_qp.InvalidInputError, "k_trans", lambda: dr_qp.ControllerConfig(k_trans=-1))
    _raises(dr_qp.InvalidInputError, "config", lambda: dr_qp.Controller(make_grid(6, 6), [[0], [35]], config={"k": 1}))


@pytest.mark.parametrize(
    "kwargs, argument",
    [({"mode": "lsq"}, "mode"), ({"formulation": "strict"}, "formulation"), ({"mode": "QP"}, "mode")],
)
def test_unknown_mode_or_formulation(kwargs, argument):
    value = next(iter(kwargs.values()))
    err = _raises(
        dr_qp.InvalidInputError, argument, lambda: dr_qp.Controller(make_grid(6, 6), [[0], [35]], **kwargs), repr(value)
    )
    choices = dr_qp.MODES if argument == "mode" else dr_qp.FORMULATIONS
    assert all(repr(c) in err.expected for c in choices)


def test_other_construction_errors():
    rest = make_grid(6, 6)
    _raises(dr_qp.InvalidInputError, "rest_points", lambda: dr_qp.Controller(rest[:1], [[0]]), "at least 2")
    _raises(dr_qp.InvalidInputError, "rest_points", lambda: dr_qp.Controller(rest[:, :2], [[0]]), "(*, 3)")
    _raises(dr_qp.InvalidInputError, "edges", lambda: dr_qp.Controller(rest, [[0]], geodesic=True), "geodesic")
    _raises(dr_qp.InvalidInputError, "pairs", lambda: dr_qp.Controller(rest, [[0]], pairs=[[0, 36]]), "[0, 36)")
    _raises(
        dr_qp.InvalidInputError,
        "gripper_shapes",
        lambda: dr_qp.Controller(rest, [[0], [35]], gripper_shapes=[dr_qp.GripperShape()]),
        "2 of them",
    )
    _raises(dr_qp.InvalidInputError, "half_extents", lambda: dr_qp.Box(half_extents=[0.1, 0.0, 0.1]), "positive")
    _raises(dr_qp.InvalidInputError, "radius", lambda: dr_qp.Sphere(radius=-1.0), "> 0")
    _raises(dr_qp.InvalidInputError, "quaternion", lambda: dr_qp.Sphere(quaternion=[0, 0, 0, 0]), "non-zero")
    _raises(dr_qp.InvalidInputError, "position", lambda: dr_qp.Sphere(position=[0.0, np.nan, 0.0]), "finite")
    _raises(
        dr_qp.InvalidInputError, "vertices", lambda: dr_qp.ConvexMesh(vertices=np.eye(3)[:, :3] * [1, 1, 0]), "volume"
    )


def _missing_solver():
    for name in ("cvxopt", "ecos", "scs", "highs", "qpalm", "gurobi", "mosek"):
        if name not in qpsolvers.available_solvers:
            return name
    pytest.skip("every solver we know of is installed")


@pytest.mark.parametrize("name", ["no_such_solver", "missing"])
def test_solver_not_available_lists_the_installed_ones(name):
    name = _missing_solver() if name == "missing" else name
    with pytest.raises(dr_qp.SolverNotAvailableError) as info:
        dr_qp.Controller(make_grid(6, 6), [[0], [35]], mode="qp", solver=name)
    err = info.value
    assert err.solver == name and err.available == dr_qp.available_solvers()
    message = str(err)
    assert message.startswith("solver:") and repr(name) in message
    for installed in dr_qp.available_solvers():
        assert installed in message
    # pinv mode never calls a solver: naming one there is not an error
    assert dr_qp.Controller(make_grid(6, 6), [[0], [35]], solver=name).solver == name


def test_default_solver_is_osqp_and_proxsuite_is_proxqp():
    assert dr_qp.Controller(make_grid(6, 6), [[0], [35]], mode="qp").solver == "osqp"
    if "proxqp" in dr_qp.available_solvers():
        assert dr_qp.Controller(make_grid(6, 6), [[0], [35]], mode="qp", solver="proxsuite").solver == "proxqp"


def _sunk(solver, **params):
    """Gripper 1 sunk 20 mm into a box; the damper row asks it to leave at (d - d_min) / T =
    25 mm / 1 ms = 25 m/s, with every twist component bounded by 1 mm/s.
    """
    rest = make_grid(6, 6)
    nodes = [[0], [35]]
    positions = rest[[0, 35]] + [0.0, 0.0, 0.005]
    box = dr_qp.Box(position=positions[1] + [0.0, 0.0, -0.005 + 0.02 - 0.05], half_extents=[0.05, 0.05, 0.05])
    ctrl = dr_qp.Controller(
        rest,
        nodes,
        mode="qp",
        solver=solver,
        formulation="constrained",
        collision_horizon=1e-3,
        max_speed=1e-3,
        **params,
    )
    return ctrl, (rest, poses_at(positions), np.zeros((36, 3))), box


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_gripper_sunk_into_an_obstacle_leaves_at_the_speed_limit(solver):
    """A damper row that asks for more than the speed bounds allow asks for the speed limit."""
    ctrl, (points, poses, velocity), box = _sunk(solver)
    cmd = ctrl.step(points, poses, velocity, obstacles=[box])
    assert not cmd.fallback_used and not cmd.relaxed_rows
    assert "collision[1,0]" in cmd.active_rows
    # up, out of the box, at the 1 mm/s limit
    speed = np.hypot(np.linalg.norm(cmd.twists[1, :3]), np.linalg.norm(cmd.twists[1, 3:]) / 20)
    assert speed == pytest.approx(1e-3, rel=1e-6) and cmd.twists[1, 2] > 0.999e-3


@pytest.mark.parametrize("solver", SOLVERS)
def test_contradictory_rows_are_relaxed_not_raised(solver):
    """Two boxes squeeze gripper 1 from below and above, both within d_min: the rows cannot both
    hold.  Each gives way by its least violation; the Command says which rows did and by how much.
    """
    ctrl, (points, poses, velocity), box = _sunk(solver)
    top = dr_qp.Box(position=poses[1, :3] + [0.0, 0.0, 0.005 + 0.002 + 0.05], half_extents=[0.05, 0.05, 0.05])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # some solvers warn about the infeasible first attempt
        cmd = ctrl.step(points, poses, velocity, obstacles=[box, top])
    assert not cmd.fallback_used and np.all(np.isfinite(cmd.twists))
    assert set(cmd.relaxed_rows) & {"collision[1,0]", "collision[1,1]"}
    assert all(v > 0 for v in cmd.relaxed_rows.values())
    assert "least_violation" in cmd.problems and "constrained_relaxed" in cmd.problems
    problem = cmd.twist_problem("constrained")
    G = problem.G.toarray() if hasattr(problem.G, "toarray") else np.asarray(problem.G)
    over = G @ cmd.twists.ravel() - problem.h
    reported = np.array([cmd.relaxed_rows.get(f"collision[1,{k}]", 0.0) for k in range(2)])
    np.testing.assert_allclose(over, reported, atol=1e-7)  # the report is what the command does


def test_a_failing_solver_raises_no_solution_found_with_the_problem(setup):
    """osqp stopped after one iteration finds no solution for the paper formulation's least
    squares: NoSolutionFound carries the solver, the QP's label, the problem and the status.
    """
    rest, nodes, poses, _ = setup
    velocity = np.tile([0.05, 0.0, 0.0], (N, 1))
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="osqp", solver_options={"max_iter": 1})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(dr_qp.NoSolutionFound) as info:
            ctrl.step(rest, poses, velocity)
    err = info.value
    assert err.solver == "osqp" and err.label == "least_squares"
    assert "osqp" in str(err) and "least_squares" in str(err) and "maximum iterations" in err.info["status"]
    assert isinstance(err.problem, qpsolvers.Problem) and err.solution is not None


def test_a_failing_solver_still_gives_a_constrained_command():
    """The same osqp, constrained, gripper 1 sunk into a box: the hard QP and the least
    violation fail, and the command is still one that violates the rows no more than stopping
    would; the rows it does not hold are reported.
    """
    ctrl, (points, poses, velocity), box = _sunk("osqp", solver_options={"max_iter": 1})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cmd = ctrl.step(points, poses, velocity, obstacles=[box])
    assert not cmd.fallback_used and np.all(np.isfinite(cmd.twists))
    assert "collision[1,0]" in cmd.relaxed_rows
    problem = cmd.twist_problem("constrained")
    G = problem.G.toarray() if hasattr(problem.G, "toarray") else np.asarray(problem.G)
    violation = np.maximum(G @ cmd.twists.ravel() - problem.h, 0.0)
    assert np.linalg.norm(violation) <= np.linalg.norm(np.maximum(-problem.h, 0.0)) + 1e-12


def test_a_failing_solver_falls_back_to_pinv_when_asked():
    ctrl, (points, poses, velocity), box = _sunk("osqp", solver_options={"max_iter": 1}, fallback="pinv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cmd = ctrl.step(points, poses, velocity, obstacles=[box])
    assert cmd.fallback_used
    assert cmd.fallback_reason.startswith("least_violation:") and "osqp" in cmd.fallback_reason
    assert np.all(np.isfinite(cmd.twists))
    pinv = dr_qp.Controller(ctrl.rest_points, ctrl.gripper_nodes, max_speed=1e-3)
    expected = pinv.step(points, poses, velocity, obstacles=[box])
    np.testing.assert_allclose(cmd.twists, expected.twists, atol=1e-15)
    assert cmd.twists[1, 2] > 0  # equation (2) pushes the sunk gripper up, out of the box
