"""Chessboard detection: ``cv2.findChessboardCorners`` then :func:`~rigcal.detect.subpix.refine_corners`.

Why this detector and not ``cv2.findChessboardCornersSB`` (measured on OpenCV's 26 stereo sample
images, ``shared/data/opencv_left_right``, 9x6, and on synthetic renders):

* ``findChessboardCorners`` (default flags ADAPTIVE_THRESH | NORMALIZE_IMAGE) finds the board in
  all 26 images in 2-11 ms each; ``findChessboardCornersSB`` misses 5 of them with default flags
  (1 with EXHAUSTIVE | ACCURACY) and takes 25-430 ms.
* ``findChessboardCornersSB`` reports success for a 7x5 board in an image of the 9x6 board
  (it locks onto a part of a larger board), which would silently produce wrong ids. The classic
  detector does it too on real images (asked for 8x6 it reports success in 25 of the 26 images;
  10x6 in one, taking in the board's edge); on renders it needs the exact size.

Fallback (issue 10): when the classic detector fails, ``findChessboardCornersSB`` with
EXHAUSTIVE | ACCURACY | NORMALIZE_IMAGE (``Detection.method`` says which found the board: ``"classic"``
or ``"sb"``); SB finds boards the classic one misses, e.g. without a white margin around the board.
Every result of either is checked by :func:`wrong_board` (each point an X-corner, the squares
alternately dark and light, no X-corners one grid step beyond a border), which refuses all the
sub-board readings above (measured on the 26 sample images with 8x6, 7x5, 6x5, 7x6, 5x4, 4x3, 3x3,
10x6, 9x7: no image gives points) and accepts all 26 9x6 boards; it costs ~4 ms per image.
SB's points are put in the classic order (:func:`classic_order`; SB's own order is the reverse of
the classic's on all 25 sample images both find, and the same after :func:`classic_order`).
* Accuracy: calibrating the left / right images with the resulting corners gives an RMS
  reprojection error of 0.179 / 0.181 px with classic + ``cornerSubPix`` at our spacing-based
  window (:mod:`rigcal.detect.subpix`), 0.235 / 0.237 px with SB + CALIB_CB_ACCURACY and
  0.42 / 0.46 px with the usual ``cornerSubPix(11x11)``; the focal lengths (533.1 / 536.9 px) agree
  with Bouguet's toolbox on the same images (533.0 / 537.0 px) to 0.15 px. On supersampled
  synthetic boards all are at ~0.03 px.

Board size (issue 26): asked for a size the board does not have, both detectors fail, the SB one slowly
(~0.5 s per image).  :func:`chessboard_size_seen` says which board is there: ``findChessboardCornersSB``
with CALIB_CB_LARGER grows a 3x3 seed to the whole board and gives its size in its meta output
(on the image reduced to at most :data:`PROBE_LONG_SIDE` pixels, ~17 ms for a 640x480 image; on the 26
sample images it reads 9x6 in 24, a part of the board in 2).  :func:`classic_board_found` is the quick
yes of the right size.  The detection job asks both of a few images before it runs
(:func:`rigcal.pipeline.detection.check_board_size`).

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

from rigcal.detect.consistency import checked_detection
from rigcal.detect.detection import Detection, empty_detection, make_detection
from rigcal.detect.image import image_size, to_float, to_uint8
from rigcal.detect.patterns import PatternSpec
from rigcal.detect.subpix import refine_corners

CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
X_CORNER_CONTRAST = 0.5   # beyond a border: an X-corner when its saddle contrast >= this x its neighbour's
WEAK_CORNER = 0.4         # a found corner is no X-corner below this x the board's median saddle contrast
_QUADRANT_SAMPLES = np.array([[0.25, 0.25], [0.15, 0.35], [0.35, 0.15]])   # grid units, one quadrant


def find_chessboard_corners(gray8: NDArray[np.uint8], cols: int, rows: int) -> NDArray[np.float64] | None:
    """OpenCV's corners (cols*rows, 2) in OpenCV's order, or None if the board is not found."""
    ok, corners = cv2.findChessboardCorners(gray8, (cols, rows), flags=CLASSIC_FLAGS)
    if not ok or corners is None or len(corners) != cols * rows:
        return None
    return corners.reshape(-1, 2).astype(np.float64)


def find_chessboard_corners_sb(gray8: NDArray[np.uint8], cols: int, rows: int) -> NDArray[np.float64] | None:
    """``cv2.findChessboardCornersSB`` (EXHAUSTIVE | ACCURACY | NORMALIZE_IMAGE) as found, or None.

    The order is SB's own (see :func:`classic_order`); no check for a part of a larger board
    (see :func:`extends_beyond`).
    """
    ok, corners = cv2.findChessboardCornersSB(gray8, (cols, rows), flags=SB_FLAGS)
    if not ok or corners is None or len(corners) != cols * rows:
        return None
    return corners.reshape(-1, 2).astype(np.float64)


#: the board-size probe works on the image reduced to at most this many pixels along its longer side
PROBE_LONG_SIDE = 640
PROBE_SCALE = 0.5         # ... and at least halved (SB's seed grows as well on half the pixels, 3x faster)


def chessboard_size_seen(gray: NDArray) -> tuple[int, int] | None:
    """The inner corners ``(larger, smaller)`` of the chessboard in ``gray``, whatever its size, or None
    (module docstring, "Board size"): ``findChessboardCornersSBWithMeta`` from a 3x3 seed with
    CALIB_CB_LARGER on the reduced image.  A hint, not a detection: it may read a part of the board."""
    g8 = to_uint8(gray)
    h, w = g8.shape[:2]
    scale = min(PROBE_SCALE, PROBE_LONG_SIDE / max(h, w))
    small = cv2.resize(g8, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
    ok, _, meta = cv2.findChessboardCornersSBWithMeta(small, (3, 3), cv2.CALIB_CB_LARGER | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok or meta is None or meta.ndim != 2:
        return None
    a, b = meta.shape
    return (max(a, b), min(a, b))


def classic_board_found(gray: NDArray, cols: int, rows: int) -> bool:
    """Whether the classic detector finds a ``cols x rows`` chessboard that :func:`wrong_board` accepts
    (the quick check of a size: a few ms when it is right)."""
    g8 = to_uint8(gray)
    corners = find_chessboard_corners(g8, cols, rows)
    return corners is not None and not wrong_board(_smooth(g8), corners, cols, rows)


def _sample(smooth: NDArray[np.float32], uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bilinear samples of ``smooth`` at pixels ``uv`` (k, 2); NaN outside the image."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    h, w = smooth.shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    m = uv.astype(np.float32).reshape(-1, 1, 2)
    v = cv2.remap(smooth, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.where(inside, v.reshape(-1).astype(np.float64), np.nan)


def _grid_to_image(grid: NDArray[np.float64], gc: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pixels of grid coordinates ``gc`` (k, 2: column, row; may lie outside the board) through the
    homography of the (up to) 3x3 block of found corners nearest each one (from the block's four
    corners; ``grid``: (rows, cols, 2))."""
    rows, cols = grid.shape[:2]
    nc, nr = min(3, cols), min(3, rows)
    gc = np.asarray(gc, dtype=np.float64).reshape(-1, 2)
    out = np.full((len(gc), 2), np.nan)
    c0 = np.clip(np.round(gc[:, 0]) - 1, 0, cols - nc).astype(int)
    r0 = np.clip(np.round(gc[:, 1]) - 1, 0, rows - nr).astype(int)
    for key in np.unique(r0 * cols + c0):
        sel = np.flatnonzero(r0 * cols + c0 == key)
        r, c = divmod(int(key), cols)
        ends = [(c, r), (c + nc - 1, r), (c + nc - 1, r + nr - 1), (c, r + nr - 1)]   # the block's corners
        src = np.array(ends, dtype=np.float32)
        dst = np.array([grid[j, i] for i, j in ends], dtype=np.float32)
        if nc < 2 or nr < 2:
            continue
        H = cv2.getPerspectiveTransform(src, dst).astype(np.float64)
        q = np.c_[gc[sel], np.ones(len(sel))] @ H.T
        out[sel] = q[:, :2] / q[:, 2:3]
    return out


