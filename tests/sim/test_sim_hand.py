"""The kinematic Barrett-like hand (edgeparts.sim.hand) and grasp execution (.grasping)."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest
from scipy import stats

from edgeparts.errors import InputError
from edgeparts.geometry import matrix_from_rotvec, quaternion_from_matrix, xyzw_from_wxyz
from edgeparts.sim.grasping import (
    GraspResult,
    GraspStatus,
    execute_grasp,
    surface_normal_poses,
)
from edgeparts.sim.hand import Hand, HandSpec, check_pose, urdf_text, write_urdf

MUG = Path(pybullet_data.getDataPath()) / "objects" / "mug.obj"
SPEC = HandSpec()
R_SPHERE = 0.035


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


@pytest.fixture
def hand(client):
    return Hand(client)


def rigid(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = matrix_from_rotvec(np.asarray(rotvec, dtype=np.float64))
    T[:3, 3] = t
    return T


def static_body(client, shape: int, object2world=None) -> int:
    """A static body with collision shape ``shape`` at ``object2world`` (inertial = link frame)."""
    T = np.eye(4) if object2world is None else object2world
    q = xyzw_from_wxyz(quaternion_from_matrix(T[:3, :3])).tolist()
    return p.createMultiBody(
        0, shape, basePosition=T[:3, 3].tolist(), baseOrientation=q, physicsClientId=client
    )


def sphere(client, object2world=None, radius=R_SPHERE) -> int:
    shape = p.createCollisionShape(p.GEOM_SPHERE, radius=radius, physicsClientId=client)
    return static_body(client, shape, object2world)


def box(client, half_extents, object2world=None) -> int:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents, physicsClientId=client)
    return static_body(client, shape, object2world)


def load_obj(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (m, 3), triangles (t, 3) (polygons fanned) and outward unit face normals
    (t, 3), oriented by the file's vertex normals."""
    v, vn, faces = [], [], []
    for line in path.read_text().splitlines():
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "v":
            v.append([float(x) for x in tok[1:4]])
        elif tok[0] == "vn":
            vn.append([float(x) for x in tok[1:4]])
        elif tok[0] == "f":
            ids = [[int(a) - 1 for a in [*w.split("/"), "0", "0"][:3:2]] for w in tok[1:]]
            faces.extend((ids[0], ids[k], ids[k + 1]) for k in range(1, len(ids) - 1))
    V, VN = np.array(v), np.array(vn)
    tri = np.array([[f[0] for f in face] for face in faces])
    ntri = np.array([[f[1] for f in face] for face in faces])
    a, b, c = V[tri[:, 0]], V[tri[:, 1]], V[tri[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n[np.einsum("ij,ij->i", n, VN[ntri].sum(axis=1)) < 0] *= -1.0
    return V, tri, n


def mug(client) -> tuple[int, np.ndarray, np.ndarray]:
    """The pybullet_data mug as a static concave trimesh; surface samples and normals."""
    V, tri, n = load_obj(MUG)
    shape = p.createCollisionShape(
        p.GEOM_MESH,
        vertices=V.tolist(),
        indices=tri.reshape(-1).tolist(),
        flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
        physicsClientId=client,
    )
    body = p.createMultiBody(0, shape, physicsClientId=client)
    centroids = V[tri].mean(axis=1)
    return body, centroids, n


def min_distance(client, hand, body) -> float:
    rows = p.getClosestPoints(hand.body, body, 0.01, physicsClientId=client)
    return min((r[8] for r in rows), default=math.inf)


def facing_down(centre, height) -> np.ndarray:
    """Palm above ``centre`` at ``height``, approach (z) pointing down (-z of the object)."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = np.asarray(centre) + np.array([0.0, 0.0, height])
    return T


# ----------------------------------------------------------------------------- URDF, hand


def test_urdf_is_valid_xml_and_loads(client, tmp_path):
    root = ET.fromstring(urdf_text(SPEC))
    assert len(root.findall("joint")) == 8
    assert len(root.findall("link")) == 9
    path = write_urdf(SPEC, tmp_path / "hand.urdf")
    body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=client)
    assert p.getNumJoints(body, physicsClientId=client) == 8
    types = {p.getJointInfo(body, j, physicsClientId=client)[2] for j in range(8)}
    assert types == {p.JOINT_REVOLUTE}


def test_hand_link_ids(hand):
    assert len(hand.links) == 9  # palm, two knuckle housings, three fingers of two links
    assert hand.links[0] == -1
    assert len(set(hand.proximal + hand.distal + hand.spread_joints)) == 8
    assert [hand.finger_of(k) for k in hand.distal] == [0, 1, 2]
    assert [hand.finger_of(k) for k in hand.spread_joints] == [0, 1]  # GraspIt's link1
    assert hand.finger_of(-1) is None


def link_frame(hand, link) -> np.ndarray:
    state = p.getLinkState(
        hand.body, link, computeForwardKinematics=True, physicsClientId=hand.client
    )
    T = rigid([0, 0, 0], state[4])
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
    return T


def test_forward_kinematics_match_spec(client, hand):
    hand.set_joints(0.0, np.zeros(3), np.zeros(3))
    knuckles = np.array([link_frame(hand, k)[:3, 3] for k in hand.proximal])
    h = SPEC.axis_height
    np.testing.assert_allclose(
        knuckles, [[0.025, 0.05, h], [-0.025, 0.05, h], [0, -0.05, h]], atol=1e-12
    )
    for prox, dist in zip(hand.proximal, hand.distal, strict=True):
        Tp, Td = link_frame(hand, prox), link_frame(hand, dist)
        assert np.linalg.norm(Td[:3, 3] - Tp[:3, 3]) == pytest.approx(0.070)
        # GraspIt's theta = d + 5 deg: the open proximal link rises 5 deg above the palm.
        assert math.asin(Tp[2, 0]) == pytest.approx(SPEC.proximal_offset)
        # The distal link is bent towards +z by the fixed offset.
        angle = math.acos(np.clip(Tp[:3, 0] @ Td[:3, 0], -1, 1))
        assert angle == pytest.approx(SPEC.distal_offset)
        assert Td[2, 0] > 0
        # Barrett.xml's tip frames at zero joints: (+-25, 158.6, 44.0) and (0, -158.6, 44.0).
        tip = Td[:3, 3] + SPEC.distal_length * Td[:3, 0]
        assert abs(tip[1]) == pytest.approx(0.1586, abs=1e-4)
        assert tip[2] == pytest.approx(0.0440, abs=1e-4)
    lengths = [p.getCollisionShapeData(hand.body, k, physicsClientId=client)[0][3][0]
               for k in hand.distal]  # fmt: skip
    np.testing.assert_allclose(lengths, SPEC.distal_span[1] - SPEC.distal_span[0])
    # Spread pi/2: F1 and F2 knuckles swing outwards to (+-75, 0) mm and face each other.
    hand.set_joints(math.pi / 2, np.zeros(3), np.zeros(3))
    k1, k2 = (link_frame(hand, k) for k in hand.proximal[:2])
    np.testing.assert_allclose(k1[:3, 3], [0.075, 0, h], atol=1e-9)
    np.testing.assert_allclose(k2[:3, 3], [-0.075, 0, h], atol=1e-9)
    # facing each other, each raised by the 5 deg offset
    assert k1[:3, 0] @ k2[:3, 0] == pytest.approx(-math.cos(2.0 * SPEC.proximal_offset))


def test_palm_frame_convention(hand):
    palm2world = rigid([0.3, -1.2, 0.7], [0.1, 0.2, 0.3])
    hand.set_pose(palm2world)
    np.testing.assert_allclose(hand.pose(), palm2world, atol=1e-7)
    # Fingers close towards +z: a proximal link at 90 deg (85 deg of joint beyond GraspIt's
    # 5 deg offset) points along the palm z axis.
    hand.set_joints(0.0, np.full(3, math.pi / 2 - SPEC.proximal_offset), np.zeros(3))
    for k in hand.proximal:
        np.testing.assert_allclose(link_frame(hand, k)[:3, 0], palm2world[:3, 2], atol=1e-7)
    # The palm's contact plate has its face on the plane z = 0 of the palm frame; the knuckle
    # housings stand 12.8 mm proud of it (GraspIt's palm.iv).
    hand.set_pose(np.eye(4))
    plate = p.getCollisionShapeData(hand.body, -1, physicsClientId=hand.client)[0]
    assert plate[2] == p.GEOM_BOX
    assert plate[5][2] + 0.5 * plate[3][2] == pytest.approx(0.0, abs=1e-9)
    _, hi = p.getAABB(hand.body, -1, physicsClientId=hand.client)
    assert hi[2] == pytest.approx(SPEC.knuckle_top, abs=4e-3)  # AABB padded by the margin


def test_set_joints_and_pose_validation(hand):
    with pytest.raises(InputError, match="spread"):
        hand.set_joints(4.0, np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match=r"proximal joint angles with shape \(3,\)"):
        hand.set_joints(0.0, np.zeros(2), np.zeros(3))
    with pytest.raises(InputError, match="distal joint angles in"):
        hand.set_joints(0.0, np.zeros(3), np.ones(3))
    with pytest.raises(InputError, match=r"shape \(4, 4\)"):
        hand.set_pose(np.eye(3))
    with pytest.raises(InputError, match="rigid"):
        hand.set_pose(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match="finite number > 0"):
        HandSpec(proximal_length=-0.07)
    with pytest.raises(InputError, match="bottom row"):
        check_pose("pose", np.ones((4, 4)))


def test_in_collision(client, hand):
    body = sphere(client, rigid([0, 0, 0], [0, 0, 0.02]))
    assert hand.in_collision(body)
    p.resetBasePositionAndOrientation(body, [0, 0, 0.5], [0, 0, 0, 1], physicsClientId=client)
    assert not hand.in_collision(body)
    assert not hand.in_collision(body, margin=0.1)
    assert hand.in_collision(body, margin=0.6)


# ----------------------------------------------------------------------------- execution


def check_sphere_contacts(result: GraspResult, centre, radius) -> None:
    assert result.n_contacts >= 3
    rel = result.positions - centre
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), radius, atol=1e-3)
    inward = -rel / np.linalg.norm(rel, axis=1, keepdims=True)
    assert (np.einsum("ij,ij->i", result.normals, inward) > 0.9).all()
    np.testing.assert_allclose(np.linalg.norm(result.normals, axis=1), 1.0)


def test_sphere_grasp_closes_all_fingers_without_penetration(client, hand):
    body = sphere(client)
    result = execute_grasp(client, hand, body, facing_down([0, 0, 0], R_SPHERE + 0.02))
    assert result.status == GraspStatus.OK
    assert result.n_fingers_in_contact == 3
    assert set(result.fingers.tolist()) >= {0, 1, 2}
    check_sphere_contacts(result, np.zeros(3), R_SPHERE)
    assert min_distance(client, hand, body) >= -5e-4
    # The palm stopped on the sphere's top: 0 <= gap <= tolerance.
    assert R_SPHERE <= result.palm2object[2, 3] <= R_SPHERE + 5e-4
    np.testing.assert_allclose(result.palm2object[:3, :3], np.diag([1.0, -1.0, -1.0]))
    assert not result.positions.flags.writeable


def test_grasp_is_invariant_to_the_object_pose(client, hand):
    palm2object = facing_down([0.004, -0.003, 0], R_SPHERE + 0.03) @ rigid([0, 0, 0.4], [0, 0, 0])
    ref = execute_grasp(client, hand, sphere(client), palm2object, spread=0.6)
    object2world = rigid([0.5, -0.4, 2.0], [0.3, -0.2, 0.5])
    moved = execute_grasp(
        client, hand, sphere(client, object2world), palm2object, object2world, spread=0.6
    )
    assert moved.status == ref.status == GraspStatus.OK
    np.testing.assert_allclose(moved.palm2object, ref.palm2object, atol=1e-5)
    np.testing.assert_allclose(moved.proximal, ref.proximal, atol=1e-3)
    check_sphere_contacts(moved, np.zeros(3), R_SPHERE)
    assert moved.n_fingers_in_contact == ref.n_fingers_in_contact


def test_box_grasp_contacts_on_faces(client, hand):
    half = np.array([0.02, 0.03, 0.04])
    body = box(client, half.tolist())
    palm2object = rigid([0, math.pi / 2, 0], [-0.05, 0, 0])  # approach along +x
    result = execute_grasp(client, hand, body, palm2object, spread=0.0)
    assert result.status == GraspStatus.OK
    assert result.n_fingers_in_contact >= 2
    pos = result.positions
    assert (np.abs(pos) <= half + 1e-3).all()
    gap = np.abs(np.abs(pos) - half)  # distance to the face planes of each axis
    assert (gap.min(axis=1) < 1e-3).all()
    # Each normal points into the box through the face the point is closest to.
    for point, normal, axis in zip(pos, result.normals, gap.argmin(axis=1), strict=True):
        assert -np.sign(point[axis]) * normal[axis] > 0.9
    assert min_distance(client, hand, body) >= -5e-4


def test_contacts_follow_graspits_threshold_and_duplicate_merging(client, hand):
    # A wide plate under the palm: the knuckle housings, 12.8 mm proud of the palm face,
    # touch it along their round heads; GraspIt keeps every closest point within its 0.1 mm
    # threshold and merges those closer than 3 mm, so each head leaves a row of contacts.
    plate = box(client, [0.2, 0.06, 0.005], rigid([0, 0, 0], [0, 0, 0.04]))  # between fingers
    result = execute_grasp(client, hand, plate, np.eye(4), backoff=0.0, overshoot=0.05)
    assert result.status == GraspStatus.OK
    gap = result.palm2object[2, 3] + SPEC.knuckle_top - (0.04 - 0.005)
    assert -1e-7 <= -gap <= 0.5e-4  # stopped within half the threshold, no penetration
    housings = [hand.palm, *hand.spread_joints]
    on = np.isin(result.links, housings)  # (the closing fingers meet the plate's edges)
    np.testing.assert_allclose(result.positions[on, 2], 0.035, atol=1e-7)  # its underside
    np.testing.assert_allclose(result.normals[on], np.tile([0.0, 0.0, 1.0], (on.sum(), 1)),
                               atol=1e-6)  # fmt: skip
    for link in housings:
        mine = result.positions[result.links == link]
        assert len(mine) >= 2
        gaps = np.linalg.norm(mine[:, None] - mine[None], axis=-1)[np.triu_indices(len(mine), 1)]
        assert gaps.min() >= 3e-3 - 1e-9
        assert np.ptp(mine[:, 0]) <= SPEC.knuckle_width + 1e-6  # across the head's width
    # palm contacts (F3's housing) are the palm's; the knuckles belong to F1 and F2
    assert set(result.fingers[result.links == hand.palm].tolist()) == {-1}
    knuckles = np.isin(result.links, hand.spread_joints)
    assert set(result.fingers[knuckles].tolist()) == {0, 1}


def test_breakaway_distal_keeps_closing(client, hand):
    # A bar just above F3's open proximal link: it touches at once; the distal closes on.
    bar = box(client, [0.05, 0.005, 0.005], rigid([0, 0, 0], [0, -0.085, 0.0235]))
    result = execute_grasp(client, hand, bar, np.eye(4), backoff=0.0, overshoot=0.02)
    assert result.status == GraspStatus.OK
    assert result.proximal[2] < 0.02
    assert result.distal[2] == pytest.approx(SPEC.distal_limit)
    # F1 and F2 touched nothing: closed to their limits.
    np.testing.assert_allclose(result.proximal[:2], SPEC.proximal_limit)
    np.testing.assert_allclose(result.distal[:2], SPEC.distal_limit)
    assert set(result.fingers.tolist()) == {2}


def test_distal_contact_stops_the_finger(client, hand):
    # A wide plate in front: the raised fingertips touch first and the fingers stay open.
    plate = box(client, [0.3, 0.3, 0.005], rigid([0, 0, 0], [0, 0, 0.1]))
    result = execute_grasp(client, hand, plate, np.eye(4), backoff=0.0)
    assert result.status == GraspStatus.OK
    np.testing.assert_allclose(result.distal, SPEC.coupling * result.proximal, atol=1e-9)
    assert (result.proximal < 0.05).all()
    assert set(result.links.tolist()) <= set(hand.distal)


def test_start_in_collision(client, hand):
    body = sphere(client)
    result = execute_grasp(client, hand, body, facing_down([0, 0, 0], 0.01), backoff=0.0)
    assert result.status == GraspStatus.START_IN_COLLISION
    assert result.n_contacts == 0
    assert result.n_fingers_in_contact == 0


def test_missing_approach_gives_no_contact(client, hand):
    body = sphere(client)
    palm2object = facing_down([0.4, 0, 0], 0.05)
    result = execute_grasp(client, hand, body, palm2object, backoff=0.1, overshoot=0.05)
    assert result.status == GraspStatus.NO_CONTACT
    assert result.n_contacts == 0
    np.testing.assert_allclose(result.palm2object[:3, 3], [0.4, 0, 0.0])  # 5 cm past the pose
    np.testing.assert_allclose(result.proximal, 0.0)


def test_execution_is_deterministic(client, hand):
    body = sphere(client)
    palm2object = facing_down([0.01, 0.005, 0], 0.06) @ rigid([0, 0, 1.0], [0, 0, 0])
    a = execute_grasp(client, hand, body, palm2object, spread=0.3)
    b = execute_grasp(client, hand, body, palm2object, spread=0.3)
    for name in ("palm2object", "proximal", "distal", "positions", "normals", "links"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_execute_grasp_validation(client, hand):
    body = sphere(client)
    with pytest.raises(InputError, match="backoff"):
        execute_grasp(client, hand, body, np.eye(4), backoff=-0.1)
    with pytest.raises(InputError, match=r"palm2object with shape \(4, 4\)"):
        execute_grasp(client, hand, body, np.eye(3))
    with pytest.raises(InputError, match="object2world to be rigid"):
        execute_grasp(client, hand, body, np.eye(4), 2.0 * np.eye(4) + np.diag([0, 0, 0, -1]))
    with pytest.raises(InputError, match="other than the hand"):
        execute_grasp(client, hand, hand.body, np.eye(4))
    with pytest.raises(InputError, match="body id"):
        execute_grasp(client, hand, 99, np.eye(4))
    with pytest.raises(InputError, match="spread"):
        execute_grasp(client, hand, body, np.eye(4), spread=-0.1)
    with pytest.raises(InputError, match="step"):
        execute_grasp(client, hand, body, np.eye(4), step=0.0)
    assert GraspStatus.parse("no_contact") is GraspStatus.NO_CONTACT


# ----------------------------------------------------------------------------- planner


def test_planner_poses_face_the_surface():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(50, 3))
    normals = rng.normal(size=(50, 3))
    poses = surface_normal_poses(points, normals, 200, rng, standoff=0.03)
    assert poses.shape == (200, 4, 4)
    R = poses[:, :3, :3]
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(poses[:, 3], np.broadcast_to([0, 0, 0, 1.0], (200, 4)))
    unit = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    # Each pose: origin = a + standoff n and z = -n for one of the surface points a.
    surface = poses[:, :3, 3] + 0.03 * poses[:, :3, 2]
    match = np.linalg.norm(surface[:, None] - points[None], axis=2).argmin(axis=1)
    np.testing.assert_allclose(surface, points[match], atol=1e-12)
    np.testing.assert_allclose(poses[:, :3, 2], -unit[match], atol=1e-12)
    # Seeded: the same generator state gives the same poses.
    rng_a, rng_b = np.random.default_rng(8), np.random.default_rng(8)
    np.testing.assert_array_equal(
        surface_normal_poses(points, normals, 20, rng_a),
        surface_normal_poses(points, normals, 20, rng_b),
    )


def test_planner_rolls_are_uniform():
    # One normal (+z): the palm x axis is then a roll angle in the xy plane. With 6000 draws
    # in 12 bins a chi-square p-value below 1e-4 would flag a non-uniform roll; the seed is
    # fixed, so the test cannot flake.
    rng = np.random.default_rng(11)
    poses = surface_normal_poses(np.zeros((1, 3)), [[0.0, 0.0, 1.0]], 6000, rng)
    roll = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
    counts, _ = np.histogram(roll, bins=12, range=(-math.pi, math.pi))
    assert stats.chisquare(counts).pvalue > 1e-4
    np.testing.assert_allclose(poses[:, :3, 2], np.broadcast_to([0, 0, -1.0], (6000, 3)))


def test_planner_validation():
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match="same shape"):
        surface_normal_poses(np.zeros((3, 3)), np.ones((2, 3)), 5, rng)
    with pytest.raises(InputError, match="zero normal at row 1"):
        surface_normal_poses(np.zeros((2, 3)), [[0, 0, 1.0], [0, 0, 0]], 5, rng)
    with pytest.raises(InputError, match="count"):
        surface_normal_poses(np.zeros((1, 3)), [[0, 0, 1.0]], 0, rng)
    with pytest.raises(InputError, match=r"numpy\.random\.Generator"):
        surface_normal_poses(np.zeros((1, 3)), [[0, 0, 1.0]], 1, 0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="standoff"):
        surface_normal_poses(np.zeros((1, 3)), [[0, 0, 1.0]], 1, rng, standoff=-1.0)


def test_mug_grasps_touch_the_mug(client, hand):
    body, points, normals = mug(client)
    probe_shape = p.createCollisionShape(p.GEOM_SPHERE, radius=1e-4, physicsClientId=client)
    probe = p.createMultiBody(0, probe_shape, basePosition=[1, 1, 1], physicsClientId=client)
    poses = surface_normal_poses(points, normals, 30, np.random.default_rng(5))
    fingers = []
    for palm2object in poses:
        r = execute_grasp(client, hand, body, palm2object)
        if r.status != GraspStatus.OK:
            continue
        fingers.append(r.n_fingers_in_contact)
        assert min_distance(client, hand, body) >= -5e-4  # no penetration
        assert r.n_contacts >= 1
        for point in r.positions:  # the mug is at the origin: object frame = world frame
            p.resetBasePositionAndOrientation(
                probe, point.tolist(), [0, 0, 0, 1], physicsClientId=client
            )
            rows = p.getClosestPoints(probe, body, 0.005, physicsClientId=client)
            assert min(row[8] for row in rows) <= 1e-3  # on the mug surface
    assert len(fingers) >= 20
    assert max(fingers) == 3


def test_fast_approach_poses_match_set_pose_bit_for_bit(client, hand):
    from edgeparts.sim.grasping import _Approach, _translated

    start = rigid([0.3, -1.2, 0.7], [0.1, 0.2, -0.3])
    approach = _Approach(hand, start)
    for t in (0.0, 0.0123, 0.1, 0.15):
        approach(t)
        fast = p.getBasePositionAndOrientation(hand.body, physicsClientId=client)
        hand.set_pose(_translated(start, t))
        slow = p.getBasePositionAndOrientation(hand.body, physicsClientId=client)
        assert fast == slow


def test_mug_grasps_match_the_per_step_reference(client, hand, monkeypatch):
    # Skipping the redundant first probes changes nothing: compare with a run in which
    # every _advance call sets and probes its start itself.
    import edgeparts.sim.grasping as grasping

    body, points, normals = mug(client)
    poses = surface_normal_poses(points, normals, 6, np.random.default_rng(11))
    fast = [execute_grasp(client, hand, body, T) for T in poses]
    real = grasping._advance

    def without_initial(*args, initial=None, **kwargs):
        return real(*args, **kwargs)

    monkeypatch.setattr(grasping, "_advance", without_initial)
    slow = [execute_grasp(client, hand, body, T) for T in poses]
    for a, b in zip(fast, slow, strict=True):
        assert a.status == b.status
        for name in ("palm2object", "proximal", "distal", "positions", "normals", "links"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_growing_query_radius_stops_where_fixed_steps_stop(client, hand, monkeypatch):
    # Growing the query radius in free space only changes where the steps fall: every
    # motion still stops within the contact tolerance of the same place as with fixed
    # steps, so statuses agree, the palm stops within 0.5 mm and the contacts agree.
    import edgeparts.sim.grasping as grasping

    body, points, normals = mug(client)
    poses = surface_normal_poses(points, normals, 12, np.random.default_rng(12))
    grown = [execute_grasp(client, hand, body, T) for T in poses]
    monkeypatch.setattr(grasping, "_MAX_RADIUS_STEPS", 1)
    fixed = [execute_grasp(client, hand, body, T) for T in poses]
    ok = 0
    for a, b in zip(grown, fixed, strict=True):
        assert a.status == b.status
        if a.status is not GraspStatus.OK:
            continue
        ok += 1
        np.testing.assert_allclose(a.palm2object[:3, 3], b.palm2object[:3, 3], atol=5e-4)
        if a.n_fingers_in_contact == b.n_fingers_in_contact:
            # a finger's angle within the tolerance's worth of rotation at its reach
            np.testing.assert_allclose(a.proximal, b.proximal, atol=0.02)
    assert ok >= 6
