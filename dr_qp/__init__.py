"""dr_qp: model-free manipulation of deformable objects with a diminishing-rigidity Jacobian.

The controller of "Using Task Symmetry for Human-Robot Collaborative Manipulation of Deformable
Objects Without Modeling Deformation", in pseudo-inverse mode and as least-squares QPs (any
solver qpsolvers knows), with collision avoidance through python-fcl.  ``ControllerConfig.paper()``
is the paper's equations exactly; the defaults treat rotation, stretching, the speed limit and
sensing noise so that 6-DoF grippers work on a floppy, noisily sensed object.

    >>> import numpy as np, dr_qp
    >>> rest = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5), [0.0]), -1).reshape(-1, 3)
    >>> ctrl = dr_qp.Controller(rest, [[0], [24]])
    >>> poses = np.array([[*rest[0], 0, 0, 0, 1], [*rest[24], 0, 0, 0, 1]])
    >>> cmd = ctrl.step(rest, poses, np.tile([0.0, 0.0, 0.1], (25, 1)))
    >>> cmd.twists.shape
    (2, 6)
"""

from .arms import reference_arms
from .bandits import KFMANB, KFMANDB, ModelSelector, UCB1Normal
from .collision import avoid_obstacle, collision_gamma, gamma_of
from .command import Command
from .config import ControllerConfig
from .constrained import ConstrainedQP
from .controller import FORMULATIONS, MODES, Controller
from .coverage import CoverageTask
from .diagnostics import prediction_error
from .errors import DrQPError, InvalidInputError, NoSolutionFound, SolverNotAvailableError
from .formulations import PaperQP, Pinv
from .geometry import (
    all_pairs,
    baseline_pairs,
    grid_edge_pairs,
    k_ring_pairs,
    mesh_edge_pairs,
    neighbour_pairs,
    pair_lengths,
    rest_distances,
)
from .jacobian import diminishing_rigidity_jacobian, point_jacobian, skew
from .limits import CollisionLimit, Limit, Rows, SpeedLimit, StretchingCone, StretchLimit
from .models import AdaptiveJacobian, DiminishingRigidity, LeastSquaresWindow, Model
from .named_models import MODEL_NAMES
from .noise import PAPER_NOISE_FRACTION, add_sensing_noise, box_muller
from .proximity_queries import ObstacleSet, Proximity, proximity
from .qp import (
    SOLVER_LICENSES,
    SOLVER_TOLERANCES,
    available_solvers,
    build_constrained_problem,
    build_least_squares_problem,
    build_projection_problem,
)
from .shapes import Box, Capsule, ConvexMesh, Cylinder, GripperShape, Obstacle, Sphere
from .stretching import (
    PairFilter,
    chain_threshold,
    filter_factor,
    noise_baseline,
    separation_rows,
    stretch_ratios,
    stretching_correction,
    stretching_rates,
)
from .symmetry import SymmetryPlane, SymmetryTask
from .tick import Tick

__version__ = "0.5.0"

__all__ = [
    "MODEL_NAMES",
    "Tick",
    "CoverageTask",
    "Model",
    "DiminishingRigidity",
    "AdaptiveJacobian",
    "LeastSquaresWindow",
    "UCB1Normal",
    "KFMANB",
    "KFMANDB",
    "ModelSelector",
    "reference_arms",
    "Limit",
    "Rows",
    "SpeedLimit",
    "CollisionLimit",
    "StretchLimit",
    "StretchingCone",
    "Pinv",
    "PaperQP",
    "ConstrainedQP",
    "PairFilter",
    "baseline_pairs",
    "filter_factor",
    "noise_baseline",
    "chain_threshold",
    "prediction_error",
    "separation_rows",
    "stretching_rates",
    "Box",
    "Capsule",
    "Command",
    "Controller",
    "ControllerConfig",
    "ConvexMesh",
    "Cylinder",
    "DrQPError",
    "FORMULATIONS",
    "GripperShape",
    "InvalidInputError",
    "MODES",
    "NoSolutionFound",
    "Obstacle",
    "ObstacleSet",
    "PAPER_NOISE_FRACTION",
    "Proximity",
    "SOLVER_LICENSES",
    "SOLVER_TOLERANCES",
    "SolverNotAvailableError",
    "Sphere",
    "SymmetryPlane",
    "SymmetryTask",
    "add_sensing_noise",
    "all_pairs",
    "available_solvers",
    "avoid_obstacle",
    "box_muller",
    "build_constrained_problem",
    "build_least_squares_problem",
    "build_projection_problem",
    "collision_gamma",
    "gamma_of",
    "diminishing_rigidity_jacobian",
    "grid_edge_pairs",
    "k_ring_pairs",
    "mesh_edge_pairs",
    "neighbour_pairs",
    "pair_lengths",
    "point_jacobian",
    "proximity",
    "rest_distances",
    "skew",
    "stretch_ratios",
    "stretching_correction",
]
