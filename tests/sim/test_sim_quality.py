"""Ferrari-Canny quality: slow references, analytic cases, invariances and errors."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, Delaunay
from scipy.spatial.transform import Rotation

from edgeparts.errors import InputError
from edgeparts.sim.quality import (
    QHULL_OPTIONS,
    GraspQuality,
    QualitySettings,
    ferrari_canny,
    grasp_wrenches,
    max_radius,
)

RADIUS = 0.05  # a 5 cm sphere
CENTRE = np.zeros(3)
TETRA = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)


def sphere_contacts(directions, radius=RADIUS, centre=CENTRE):
    """Contacts on a sphere at outward ``directions``; normals point into the sphere."""
    d = np.asarray(directions, dtype=float)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    return centre + radius * d, -d


def three_finger_grasp(rng, fingers=3, per_finger=4):
    """Contacts clustered in one patch per finger, fingers spread around the z axis."""
    dirs = []
    for k in range(fingers):
        azimuth = 2 * np.pi * k / fingers + rng.normal(0, 0.2)
        for _ in range(per_finger):
            a, z = azimuth + rng.normal(0, 0.13), rng.normal(0, 0.2)
            dirs.append([np.cos(a) * np.cos(z), np.sin(a) * np.cos(z), np.sin(z)])
    return sphere_contacts(dirs)


def random_tangents(rng, normals):
    t = rng.normal(size=normals.shape)
    t -= np.sum(t * normals, axis=1, keepdims=True) * normals
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def loop_wrenches(positions, normals, centre, scale, mu, n_edges, tangents):
    """Slow reference of grasp_wrenches: one contact and one edge at a time."""
    rows = []
    for p, n, t in zip(positions, normals, tangents, strict=True):
        n = n / np.linalg.norm(n)
        u = t - np.dot(t, n) * n
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        for j in range(n_edges):
            angle = 2 * np.pi * j / n_edges
            f = n + mu * (np.cos(angle) * u + np.sin(angle) * v)
            rows.append(np.concatenate([f, np.cross(p - centre, f) / scale]))
    return np.array(rows)


def brute_force_epsilon(wrenches, tol=1e-9):
    """Slow reference: enumerate every hyperplane through 6 wrenches that supports them all.

    Epsilon is the smallest distance from the origin to a supporting hyperplane, 0 if the
    origin is on or beyond one. No qhull: only linear algebra on each 6-subset.
    """
    m = len(wrenches)
    best = np.inf
    for subset in itertools.combinations(range(m), 6):
        pts = wrenches[list(subset)]
        # hyperplane a.x = b through the 6 points: null space of [pts, -1]
        A = np.hstack([pts, -np.ones((6, 1))])
        _, s, vt = np.linalg.svd(A)
        if s[-1] < 1e-9 * s[0]:  # the 6 points are affinely dependent: no unique plane
            continue
        a, b = vt[-1, :6], vt[-1, 6]
        norm = np.linalg.norm(a)
        a, b = a / norm, b / norm
        side = wrenches @ a - b
        if (side <= tol).all():
            pass
        elif (side >= -tol).all():
            a, b = -a, -b
        else:
            continue  # not a supporting hyperplane
        # all points satisfy a.x <= b; origin strictly inside needs b > 0
        if b <= tol:
            return 0.0
        best = min(best, b)
    return 0.0 if not np.isfinite(best) else float(best)


def in_hull(point, wrenches):
    """True if ``point`` is a convex combination of ``wrenches`` (a feasibility LP)."""
    m = len(wrenches)
    A_eq = np.vstack([wrenches.T, np.ones((1, m))])
    b_eq = np.concatenate([point, [1.0]])
    res = linprog(np.zeros(m), A_eq=A_eq, b_eq=b_eq, bounds=[(0, None)] * m, method="highs")
    return res.status == 0


# --- references --------------------------------------------------------------------------


def test_wrenches_match_a_slow_loop():
    rng = np.random.default_rng(0)
    positions, normals = three_finger_grasp(rng)
    normals = normals * rng.uniform(0.5, 2.0, size=(len(normals), 1))  # any non-zero length
    tangents = random_tangents(rng, normals / np.linalg.norm(normals, axis=1, keepdims=True))
    centre = np.array([0.001, -0.002, 0.003])
    settings = QualitySettings(mu=0.4, n_edges=6)
    got = grasp_wrenches(positions, normals, centre, 0.07, settings, tangents=tangents)
    want = loop_wrenches(positions, normals, centre, 0.07, 0.4, 6, tangents)
    assert got.shape == (12 * 6, 6)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-15)


def test_per_contact_friction_matches_the_slow_loop_contact_by_contact():
    rng = np.random.default_rng(3)
    positions, normals = three_finger_grasp(rng)
    tangents = random_tangents(rng, normals)
    mu = rng.uniform(0.1, 1.0, size=len(positions))
    centre = np.zeros(3)
    settings = QualitySettings(mu=0.3, n_edges=8)
    got = grasp_wrenches(positions, normals, centre, 0.07, settings, tangents, friction=mu)
    for i in range(len(positions)):
        one = loop_wrenches(positions[i : i + 1], normals[i : i + 1], centre, 0.07, mu[i], 8,
                            tangents[i : i + 1])  # fmt: skip
        np.testing.assert_allclose(got[8 * i : 8 * i + 8], one, atol=1e-15)
    # equal coefficients are the settings' mu; more friction on every contact never hurts
    same = grasp_wrenches(positions, normals, centre, 0.07, settings, tangents)
    np.testing.assert_array_equal(
        grasp_wrenches(positions, normals, centre, 0.07, settings, tangents,
                       friction=np.full(len(positions), 0.3)),
        same,
    )  # fmt: skip
    low = ferrari_canny(positions, normals, centre, 0.07, settings, tangents, friction=mu)
    high = ferrari_canny(positions, normals, centre, 0.07, settings, tangents, friction=mu + 0.2)
    assert high.epsilon >= low.epsilon
    with pytest.raises(InputError, match=r"shape \(12,\)"):
        grasp_wrenches(positions, normals, centre, 0.07, settings, friction=mu[:3])
    with pytest.raises(InputError, match="> 0 and finite"):
        grasp_wrenches(positions, normals, centre, 0.07, settings, friction=-mu)


def test_edges_have_unit_normal_component_and_mu_tangent():
    positions, normals = sphere_contacts(TETRA)
    w = grasp_wrenches(positions, normals, CENTRE, RADIUS, QualitySettings(mu=0.3))
    forces = w[:, :3].reshape(4, 8, 3)
    along = np.einsum("kej,kj->ke", forces, normals)
    np.testing.assert_allclose(along, 1.0, atol=1e-15)
    tangential = forces - along[..., None] * normals[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(tangential, axis=-1), 0.3, atol=1e-15)
    # default tangents are orthogonal to the normals and the edges go round the cone
    assert len(np.unique(np.round(tangential[0], 12), axis=0)) == 8


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_epsilon_matches_brute_force_facet_enumeration(seed):
    rng = np.random.default_rng(seed)
    directions = TETRA + rng.normal(0, 0.15, size=TETRA.shape)
    positions, normals = sphere_contacts(directions)
    settings = QualitySettings(mu=0.5, n_edges=4)  # 16 wrenches: 8008 6-subsets
    tangents = random_tangents(rng, normals)
    quality = ferrari_canny(positions, normals, CENTRE, RADIUS, settings, tangents=tangents)
    wrenches = grasp_wrenches(positions, normals, CENTRE, RADIUS, settings, tangents=tangents)
    assert quality.epsilon > 0.05
    assert quality.epsilon == pytest.approx(brute_force_epsilon(wrenches), abs=1e-9)


def test_epsilon_is_the_minimum_of_the_support_function():
    rng = np.random.default_rng(4)
    positions, normals = three_finger_grasp(rng)
    quality = ferrari_canny(positions, normals, CENTRE, RADIUS)
    wrenches = grasp_wrenches(positions, normals, CENTRE, RADIUS)
    assert quality.epsilon > 0
    # h(d) = max_i w_i . d >= epsilon for every unit direction d ...
    d = rng.normal(size=(20000, 6))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    assert (wrenches @ d.T).max(axis=0).min() >= quality.epsilon - 1e-12
    # ... with equality at the nearest facet's normal
    hull = ConvexHull(wrenches, qhull_options=QHULL_OPTIONS)
    nearest = hull.equations[np.argmax(hull.equations[:, -1]), :6]
    assert (wrenches @ nearest).max() == pytest.approx(quality.epsilon, abs=1e-12)
    # and the ball of that radius touches the boundary there: LP membership either side
    assert in_hull(0.999 * quality.epsilon * nearest, wrenches)
    assert not in_hull(1.001 * quality.epsilon * nearest, wrenches)


def test_volume_matches_a_delaunay_triangulation():
    rng = np.random.default_rng(5)
    positions, normals = three_finger_grasp(rng, per_finger=2)
    wrenches = grasp_wrenches(positions, normals, CENTRE, RADIUS)
    tri = Delaunay(wrenches)
    simplices = wrenches[tri.simplices]
    edges = simplices[:, 1:] - simplices[:, :1]
    volume = np.abs(np.linalg.det(edges)).sum() / 720.0  # 6! = 720
    quality = ferrari_canny(positions, normals, CENTRE, RADIUS)
    assert quality.volume == pytest.approx(volume, rel=1e-9)


def test_qhull_options_agree_with_scipy_default():
    rng = np.random.default_rng(6)
    positions, normals = three_finger_grasp(rng)
    wrenches = grasp_wrenches(positions, normals, CENTRE, RADIUS)
    fast = ConvexHull(wrenches, qhull_options=QHULL_OPTIONS)
    default = ConvexHull(wrenches)
    assert fast.equations[:, -1].max() == pytest.approx(default.equations[:, -1].max(), abs=1e-12)
    assert fast.volume == pytest.approx(default.volume, rel=1e-12)


# --- analytic cases ----------------------------------------------------------------------


def test_antipodal_pinch_has_zero_epsilon():
    # two point contacts cannot resist a torque about the line joining them: flat 6-D hull
    positions, normals = sphere_contacts([[1, 0, 0], [-1, 0, 0]])
    quality = ferrari_canny(positions, normals, CENTRE, RADIUS, QualitySettings(mu=1.0))
    assert quality.epsilon == 0.0
    assert quality.volume == 0.0
    assert not quality.success


def test_fewer_than_seven_wrenches_is_degenerate():
    positions, normals = sphere_contacts(TETRA[:2])
    quality = ferrari_canny(positions, normals, CENTRE, RADIUS, QualitySettings(n_edges=3))
    assert (quality.epsilon, quality.volume) == (0.0, 0.0)
    empty = ferrari_canny(np.zeros((0, 3)), np.zeros((0, 3)), CENTRE, RADIUS)
    assert (empty.epsilon, empty.n_contacts) == (0.0, 0)


@pytest.mark.parametrize(
    "directions",
    [
        TETRA,
        [[np.cos(a), np.sin(a), 0.0] for a in 2 * np.pi * np.arange(3) / 3],
        [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
    ],
    ids=["tetrahedron", "equator-3", "octahedron"],
)
def test_symmetric_grasps_are_force_closure_and_improve_with_friction(directions):
    positions, normals = sphere_contacts(directions)
    mus = [0.1, 0.2, 0.3, 0.5, 1.0]
    eps = [
        ferrari_canny(positions, normals, CENTRE, RADIUS, QualitySettings(mu=m)).epsilon
        for m in mus
    ]
    assert eps[0] > 0
    assert np.all(np.diff(eps) > 1e-6)


def test_contacts_on_one_side_have_zero_epsilon():
    # contacts on the bottom cap push up; their cones (half-angle atan 0.3 = 17 deg) stay
    # above the horizontal, so no net downward force is possible
    rng = np.random.default_rng(7)
    tilt = rng.uniform(0, np.radians(30), size=8)
    azimuth = rng.uniform(0, 2 * np.pi, size=8)
    directions = np.stack(
        [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)], axis=1
    )
    positions, normals = sphere_contacts(directions)
    quality = ferrari_canny(positions, normals, CENTRE, RADIUS)
    assert quality.epsilon == 0.0
    assert quality.volume > 0.0  # the hull is full-dimensional, the origin is outside


def test_success_uses_the_threshold_and_as_dict_is_json():
    positions, normals = sphere_contacts(TETRA)
    eps = ferrari_canny(positions, normals, CENTRE, RADIUS).epsilon
    above = ferrari_canny(positions, normals, CENTRE, RADIUS, QualitySettings(threshold=eps / 2))
    below = ferrari_canny(positions, normals, CENTRE, RADIUS, QualitySettings(threshold=eps * 2))
    assert above.success
    assert not below.success
    record = json.loads(json.dumps(above.as_dict()))
    assert record == {
        "epsilon": eps,
        "volume": above.volume,
        "success": True,
        "mu": 0.3,
        "n_edges": 8,
        "threshold": eps / 2,
        "torque_scale": RADIUS,
        "n_contacts": 4,
    }
    assert isinstance(above, GraspQuality)


def test_max_radius():
    vertices = np.array([[0.0, 0, 0], [0.03, 0, 0], [0, 0.04, 0]])
    assert max_radius(vertices, [0.0, 0.0, 0.0]) == pytest.approx(0.04)
    assert max_radius(vertices, [0.0, 0.04, 0.0]) == pytest.approx(0.05)


# --- invariances -------------------------------------------------------------------------


def test_rigid_transform_leaves_epsilon_unchanged():
    rng = np.random.default_rng(8)
    positions, normals = three_finger_grasp(rng)
    tangents = random_tangents(rng, normals)
    centre = np.array([0.002, 0.001, -0.003])
    before = ferrari_canny(positions, normals, centre, RADIUS, tangents=tangents)
    R = Rotation.random(random_state=9).as_matrix()
    t = np.array([0.3, -0.2, 0.5])
    after = ferrari_canny(
        positions @ R.T + t, normals @ R.T, R @ centre + t, RADIUS, tangents=tangents @ R.T
    )
    assert before.epsilon > 0
    assert after.epsilon == pytest.approx(before.epsilon, abs=1e-9)
    assert after.volume == pytest.approx(before.volume, rel=1e-9)


def test_permuting_contacts_leaves_epsilon_unchanged():
    rng = np.random.default_rng(10)
    positions, normals = three_finger_grasp(rng)
    tangents = random_tangents(rng, normals)
    order = rng.permutation(len(positions))
    before = ferrari_canny(positions, normals, CENTRE, RADIUS, tangents=tangents)
    after = ferrari_canny(
        positions[order], normals[order], CENTRE, RADIUS, tangents=tangents[order]
    )
    assert after.epsilon == pytest.approx(before.epsilon, abs=1e-12)
    assert after.volume == pytest.approx(before.volume, rel=1e-12)


def test_scaling_the_object_with_the_torque_scale_leaves_epsilon_unchanged():
    rng = np.random.default_rng(11)
    positions, normals = three_finger_grasp(rng)
    centre = np.array([0.001, 0.002, 0.0])
    before = ferrari_canny(positions, normals, centre, RADIUS)
    for s in (0.1, 3.0, 20.0):
        after = ferrari_canny(s * positions, normals, s * centre, s * RADIUS)
        assert after.epsilon == pytest.approx(before.epsilon, abs=1e-9)
    # without the scaling (torques in metres on a 5 cm object) epsilon is different
    unscaled = ferrari_canny(positions, normals, centre, 1.0)
    assert abs(unscaled.epsilon - before.epsilon) > 0.1 * before.epsilon
    assert unscaled.torque_scale == 1.0


# --- errors ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mu": 0.0}, "mu"),
        ({"mu": float("inf")}, "mu"),
        ({"mu": float("nan")}, "mu"),
        ({"n_edges": 2}, "n_edges"),
        ({"n_edges": 8.0}, "n_edges"),
        ({"n_edges": True}, "n_edges"),
        ({"threshold": -0.1}, "threshold"),
    ],
)
def test_settings_errors(kwargs, match):
    with pytest.raises(InputError, match=match):
        QualitySettings(**kwargs)


def test_input_errors():
    positions, normals = sphere_contacts(TETRA)
    with pytest.raises(InputError, match=r"positions with shape \(n, 3\)"):
        ferrari_canny(positions[:, :2], normals, CENTRE, RADIUS)
    with pytest.raises(InputError, match="normals with the shape of positions"):
        ferrari_canny(positions, normals[:3], CENTRE, RADIUS)
    bad = positions.copy()
    bad[2, 0] = np.nan
    with pytest.raises(InputError, match="positions to be finite"):
        ferrari_canny(bad, normals, CENTRE, RADIUS)
    zero = normals.copy()
    zero[1] = 0.0
    with pytest.raises(InputError, match=r"normals to be non-zero.*row 1"):
        ferrari_canny(positions, zero, CENTRE, RADIUS)
    with pytest.raises(InputError, match=r"centre with shape \(3,\)"):
        ferrari_canny(positions, normals, np.zeros(2), RADIUS)
    with pytest.raises(InputError, match="centre to be finite"):
        ferrari_canny(positions, normals, [0.0, np.inf, 0.0], RADIUS)
    with pytest.raises(InputError, match="torque_scale"):
        ferrari_canny(positions, normals, CENTRE, 0.0)
    with pytest.raises(InputError, match="settings to be a QualitySettings"):
        ferrari_canny(positions, normals, CENTRE, RADIUS, settings={"mu": 0.3})
    with pytest.raises(InputError, match=r"tangents not parallel.*row 0"):
        ferrari_canny(positions, normals, CENTRE, RADIUS, tangents=normals * 2)
    with pytest.raises(InputError, match="tangents with the shape of normals"):
        ferrari_canny(positions, normals, CENTRE, RADIUS, tangents=normals[:2])
    with pytest.raises(InputError, match="vertices with at least one row"):
        max_radius(np.zeros((0, 3)), CENTRE)
    with pytest.raises(InputError, match="maximum radius of 0"):
        max_radius(np.zeros((2, 3)), CENTRE)


def test_sphere_figures_of_the_simulation_issue():
    # The issue's sanity figures on a 5 cm sphere at mu = 0.4: three contacts 120 deg apart
    # on the equator ~0.22, six axis-aligned contacts ~0.33; the same in millimetres.
    radius = 0.05
    angles = np.radians([0.0, 120.0, 240.0])
    ring = radius * np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)
    settings = QualitySettings(mu=0.4)
    three = ferrari_canny(ring, -ring / radius, np.zeros(3), radius, settings)
    assert three.epsilon == pytest.approx(0.222, abs=0.005)
    axes = radius * np.concatenate([np.eye(3), -np.eye(3)])
    six = ferrari_canny(axes, -axes / radius, np.zeros(3), radius, settings)
    assert six.epsilon == pytest.approx(0.327, abs=0.005)
    in_mm = ferrari_canny(ring * 1000, -ring / radius, np.zeros(3), radius * 1000, settings)
    assert in_mm.epsilon == pytest.approx(three.epsilon, rel=1e-9)


# --- fast paths ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_skipping_the_volume_keeps_epsilon_and_success(seed):
    rng = np.random.default_rng(100 + seed)
    fingers = int(rng.integers(2, 4))
    positions, normals = three_finger_grasp(rng, fingers=fingers, per_finger=3)
    full = ferrari_canny(positions, normals, CENTRE, RADIUS)
    fast = ferrari_canny(positions, normals, CENTRE, RADIUS, volume=False)
    assert fast.epsilon == pytest.approx(full.epsilon, abs=1e-9)
    assert fast.success == full.success
    assert np.isnan(fast.volume)
    assert fast.as_dict()["volume"] is None
    json.dumps(fast.as_dict(), allow_nan=False)


def test_one_sided_contacts_skip_the_hull_without_volume(monkeypatch):
    # all contacts push up: the forces lie in a half-space, epsilon is 0 without a 6-D hull
    tilt = np.radians([5.0, 10.0, 20.0, 25.0])
    azimuth = np.radians([0.0, 100.0, 200.0, 300.0])
    directions = np.stack(
        [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)], axis=1
    )
    positions, normals = sphere_contacts(directions)
    import edgeparts.sim.quality as quality

    calls = []
    real = quality.ConvexHull

    def counting(points, *args, **kwargs):
        calls.append(np.shape(points)[1])
        return real(points, *args, **kwargs)

    monkeypatch.setattr(quality, "ConvexHull", counting)
    fast = ferrari_canny(positions, normals, CENTRE, RADIUS, volume=False)
    assert fast.epsilon == 0.0
    assert 6 not in calls  # only 3-D hulls of the forces were built
    assert ferrari_canny(positions, normals, CENTRE, RADIUS).volume > 0.0


def test_a_failing_exact_hull_falls_back_to_the_joggled_one(monkeypatch):
    import edgeparts.sim.quality as quality

    rng = np.random.default_rng(8)
    positions, normals = three_finger_grasp(rng)
    exact = ferrari_canny(positions, normals, CENTRE, RADIUS)
    real = quality.ConvexHull

    def topology_error(points, qhull_options=None, **kwargs):
        if qhull_options == quality.QHULL_OPTIONS:
            raise quality.QhullError("QH6271 qhull topology error (qh_check_dupridge)")
        return real(points, qhull_options=qhull_options, **kwargs)

    monkeypatch.setattr(quality, "ConvexHull", topology_error)
    joggled = ferrari_canny(positions, normals, CENTRE, RADIUS)
    assert exact.epsilon > 0.0
    assert joggled.epsilon == pytest.approx(exact.epsilon, abs=1e-8)
    assert joggled.volume == pytest.approx(exact.volume, rel=1e-6)
    # a flat input still has epsilon 0 on the fallback path
    pinch = sphere_contacts([[1, 0, 0], [-1, 0, 0]])
    flat = ferrari_canny(*pinch, CENTRE, RADIUS, QualitySettings(mu=1.0))
    assert (flat.epsilon, flat.volume) == (0.0, 0.0)


def test_without_volume_the_joggled_hull_comes_first_and_the_exact_one_is_its_fallback(
    monkeypatch,
):
    import edgeparts.sim.quality as quality

    rng = np.random.default_rng(8)
    positions, normals = three_finger_grasp(rng)
    exact = ferrari_canny(positions, normals, CENTRE, RADIUS)
    real = quality.ConvexHull
    used = []

    def record(points, qhull_options=None, **kwargs):
        if np.shape(points)[1] == 6:
            used.append(qhull_options)
        return real(points, qhull_options=qhull_options, **kwargs)

    monkeypatch.setattr(quality, "ConvexHull", record)
    fast = ferrari_canny(positions, normals, CENTRE, RADIUS, volume=False)
    assert used == [quality.JOGGLE_OPTIONS]
    assert fast.epsilon == pytest.approx(exact.epsilon, abs=1e-9)

    def joggle_error(points, qhull_options=None, **kwargs):
        if qhull_options == quality.JOGGLE_OPTIONS:
            raise quality.QhullError("QH6154 qhull precision error")
        return record(points, qhull_options=qhull_options, **kwargs)

    used.clear()
    monkeypatch.setattr(quality, "ConvexHull", joggle_error)
    fallback = ferrari_canny(positions, normals, CENTRE, RADIUS, volume=False)
    assert used == [quality.QHULL_OPTIONS]
    assert fallback.epsilon == exact.epsilon
