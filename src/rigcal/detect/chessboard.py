"""Chessboard detection: ``cv2.findChessboardCorners`` then :func:`~rigcal.detect.subpix.refine_corners`.

Why this detector and not ``cv2.findChessboardCornersSB`` (measured on OpenCV's 26 stereo sample
images, ``shared/data/opencv_left_right``, 9x6, and on synthetic renders):

* ``findChessboardCorners`` (default flags ADAPTIVE_THRESH | NORMALIZE_IMAGE) finds the board in
  all 26 images in 2-11 ms each; ``findChessboardCornersSB`` misses 5 of them with default flags
  (1 with EXHAUSTIVE | ACCURACY) and takes 25-430 ms.
* ``findChessboardCornersSB`` reports success for a 7x5 board in an image of the 9x6 board
  (it locks onto a part of a larger board), which would silently produce wrong ids; the
  classic detector requires the exact size.
* Accuracy: calibrating the left / right images with the resulting corners gives an RMS
  reprojection error of 0.179 / 0.181 px with classic + ``cornerSubPix`` at our spacing-based
  window (:mod:`rigcal.detect.subpix`), 0.235 / 0.237 px with SB + CALIB_CB_ACCURACY and
  0.42 / 0.46 px with the usual ``cornerSubPix(11x11)``; the focal lengths (533.1 / 536.9 px) agree
  with Bouguet's toolbox on the same images (533.0 / 537.0 px) to 0.15 px. On supersampled
  synthetic boards all are at ~0.03 px.

Order: OpenCV's, row by row, point id = index, object point ``(c*pitch, r*pitch, 0)``. For a
board with an odd and an even dimension (e.g. 9x6) the order is unique: OpenCV starts at the end
whose outer corner square is black (verified at every in-plane rotation and for both colourings);
the tests check that invariant on the real images. For boards whose colour pattern is symmetric
under a half turn (both dimensions odd or both even) OpenCV's start corner depends on the view:
use an odd x even board if the ids must be consistent across images (OpenCV's advice too).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from rigcal.detect.detection import Detection, empty_detection, make_detection
from rigcal.detect.image import image_size, to_float, to_uint8
from rigcal.detect.patterns import PatternSpec
from rigcal.detect.subpix import refine_corners


def find_chessboard_corners(gray8: NDArray[np.uint8], cols: int, rows: int) -> NDArray[np.float64] | None:
    """OpenCV's corners (cols*rows, 2) in OpenCV's order, or None if the board is not found."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(gray8, (cols, rows), flags=flags)
    if not ok or corners is None or len(corners) != cols * rows:
        return None
    return corners.reshape(-1, 2).astype(np.float64)


def detect_chessboard(gray: NDArray, spec: PatternSpec, refine: bool = True) -> Detection:
    """All ``spec.n_points`` corners of a chessboard, or 0 points with the reason."""
    size = image_size(gray)
    corners = find_chessboard_corners(to_uint8(gray), spec.cols, spec.rows)
    if corners is None:
        return empty_detection(size, f"no {spec.cols}x{spec.rows} chessboard found")
    if refine:
        corners = refine_corners(to_float(gray), corners)
    return make_detection(spec, size, np.arange(spec.n_points), corners)
