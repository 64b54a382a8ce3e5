"""ChArUco detection with ``cv2.aruco.CharucoDetector`` (OpenCV >= 4.7 API).

* Board: ``cv2.aruco.CharucoBoard((COLS, ROWS), SQUARE, MARKER, dictionary)``; corner ids and
  object points are OpenCV's (``getChessboardCorners()``), see :mod:`rigcal.detect.patterns`.
* Partial views are kept: any subset of corners with their ids, provided there are >= 4 and
  they are not all on one line (``CharucoBoard.checkCharucoCornersCollinear``: a pose cannot be
  computed from collinear points); otherwise 0 points and a message.
* Missed markers are recovered with ``CharucoParameters.tryRefineMarkers = True`` (OpenCV's
  ``refineDetectedMarkers``: the board layout predicts where undetected markers must be and they
  are searched there). On the ROS-Industrial set OpenCV's defaults find 24, 20, 22, 19, 24, 24,
  24, 24, 24, 20 corners (images 0, 1, 3, 5, 6, 8, 10, 11, 13, 14: the counts of its SOURCE.md)
  and, worse, 24, 20, 24, 19, 20, ... when the gray image differs by one grey level (decoder vs
  ``cv2.cvtColor`` conversion); with the refinement 24 in every image but the last (22), each added
  corner within 1.04 px of the homography of the default ones and the common corners unchanged.
  ``detect_charuco(..., refine_markers=False)`` gives OpenCV's defaults.
* Subpixel refinement: ``CharucoDetector.detectBoard`` already runs ``cv2.cornerSubPix`` on the
  interpolated corners. A second pass with our spacing-based window moves them by 0.01-0.02 px
  on average (0.12 px at most) on the ROS-Industrial 1600x1200 set, and on supersampled
  synthetic boards the detector's corners are as accurate as a second pass (0.016 px mean
  error), so they are not refined twice; ``refine`` therefore has no effect for ChArUco.
* Legacy pattern: boards with an even number of rows were drawn differently before OpenCV 4.6
  (``CharucoBoard.setLegacyPattern``); with the wrong setting the markers are found but no
  corner is. We detect with the current pattern and, for even-row boards that yield fewer than
  4 corners, retry with the legacy one and keep the better result. The real 5x7 board of the
  ROS-Industrial set (odd rows) detects identically with both settings (the expected corner
  counts 24, 20, 22, 19, 24, 24, 24, 24, 24, 20).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from rigcal.detect.consistency import checked_detection
from rigcal.detect.detection import Detection, empty_detection
from rigcal.detect.image import image_size, to_float, to_uint8
from rigcal.detect.patterns import PatternSpec, aruco_dictionary_names
from rigcal.detect.subpix import FIT_FRACTION, fit_junctions, fit_windows
from rigcal.errors import InputError

MIN_CORNERS = 4
MARKER_CLEARANCE = 0.8


def charuco_board(spec: PatternSpec, legacy: bool = False):
    """The ``cv2.aruco.CharucoBoard`` of a charuco spec."""
    if spec.kind != "charuco":
        raise InputError(f"not a charuco pattern: {spec}")
    name = aruco_dictionary_names()[str(spec.dictionary)]
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    board = cv2.aruco.CharucoBoard((spec.cols, spec.rows), spec.pitch, float(spec.marker), dictionary)
    board.setLegacyPattern(bool(legacy))
    return board


def _detect_once(gray8: NDArray[np.uint8], spec: PatternSpec, legacy: bool, refine_markers: bool):
    board = charuco_board(spec, legacy)
    params = cv2.aruco.CharucoParameters()
    params.tryRefineMarkers = bool(refine_markers)
    detector = cv2.aruco.CharucoDetector(board, params)
    corners, ids, _marker_corners, marker_ids = detector.detectBoard(gray8)
    n_markers = 0 if marker_ids is None else len(marker_ids)
    if ids is None or corners is None or len(ids) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 2)), n_markers, board
    return ids.reshape(-1).astype(np.int64), corners.reshape(-1, 2).astype(np.float64), n_markers, board


def detect_charuco(gray: NDArray, spec: PatternSpec, refine: bool = True,
                   refine_markers: bool = True) -> Detection:
    """The ChArUco corners seen (>= 4, not collinear), with OpenCV's ids; else 0 points and why.

    ``refine_markers``: ``CharucoParameters.tryRefineMarkers`` (module docstring).
    """
    size = image_size(gray)
    g8 = to_uint8(gray)
    ids, pts, n_markers, board = _detect_once(g8, spec, False, refine_markers)
    if len(ids) < MIN_CORNERS and spec.rows % 2 == 0 and n_markers > 0:
        ids2, pts2, n2, board2 = _detect_once(g8, spec, True, refine_markers)
        if len(ids2) > len(ids):
            ids, pts, n_markers, board = ids2, pts2, n2, board2
    if len(ids) < MIN_CORNERS:
        if n_markers == 0:
            return empty_detection(size, f"no ArUco markers of {spec.dictionary} found")
        return empty_detection(size, f"only {len(ids)} ChArUco corner(s) found ({n_markers} marker(s)); "
                                     f"need >= {MIN_CORNERS}")
    if board.checkCharucoCornersCollinear(ids.astype(np.int32).reshape(-1, 1)):
        return empty_detection(size, f"the {len(ids)} ChArUco corners found are collinear")
    keep = (ids >= 0) & (ids < spec.n_points)
    ids, pts = ids[keep], pts[keep]
    if refine:
        pts = fit_junctions(to_float(gray), pts, fit_windows(pts, charuco_fit_fraction(spec)))
    # OpenCV refined the corners (no initial estimates here): the local homography test only
    return checked_detection(spec, size, ids, pts, None, method="charuco")


def charuco_fit_fraction(spec: PatternSpec) -> float:
    """Junction-fit window of a ChArUco corner, as a fraction of the corner spacing: the usual 0.35,
    or less so that the disc stays clear of the markers.

    The markers (side ``m``) sit in the middle of the white squares (side ``s``); the nearest marker
    point to a chessboard corner is a marker corner, ``sqrt(2) (s - m) / 2`` away. The window keeps
    ``MARKER_CLEARANCE`` of that distance (the rest: the blur and the perspective of a tilted board).
    """
    clearance = MARKER_CLEARANCE * np.sqrt(2.0) * (spec.pitch - float(spec.marker)) / (2.0 * spec.pitch)
    return float(min(FIT_FRACTION, clearance))
