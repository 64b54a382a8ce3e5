"""Circle grid detection (symmetric and asymmetric): ``cv2.findCirclesGrid`` + our centres and order.

Steps, per image:

1. ``cv2.findCirclesGrid`` (``CALIB_CB_SYMMETRIC_GRID`` / ``CALIB_CB_ASYMMETRIC_GRID``) with a
   ``cv2.SimpleBlobDetector``, tried in turn: OpenCV's default (strict) blob filters, then
   permissive ones (``minArea`` 25 px, no circularity / convexity / inertia filters — what small,
   blurred or strongly tilted dots such as the ROS-Industrial 10x10 target need), first for dark
   dots on a light background, then for light dots. ``maxArea`` is raised to the largest area a
   dot of a grid that fits in the image can have. The detector runs first and ``findCirclesGrid``
   gets its blob centres (``blobDetector=None``; the same result as passing the detector), so an
   attempt with fewer blobs than the grid has dots is skipped without the grid search.
2. Centres refined by the grey-level weighted centroid of each dot
   (:mod:`rigcal.detect.circle_centres`), which also measures each dot's area.
3. A dot markedly larger than its neighbours (area >= 2x the median of its 8 nearest dots, all
   other dots < 1.5x) is a marker of the origin, e.g. the big dot of the ROS-Industrial
   "modified circle grid".
4. The order is made right-handed and consistent (:mod:`rigcal.detect.grid_order`): with a big
   dot, the dot gets the smallest possible id — id 0 when it is at a corner; without one,
   OpenCV's order is kept (only repaired when OpenCV returns it mirrored or, for even-row
   asymmetric grids, with rows swapped in pairs).
5. Guards against false blobs the permissive detector lets through: every point must lie on the
   lattice (second differences of neighbouring centres along rows and columns below 0.4 of the
   local spacing — a test that tolerates lens distortion and perspective) and have an area within
   4x of its neighbours' (the big dot excepted); and the grid must not continue: ``findCirclesGrid``
   happily returns a 7x5 part of a 10x10 grid, so one lattice step beyond each side of the grid
   (linear extrapolation from the two outer rows / columns) must not hold dots of the grid's size
   at half or more of that side's points. A grid that fails is rejected (the next blob detector is
   tried; finally 0 points with the reason).
6. With ``refine=True`` the weighted centroids, corrected for the perspective bias of ellipse
   centres (:mod:`rigcal.detect.ellipse_bias`, Heikkilä 2000), are reported; with
   ``refine=False`` OpenCV's blob centres, in the same order.

Frame of a grid with a big origin dot (ROS-Industrial 10x10): the big dot is id 0 at (0, 0, 0);
x runs along the first row (ids 0..COLS-1) away from the big dot, y along the first column
(ids 0, COLS, 2*COLS, ...), and z = x cross y points *into* the target, away from a camera that
sees its printed side — the handedness of OpenCV's chessboard frame, so a camera sees every
target with a positive Jacobian determinant of the target -> image map. With the big dot at the
lower left of the printed target (as on the ROS-Industrial target), x therefore points *up* the
left column and y *right* along the bottom row. A frame with x right along the bottom row, y up
the left column and z out of the target (as a robotics tool may define it) is this frame with x
and y exchanged and z reversed.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rigcal.detect.circle_centres import refine_circle_centres
from rigcal.detect.consistency import checked_detection
from rigcal.detect.detection import Detection, empty_detection, make_detection
from rigcal.detect.ellipse_bias import correct_projection_bias
from rigcal.detect.grid_order import order_grid
from rigcal.detect.image import image_size, to_float, to_uint8
from rigcal.detect.patterns import PatternSpec
from rigcal.detect.subpix import nearest_neighbour_distance

BIG_DOT_RATIO = 2.0        # area ratio to the neighbours that marks the origin dot
OTHERS_MAX_RATIO = 1.5     # every other dot stays below this ratio
LATTICE_TOLERANCE = 0.4    # second difference / local spacing
AREA_TOLERANCE = 4.0       # area ratio to the neighbours allowed for ordinary dots
_NEIGHBOURS = 8
_GRID_PARAMS = cv2.CirclesGridFinderParameters()   # findCirclesGrid's default


def blob_detector(strict: bool, dark: bool, size: tuple[int, int], n_points: int):
    """The ``cv2.SimpleBlobDetector`` of one attempt (see the module docstring)."""
    p = cv2.SimpleBlobDetector_Params()
    p.blobColor = 0 if dark else 255
    # a grid of n dots fits in the image: spacing^2 * n <= w * h and a dot is < spacing across
    p.maxArea = float(max(p.maxArea, size[0] * size[1] / max(n_points, 1)))
    if not strict:
        p.minArea = 25.0
        p.filterByCircularity = False
        p.filterByConvexity = False
        p.filterByInertia = False
    return cv2.SimpleBlobDetector_create(p)


def detect_circles(gray: NDArray, spec: PatternSpec, refine: bool = True) -> Detection:
    """All ``spec.n_points`` circle centres of a (a)symmetric grid, or 0 points with the reason."""
    size = image_size(gray)
    g8, gf = to_uint8(gray), to_float(gray)
    flags = cv2.CALIB_CB_SYMMETRIC_GRID if spec.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
    rejected = ""
    for dark in (True, False):
        for strict in (True, False):
            # the blobs first, then findCirclesGrid on them (what it does with a blob detector):
            # with fewer blobs than the grid has dots, its grid search cannot succeed and is skipped
            blobs = blob_detector(strict, dark, size, spec.n_points).detect(g8)
            if len(blobs) < spec.n_points:
                continue
            pts = cv2.KeyPoint_convert(blobs).reshape(-1, 1, 2)
            ok, centres = cv2.findCirclesGrid(pts, (spec.cols, spec.rows), flags, None, _GRID_PARAMS)
            if not ok or centres is None or len(centres) != spec.n_points:
                continue
            got = finish_grid(g8, gf, centres.reshape(-1, 2).astype(np.float64), spec, dark, refine, size)
            if isinstance(got, Detection):
                return got
            rejected = got
    what = "symmetric" if spec.kind == "circles" else "asymmetric"
    return empty_detection(size, rejected or f"no {spec.cols}x{spec.rows} {what} circle grid found")


def finish_grid(g8: NDArray[np.uint8], gf: NDArray[np.float32], raw: NDArray[np.float64], spec: PatternSpec,
                dark: bool, refine: bool, size: tuple[int, int]) -> Detection | str:
    """Refine, orient and check OpenCV's grid; a Detection, or the reason for rejecting it."""
    spacing = nearest_neighbour_distance(raw)
    centres, areas, ok = refine_circle_centres(g8, gf, raw, spacing, dark)
    ratio = neighbour_area_ratio(centres, areas)
    big = big_dot(ratio)
    _, xyz = spec.object_points()
    order = order_grid(centres, xyz[:, :2], spec.cols, spec.rows,
                       pair_swaps=spec.kind == "acircles", big=big)
    if order is None or order.rms > 0.5 * float(np.median(spacing)):
        return f"circle grid rejected: the {spec.cols}x{spec.rows} points do not form the target's lattice"
    perm = order.perm
    off = off_lattice(centres[perm], spec)
    if off.size:
        return f"circle grid rejected: point id {int(off[0])} is off the lattice (false blob?)"
    side = grid_continues(g8, gf, centres[perm], areas[perm], spec, dark)
    if side:
        return (f"circle grid rejected: the dots continue beyond the {side} of the {spec.cols}x{spec.rows} "
                f"points (a larger grid? check COLSxROWS)")
    r = ratio[perm]
    bad_area = np.flatnonzero(np.isfinite(r) & ((r > AREA_TOLERANCE) | (r < 1 / AREA_TOLERANCE)))
    if big is not None:
        bad_area = bad_area[perm[bad_area] != big]
    if bad_area.size:
        return f"circle grid rejected: dot id {int(bad_area[0])} has {r[bad_area[0]]:.1f}x its neighbours' area"
    notes = []
    if big is not None:
        big_id = int(np.flatnonzero(perm == big)[0])
        if big_id != 0:
            notes.append(f"the large dot is id {big_id}, not 0: is the grid {spec.rows}x{spec.cols}?")
    ids = np.arange(spec.n_points)
    if not refine:
        return make_detection(spec, size, ids, raw[perm], "; ".join(notes), method="circles")
    points = correct_projection_bias(centres[perm], areas[perm], xyz[:, :2])
    # a dot cut by the image border (or without a clear outline) has no unbiased centre: it is dropped
    unrefined = np.flatnonzero(~ok[perm])
    if unrefined.size:
        shown = ", ".join(str(int(i)) for i in unrefined[:5]) + (", ..." if unrefined.size > 5 else "")
        notes.append(f"{unrefined.size} dot(s) cut by the image border or unclear dropped (id {shown})")
    keep = ok[perm]
    det = checked_detection(spec, size, ids[keep], points[keep], None, "; ".join(notes), method="circles",
                            what="dot")
    det.dropped += int(unrefined.size)
    det.dropped_points = np.r_[points[unrefined], det.dropped_points].reshape(-1, 2)
    return det


