"""Tests of edgeparts.bags.TfBuffer against a slow reference (scipy Slerp, matrices by hand)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from edgeparts.bags import TfBuffer
from edgeparts.errors import InputError


def _random_transforms(rng: np.random.Generator, n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 31)).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


def _reference_edge(stamps: np.ndarray, T: np.ndarray, t: int) -> np.ndarray:
    """child2parent at t by scipy: Slerp of rotations, lerp of translations."""
    rot = Slerp(stamps.astype(float), Rotation.from_matrix(T[:, :3, :3]))
    out = np.eye(4)
    out[:3, :3] = rot([float(t)]).as_matrix()[0]
    for k in range(3):
        out[k, 3] = np.interp(float(t), stamps.astype(float), T[:, k, 3])
    return out


@pytest.fixture
def chain():
    """base -(static)-> a -(dynamic)-> b -(dynamic)-> c, and a -(dynamic)-> d."""
    rng = np.random.default_rng(7)
    buf = TfBuffer()
    a2base = _random_transforms(rng, 1)[0]
    s_ab = np.array([0, 100, 250, 400])
    s_bc = np.array([50, 150, 300, 450])
    s_ad = np.array([0, 200, 400])
    T_ab, T_bc, T_ad = (_random_transforms(rng, len(s)) for s in (s_ab, s_bc, s_ad))
    buf.add("base", "a", [0], a2base, static=True)
    buf.add("a", "b", s_ab, T_ab)
    buf.add("b", "c", s_bc, T_bc)
    buf.add("a", "d", s_ad, T_ad)
    ref = {"a2base": a2base, "ab": (s_ab, T_ab), "bc": (s_bc, T_bc), "ad": (s_ad, T_ad)}
    return buf, ref


def test_lookup_matches_slow_composition(chain):
    buf, ref = chain
    for t in (50, 123, 250, 399, 400):
        b2a = _reference_edge(*ref["ab"], t)
        c2b = _reference_edge(*ref["bc"], t)
        expected = ref["a2base"] @ b2a @ c2b
        np.testing.assert_allclose(buf.lookup("base", "c", t), expected, atol=1e-9)
        # The inverse direction.
        np.testing.assert_allclose(buf.lookup("c", "base", t), np.linalg.inv(expected), atol=1e-9)
        # Through a common ancestor that is not the root: c -> d via a.
        d2a = _reference_edge(*ref["ad"], t)
        np.testing.assert_allclose(
            buf.lookup("d", "c", t), np.linalg.inv(d2a) @ b2a @ c2b, atol=1e-9
        )


def test_interpolation_at_midpoint_is_slerp_and_lerp():
    T = np.tile(np.eye(4), (2, 1, 1))
    T[1, :3, :3] = Rotation.from_rotvec([0.0, 0.0, 1.2]).as_matrix()
    T[1, :3, 3] = [1.0, -2.0, 4.0]
    buf = TfBuffer()
    buf.add("p", "c", [1000, 3000], T)
    mid = buf.lookup("p", "c", 2000)
    np.testing.assert_allclose(mid[:3, 3], [0.5, -1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(
        mid[:3, :3], Rotation.from_rotvec([0.0, 0.0, 0.6]).as_matrix(), atol=1e-12
    )


def test_lookup_many_equals_loop(chain):
    buf, _ = chain
    stamps = np.array([50, 77, 250, 333, 400])
    many = buf.lookup_many("d", "c", stamps)
    assert many.shape == (5, 4, 4)
    for k, t in enumerate(stamps):
        np.testing.assert_allclose(many[k], buf.lookup("d", "c", int(t)), atol=1e-12)
    assert buf.lookup_many("base", "c", np.zeros(0, np.int64)).shape == (0, 4, 4)


def test_identity_and_static_only():
    buf = TfBuffer()
    T = _random_transforms(np.random.default_rng(1), 1)[0]
    buf.add("/world", "/cam", 0, T, static=True)
    assert buf.frames == ("cam", "world")
    np.testing.assert_allclose(buf.lookup("world", "cam", 10**15), T)
    np.testing.assert_allclose(buf.lookup("cam", "cam", 5), np.eye(4))
    assert buf.is_static("world", "cam")


def test_extrapolation_error_names_frames_stamp_and_span(chain):
    buf, _ = chain
    with pytest.raises(InputError, match=r"a -> b at 401 ns: its samples span 0 \.\. 400 ns"):
        buf.lookup("base", "b", 401)
    with pytest.raises(InputError, match=r"b -> c at 10 ns: its samples span 50 \.\. 450 ns"):
        buf.lookup("base", "c", 10)
    # Within an allowed extrapolation the nearest sample is used.
    np.testing.assert_allclose(
        buf.lookup("a", "b", 420, max_extrapolation_ns=20), buf.lookup("a", "b", 400)
    )
    loose = TfBuffer(max_extrapolation_ns=100)
    loose.add("a", "b", [0, 10], np.tile(np.eye(4), (2, 1, 1)))
    np.testing.assert_allclose(loose.lookup("a", "b", 110), np.eye(4))


def test_two_parents_and_cycles_are_errors():
    buf = TfBuffer()
    buf.add("a", "b", [0], np.eye(4))
    with pytest.raises(InputError, match="Frame 'b' has two parents, 'a' and 'x'"):
        buf.add("x", "b", [0], np.eye(4))
    buf.add("b", "c", [0], np.eye(4))
    with pytest.raises(InputError, match="would close a cycle"):
        buf.add("c", "a", [0], np.eye(4))
    with pytest.raises(InputError, match="is dynamic and cannot also be static"):
        buf.add("a", "b", [0], np.eye(4), static=True)


def test_unknown_and_unconnected_frames_list_known_frames():
    buf = TfBuffer()
    buf.add("a", "b", [0], np.eye(4), static=True)
    buf.add("x", "y", [0], np.eye(4), static=True)
    with pytest.raises(InputError, match="Unknown tf frame 'q'; known frames are a, b, x, y"):
        buf.lookup("a", "q", 0)
    with pytest.raises(InputError, match="'y' and 'b' are not connected"):
        buf.lookup("b", "y", 0)
    assert buf.has_frame("a")
    assert not buf.has_frame("q")


def test_out_of_order_stamps_are_sorted_and_duplicates_keep_last():
    rng = np.random.default_rng(3)
    T = _random_transforms(rng, 4)
    buf = TfBuffer()
    buf.add("p", "c", [300, 100], T[[2, 0]])
    buf.add("p", "c", [200, 100], T[[1, 3]])  # 100 again: the later sample wins
    np.testing.assert_array_equal(buf.edge_stamps("p", "c"), [100, 200, 300])
    np.testing.assert_allclose(buf.lookup("p", "c", 100), T[3], atol=1e-12)
    np.testing.assert_allclose(buf.lookup("p", "c", 200), T[1], atol=1e-12)
    expected = _reference_edge(np.array([100, 200, 300]), T[[3, 1, 2]], 250)
    np.testing.assert_allclose(buf.lookup("p", "c", 250), expected, atol=1e-9)


def test_quaternion_sign_flips_take_the_short_arc():
    # Rotations of 170 and -170 degrees about z: the short arc passes through 180 degrees.
    T = np.tile(np.eye(4), (2, 1, 1))
    T[0, :3, :3] = Rotation.from_rotvec([0, 0, np.radians(170)]).as_matrix()
    T[1, :3, :3] = Rotation.from_rotvec([0, 0, np.radians(-170)]).as_matrix()
    buf = TfBuffer()
    buf.add("p", "c", [0, 10], T)
    mid = buf.lookup("p", "c", 5)
    np.testing.assert_allclose(mid[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-9)


def test_latest_before():
    buf = TfBuffer()
    buf.add("cam", "object", [10, 20, 30], np.tile(np.eye(4), (3, 1, 1)))
    assert buf.latest_before("cam", "object", 25) == 20
    assert buf.latest_before("cam", "object", 30) == 30
    assert buf.latest_before("cam", "object", 5) is None
    assert buf.latest_before("cam", "nothing", 25) is None


def test_bad_inputs():
    buf = TfBuffer()
    with pytest.raises(InputError, match="Expected 2 integer stamps"):
        buf.add("a", "b", [0], np.tile(np.eye(4), (2, 1, 1)))
    with pytest.raises(InputError, match="two different frames"):
        buf.add("a", "a", [0], np.eye(4))
    with pytest.raises(InputError, match="rigid"):
        buf.add("a", "b", [0], np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(InputError, match="max_extrapolation_ns >= 0"):
        TfBuffer(-1)


def test_samples_returns_the_raw_edge(chain):
    buf, ref = chain
    stamps, T = buf.samples("a", "b")
    np.testing.assert_array_equal(stamps, ref["ab"][0])
    np.testing.assert_allclose(T, ref["ab"][1], atol=1e-12)
    stamps, T = buf.samples("base", "a")
    assert T.shape == (1, 4, 4)
    np.testing.assert_allclose(T[0], ref["a2base"], atol=1e-12)
    with pytest.raises(InputError, match=r"No tf edge base -> c; the edges are base -> a"):
        buf.samples("base", "c")
