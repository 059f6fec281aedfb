"""Compiled kernel sums over a uniform grid of cells (the fast path of ``edgeparts.density``).

Kernels are bucketed into cubic cells whose side equals the support radius of the position
kernel, and stored sorted by cell. A query only visits the 3 x 3 x 3 cells around its own:
the three cells of each (y, z) row are consecutive in memory, so a query touches nine
contiguous runs of kernels. The cell table is dense (one prefix count per cell) when the grid
is small and sparse (sorted keys, binary search) otherwise, so memory stays O(n).

Every kernel within the support radius is evaluated exactly; the result equals the plain
double loop up to floating-point summation order (tests compare against one). Each query's
sum runs serially in a fixed order, so results do not depend on threads or batch order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["CellIndex", "build_index", "kernel_sums"]

# Position kernels.
POS_GAUSSIAN = 0  # exp(-d^2 / (2 h^2)) for d <= radius
POS_CONE = 1  # 1 - d / (2 h) for d <= 2 h
# Orientation kernels (t = mu . x).
ORI_EXP = 0  # exp(k (t - 1))                                directed
ORI_EXP_ABS = 1  # exp(k (|t| - 1))                          Nuklei axial, q = -q
ORI_MIXTURE = 2  # (exp(k (t - 1)) + exp(k (-t - 1))) / (1 + exp(-2 k))   paper axial

# A dense cell table is used up to this many cells (or 8 per kernel, whichever is larger).
_DENSE_MIN_CELLS = 1 << 18
_MAX_CELLS = 1 << 62
# Mean kernels per occupied cell above which cells are halved (see build_index).
_SPLIT_OCCUPANCY = 40


@dataclass(frozen=True, eq=False)
class CellIndex:
    """Kernels sorted by grid cell, with the lookup table of the cells.

    Attributes
    ----------
    columns : ndarray of shape (8, n)
        The kernels sorted by cell, one row per coordinate (so that the inner loop reads
        contiguous memory): x, y, z in metres, the orientation's 3 or 4 components (a zero
        row pads directions), then the weight.
    origin : ndarray of shape (3,), metres
        Lower corner of cell (0, 0, 0).
    cell_size : float, metres
        Side of a cell (the support radius of the position kernel).
    dims : ndarray of shape (3,), int64
        Number of cells along x, y and z.
    dense : bool
        True if ``table`` holds one prefix count per cell; False if ``keys`` is searched.
    keys : ndarray of shape (k,), int64
        Sorted keys of the non-empty cells (sparse table); empty when dense.
    table : ndarray, int64
        Dense: (nx ny nz + 1,) start of each cell. Sparse: (k + 1,) start of each key.
    """

    columns: np.ndarray
    origin: np.ndarray
    cell_size: float
    dims: np.ndarray
    dense: bool
    keys: np.ndarray
    table: np.ndarray

    @property
    def nbytes(self) -> int:
        """Memory held by the index arrays, in bytes."""
        arrays = (self.columns, self.keys, self.table)
        return int(sum(a.nbytes for a in arrays))


def build_index(
    positions: np.ndarray, orientations: np.ndarray, weights: np.ndarray, radius: float
) -> CellIndex:
    """Sort kernels into cells and build the lookup table.

    Cells have side ``radius``, or ``radius / 2`` when cells of side ``radius`` would hold
    more than ``_SPLIT_OCCUPANCY`` kernels on average: small cells cut the number of kernels
    tested per query, large ones the number of cell lookups (measured in benchmarks/kde.py).

    Parameters
    ----------
    positions : ndarray of shape (n, 3), metres
    orientations : ndarray of shape (n, d)
    weights : ndarray of shape (n,)
    radius : float, metres
        Support radius of the position kernel.

    Returns
    -------
    CellIndex
    """
    cells = np.floor((positions - positions.min(axis=0)) / radius).astype(np.int64)
    n_occupied = len(np.unique(cells @ np.array([1, 1 << 21, 1 << 42], dtype=np.int64)))
    cell_size = radius / 2.0 if len(positions) > _SPLIT_OCCUPANCY * n_occupied else radius
    origin = positions.min(axis=0) - 1e-9
    extent = positions.max(axis=0) - origin
    dims = np.floor(extent / cell_size).astype(np.int64) + 1
    n_cells = float(dims[0]) * float(dims[1]) * float(dims[2])
    if n_cells >= _MAX_CELLS:
        msg = (
            f"The kernels span {extent.max():.3g} m, too many cells of {cell_size:.3g} m "
            "for one grid; use a larger position bandwidth or split the density."
        )
        raise OverflowError(msg)
    cells = np.floor((positions - origin) / cell_size).astype(np.int64)
    np.clip(cells, 0, dims - 1, out=cells)
    keys = cells[:, 0] + dims[0] * (cells[:, 1] + dims[1] * cells[:, 2])
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    dense = n_cells <= max(_DENSE_MIN_CELLS, 8 * len(keys))
    if dense:
        counts = np.bincount(keys, minlength=int(n_cells))
        table = np.zeros(int(n_cells) + 1, dtype=np.int64)
        np.cumsum(counts, out=table[1:])
        unique = np.zeros(0, dtype=np.int64)
    else:
        unique, starts = np.unique(keys, return_index=True)
        table = np.append(starts, len(keys)).astype(np.int64)
    columns = np.zeros((8, len(keys)), dtype=np.float64)
    columns[0:3] = positions[order].T
    columns[3 : 3 + orientations.shape[1]] = orientations[order].T
    columns[7] = weights[order]
    return CellIndex(
        columns=columns,
        origin=origin,
        cell_size=float(cell_size),
        dims=dims,
        dense=bool(dense),
        keys=unique,
        table=table,
    )


def kernel_sums(
    index: CellIndex,
    query_positions: np.ndarray,
    query_orientations: np.ndarray,
    *,
    position_kernel: int,
    position_scale: float,
    radius: float,
    orientation_kernel: int,
    concentration: float,
) -> np.ndarray:
    """Weighted sums of peak-1 kernels at each query.

    Parameters
    ----------
    index : CellIndex
    query_positions : ndarray of shape (m, 3), metres
    query_orientations : ndarray of shape (m, d)
    position_kernel : int
        ``POS_GAUSSIAN`` (``position_scale`` = 1 / (2 h^2)) or ``POS_CONE``
        (``position_scale`` = 1 / (2 h)).
    position_scale : float
    radius : float, metres
        Support radius; kernels farther than this contribute nothing.
    orientation_kernel : int
        ``ORI_EXP``, ``ORI_EXP_ABS`` or ``ORI_MIXTURE``.
    concentration : float
        The k of the orientation kernel.

    Returns
    -------
    ndarray of shape (m,)
        sum_i w_i phi(|x - p_i|) psi(mu_i . o).
    """
    qp = np.ascontiguousarray(query_positions, dtype=np.float64)
    qo = np.ascontiguousarray(query_orientations, dtype=np.float64)
    out = np.empty(len(qp), dtype=np.float64)
    if len(qp) == 0:
        return out
    mixture_norm = 1.0 / (1.0 + np.exp(-2.0 * concentration))
    _sums(
        qp,
        qo,
        index.columns,
        index.origin,
        index.cell_size,
        index.dims,
        index.dense,
        index.keys,
        index.table,
        position_kernel,
        position_scale,
        radius * radius,
        orientation_kernel,
        concentration,
        mixture_norm,
        out,
    )
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _lower_bound(keys, key):  # pragma: no cover - compiled
    lo = 0
    hi = keys.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


# exp(x) for x <= 0 as (Taylor(x / 256))^256: branch-free, so the loops below vectorise.
# Relative error < 1e-13 on [-60, 0]; arguments below -60 (e^-60 = 9e-27 of a kernel's peak)
# are flushed to zero.
_EXP_FLUSH = -60.0
# Reassociation lets LLVM vectorise the sums; no NaN/inf assumptions (inputs are validated,
# but we keep IEEE semantics for them anyway).
_FAST = {"reassoc", "contract", "nsz", "arcp", "afn"}


@numba.njit(cache=True, nogil=True, inline="always", fastmath=_FAST)
def _exp_neg(x):  # pragma: no cover - compiled
    y = max(x, _EXP_FLUSH) * (1.0 / 256.0)
    p = 1.0 + y * (
        1.0
        + y
        * (
            1.0 / 2.0
            + y
            * (
                1.0 / 6.0
                + y
                * (
                    1.0 / 24.0
                    + y
                    * (
                        1.0 / 120.0
                        + y
                        * (
                            1.0 / 720.0
                            + y
                            * (
                                1.0 / 5040.0
                                + y
                                * (
                                    1.0 / 40320.0
                                    + y
                                    * (
                                        1.0 / 362880.0
                                        + y * (1.0 / 3628800.0 + y * (1.0 / 39916800.0))
                                    )
                                )
                            )
                        )
                    )
                )
            )
        )
    )
    for _ in range(8):
        p = p * p
    return p if x >= _EXP_FLUSH else 0.0


@numba.njit(cache=True, nogil=True, inline="always", fastmath=_FAST, boundscheck=False)
def _run(  # pragma: no cover - compiled
    start,
    stop,
    cols,
    x0,
    x1,
    x2,
    q0,
    q1,
    q2,
    q3,
    sym,
    gauss_scale,
    cone_scale,
    radius2,
    kappa,
    mixture,
    mixture_norm,
):
    """Sum of kernels start..stop at one query, branch-free per kernel so that it vectorises.

    value = w max(0, 1 - r cone_scale) exp(k (t' - 1) - r^2 gauss_scale) [mixture factor],
    t' = |t| if sym else t; one of gauss_scale, cone_scale is zero.
    """
    total = 0.0
    if mixture:
        for i in range(start, stop):
            dx = cols[0, i] - x0
            dy = cols[1, i] - x1
            dz = cols[2, i] - x2
            r2 = dx * dx + dy * dy + dz * dz
            t = cols[3, i] * q0 + cols[4, i] * q1 + cols[5, i] * q2 + cols[6, i] * q3
            t = abs(t)
            v = _exp_neg(kappa * (t - 1.0) - r2 * gauss_scale)
            v = v * (1.0 + _exp_neg(-2.0 * kappa * t)) * mixture_norm
            total += cols[7, i] * (v if r2 <= radius2 else 0.0)
        return total
    for i in range(start, stop):
        dx = cols[0, i] - x0
        dy = cols[1, i] - x1
        dz = cols[2, i] - x2
        r2 = dx * dx + dy * dy + dz * dz
        t = cols[3, i] * q0 + cols[4, i] * q1 + cols[5, i] * q2 + cols[6, i] * q3
        t = sym * abs(t) + (1.0 - sym) * t
        v = max(0.0, 1.0 - np.sqrt(r2) * cone_scale) * _exp_neg(
            kappa * (t - 1.0) - r2 * gauss_scale
        )
        total += cols[7, i] * (v if r2 <= radius2 else 0.0)
    return total


@numba.njit(cache=True, nogil=True, inline="always")
def _gap(v, lo, hi):  # pragma: no cover - compiled
    """Distance from v to the interval [lo, hi] (0 inside)."""
    if v < lo:
        return lo - v
    if v > hi:
        return v - hi
    return 0.0


@numba.njit(cache=True, nogil=True, boundscheck=False, fastmath=_FAST)
def _sums(  # pragma: no cover - compiled
    qp,
    qo,
    cols,
    origin,
    cell,
    dims,
    dense,
    keys,
    table,
    pos_kernel,
    pos_scale,
    radius2,
    ori_kernel,
    kappa,
    mixture_norm,
    out,
):
    m = qp.shape[0]
    d = qo.shape[1]
    sym = 0.0 if ori_kernel == 0 else 1.0
    mixture = ori_kernel == 2
    gauss_scale = pos_scale if pos_kernel == 0 else 0.0
    cone_scale = pos_scale if pos_kernel == 1 else 0.0
    nx, ny, nz = dims[0], dims[1], dims[2]
    radius = np.sqrt(radius2)
    for j in range(m):
        # Query position relative to the grid origin, in metres.
        x0 = qp[j, 0] - origin[0]
        x1 = qp[j, 1] - origin[1]
        x2 = qp[j, 2] - origin[2]
        q0 = qo[j, 0]
        q1 = qo[j, 1]
        q2 = qo[j, 2]
        q3 = qo[j, 3] if d == 4 else 0.0
        total = 0.0
        zlo = np.floor((x2 - radius) / cell)
        zhi = np.floor((x2 + radius) / cell)
        ylo = np.floor((x1 - radius) / cell)
        yhi = np.floor((x1 + radius) / cell)
        if zhi < 0 or zlo >= nz or yhi < 0 or ylo >= ny:
            out[j] = 0.0
            continue
        for iz in range(max(np.int64(zlo), 0), min(np.int64(zhi), nz - 1) + 1):
            gz = _gap(x2, iz * cell, (iz + 1) * cell)
            for iy in range(max(np.int64(ylo), 0), min(np.int64(yhi), ny - 1) + 1):
                gy = _gap(x1, iy * cell, (iy + 1) * cell)
                rest = radius2 - gy * gy - gz * gz
                if rest < 0.0:
                    continue
                half = np.sqrt(rest)
                fxlo = np.floor((x0 - half) / cell)
                fxhi = np.floor((x0 + half) / cell)
                if fxhi < 0 or fxlo >= nx:
                    continue
                xlo = max(np.int64(fxlo), 0)
                xhi = min(np.int64(fxhi), nx - 1)
                row = nx * (iy + ny * iz)
                if dense:
                    start = table[row + xlo]
                    stop = table[row + xhi + 1]
                else:
                    start = table[_lower_bound(keys, row + xlo)]
                    stop = table[_lower_bound(keys, row + xhi + 1)]
                total += _run(
                    start,
                    stop,
                    cols,
                    qp[j, 0],
                    qp[j, 1],
                    qp[j, 2],
                    q0,
                    q1,
                    q2,
                    q3,
                    sym,
                    gauss_scale,
                    cone_scale,
                    radius2,
                    kappa,
                    mixture,
                    mixture_norm,
                )
        out[j] = total
