"""The detection entry points: image (array or file) + pattern -> :class:`Detection`; point refinement."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.detect.charuco import detect_charuco
from rigcal.detect.chessboard import detect_chessboard
from rigcal.detect.circle_centres import blob_polarity, refine_circle_centres
from rigcal.detect.circles import detect_circles
from rigcal.detect.detection import Detection
from rigcal.detect.ellipse_bias import correct_projection_bias
from rigcal.detect.image import as_gray, load_image, to_float, to_uint8
from rigcal.detect.patterns import PatternSpec, parse_pattern
from rigcal.detect.subpix import nearest_neighbour_distance, refine_corners
from rigcal.errors import InputError

_DETECTORS = {"chessboard": detect_chessboard, "circles": detect_circles,
              "acircles": detect_circles, "charuco": detect_charuco}


def _spec(spec: PatternSpec | str) -> PatternSpec:
    return spec if isinstance(spec, PatternSpec) else parse_pattern(spec)


def detect_pattern(gray: NDArray, spec: PatternSpec | str, refine: bool = True) -> Detection:
    """Detect ``spec`` in an image array (gray, BGR or BGRA; uint8, uint16 or float).

    Never raises because the target is not found: returns 0 points and a message instead.
    ``refine``: subpixel refinement of the points (chessboard: ``cv2.cornerSubPix``; circle
    grids: weighted centroids with the perspective-bias correction; ChArUco: always refined by
    OpenCV's detector). Points are in the rigcal pixel convention, ids index ``spec.object_points()``.
    """
    s = _spec(spec)
    return _DETECTORS[s.kind](as_gray(gray), s, refine)


def detect_file(path: str | os.PathLike[str], spec: PatternSpec | str, refine: bool = True) -> Detection:
    """:func:`load_image` then :func:`detect_pattern`; raises DetectionError for an unusable file."""
    s = _spec(spec)
    return detect_pattern(load_image(path), s, refine)


def refine_points(gray: NDArray, image_points: ArrayLike, spec: PatternSpec | str,
                  window: int | None = None, object_points: ArrayLike | None = None) -> NDArray[np.float64]:
    """Subpixel refinement of given points (e.g. the points of an existing .pts file).

    Chessboard / ChArUco corners: ``cv2.cornerSubPix`` with half window ``window`` (default: 0.3
    times the distance to the nearest other point, clipped to [3, 11]; see
    :mod:`rigcal.detect.subpix`). Circle centres: the weighted centroid of
    :mod:`rigcal.detect.circle_centres` in a window of half side ``window`` (default: half the
    distance to the nearest other point); the dots' polarity (dark / light) is taken from the
    image. With ``object_points`` ((n, 3), on the z = 0 plane, one per image point) the
    circle centres are also corrected for the perspective bias (:mod:`rigcal.detect.ellipse_bias`).
    Points that cannot be refined keep their input position. Returns (n, 2) float64.
    """
    s = _spec(spec)
    g = as_gray(gray)
    pts = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return pts.copy()
    if window is not None and int(window) < 1:
        raise InputError(f"window must be a positive number of pixels, got {window}")
    if s.kind in ("chessboard", "charuco"):
        return refine_corners(to_float(g), pts, None if window is None else int(window))
    g8 = to_uint8(g)
    spacing = (np.full(len(pts), 2.0 * int(window)) if window is not None
               else nearest_neighbour_distance(pts))
    spacing = np.where(np.isfinite(spacing), spacing, 2.0 * 11)
    dark = blob_polarity(g8, pts, spacing)
    centres, areas, _ = refine_circle_centres(g8, to_float(g), pts, spacing, dark)
    if object_points is not None:
        xyz = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
        if len(xyz) != len(pts):
            raise InputError(f"{len(xyz)} object points for {len(pts)} image points")
        planar = np.ptp(xyz[:, 2]) <= 1e-9 * max(1.0, float(np.abs(xyz).max()))
        if planar:  # the correction models a planar target (one homography); 3-D targets skip it
            centres = correct_projection_bias(centres, areas, xyz[:, :2])
    return centres
