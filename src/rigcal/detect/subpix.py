"""Subpixel refinement of chessboard / ChArUco corners with ``cv2.cornerSubPix``.

``cv2.cornerSubPix`` (Förstner's operator: the corner is the point that is orthogonal to every
image gradient around it; https://docs.opencv.org/4.x/dd/d1a/group__imgproc__feature.html)
takes the *half* side ``winSize`` of its search window. We use, per corner, 0.3 times the
distance to its nearest neighbouring corner, rounded and clipped to [3, 11] (3: the smallest
window with enough edge pixels; 11: the 23x23 window of the OpenCV samples). The factor is
measured, not guessed: calibrating OpenCV's 26 stereo sample images (``cv2.calibrateCamera``,
CALIB_FIX_ASPECT_RATIO, left / right camera) gives an RMS reprojection error of

* 0.409 / 0.450 px with half the spacing (0.5, which is 11 for every corner of these images) —
  the same as OpenCV's usual ``cornerSubPix(11x11)`` (0.42 / 0.46 px);
* 0.213 / 0.333 px with 0.4, 0.177 / 0.181 px with 0.3, 0.179 / 0.185 px with 0.25,
  0.183 / 0.192 px with 0.2;
* 0.235 / 0.237 px for ``findChessboardCornersSB`` with CALIB_CB_ACCURACY.

Large windows suffer from lens distortion (curved edges) and blur in real images; on ideal
synthetic boards (straight edges) larger windows are only marginally better (0.034 vs 0.040 px).
Corners are grouped by window size, one ``cornerSubPix`` call per group. A corner that moves by
more than its window (the iteration ran off to a neighbouring structure) keeps its input position.

OpenCV's corner coordinates have pixel centres at integer values, the rigcal convention; the
synthetic tests verify this to better than 0.05 px.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rigcal.errors import InputError

WINDOW_FRACTION = 0.3
MIN_WINDOW = 3
MAX_WINDOW = 11
_CRITERIA_ITER = 40
_CRITERIA_EPS = 1e-3


def nearest_neighbour_distance(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n,) distance of each point to its nearest other point (inf for a single point)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 2:
        return np.full(len(p), np.inf)
    d, _ = cKDTree(p).query(p, k=2)
    return d[:, 1]


def corner_windows(points: NDArray[np.float64]) -> NDArray[np.int64]:
    """Per-corner ``cornerSubPix`` half window: 0.3 * nearest-neighbour distance, clipped to [3, 11]."""
    nn = nearest_neighbour_distance(points)
    half = np.where(np.isfinite(nn), np.round(WINDOW_FRACTION * np.nan_to_num(nn, posinf=4 * MAX_WINDOW)),
                    MAX_WINDOW)
    return np.clip(half, MIN_WINDOW, MAX_WINDOW).astype(np.int64)


def refine_corners(gray: NDArray, points: NDArray[np.float64],
                   window: int | NDArray[np.int64] | None = None) -> NDArray[np.float64]:
    """Refine corner positions with ``cv2.cornerSubPix``.

    ``gray``: 2-D uint8 or float32 image (other depths are converted to float32, which keeps
    16-bit precision); ``points``: (n, 2) pixels; ``window``: half window size (one int for all,
    or one per point), default :func:`corner_windows`. Returns (n, 2) float64.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    out = pts.copy()
    if len(pts) == 0:
        return out
    img = gray if gray.dtype in (np.uint8, np.float32) else np.asarray(gray, dtype=np.float32)
    img = np.ascontiguousarray(img)
    h, w = img.shape[:2]
    if window is None:
        half = corner_windows(pts)
    else:
        half = np.broadcast_to(np.asarray(window, dtype=np.int64), (len(pts),)).copy()
        if np.any(half < 1):
            raise InputError(f"cornerSubPix half window must be >= 1, got {half.min()}")
    usable = np.all(np.isfinite(pts), axis=1) & (pts[:, 0] >= 0) & (pts[:, 1] >= 0) & \
        (pts[:, 0] <= w - 1) & (pts[:, 1] <= h - 1)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, _CRITERIA_ITER, _CRITERIA_EPS)
    for size in np.unique(half[usable]):
        sel = np.flatnonzero(usable & (half == size))
        start = pts[sel].astype(np.float32).reshape(-1, 1, 2)
        got = cv2.cornerSubPix(img, start.copy(), (int(size), int(size)), (-1, -1), criteria)
        got = got.reshape(-1, 2).astype(np.float64)
        moved = np.max(np.abs(got - pts[sel]), axis=1)
        ok = np.isfinite(moved) & (moved <= size)
        out[sel[ok]] = got[ok]
    return out
