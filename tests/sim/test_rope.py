"""Rope: rest geometry, end nodes, spec checks, stability refusal, held by two grippers, released."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest
from dr_qp_sim.cloth import required_substeps, stability_ratio
from dr_qp_sim.grippers import Gripper
from dr_qp_sim.rope import (
    ROPE_STABILITY_LIMIT,
    SECTION_NODES,
    RopeSpec,
    fibre_pairs,
    make_rope,
    rope_faces,
    rope_pairs,
    rope_points,
    rope_substeps,
)
from dr_qp_sim.world import DEFAULT_DT, close_world, make_world

from dr_qp.errors import InvalidInputError

DT = DEFAULT_DT


# ----------------------------------------------------------------------------- geometry


def test_rest_points_lie_straight_along_x() -> None:
    spec = RopeSpec(length=0.4, segments=8, width=0.006, height=0.7)
    x = rope_points(spec)
    assert x.shape == (SECTION_NODES * 9, 3) == (spec.num_nodes, 3)
    sections = x.reshape(9, SECTION_NODES, 3)
    np.testing.assert_allclose(sections[:, :, 0], np.linspace(-0.2, 0.2, 9)[:, None] * np.ones(SECTION_NODES))
    # node 0 of a cross-section on the axis, the others on an equilateral triangle of side `width` around it
    np.testing.assert_allclose(sections[:, 0, 1:], [[0.0, 0.7]] * 9, atol=1e-15)
    np.testing.assert_allclose(sections.mean(axis=1)[:, 1:], [[0.0, 0.7]] * 9, atol=1e-15)
    corners = sections[:, 1:, 1:] - [0.0, 0.7]
    np.testing.assert_allclose(np.linalg.norm(corners, axis=2), spec.width / math.sqrt(3.0))
    sides = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2)
    np.testing.assert_allclose(sides, spec.width)
    assert np.all(sections[:, 1, 2] > 0.7)  # corner 1 on top


def test_pairs_and_mesh() -> None:
    segments = 6
    faces = rope_faces(segments)
    assert faces.shape == (10 * segments + 3, 3)
    assert faces.min() == 0 and faces.max() == SECTION_NODES * (segments + 1) - 1
    edges = {tuple(sorted(e)) for e in faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).tolist()}
    pairs, fibres = rope_pairs(segments), fibre_pairs(segments)
    assert pairs.shape == (segments, 2) and fibres.shape == (3 * segments, 2)
    assert {tuple(e) for e in pairs.tolist()} <= edges  # the axis links are springs
    assert {tuple(e) for e in fibres.tolist()} <= edges
    assert np.all(pairs % SECTION_NODES == 0) and np.all(fibres % SECTION_NODES != 0)


def test_mesh_is_its_own_mirror_image_for_even_segments() -> None:
    spec = RopeSpec(segments=8)
    x = rope_points(spec)
    mirror = np.array([int(np.argmin(np.linalg.norm(x - q * [-1.0, 1.0, 1.0], axis=1))) for q in x])
    edges = {tuple(sorted(e)) for e in rope_faces(8)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).tolist()}
    mirrored = {tuple(sorted((int(mirror[a]), int(mirror[b])))) for a, b in edges}
    assert mirrored == edges


# ----------------------------------------------------------------------------- spec


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("segments", 0),
        ("segments", 2.5),
        ("segments", True),
        ("length", -0.5),
        ("width", 0.0),
        ("width", 0.05),  # wider than the 2 cm spacing
        ("mass", math.nan),
        ("elastic_stiffness", 0.0),
        ("damping_stiffness", -0.1),
        ("bending_stiffness", -1.0),
        ("friction", -0.1),
        ("collision_margin", math.inf),
        ("height", math.inf),
        ("rgba", (1.0, 0.0, 0.0)),
    ],
)
def test_bad_spec_values_are_refused(field: str, value: object) -> None:
    with pytest.raises(InvalidInputError) as info:
        RopeSpec(**{field: value})  # type: ignore[arg-type]
    assert info.value.argument == field


def test_spec_reads_like_a_cloth_spec_for_the_stability_rule() -> None:
    spec = RopeSpec()
    assert spec.spacing == pytest.approx(spec.length / spec.segments)
    assert spec.node_mass == pytest.approx(spec.mass / (SECTION_NODES * (spec.segments + 1)))
    n = rope_substeps(spec, DT)
    assert stability_ratio(spec, DT, n) <= ROPE_STABILITY_LIMIT < stability_ratio(spec, DT, n - 1)
    assert required_substeps(spec, DT) == n  # the cloth's rule gives the same world for the default rope


def test_make_rope_refuses_too_few_substeps() -> None:
    spec = RopeSpec()
    client = make_world(dt=DT, substeps=rope_substeps(spec, DT) - 1)
    try:
        with pytest.raises(InvalidInputError, match="substeps") as info:
            make_rope(client, spec)
        assert info.value.argument == "substeps"
    finally:
        close_world(client)


# ----------------------------------------------------------------------------- loaded and held


def test_loaded_rope_starts_at_rest_with_its_end_nodes() -> None:
    spec = RopeSpec()
    client = make_world(dt=DT, substeps=rope_substeps(spec, DT))
    try:
        rope = make_rope(client, spec)
        assert rope.index_map is None
        assert rope.num_nodes == spec.num_nodes
        np.testing.assert_allclose(rope.positions(), rope.rest_points, atol=1e-6)
        np.testing.assert_allclose(rope.grid_rest_lengths, spec.spacing, rtol=1e-12)
        np.testing.assert_allclose(rope.rest_lengths(rope.fibre_pairs), spec.spacing, rtol=1e-12)
        np.testing.assert_allclose(rope.stretch(), 1.0, atol=1e-4)
        for end, x_end in (("left", -0.5 * spec.length), ("right", 0.5 * spec.length)):
            nodes = rope.end_nodes[end]
            assert len(nodes) == SECTION_NODES
            np.testing.assert_allclose(rope.rest_points[nodes, 0], x_end, atol=1e-12)
        line = rope.centreline(rope.rest_points)
        assert line.shape == (spec.segments + 1, 3)
        np.testing.assert_allclose(line[:, 1:], [[0.0, spec.height]] * len(line), atol=1e-12)
        assert set(rope.nodes_within(line[0], 0.5 * spec.spacing).tolist()) == set(rope.end_nodes["left"].tolist())
    finally:
        close_world(client)


@pytest.fixture(scope="module")
def held() -> dict:
    """The default rope held 1 s by its end cross-sections at rest, then 0.5 s after the right end is let go."""
    spec = RopeSpec()
    client = make_world(dt=DT, substeps=required_substeps(spec, DT))
    try:
        rope = make_rope(client, spec)
        grippers = {}
        for end, k in (("left", 0), ("right", -1)):
            grippers[end] = Gripper(client, rope.centreline(rope.rest_points)[k], cloth=rope)
            grippers[end].grasp(rope, nodes=rope.end_nodes[end])
        stretch = []
        for _ in range(int(round(1.0 / DT))):
            p.stepSimulation(physicsClientId=client)
            stretch.append(float(rope.stretch().max()))
        x_held = rope.positions()
        grippers["right"].release()
        for _ in range(int(round(0.5 / DT))):
            p.stepSimulation(physicsClientId=client)
        return {"spec": spec, "rope": rope, "stretch": np.array(stretch), "held": x_held, "released": rope.positions()}
    finally:
        close_world(client)


def test_held_rope_is_nearly_inextensible(held: dict) -> None:
    # measured: 1.92 % at most while it drops (the first 0.3 s), 1.05 % after 1 s
    assert np.all(np.isfinite(held["held"]))
    assert held["stretch"].max() < 1.03
    assert held["rope"].stretch(held["held"]).max() < 1.015


def test_held_rope_sags_in_the_middle(held: dict) -> None:
    line = held["rope"].centreline(held["held"])
    ends, middle = line[[0, -1], 2], line[len(line) // 2, 2]
    np.testing.assert_allclose(ends, held["spec"].height, atol=1e-6)  # the grippers hold them
    assert 0.02 < ends.mean() - middle < 0.04  # measured 2.96 cm
    assert np.abs(line[:, 1]).max() < 2e-3  # no sideways drift


def test_released_end_falls(held: dict) -> None:
    line = held["rope"].centreline(held["released"])
    height = held["spec"].height
    assert line[-1, 2] < height - 0.3  # measured: 0.47 m below after 0.5 s
    np.testing.assert_allclose(line[0], [-0.5 * held["spec"].length, 0.0, height], atol=1e-6)