def x_corner_scores(smooth: NDArray[np.float32], grid: NDArray[np.float64],
                    gc: NDArray[np.float64]) -> NDArray[np.float64]:
    """Saddle contrast at grid coordinates ``gc``: with the mean grey levels a, b, c, d of the four
    quadrants around the point (in turn), ``max(min(a, c) - max(b, d), min(b, d) - max(a, c))``:
    positive only at an X-corner (opposite quadrants alike, neighbours different), about the
    black-white contrast there, <= 0 on an edge or a flat area. NaN where a sample is outside the image."""
    gc = np.asarray(gc, dtype=np.float64).reshape(-1, 2)
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])        # a, b, c, d
    offsets = (signs[:, None, :] * _QUADRANT_SAMPLES[None, :, :]).reshape(-1, 2)
    pts = (gc[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    q = _sample(smooth, _grid_to_image(grid, pts)).reshape(len(gc), 4, len(_QUADRANT_SAMPLES)).mean(axis=2)
    a, b, c, d = q.T
    return np.maximum(np.minimum(a, c) - np.maximum(b, d), np.minimum(b, d) - np.maximum(a, c))


def _smooth(gray8: NDArray[np.uint8]) -> NDArray[np.float32]:
    return cv2.GaussianBlur(gray8.astype(np.float32), (0, 0), 1.0)


def own_corner_scores(smooth: NDArray[np.float32], corners: NDArray[np.float64], cols: int,
                      rows: int) -> NDArray[np.float64]:
    """(rows, cols) saddle contrast (:func:`x_corner_scores`) at the found corners."""
    grid = corners.reshape(rows, cols, 2)
    cc, rr = np.meshgrid(np.arange(cols, dtype=float), np.arange(rows, dtype=float))
    return x_corner_scores(smooth, grid, np.c_[cc.reshape(-1), rr.reshape(-1)]).reshape(rows, cols)


def not_all_x_corners(own: NDArray[np.float64]) -> int:
    """How many found corners are no X-corner: saddle contrast below ``WEAK_CORNER`` times the
    median of the found corners (SB's wrong readings mix in board edges and margin points). A corner
    too near the image border for its quadrants to be sampled (NaN) is not judged: a real board
    corner can be that near (a corner 8 px from the border of a rendered 1280x960 view was refused)."""
    ref = np.nanmedian(own) if np.any(np.isfinite(own)) else np.nan
    if not np.isfinite(ref) or ref <= 0:
        return int(own.size)
    return int(np.sum(np.isfinite(own) & (own < WEAK_CORNER * ref)))


def extends_beyond(smooth: NDArray[np.float32], corners: NDArray[np.float64], cols: int, rows: int,
                   own: NDArray[np.float64] | None = None) -> str:
    """Which border of the found ``cols`` x ``rows`` corners a larger chessboard continues beyond
    (``"top"``, ``"bottom"``, ``"left"``, ``"right"``), or ``""``.

    A border is continued when, one grid step beyond it (the local homography of the nearest
    found corners), at least half of the positions inside the image (and at least 2, or all of
    them when fewer) are X-corners with at least ``X_CORNER_CONTRAST`` times the saddle contrast
    of the found corner next to them. Just outside a real board's outer row the quadrants are the
    margin and the outer squares: no saddle (contrast <= 0).
    """
    grid = corners.reshape(rows, cols, 2)
    own = own_corner_scores(smooth, corners, cols, rows) if own is None else own
    c, r = np.arange(cols, dtype=float), np.arange(rows, dtype=float)
    borders = {"top": (np.c_[c, np.full(cols, -1.0)], own[0]),
               "bottom": (np.c_[c, np.full(cols, float(rows))], own[-1]),
               "left": (np.c_[np.full(rows, -1.0), r], own[:, 0]),
               "right": (np.c_[np.full(rows, float(cols)), r], own[:, -1])}
    for name, (gc, next_to) in borders.items():
        s = x_corner_scores(smooth, grid, gc)
        seen = np.isfinite(s) & np.isfinite(next_to) & (next_to > 0)
        n_seen = int(seen.sum())
        n_x = int(np.sum(s[seen] >= X_CORNER_CONTRAST * next_to[seen]))
        if n_seen and n_x >= max(min(2, n_seen), 0.5 * n_seen):
            return name
    return ""


def squares_not_alternating(smooth: NDArray[np.float32], corners: NDArray[np.float64], cols: int,
                            rows: int) -> int:
    """How many pairs of neighbouring squares framed by the found corners (grey level at the mean of
    each square's 4 corners) are not dark / light in the chessboard's way: the difference, signed
    by the board's colouring, below ``WEAK_CORNER`` times its median. SB's readings with a step
    that is not the board's (e.g. 6x5 spread over the 9x6 sample board) fail this."""
    if cols < 2 or rows < 2:
        return 0
    g = corners.reshape(rows, cols, 2)
    centres = (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:]) / 4.0
    v = _sample(smooth, centres.reshape(-1, 2)).reshape(rows - 1, cols - 1)
    sign = np.where((np.add.outer(np.arange(rows - 1), np.arange(cols - 1)) % 2) == 0, 1.0, -1.0)
    d = np.r_[((v[:, :-1] - v[:, 1:]) * sign[:, :-1]).reshape(-1), ((v[:-1] - v[1:]) * sign[:-1]).reshape(-1)]
    if d.size == 0:
        return 0
    d = d * (1.0 if np.nanmedian(d) >= 0 else -1.0)
    ref = np.nanmedian(d)
    if not np.isfinite(ref) or ref <= 0:
        return int(d.size)
    return int(np.sum(~(d >= WEAK_CORNER * ref)))


_NAMES = {"classic": "findChessboardCorners", "sb": "findChessboardCornersSB"}


def wrong_board(smooth: NDArray[np.float32], corners: NDArray[np.float64], cols: int, rows: int) -> str:
    """Why ``corners`` are not the ``cols`` x ``rows`` chessboard (``""`` when they are): some are no
    X-corner (:func:`not_all_x_corners`: a reading larger than the board, or of the background) or
    the chessboard continues beyond them (:func:`extends_beyond`: a part of a larger board).
    Both OpenCV detectors do this on real images (e.g. 8x6 and 10x6 in the 9x6 sample images)."""
    own = own_corner_scores(smooth, corners, cols, rows)
    n_weak = not_all_x_corners(own)
    if n_weak:
        return f"include {n_weak} point(s) that are no chessboard corner"
    n_bad = squares_not_alternating(smooth, corners, cols, rows)
    if n_bad:
        return f"do not frame alternating squares ({n_bad} neighbouring square pair(s) alike)"
    beyond = extends_beyond(smooth, corners, cols, rows, own)
    return f"are part of a larger chessboard (it continues beyond the {beyond} border)" if beyond else ""


def classic_order(smooth: NDArray[np.float32], corners: NDArray[np.float64], cols: int, rows: int) -> NDArray[np.float64]:
    """``corners`` (a row-by-row reading of the grid) in the order ``cv2.findChessboardCorners``
    gives: right-handed in the image (row direction x column direction clockwise, y down); for an
    odd x even board, id 0 at the end whose corner square is dark; for an even x even board, the
    first row above the last (OpenCV's rule); for an odd x odd board, id 0 the end nearer the top
    left of the image (what OpenCV gives in most views). Boards of the last two kinds have no
    view-independent start corner (module docstring)."""
    g = corners.reshape(rows, cols, 2)
    if cols > 1 and rows > 1:
        x, y = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
        if x[0] * y[1] - x[1] * y[0] < 0:
            g = g[::-1]
        if (cols + rows) % 2 == 1:
            first, last = g[:2, :2].reshape(-1, 2).mean(axis=0), g[-2:, -2:].reshape(-1, 2).mean(axis=0)
            v0, v1 = _sample(smooth, np.array([first, last]))
            if v0 > v1:
                g = g[::-1, ::-1]
        elif (cols % 2 == 0 and g[-1, 0, 1] < g[0, 0, 1]) or \
                (cols % 2 == 1 and np.sum(g[-1, -1] - g[0, 0]) < 0):   # odd x odd: id 0 towards the top left
            g = g[::-1, ::-1]
    return np.ascontiguousarray(g).reshape(-1, 2).copy()


def detect_chessboard(gray: NDArray, spec: PatternSpec, refine: bool = True) -> Detection:
    """All ``spec.n_points`` corners of a chessboard, or 0 points with the reason.

    ``cv2.findChessboardCorners`` first (method ``"classic"``); when it fails,
    ``cv2.findChessboardCornersSB`` (method ``"sb"``), put in the classic order and refused when a
    larger chessboard continues beyond the corners found (wrong ids). Both refined by
    :func:`~rigcal.detect.subpix.refine_corners` when ``refine``.
    """
    size = image_size(gray)
    g8 = to_uint8(gray)
    cols, rows = spec.cols, spec.rows
    smooth = _smooth(g8)
    refusals = []
    for method, find in (("classic", find_chessboard_corners), ("sb", find_chessboard_corners_sb)):
        corners = find(g8, cols, rows)
        if corners is None:
            continue
        why = wrong_board(smooth, corners, cols, rows)
        if why:
            refusals.append(f"{_NAMES[method]} found {cols}x{rows} corners that {why}: refused")
            continue
        if method == "sb":
            corners = classic_order(smooth, corners, cols, rows)
        break
    else:
        return empty_detection(size, f"no {cols}x{rows} chessboard found"
                               + (f" ({'; '.join(refusals)})" if refusals else ""))
    if refine:   # then drop the corners that ran off or break the grid (rigcal.detect.consistency)
        refined = refine_corners(to_float(gray), corners)
        return checked_detection(spec, size, np.arange(spec.n_points), refined, corners, method=method)
    return make_detection(spec, size, np.arange(spec.n_points), corners, method=method)
