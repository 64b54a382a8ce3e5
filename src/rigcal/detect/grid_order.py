"""Put the points of a detected circle grid in a consistent, right-handed id order.

``cv2.findCirclesGrid`` (OpenCV 5.1, measured on synthetic grids at every in-plane rotation)
returns, besides OpenCV's usual row-by-row order:

* for symmetric grids, sometimes a *mirrored* order (rows read right to left) — a reflection that
  no camera pose can produce, which breaks calibration;
* for asymmetric grids with an even number of rows, sometimes rows swapped in pairs (0<->1,
  2<->3, ...), an order that no homography maps to the target layout.

So the order is checked and repaired geometrically: every candidate relabelling of OpenCV's
points (the symmetries of the index grid: identity, half turn, the two mirrors and for square
grids the four transposes; for asymmetric grids with even rows also each of those with rows
swapped in pairs) is scored by the RMS residual of the best homography target -> image
(normalised DLT, batched over candidates). Candidates whose Jacobian determinant is negative
are left out (they are mirror images: OpenCV's chessboard convention, x right / y down for an
upright target seen from the front, z into the target, has a positive determinant in the
image's u-right / v-down frame). Among the equally good right-handed candidates (a symmetric
grid looks the same after a half turn, a square one after a quarter turn) the choice is:

* with a large marker dot (``big``), the candidate that gives that dot the smallest id (id 0
  when the dot is at a corner of the grid);
* otherwise the first of: OpenCV's order, OpenCV's rows read backwards, ... — i.e. OpenCV's own
  order whenever it is right-handed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.detect.ellipse_bias import apply_homography, homography_jacobian_det
from rigcal.geometry import homography_dlt

_TIE = 1e-6


@dataclass(frozen=True)
class GridOrder:
    """``perm[i]`` = index into OpenCV's points of the point with id ``i``; residuals in px."""

    perm: NDArray[np.int64]
    rms: float
    residuals: NDArray[np.float64]


def candidate_orders(cols: int, rows: int, pair_swaps: bool) -> list[NDArray[np.int64]]:
    """Index permutations (each (rows*cols,)) in order of preference; see the module docstring."""
    idx = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    grids = _dihedral(idx, square=cols == rows)
    if pair_swaps and rows % 2 == 0:
        grids += [_swap_pairs(g) for g in grids]
        grids += _dihedral(_swap_pairs(idx), square=cols == rows)
    seen: set[bytes] = set()
    unique = []
    for g in grids:  # drop duplicates, keep the first occurrence
        p = np.ascontiguousarray(g).reshape(-1)
        if p.tobytes() not in seen:
            seen.add(p.tobytes())
            unique.append(p)
    return unique


def _dihedral(g: NDArray[np.int64], square: bool) -> list[NDArray[np.int64]]:
    """The grid read in every way that keeps its shape: identity, mirrors, half turn (+ transposes)."""
    out = [g, g[:, ::-1], g[::-1, ::-1], g[::-1, :]]
    if square:
        t = g.T
        out += [t, t[:, ::-1], t[::-1, ::-1], t[::-1, :]]
    return out


def _swap_pairs(g: NDArray[np.int64]) -> NDArray[np.int64]:
    """Rows swapped in pairs: 0<->1, 2<->3, ... (an even number of rows)."""
    s = g.copy()
    s[0::2], s[1::2] = g[1::2], g[0::2]
    return s


def order_grid(points: NDArray[np.float64], object_xy: NDArray[np.float64], cols: int, rows: int,
               pair_swaps: bool = False, big: int | None = None) -> GridOrder | None:
    """The right-handed relabelling of ``points`` (OpenCV's order) that best fits ``object_xy``.

    ``object_xy``: (n, 2) target layout in id order; ``big``: index (in OpenCV's order) of a
    markedly larger dot, or None. Returns None if no candidate is right-handed.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    X = np.asarray(object_xy, dtype=float).reshape(-1, 2)
    cands = candidate_orders(cols, rows, pair_swaps)
    P = np.stack(cands)                                  # (k, n)
    dst = pts[P]                                         # (k, n, 2)
    H = homography_dlt(np.broadcast_to(X, dst.shape), dst)
    res = np.stack([np.linalg.norm(apply_homography(h, X) - d, axis=1) for h, d in zip(H, dst)])
    rms = np.sqrt(np.mean(res ** 2, axis=1))
    det = np.array([np.median(homography_jacobian_det(h, X)) for h in H])
    good = np.isfinite(rms) & (det > 0)
    if not good.any():
        return None
    best = rms[good].min()
    ties = np.flatnonzero(good & (rms <= best * (1 + _TIE) + 1e-9))
    if big is not None:
        big_id = np.array([int(np.flatnonzero(P[k] == big)[0]) for k in ties])
        k = int(ties[np.argmin(big_id)])   # argmin keeps the earliest (preferred) of equal ids
    else:
        k = int(ties[0])
    return GridOrder(P[k], float(rms[k]), res[k])
