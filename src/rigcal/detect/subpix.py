"""Subpixel refinement of chessboard corners: ``cv2.cornerSubPix``, then a junction-model fit.

Stage 1, ``cv2.cornerSubPix`` (Förstner's operator: the corner is the point that is orthogonal to
every image gradient around it; https://docs.opencv.org/4.x/dd/d1a/group__imgproc__feature.html),
takes the *half* side ``winSize`` of its search window. We use, per corner, 0.3 times the
distance to its nearest neighbouring corner, rounded and clipped to [3, 11]. Measured on OpenCV's 26
stereo sample images (``cv2.calibrateCamera``, CALIB_FIX_ASPECT_RATIO, left / right camera): RMS
reprojection error 0.409 / 0.450 px with half the spacing (0.5, which is 11 for every corner of
these images, as OpenCV's usual ``cornerSubPix(11x11)``), 0.177 / 0.181 px with 0.3, 0.183 / 0.192 px
with 0.2; ``findChessboardCornersSB`` with CALIB_CB_ACCURACY gives 0.235 / 0.237 px. A corner that
moves by more than its window (the iteration ran off to a neighbouring structure) keeps its input.

Stage 2, :func:`rigcal.detect.corner_fit.fit_x_corners`: the maximum-likelihood fit of a blurred
two-edge junction to the pixels of a disc of half size 0.35 of the corner spacing, clipped to
[3, 11] and shrunk to stay inside the image. Measured (``benchmarks/bench_detect.py --accuracy``,
BENCHMARKS.md "Corner accuracy"): on rendered distorted boards its RMS error against the truth is
about a third of the best OpenCV recipe's; on the 26 real stereo images the rigcal calibration's RMS
reprojection error drops from 0.177 / 0.180 px (stage 1 alone) to 0.158 / 0.155 px. Fractions
0.2 / 0.25 / 0.3 / 0.35 / 0.4 / 0.5 gave 0.161 / 0.160 / 0.159 / 0.158 / 0.158 / 0.156 px (left),
but at 0.5 the largest residual of the right camera grew from 3.8 to 5.7 sigma (curved edges of the
strong barrel distortion): 0.35 is the largest fraction that keeps every residual below 4 sigma.
The cap: 11, 13 and 15 px give 0.1585 / 0.1582 / 0.1581 px (left) and, on the rendered boards
(spacing 38-70 px), 0.0168 / 0.0156 / 0.0154 px RMS error at blur 0.7 px, for 14 / 19 / 24 ms of fit
per 54-corner image: 11, the cap of stage 1 too, keeps nearly all of the gain at 60 % of the cost.

OpenCV's corner coordinates have pixel centres at integer values, the rigcal convention; the
synthetic tests verify this to better than 0.05 px.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rigcal.detect.corner_fit import fit_x_corners
from rigcal.errors import InputError

WINDOW_FRACTION = 0.3
MIN_WINDOW = 3
MAX_WINDOW = 11
FIT_FRACTION = 0.35
FIT_MAX_WINDOW = 11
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


def fit_windows(points: NDArray[np.float64], fraction: float = FIT_FRACTION) -> NDArray[np.int64]:
    """Per-corner half window of the junction fit: ``fraction`` (default 0.35) of the nearest-neighbour
    distance, clipped to [3, 11]."""
    nn = nearest_neighbour_distance(points)
    half = np.round(fraction * np.nan_to_num(nn, posinf=4 * FIT_MAX_WINDOW))
    return np.clip(half, MIN_WINDOW, FIT_MAX_WINDOW).astype(np.int64)


def border_room(points: NDArray[np.float64], w: int, h: int) -> NDArray[np.int64]:
    """(n,) the largest half window around each point that stays a pixel inside a ``w`` x ``h`` image."""
    p = np.nan_to_num(np.asarray(points, dtype=float).reshape(-1, 2), nan=-1.0)
    room = np.minimum.reduce([p[:, 0], p[:, 1], w - 1 - p[:, 0], h - 1 - p[:, 1]])
    return np.maximum(np.floor(room).astype(np.int64) - 2, 0)


def refine_corners(gray: NDArray, points: NDArray[np.float64],
                   window: int | NDArray[np.int64] | None = None, junction_fit: bool = True) -> NDArray[np.float64]:
    """Refine corner positions: ``cv2.cornerSubPix``, then the junction fit (module docstring).

    ``gray``: 2-D uint8 or float32 image (other depths are converted to float32, which keeps
    16-bit precision); ``points``: (n, 2) pixels; ``window``: half window size (one int for all,
    or one per point) of both stages, default :func:`corner_windows` for cornerSubPix and
    :func:`fit_windows` for the fit, each shrunk at the image border; ``junction_fit``: False for
    cornerSubPix alone. Returns (n, 2) float64.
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
    if junction_fit:
        out[usable] = fit_junctions(img, out[usable], fit_windows(pts[usable]) if window is None else half[usable])
    return out


def fit_junctions(gray: NDArray, points: NDArray[np.float64], half: NDArray[np.int64]) -> NDArray[np.float64]:
    """Stage 2 alone: the junction fit of corners ``points`` (n, 2) over half windows ``half`` (n,),
    shrunk at the image border; corners whose fit fails keep their input. Returns (n, 2)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    h, w = gray.shape[:2]
    fitted, _, ok = fit_x_corners(gray, pts, np.minimum(half, border_room(pts, w, h)))
    out = pts.copy()
    out[ok] = fitted[ok]
    return out
