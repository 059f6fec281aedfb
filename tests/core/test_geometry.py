"""Tests for edgeparts.geometry: references (scipy, slow loops), round trips, invariances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from edgeparts import geometry as g
from edgeparts.errors import InputError

N = 100


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def _scipy(q: np.ndarray) -> Rotation:
    return Rotation.from_quat(g.xyzw_from_wxyz(q))


def _random_transforms(n: int, rng: np.random.Generator) -> np.ndarray:
    return g.transform_from_pq(rng.normal(size=(n, 3)), g.random_quaternions(n, rng))


def _same_rotation(q1: np.ndarray, q2: np.ndarray, atol: float = 1e-12) -> bool:
    """Quaternions equal up to sign, row by row."""
    d = np.minimum(np.abs(q1 - q2).max(axis=-1), np.abs(q1 + q2).max(axis=-1))
    return bool((d <= atol).all())


# --- validators -----------------------------------------------------------------------------


def test_check_positions_coerces_to_float64():
    out = g.check_positions([[1, 2, 3], [4, 5, 6]])
    assert out.dtype == np.float64
    assert out.shape == (2, 3)
    np.testing.assert_array_equal(out, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize("shape", [(3,), (5, 2), (5, 4), (2, 5, 3), ()])
def test_check_positions_rejects_shapes(shape):
    with pytest.raises(InputError, match=r"Expected positions with shape \(n, 3\), got"):
        g.check_positions(np.zeros(shape))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_check_positions_rejects_non_finite(bad):
    x = np.zeros((4, 3))
    x[2, 1] = bad
    with pytest.raises(InputError, match=r"Expected points to be finite.*row 2"):
        g.check_positions(x, name="points")


def test_check_positions_rejects_non_numeric():
    with pytest.raises(InputError, match="numeric array"):
        g.check_positions([["a", "b", "c"]])
    with pytest.raises(InputError, match="numeric array"):
        g.check_positions([[1.0, 2.0], [3.0]])


def test_check_directions_renormalises_within_atol():
    d = np.array([[1.0 + 5e-7, 0.0, 0.0], [0.0, 0.6, 0.8]])
    out = g.check_directions(d)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, rtol=0, atol=1e-15)
    with pytest.raises(InputError, match=r"All normals must be unit vectors.*norm 2 at row 1"):
        g.check_directions([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]], name="normals")
    with pytest.raises(InputError, match="must be unit vectors"):
        g.check_directions(d, atol=1e-8)


def test_check_quaternions():
    q = g.random_quaternions(N, _rng())
    np.testing.assert_allclose(g.check_quaternions(q * (1 + 1e-7)), q, atol=1e-15)
    with pytest.raises(InputError, match=r"Expected quaternions with shape \(n, 4\), got \(5, 3\)"):
        g.check_quaternions(np.ones((5, 3)))
    with pytest.raises(InputError, match="must be unit quaternions"):
        g.check_quaternions(2 * q)
    with pytest.raises(InputError, match="finite"):
        g.check_quaternions([[np.nan, 0, 0, 1]])


def test_check_transforms():
    T = _random_transforms(N, _rng())
    np.testing.assert_array_equal(g.check_transforms(T), T)
    with pytest.raises(InputError, match=r"with shape \(n, 4, 4\), got \(4, 4\)"):
        g.check_transforms(np.eye(4))
    scaled = T.copy()
    scaled[7, :3, :3] *= 1.1
    with pytest.raises(InputError, match=r"rigid.*row 7 is not orthonormal"):
        g.check_transforms(scaled)
    mirrored = T.copy()
    mirrored[3, :3, 0] *= -1
    with pytest.raises(InputError, match="reflection"):
        g.check_transforms(mirrored)
    projective = T.copy()
    projective[0, 3, 0] = 0.5
    with pytest.raises(InputError, match=r"bottom row \(0, 0, 0, 1\)"):
        g.check_transforms(projective)


def test_check_weights():
    np.testing.assert_array_equal(g.check_weights(None, 3), np.ones(3))
    np.testing.assert_array_equal(g.check_weights([0, 1, 2], 3), [0.0, 1.0, 2.0])
    with pytest.raises(InputError, match="Expected weights to be non-negative, got -1"):
        g.check_weights([1, -1, 2], 3)
    with pytest.raises(InputError, match=r"with shape \(3,\)"):
        g.check_weights([1, 2], 3)
    with pytest.raises(InputError, match="positive sum"):
        g.check_weights([0, 0, 0], 3)
    with pytest.raises(InputError, match="finite"):
        g.check_weights([1, np.nan, 1], 3)
    with pytest.raises(InputError, match="non-negative integer"):
        g.check_weights(None, -1)


# --- quaternion algebra ---------------------------------------------------------------------


def test_quaternion_multiply_matches_matrix_product_and_broadcasts():
    rng = _rng(1)
    q1, q2 = g.random_quaternions(N, rng), g.random_quaternions(N, rng)
    R = g.matrix_from_quaternion(g.quaternion_multiply(q1, q2))
    np.testing.assert_allclose(
        R, g.matrix_from_quaternion(q1) @ g.matrix_from_quaternion(q2), atol=1e-14
    )
    single = g.quaternion_multiply(q1[0], q2)
    assert single.shape == (N, 4)
    np.testing.assert_allclose(single[5], g.quaternion_multiply(q1[0], q2[5]), atol=1e-15)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(g.quaternion_multiply(identity, q1), q1, atol=0)
    with pytest.raises(InputError, match="broadcast"):
        g.quaternion_multiply(q1, q2[:3])


def test_quaternion_conjugate_is_inverse():
    q = g.random_quaternions(N, _rng(2))
    prod = g.quaternion_multiply(q, g.quaternion_conjugate(q))
    np.testing.assert_allclose(prod, np.tile([1.0, 0, 0, 0], (N, 1)), atol=1e-15)


def test_canonical_quaternions():
    q = g.random_quaternions(N, _rng(3))
    c = g.canonical_quaternions(q)
    assert (c[:, 0] >= 0).all()
    assert _same_rotation(c, q, atol=0)
    np.testing.assert_array_equal(g.canonical_quaternions(-q), c)
    half_turns = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -0.6, 0.8], [-0.0, 0.0, 0.0, -1.0]])
    np.testing.assert_array_equal(
        g.canonical_quaternions(half_turns), [[0, 1, 0, 0], [0, 0, 0.6, -0.8], [0, 0, 0, 1]]
    )


def test_quaternion_angle_matches_scipy_and_ignores_sign():
    rng = _rng(4)
    q1, q2 = g.random_quaternions(N, rng), g.random_quaternions(N, rng)
    expected = (_scipy(q1).inv() * _scipy(q2)).magnitude()
    angle = g.quaternion_angle(q1, q2)
    np.testing.assert_allclose(angle, expected, atol=1e-12)
    np.testing.assert_allclose(g.quaternion_angle(-q1, q2), angle, atol=1e-15)
    np.testing.assert_allclose(g.quaternion_angle(q1, -q2), angle, atol=1e-15)
    np.testing.assert_allclose(g.quaternion_angle(q2, q1), angle, atol=1e-15)
    assert ((angle >= 0) & (angle <= np.pi)).all()
    np.testing.assert_allclose(g.quaternion_angle(q1, q1), 0.0, atol=1e-15)


def test_quaternion_angle_is_accurate_for_tiny_angles():
    rng = _rng(5)
    q = g.random_quaternions(N, rng)
    angles = np.geomspace(1e-12, 1e-4, N)
    delta = g.quaternion_from_rotvec(g.random_directions(N, rng) * angles[:, None])
    # arccos of the dot product would lose everything below ~1e-8 here.
    np.testing.assert_allclose(
        g.quaternion_angle(q, g.quaternion_multiply(q, delta)), angles, rtol=1e-3
    )


def test_rotate_vectors_matches_scipy_and_broadcasts():
    rng = _rng(6)
    q, v = g.random_quaternions(N, rng), rng.normal(size=(N, 3))
    np.testing.assert_allclose(g.rotate_vectors(q, v), _scipy(q).apply(v), atol=1e-14)
    np.testing.assert_allclose(g.rotate_vectors(q[0], v), _scipy(q[0]).apply(v), atol=1e-14)
    with pytest.raises(InputError, match="must be unit quaternions"):
        g.rotate_vectors(2 * q, v)


# --- rotation conversions -------------------------------------------------------------------


def test_matrix_quaternion_round_trip_matches_scipy():
    q = g.random_quaternions(N, _rng(7))
    R = g.matrix_from_quaternion(q)
    np.testing.assert_allclose(R, _scipy(q).as_matrix(), atol=1e-14)
    back = g.quaternion_from_matrix(R)
    assert (back[:, 0] >= 0).all()
    np.testing.assert_allclose(back, g.canonical_quaternions(q), atol=1e-14)
    ref = g.wxyz_from_xyzw(Rotation.from_matrix(R).as_quat())
    assert _same_rotation(back, ref, atol=1e-14)


def test_quaternion_from_matrix_at_half_turns():
    axes = g.random_directions(N, _rng(8))
    q = np.concatenate([np.zeros((N, 1)), axes], axis=1)
    back = g.quaternion_from_matrix(g.matrix_from_quaternion(q))
    assert _same_rotation(back, q, atol=1e-14)
    np.testing.assert_allclose(
        g.matrix_from_quaternion(back), g.matrix_from_quaternion(q), atol=1e-14
    )


def test_quaternion_from_matrix_rejects_non_rotations():
    with pytest.raises(InputError, match="not orthonormal"):
        g.quaternion_from_matrix(2 * np.eye(3))
    with pytest.raises(InputError, match="reflection"):
        g.quaternion_from_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InputError, match=r"shape \(\.\.\., 3, 3\), got \(3, 4\)"):
        g.quaternion_from_matrix(np.zeros((3, 4)))


unit_quaternions = (
    arrays(np.float64, 4, elements=st.floats(-1.0, 1.0))
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)


@settings(max_examples=200, deadline=None)
@given(unit_quaternions)
def test_property_quaternion_matrix_round_trip_is_canonical(q):
    back = g.quaternion_from_matrix(g.matrix_from_quaternion(q))
    assert back[0] >= 0
    if abs(q[0]) > 1e-6:  # otherwise the sign of a near-half-turn is legitimately ambiguous
        np.testing.assert_allclose(back, g.canonical_quaternions(q), atol=1e-12)
    else:
        assert _same_rotation(back, q, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, 3, elements=st.floats(-1.8, 1.8)))
def test_property_exp_log_round_trip(v):
    if np.linalg.norm(v) < np.pi - 1e-6:
        np.testing.assert_allclose(
            g.rotvec_from_quaternion(g.quaternion_from_rotvec(v)), v, atol=1e-12
        )


def _rotvecs_with_angles(angles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return g.random_directions(len(angles), rng) * angles[:, None]


@pytest.mark.parametrize(
    "angles",
    [
        np.linspace(0.0, np.pi - 1e-3, N),
        np.concatenate([[0.0], np.geomspace(1e-15, 1e-3, N - 1)]),
        np.pi - np.geomspace(1e-9, 1e-3, N),
    ],
    ids=["uniform", "near-zero", "near-pi"],
)
def test_exp_log_match_scipy(angles):
    rng = _rng(9)
    v = _rotvecs_with_angles(angles, rng)
    q = g.quaternion_from_rotvec(v)
    ref = Rotation.from_rotvec(v)
    np.testing.assert_allclose(q, g.wxyz_from_xyzw(ref.as_quat(canonical=True)), atol=1e-14)
    np.testing.assert_allclose(g.matrix_from_rotvec(v), ref.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(g.rotvec_from_quaternion(q), v, atol=1e-9)
    np.testing.assert_allclose(g.rotvec_from_quaternion(q), ref.as_rotvec(), atol=1e-9)
    np.testing.assert_allclose(g.rotvec_from_matrix(ref.as_matrix()), ref.as_rotvec(), atol=1e-9)
    np.testing.assert_allclose(g.rotvec_from_quaternion(-q), v, atol=1e-9)


def test_log_at_exactly_pi_and_beyond():
    rng = _rng(10)
    v = _rotvecs_with_angles(np.full(N, np.pi), rng)
    log = g.rotvec_from_matrix(g.matrix_from_rotvec(v))
    np.testing.assert_allclose(np.linalg.norm(log, axis=1), np.pi, atol=1e-12)
    np.testing.assert_allclose(g.matrix_from_rotvec(log), g.matrix_from_rotvec(v), atol=1e-12)
    big = _rotvecs_with_angles(rng.uniform(np.pi, 10.0, N), rng)
    np.testing.assert_allclose(
        g.matrix_from_rotvec(big), Rotation.from_rotvec(big).as_matrix(), atol=1e-13
    )
    assert (
        np.linalg.norm(g.rotvec_from_quaternion(g.quaternion_from_rotvec(big)), axis=1)
        <= np.pi + 1e-12
    ).all()


def test_xyzw_wxyz_round_trip_and_order():
    q = g.random_quaternions(N, _rng(11))
    np.testing.assert_array_equal(g.wxyz_from_xyzw(g.xyzw_from_wxyz(q)), q)
    np.testing.assert_array_equal(g.xyzw_from_wxyz([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])
    np.testing.assert_array_equal(g.wxyz_from_xyzw([2.0, 3.0, 4.0, 1.0]), [1.0, 2.0, 3.0, 4.0])


# --- random rotations -----------------------------------------------------------------------


def test_random_quaternions_are_uniform_on_so3():
    n = 100_000
    q = g.random_quaternions(n, _rng(12))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    R = g.matrix_from_quaternion(q)
    # Under the Haar measure every entry of R is a coordinate of a uniform unit vector: mean 0,
    # variance 1/3; and its square has mean 1/3, variance 4/45. With n = 1e5 the sample means
    # have standard deviations 1.8e-3 and 9.4e-4, so the tolerance 1e-2 is >= 5.4 sigma per
    # entry (a false failure has probability < 1e-6 over all 18 checks for any seed), and the
    # seed is fixed, so the test is deterministic. Concentrated or mis-ordered samplers fail.
    np.testing.assert_allclose(R.mean(axis=0), np.zeros((3, 3)), atol=1e-2)
    np.testing.assert_allclose((R**2).mean(axis=0), np.full((3, 3), 1 / 3), atol=1e-2)


def test_random_directions_are_uniform_on_sphere():
    n = 100_000
    d = g.random_directions(n, _rng(13))
    assert d.shape == (n, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-15)
    # Same argument as above: mean 0 and second moment I/3, standard deviations <= 1.8e-3.
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-2)
    np.testing.assert_allclose(d.T @ d / n, np.eye(3) / 3, atol=1e-2)


def test_random_functions_are_reproducible_and_need_a_generator():
    np.testing.assert_array_equal(
        g.random_quaternions(5, _rng(1)), g.random_quaternions(5, _rng(1))
    )
    assert g.random_directions(0, _rng()).shape == (0, 3)
    with pytest.raises(InputError, match=r"numpy\.random\.Generator"):
        g.random_quaternions(5, 42)
    with pytest.raises(InputError, match="non-negative integer"):
        g.random_directions(-1, _rng())
    with pytest.raises(TypeError):
        g.random_quaternions(5)  # no default generator


# --- poses and rigid transforms -------------------------------------------------------------


def test_transform_pq_round_trip():
    rng = _rng(14)
    p, q = rng.normal(size=(N, 3)), g.random_quaternions(N, rng)
    T = g.transform_from_pq(p, q)
    assert T.shape == (N, 4, 4)
    np.testing.assert_array_equal(T[:, 3], np.tile([0.0, 0, 0, 1], (N, 1)))
    p2, q2 = g.pq_from_transform(T)
    np.testing.assert_array_equal(p2, p)
    np.testing.assert_allclose(q2, g.canonical_quaternions(q), atol=1e-14)
    np.testing.assert_allclose(g.transform_from_pq(p2, q2), T, atol=1e-14)


def test_invert_transforms():
    T = _random_transforms(N, _rng(15))
    inv = g.invert_transforms(T)
    np.testing.assert_allclose(T @ inv, np.broadcast_to(np.eye(4), (N, 4, 4)), atol=1e-14)
    np.testing.assert_allclose(inv, np.linalg.inv(T), atol=1e-13)
    assert g.invert_transforms(T[0]).shape == (4, 4)
    with pytest.raises(InputError, match="rigid"):
        g.invert_transforms(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_concatenate_transforms():
    rng = _rng(16)
    a2b, b2c, c2d = (_random_transforms(N, rng) for _ in range(3))
    np.testing.assert_allclose(g.concatenate_transforms(a2b, b2c), b2c @ a2b, atol=1e-15)
    left = g.concatenate_transforms(g.concatenate_transforms(a2b, b2c), c2d)
    right = g.concatenate_transforms(a2b, g.concatenate_transforms(b2c, c2d))
    np.testing.assert_allclose(left, right, atol=1e-13)
    single = g.concatenate_transforms(a2b, b2c[0])
    assert single.shape == (N, 4, 4)
    np.testing.assert_allclose(single[9], b2c[0] @ a2b[9], atol=1e-15)
    with pytest.raises(InputError, match="broadcast"):
        g.concatenate_transforms(a2b, b2c[:3])


def test_transform_points_broadcasts_against_a_loop_reference():
    rng = _rng(17)
    T, points = _random_transforms(N, rng), rng.normal(size=(N, 3))
    single = g.transform_points(T[0], points)
    batch = g.transform_points(T, points)
    for i in range(N):
        np.testing.assert_allclose(single[i], (T[0] @ np.append(points[i], 1.0))[:3], atol=1e-14)
        np.testing.assert_allclose(batch[i], (T[i] @ np.append(points[i], 1.0))[:3], atol=1e-14)
    with pytest.raises(
        InputError, match=r"broadcast, got transforms a2b \(5, 4, 4\) and points \(3, 3\)"
    ):
        g.transform_points(T[:5], points[:3])
    sheared = T[0].copy()
    sheared[0, 1] += 0.1
    with pytest.raises(InputError, match="not orthonormal"):
        g.transform_points(sheared, points)


def test_transform_oriented_points_against_a_loop_reference():
    rng = _rng(18)
    T, p, d = _random_transforms(N, rng), rng.normal(size=(N, 3)), g.random_directions(N, rng)
    for a2b in (T, T[0]):
        new_p, new_d = g.transform_oriented_points(a2b, p, d)
        for i in range(N):
            Ti = a2b if a2b.ndim == 2 else a2b[i]
            np.testing.assert_allclose(new_p[i], Ti[:3, :3] @ p[i] + Ti[:3, 3], atol=1e-14)
            np.testing.assert_allclose(new_d[i], Ti[:3, :3] @ d[i], atol=1e-14)
    with pytest.raises(InputError, match="must be unit vectors"):
        g.transform_oriented_points(T, p, 3 * d)


def test_transform_poses_matches_matrix_product():
    rng = _rng(19)
    a2b, p, q = _random_transforms(N, rng), rng.normal(size=(N, 3)), g.random_quaternions(N, rng)
    for T in (a2b, a2b[0]):
        new_p, new_q = g.transform_poses(T, p, q)
        expected = T @ g.transform_from_pq(p, q)
        assert (new_q[:, 0] >= 0).all()
        np.testing.assert_allclose(g.transform_from_pq(new_p, new_q), expected, atol=1e-13)


def test_compose_and_invert_pq_match_transforms():
    rng = _rng(20)
    p1, q1 = rng.normal(size=(N, 3)), g.random_quaternions(N, rng)
    p2, q2 = rng.normal(size=(N, 3)), g.random_quaternions(N, rng)
    T1, T2 = g.transform_from_pq(p1, q1), g.transform_from_pq(p2, q2)
    p, q = g.compose_pq(p1, q1, p2, q2)
    np.testing.assert_allclose(g.transform_from_pq(p, q), T1 @ T2, atol=1e-13)
    pi, qi = g.invert_pq(p1, q1)
    assert (qi[:, 0] >= 0).all()
    np.testing.assert_allclose(g.transform_from_pq(pi, qi), g.invert_transforms(T1), atol=1e-13)
    p0, q0 = g.compose_pq(p1[0], q1[0], p2, q2)  # a single pose against a batch
    assert p0.shape == (N, 3)
    assert q0.shape == (N, 4)
    identity = g.compose_pq(*g.invert_pq(p1, q1), p1, q1)
    np.testing.assert_allclose(identity[0], 0.0, atol=1e-13)
    np.testing.assert_allclose(identity[1], np.tile([1.0, 0, 0, 0], (N, 1)), atol=1e-13)


# --- SE(3) tangent space --------------------------------------------------------------------


def _twist_matrix(xi: np.ndarray) -> np.ndarray:
    """The 4x4 matrix of a tangent vector [w, v]: the slow reference goes through expm."""
    w, v = xi[:3], xi[3:]
    M = np.zeros((4, 4))
    M[:3, :3] = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
    M[:3, 3] = v
    return M


def test_se3_exp_matches_the_matrix_exponential_and_log_inverts_it():
    from scipy.linalg import expm

    rng = _rng(3)
    xi = rng.normal(size=(30, 6)) * 0.9
    xi[0] = 0.0
    xi[1, :3] = 1e-10  # the small-angle branch
    xi[2, :3] = [np.pi - 1e-3, 0.0, 0.0]  # near the cut
    T = g.se3_exp(xi)
    assert T.shape == (30, 4, 4)
    for i in range(30):
        np.testing.assert_allclose(T[i], expm(_twist_matrix(xi[i])), atol=1e-12)
    np.testing.assert_allclose(g.se3_log(T), xi, atol=1e-9)
    np.testing.assert_allclose(g.se3_exp(xi[4]), T[4])  # one vector, no batch
    np.testing.assert_allclose(g.se3_exp(xi.reshape(5, 6, 6)), T.reshape(5, 6, 4, 4))


def test_se3_adjoint_moves_a_right_perturbation_to_the_left():
    rng = _rng(4)
    T = _random_transforms(10, rng)
    xi = rng.normal(size=(10, 6)) * 0.3
    left = g.se3_exp((g.se3_adjoint(T) @ xi[..., None])[..., 0])
    np.testing.assert_allclose(T @ g.se3_exp(xi) @ g.invert_transforms(T), left, atol=1e-12)


def test_se3_functions_reject_bad_input():
    with pytest.raises(InputError, match=r"shape \(\.\.\., 6\), got \(3,\)"):
        g.se3_exp(np.zeros(3))
    with pytest.raises(InputError, match="finite"):
        g.se3_exp([np.nan, 0, 0, 0, 0, 0])
    with pytest.raises(InputError, match="bottom row"):
        g.se3_log(np.zeros((4, 4)))
    with pytest.raises(InputError, match="shape"):
        g.se3_adjoint(np.eye(3))


# --------------------------------------------------------------------------- check_transform


def test_check_transform_returns_one_float64_matrix():
    T = g.transform_from_pq(
        np.array([[0.1, 0.2, 0.3]]), g.random_quaternions(1, np.random.default_rng(0))
    )[0]
    out = g.check_transform(T.astype(np.float32), "cam2world", atol=1e-5)
    assert out.shape == (4, 4)
    assert out.dtype == np.float64
    np.testing.assert_allclose(out, T, atol=1e-6)
    assert (
        g.check_transform([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]).dtype
        == np.float64
    )


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (np.eye(4)[None], r"cam2world with shape \(4, 4\), got \(1, 4, 4\)"),
        (np.eye(3), r"cam2world with shape \(4, 4\), got \(3, 3\)"),
        ("eye", "cam2world to be a numeric array"),
        (np.full((4, 4), np.nan), "cam2world to be finite"),
        (np.diag([1.0, 1.0, 1.0, 2.0]), r"bottom row \(0, 0, 0, 1\)"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "cam2world"),
    ],
)
def test_check_transform_names_the_input_on_bad_values(value, match):
    with pytest.raises(InputError, match=match):
        g.check_transform(value, "cam2world")


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        (3, True),
        (np.int64(3), True),
        (np.uint8(0), True),
        (-2, True),
        (True, False),
        (np.bool_(True), False),
        (3.0, False),
        ("3", False),
        (None, False),
    ],
)
def test_is_integer_takes_python_and_numpy_integers_but_no_bools(value, expected):
    assert g.is_integer(value) is expected
