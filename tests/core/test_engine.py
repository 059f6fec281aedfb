"""Tests of the compiled kernel sums in edgeparts._engine."""

from __future__ import annotations

import numpy as np
import pytest

from edgeparts import _engine


def test_fast_exp_matches_numpy_on_its_range():
    x = np.concatenate([np.linspace(-60.0, 0.0, 200_001), [-1e-300, -0.0, -59.999999]])
    got = np.array([_engine._exp_neg(v) for v in x[::97]] + [_engine._exp_neg(v) for v in x[-3:]])
    want = np.exp(np.concatenate([x[::97], x[-3:]]))
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)


def test_fast_exp_flushes_below_the_threshold():
    assert _engine._exp_neg(-60.0000001) == 0.0
    assert _engine._exp_neg(-1e300) == 0.0


def brute_force(index, qp, qo, radius, kappa):
    cols = index.columns
    kp, ko, kw = cols[:3].T, cols[3:7].T, cols[7]
    d = np.linalg.norm(qp[:, None, :] - kp[None], axis=2)
    qo4 = np.pad(qo, ((0, 0), (0, 4 - qo.shape[1])))
    t = np.abs(qo4 @ ko.T)
    vals = np.where(d <= radius, np.maximum(0, 1 - d / radius), 0) * np.exp(kappa * (t - 1))
    return vals @ kw


@pytest.mark.parametrize("n", [1, 7, 3000])
def test_both_cell_sizes_and_tables_agree_with_brute_force(n):
    # 3000 kernels in a 1 cm ball with a 1 cm radius: > 40 per cell, so cells are halved.
    rng = np.random.default_rng(0)
    kp = rng.normal(scale=0.005, size=(n, 3))
    ko = rng.normal(size=(n, 3))
    ko /= np.linalg.norm(ko, axis=1, keepdims=True)
    kw = rng.uniform(0.5, 1.5, n)
    radius = 0.01
    index = _engine.build_index(kp, ko, kw, radius)
    assert index.cell_size == pytest.approx(radius / 2 if n == 3000 else radius)
    qp = rng.normal(scale=0.015, size=(500, 3))
    qo = rng.normal(size=(500, 3))
    qo /= np.linalg.norm(qo, axis=1, keepdims=True)
    got = _engine.kernel_sums(
        index,
        qp,
        qo,
        position_kernel=_engine.POS_CONE,
        position_scale=1 / radius,
        radius=radius,
        orientation_kernel=_engine.ORI_EXP_ABS,
        concentration=20.0,
    )
    np.testing.assert_allclose(
        got, brute_force(index, qp, qo, radius, 20.0), rtol=1e-10, atol=1e-14
    )


def test_empty_query_batch():
    index = _engine.build_index(np.zeros((1, 3)), np.array([[0.0, 0, 1]]), np.ones(1), 0.01)
    out = _engine.kernel_sums(
        index,
        np.zeros((0, 3)),
        np.zeros((0, 3)),
        position_kernel=_engine.POS_GAUSSIAN,
        position_scale=1.0,
        radius=0.01,
        orientation_kernel=_engine.ORI_EXP,
        concentration=1.0,
    )
    assert out.shape == (0,)


def test_grid_too_large_raises():
    kp = np.array([[0.0, 0, 0], [1e7, 1e7, 1e7]])
    ko = np.array([[0.0, 0, 1], [0.0, 0, 1]])
    with pytest.raises(OverflowError, match="too many cells"):
        _engine.build_index(kp, ko, np.ones(2), 1e-6)
