"""Loading a mass-spring soft body into pybullet: the cloth's and the rope's shared loader.

:func:`check_world` refuses a world whose internal step is too long for the springs (explicit
springs: keep :func:`stability_ratio` below the object's limit) or that has no gravity;
:func:`load_soft_body` writes the mesh, loads it with the spec's springs and returns the body and
the map from the mesh's nodes to pybullet's simulation vertices.
"""

from __future__ import annotations

import os
import tempfile
from typing import Any

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from dr_qp.errors import InvalidInputError

from .grid import write_obj
from .world import step_parameters

__all__ = ["stability_ratio", "check_world", "load_soft_body"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def stability_ratio(spec: Any, dt: float, substeps: int) -> float:
    """``(k + k_bend) h^2 / m_node`` with ``h = dt / substeps``: keep it below ~1 (explicit springs)."""
    h = dt / substeps
    return (spec.elastic_stiffness + spec.bending_stiffness) * h * h / spec.node_mass


def _index_map(raw: FloatArray, rest: FloatArray, tol: float) -> IntArray | None:
    """Match simulation vertices to grid nodes; ``None`` for the identity."""
    if raw.shape != rest.shape:
        raise RuntimeError(
            f"pybullet's simulation mesh has {len(raw)} vertices, the OBJ grid {len(rest)}: "
            "the loader merged or split vertices"
        )
    if np.max(np.abs(raw - rest)) <= tol:
        return None
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(raw).query(rest)
    if np.max(dist) > tol or len(np.unique(idx)) != len(rest):
        raise RuntimeError("pybullet's simulation mesh vertices do not match the OBJ grid")
    return idx.astype(np.intp)


def check_world(client: int, spec: Any, *, limit: float, need: int, what: str, why: str) -> None:
    """Refuse a world whose internal step is too long for ``spec``'s springs, or that has no gravity.

    Args:
        client: pybullet client id.
        spec: a :class:`ClothSpec` or a :class:`dr_qp_sim.rope.RopeSpec`.
        limit: the largest :func:`stability_ratio` accepted (``inf``: not checked).
        need: the substeps the message asks for.
        what: ``"cloth"`` or ``"rope"``.
        why: the message's reason (the function that gives the substeps, what goes wrong above it).
    """
    dt, substeps = step_parameters(client)
    ratio = stability_ratio(spec, dt, substeps)
    if ratio > limit:
        raise InvalidInputError(
            "substeps",
            f"at least {need} internal steps per dt = {dt:.6g} s for this {what} (make_world(dt, substeps={need}), {why})",
            f"{substeps}, which make k h^2 / m_node = {ratio:.2f}",
        )
    gz = p.getPhysicsEngineParameters(physicsClientId=client)["gravityAccelerationZ"]
    if gz == 0.0:
        raise InvalidInputError(
            "client", f"a world with gravity set (dr_qp_sim.world.reset_world) before the {what} loads", "gravity 0"
        )


def load_soft_body(client: int, rest: FloatArray, faces: IntArray, spec: Any, what: str) -> tuple[int, IntArray | None]:
    """Load a mass-spring soft body of ``spec``'s springs from its rest points (N, 3) m and triangles (F, 3).

    The cloth's and the rope's loader: an OBJ in a temporary folder, ``loadSoftBody`` with the
    spec's springs, damping, friction and margin, its colour, no sleeping, and the map from grid
    nodes to simulation vertices.  Returns ``(body id, index map or None)``.
    """
    with tempfile.TemporaryDirectory(prefix=f"dr_qp_{what}_") as folder:
        path = os.path.join(folder, f"{what}.obj")
        write_obj(path, rest, faces)
        body = p.loadSoftBody(
            path,
            basePosition=[0.0, 0.0, 0.0],
            mass=spec.mass,
            useMassSpring=1,
            useBendingSprings=1,  # ignored by pybullet: bending is on iff springBendingStiffness > 0
            springElasticStiffness=spec.elastic_stiffness,
            springDampingStiffness=spec.damping_stiffness,
            springDampingAllDirections=int(spec.damp_all_directions),
            springBendingStiffness=spec.bending_stiffness,
            useSelfCollision=int(spec.self_collision),
            useFaceContact=1,
            frictionCoeff=spec.friction,
            collisionMargin=spec.collision_margin,
            physicsClientId=client,
        )
    if body < 0:
        raise RuntimeError(f"pybullet failed to load the {what} OBJ")
    p.changeVisualShape(body, -1, rgbaColor=list(spec.rgba), flags=0, physicsClientId=client)
    # Bullet puts a soft body to sleep once it has been nearly still for a while, and moving the
    # kinematic grippers it is anchored to does not wake it: measured in a fold where the
    # autonomous grippers waited at an obstacle, the whole cloth froze in mid-air and later
    # stretched 3.8 times as the user lifted the anchored nodes alone.
    p.changeDynamics(body, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=client)
    _, verts = p.getMeshData(body, -1, flags=p.MESH_DATA_SIMULATION_MESH, physicsClientId=client)
    return body, _index_map(np.asarray(verts, dtype=np.float64), rest, tol=1e-6)