def neighbour_area_ratio(centres: NDArray[np.float64], areas: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n,) each dot's area over the median area of its nearest dots (NaN where unknown)."""
    n = len(centres)
    k = min(_NEIGHBOURS, n - 1)
    if k < 1:
        return np.full(n, np.nan)
    _, nb = cKDTree(centres).query(centres, k=k + 1)
    # np.nanmedian over axis 1, vectorised (np.nanmedian loops over rows): NaNs sort last
    v = np.sort(areas[nb[:, 1:]], axis=1)
    cnt = (~np.isnan(v)).sum(axis=1)
    rows = np.arange(n)
    lo, hi = np.maximum(cnt - 1, 0) // 2, np.minimum(cnt // 2, k - 1)
    with np.errstate(all="ignore"):
        med = np.where(cnt > 0, (v[rows, lo] + v[rows, hi]) / 2, np.nan)
        return areas / med


def big_dot(ratio: NDArray[np.float64]) -> int | None:
    """Index of the one dot markedly larger than its neighbours, or None."""
    r = np.where(np.isfinite(ratio), ratio, 0.0)
    if len(r) < 2:
        return None
    order = np.argsort(r)[::-1]
    if r[order[0]] >= BIG_DOT_RATIO and r[order[1]] < OTHERS_MAX_RATIO:
        return int(order[0])
    return None


