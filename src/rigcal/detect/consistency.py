"""Gross-corner check after subpixel refinement: drop corners that ran off or break the grid.

Two tests, per image, on the refined points ``u_i`` (pixels) of a planar target with target
points ``x_i`` (the ``(x, y)`` of ``spec.object_points()``):

(a) **Run-off.** ``s_i`` is the local corner spacing (distance of the initial estimate to its
    nearest other initial estimate). A corner whose refinement moved it by
    ``|u_i - u0_i| > MAX_SHIFT_FRACTION * s_i`` from its initial estimate ``u0_i`` ran off to
    another structure. (:func:`rigcal.detect.subpix.refine_corners` itself keeps the input
    position of a corner whose iteration left its window; such an unrefined detector position,
    several px off in bad cases, is caught by test (b). "Unchanged by the refinement" is no
    test: on clean renders OpenCV's own corners are often already converged, bit for bit.)
    Measured on the 26 bundled OpenCV images (9x6, 640x480, spacing 19-56 px): the refinement
    moves corners by at most 0.131 of the spacing (median 0.006, 4.4 px at most), and on 12
    rendered 9x6 boards (tilt <= 50 deg, blur 0.5-1.5 px, noise 1 %) by at most 0.045;
    ``MAX_SHIFT_FRACTION = 0.25`` leaves a factor 1.9 and stays below the 0.3 spacing of the
    refinement window.

(b) **Local homography consistency.** For each corner ``i`` a homography ``H_i`` is fitted
    (normalised DLT, :func:`rigcal.geometry.homography_dlt`, all corners in one batched solve) to
    its ``NEIGHBOURS = 8`` nearest neighbours ``N_i`` in the target plane (dropped ones left out) within
    ``NEIGHBOUR_RADIUS = 2`` point spacings ``p`` (the 3x3 ring inside the grid; a 3x3 patch next
    to it at an edge or a board corner), *leaving* ``i`` *out*, and the corner is predicted at
    ``H_i x_i``. A small patch of a plane maps by a homography up to lens distortion, which is
    smooth, so the residual ``r_i = |u_i - H_i x_i|`` is small for every good corner. With the
    robust scale ``sigma = 1.4826 * median_i |r_i - median(r)|`` (MAD) a corner is inconsistent
    when ``r_i > max(median(r) + K_SIGMA * sigma, MIN_RESIDUAL_PX, MIN_RESIDUAL_FRACTION * s)``
    (``s``: the median corner spacing of the image). The worst inconsistent corner is dropped
    and the residuals are recomputed without it (a gross corner also spoils its neighbours'
    fits), until none is left. Measured on the 26 bundled images (strong barrel distortion,
    k1 = -0.27, corners refined by :func:`rigcal.detect.subpix.refine_corners`): the largest residual
    is 1.41 px (an extrapolated board corner), the largest residual over the median spacing 0.045,
    the largest ``(r - median) / sigma`` 7.0; on the real ChArUco set (ic_handeye_charuco_static_cam,
    1600x1200, spacing 55-125 px, OpenCV's corners) 4.09 px, 0.045 and 6.0. A corner moved by 6 px
    (40 random corners, directions and images of the bundled set, plus the five of the tests) ends
    3.4-6.2 px from its neighbours' prediction, 0.088-0.18 of the spacing, 7.9-21 sigma. A limit
    must be passed in all three measures, hence ``K_SIGMA = 6``, ``MIN_RESIDUAL_PX = 2`` (1.4x the
    largest good residual of the bundled set) and ``MIN_RESIDUAL_FRACTION = 0.065`` (1.44x the
    largest good ratio of both sets: large images have proportionally larger distortion residuals):
    no good corner of either set passes all three, every moved corner does.
    ChArUco corners come refined by OpenCV (no initial estimates): test (b) only.
    A corner with fewer than ``MIN_NEIGHBOURS`` live neighbours, or with neighbours on one line
    (the homography is then undetermined), is not tested by (b).

Cost (measured): 1.7 ms per 54-corner image (one batched DLT per iteration), against ~10 ms
for ``findChessboardCorners`` + ``cornerSubPix``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rigcal.detect.detection import Detection, make_detection
from rigcal.detect.patterns import PatternSpec
from rigcal.geometry import homography_dlt

MAX_SHIFT_FRACTION = 0.25
NEIGHBOUR_RADIUS = 2.0
MIN_NEIGHBOURS = 5
K_SIGMA = 6.0
MIN_RESIDUAL_PX = 2.0
MIN_RESIDUAL_FRACTION = 0.065
NEIGHBOURS = 8


def run_off(initial: NDArray[np.float64], refined: NDArray[np.float64],
            fraction: float = MAX_SHIFT_FRACTION) -> NDArray[np.bool_]:
    """(n,) True where the refinement moved a corner more than ``fraction`` of the local spacing
    from its initial estimate (test (a))."""
    u0 = np.asarray(initial, dtype=float).reshape(-1, 2)
    u = np.asarray(refined, dtype=float).reshape(-1, 2)
    if len(u0) < 2:
        return np.zeros(len(u0), bool)
    d, _ = cKDTree(u0).query(u0, k=2)
    shift = np.linalg.norm(u - u0, axis=1)
    return shift > fraction * d[:, 1]


def _neighbourhoods(xy: NDArray[np.float64], pitch: float) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """(n, k) neighbour indices (self excluded, padded with 0) and their validity mask."""
    n = len(xy)
    k = min(NEIGHBOURS + 1, n)
    d, nb = cKDTree(xy).query(xy, k=k)
    d, nb = d.reshape(n, k)[:, 1:], nb.reshape(n, k)[:, 1:]
    valid = d <= NEIGHBOUR_RADIUS * pitch * (1 + 1e-9)
    return np.where(valid, nb, 0), valid


def local_residuals(object_xy: NDArray[np.float64], image_points: NDArray[np.float64], pitch: float,
                    alive: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """(n,) distance (px) of each point to its prediction by the homography of its live neighbours
    (test (b) of the module docstring); NaN where it cannot be predicted."""
    xy = np.asarray(object_xy, dtype=float).reshape(-1, 2)
    uv = np.asarray(image_points, dtype=float).reshape(-1, 2)
    n = len(xy)
    out = np.full(n, np.nan)
    if n < MIN_NEIGHBOURS + 1:
        return out
    live = np.ones(n, bool) if alive is None else np.asarray(alive, bool)
    nb, valid = _neighbourhoods(xy, pitch)
    valid = valid & live[nb]
    src, dst = xy[nb], uv[nb]                                   # (n, k, 2)
    # not enough neighbours, or all on one line: smallest spread across the main direction
    cnt = valid.sum(axis=1)
    w = valid[..., None].astype(float)
    mean = (src * w).sum(axis=1) / np.maximum(cnt, 1)[:, None]
    c = src - mean[:, None, :]
    cov = np.einsum("nki,nkj->nij", c * w, c) / np.maximum(cnt, 1)[:, None, None]
    spread = np.linalg.eigvalsh(cov)[:, 0]
    ok = live & (cnt >= MIN_NEIGHBOURS) & (spread > (0.2 * pitch) ** 2)
    if not ok.any():
        return out
    H = homography_dlt(src[ok], dst[ok], valid[ok])            # (m, 3, 3)
    p = np.einsum("mij,mj->mi", H, np.c_[xy[ok], np.ones(ok.sum())])
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = p[:, :2] / p[:, 2:3]
    out[ok] = np.linalg.norm(uv[ok] - pred, axis=1)
    return out


def inconsistent(object_xy: NDArray[np.float64], image_points: NDArray[np.float64],
                 pitch: float) -> NDArray[np.bool_]:
    """(n,) True for the corners dropped by test (b), worst first, one at a time (module docstring)."""
    uv = np.asarray(image_points, dtype=float).reshape(-1, 2)
    alive = np.ones(len(uv), bool)
    if len(uv) < 2:
        return ~alive
    d, _ = cKDTree(uv).query(uv, k=2)
    spacing = float(np.median(d[:, 1]))
    for _ in range(len(uv)):
        r = local_residuals(object_xy, uv, pitch, alive)
        good = np.isfinite(r)
        if good.sum() < 3:
            break
        med = float(np.median(r[good]))
        sigma = 1.4826 * float(np.median(np.abs(r[good] - med)))
        limit = max(K_SIGMA * sigma + med, MIN_RESIDUAL_PX, MIN_RESIDUAL_FRACTION * spacing)
        excess = np.where(good, r / limit, 0.0)
        worst = int(np.argmax(excess))
        if excess[worst] <= 1.0:
            break
        alive[worst] = False
    return ~alive


def gross_corners(object_xy: NDArray[np.float64], initial: NDArray[np.float64] | None,
                  refined: NDArray[np.float64], pitch: float) -> NDArray[np.bool_]:
    """(n,) True for the corners to drop: test (a) (when the initial estimates are known) or (b)."""
    u = np.asarray(refined, dtype=float).reshape(-1, 2)
    bad = np.zeros(len(u), bool) if initial is None else run_off(initial, u)
    keep = ~bad
    if keep.sum() > MIN_NEIGHBOURS:
        bad[np.flatnonzero(keep)[inconsistent(np.asarray(object_xy, float).reshape(-1, 2)[keep], u[keep], pitch)]] = True
    return bad


def dropped_message(n: int, what: str = "corner") -> str:
    """``"2 corners dropped (refinement ran off or off the local grid)"``, ``""`` for 0; ``what``
    names the points (``"dot"`` for circle grids)."""
    if n == 0:
        return ""
    return f"{n} {what}{'s' if n != 1 else ''} dropped (refinement ran off or off the local grid)"


def checked_detection(spec: PatternSpec, image_size: tuple[int, int], ids: NDArray[np.int64],
                      refined: NDArray[np.float64], initial: NDArray[np.float64] | None = None,
                      message: str = "", method: str = "", what: str = "corner") -> Detection:
    """:func:`~rigcal.detect.detection.make_detection` of the corners :func:`gross_corners` keeps;
    the dropped ones are counted (``Detection.dropped``, their refined positions in
    ``Detection.dropped_points``) and said in the message."""
    ids = np.asarray(ids, dtype=np.int64).reshape(-1)
    u = np.asarray(refined, dtype=np.float64).reshape(-1, 2)
    _, xyz = spec.object_points()
    bad = gross_corners(xyz[ids, :2], initial, u, spec.point_spacing)
    note = dropped_message(int(bad.sum()), what)
    text = "; ".join(t for t in (message, note) if t)
    det = make_detection(spec, image_size, ids[~bad], u[~bad], text, method=method)
    det.dropped = int(bad.sum())
    det.dropped_points = u[bad].copy()
    return det
