"""The dynamic lift-and-shake oracle (edgeparts.sim.dynamics)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from edgeparts.errors import InputError
from edgeparts.sim import dynamics
from edgeparts.sim.dynamics import DynamicOutcome, convex_pieces, lift_test
from edgeparts.sim.grasping import GraspResult, GraspStatus, execute_grasp
from edgeparts.sim.hand import Hand
from edgeparts.sim.objects import Mesh, add_to_world

HALF = 0.03  # metres: a 6 cm cube


def cube(half: float = HALF) -> Mesh:
    """A closed cube centred at the origin, outward (counter-clockwise) faces."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return Mesh("cube", corners, np.array(faces))


def facing_down(height: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = height
    return T


@pytest.fixture(scope="module")
def power_grasp() -> tuple[Mesh, GraspResult]:
    """The cube grasped from above with the palm on its top face, fingers around it."""
    mesh = cube()
    client = p.connect(p.DIRECT)
    try:
        body = add_to_world(client, mesh)
        result = execute_grasp(client, Hand(client), body, facing_down(HALF + 0.02))
    finally:
        p.disconnect(physicsClientId=client)
    assert result.status is GraspStatus.OK
    assert result.n_fingers_in_contact == 3
    return mesh, result


def open_result(palm2object: np.ndarray, status: GraspStatus = GraspStatus.OK) -> GraspResult:
    empty = np.zeros((0, 3))
    return GraspResult(
        status=status,
        palm2object=palm2object,
        spread=0.0,
        proximal=np.zeros(3),
        distal=np.zeros(3),
        positions=empty,
        normals=empty,
        links=np.zeros(0, np.int64),
        fingers=np.zeros(0, np.int64),
        n_fingers_in_contact=0,
    )


def test_cube_power_grasp_is_held(power_grasp):
    mesh, result = power_grasp
    outcome = lift_test(mesh, result, mu=0.5)
    assert outcome.outcome is DynamicOutcome.HELD
    assert outcome.held
    assert outcome.displacement < 0.01
    assert outcome.n_contacts > 0
    assert outcome.penetration < 0.005
    assert 0.2 <= outcome.mass <= 0.5
    assert not outcome.object2palm.flags.writeable


def test_palm_resting_on_top_with_open_fingers_drops_the_cube():
    # The palm touches the top face and the fingers stay open: the cube falls off the palm.
    # (A 5 cm cube fits between the knuckle housings, which start 27.6 mm out on the palm.)
    half = 0.025
    outcome = lift_test(cube(half), open_result(facing_down(half + 1e-4)), mu=1.0, closing=0.0)
    assert outcome.outcome is DynamicOutcome.DROPPED
    assert outcome.penetration < 0.005  # it did start (V-HACD pieces are ~1 mm larger)


def test_empty_grasp_is_dropped_and_failed_grasps_do_not_start():
    mesh = cube()
    far = facing_down(HALF + 0.15)  # hand open, 15 cm above the cube: no contact
    dropped = lift_test(mesh, open_result(far), shake=False)
    assert dropped.outcome is DynamicOutcome.DROPPED
    assert dropped.displacement > 0.5  # it fell freely for 1.5 s
    failed = lift_test(mesh, open_result(far, GraspStatus.NO_CONTACT))
    assert failed.outcome is DynamicOutcome.START_FAILED
    assert math.isinf(failed.displacement)
    inside = lift_test(mesh, open_result(facing_down(0.0)))  # palm through the cube
    assert inside.outcome is DynamicOutcome.START_FAILED
    assert inside.penetration > 0.005


def test_lift_test_is_deterministic(power_grasp):
    mesh, result = power_grasp
    a = lift_test(mesh, result, rng=np.random.default_rng(3))
    b = lift_test(mesh, result, rng=np.random.default_rng(3))
    assert a.outcome is b.outcome
    np.testing.assert_array_equal(a.object2palm, b.object2palm)
    assert a.displacement == b.displacement


def test_convex_pieces_are_cached_and_cover_the_mesh():
    mesh = cube(0.025)
    text = convex_pieces(mesh)
    assert convex_pieces(cube(0.025)) is text  # same content: served from the cache
    vertices = np.array(
        [[float(x) for x in line.split()[1:4]] for line in text.splitlines() if line[:2] == "v "]
    )
    assert np.abs(vertices).max() == pytest.approx(0.025, abs=0.003)
    assert len(dynamics._CACHE) >= 1


def test_lift_test_validation(power_grasp):
    mesh, result = power_grasp
    with pytest.raises(InputError, match="GraspResult"):
        lift_test(mesh, "grasp")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="mu"):
        lift_test(mesh, result, mu=0.0)
    with pytest.raises(InputError, match="closing"):
        lift_test(mesh, result, closing=-0.1)
    with pytest.raises(InputError, match="Mesh with at least one face"):
        convex_pieces("cube")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="resolution"):
        convex_pieces(mesh, resolution=10)
    with pytest.raises(InputError, match="dynamic outcome"):
        DynamicOutcome.parse("kept")