def off_lattice(points: NDArray[np.float64], spec: PatternSpec) -> NDArray[np.int64]:
    """Ids of points whose second difference along a row or column exceeds the tolerance."""
    g = points.reshape(spec.rows, spec.cols, 2)
    bad = np.zeros((spec.rows, spec.cols), bool)
    col_step = 2 if spec.kind == "acircles" else 1   # acircles: rows r and r+2 share x
    for axis, step in ((1, 1), (0, col_step)):
        gm = np.moveaxis(g, axis, 0)          # (n along the axis, m, 2), a view
        n = gm.shape[0]
        if n < 2 * step + 1:
            continue
        a, b, c = gm[: n - 2 * step], gm[step: n - step], gm[2 * step:]
        second = np.linalg.norm(a - 2 * b + c, axis=-1)
        local = 0.5 * (np.linalg.norm(b - a, axis=-1) + np.linalg.norm(c - b, axis=-1))
        np.moveaxis(bad, axis, 0)[step: n - step] |= ~(second <= LATTICE_TOLERANCE * local)
    return np.flatnonzero(bad.reshape(-1))


def grid_continues(g8: NDArray[np.uint8], gf: NDArray[np.float32], points: NDArray[np.float64],
                   areas: NDArray[np.float64], spec: PatternSpec, dark: bool) -> str:
    """The side ("first row", "last row", "first column", "last column") beyond which dots like the
    grid's continue the lattice, or "" (module docstring, step 5)."""
    g = points.reshape(spec.rows, spec.cols, 2)
    a = areas.reshape(spec.rows, spec.cols)
    h, w = g8.shape
    names = ("first row", "last row", "first column", "last column")
    outer = np.concatenate([g[0], g[-1], g[:, 0], g[:, -1]])
    inner = np.concatenate([g[1], g[-2], g[:, 1], g[:, -2]])
    outer_area = np.concatenate([a[0], a[-1], a[:, 0], a[:, -1]])
    side = np.repeat(np.arange(4), [spec.cols, spec.cols, spec.rows, spec.rows])
    step = np.linalg.norm(outer - inner, axis=1)
    guess = 2 * outer - inner
    inside = (guess[:, 0] >= 0) & (guess[:, 1] >= 0) & (guess[:, 0] <= w - 1) & (guess[:, 1] <= h - 1)
    # every side's candidate dots in one refinement call (each dot is refined on its own)
    found, area, ok = refine_circle_centres(g8, gf, guess[inside], step[inside], dark)
    near = np.linalg.norm(found - guess[inside], axis=1) < 0.3 * step[inside]
    with np.errstate(invalid="ignore"):
        alike = (area > 0.4 * outer_area[inside]) & (area < 2.5 * outer_area[inside])
    hits = np.bincount(side[inside][ok & near & alike], minlength=4)
    length = np.array([spec.cols, spec.cols, spec.rows, spec.rows])
    cont = np.flatnonzero(hits >= np.maximum(2, 0.5 * length))
    return names[int(cont[0])] if cont.size else ""
