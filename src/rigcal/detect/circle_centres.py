"""Subpixel centres (and areas) of circular blobs: a grey-level weighted centroid per blob.

For each approximate centre (from ``cv2.findCirclesGrid``, or points given by the user):

1. take a square window of half side ``ceil(0.5 * spacing)`` (``spacing`` = distance to the
   nearest neighbouring centre in the image): it holds the whole blob for any circle of
   diameter up to the spacing, and neighbouring blobs only partially;
2. threshold it locally with Otsu's method (``cv2.threshold(..., THRESH_OTSU)``, robust to the
   illumination changing across the target) and take the 8-connected component that contains
   the approximate centre (``cv2.connectedComponentsWithStats``). If the component touches the
   window border the window grows (x1.5, twice). A blob still cut off by the window, cut by the
   image border, or with no component keeps its input centre and is reported as not refined
   (a blob cut by the image border still reports its visible area);
3. estimate the blob level (median inside the component) and the background level (median of
   the window outside the component grown by 2 px and outside other blobs), and give every pixel
   of the grown component the weight ``w = clip((I - background) / (blob - background), 0, 1)``,
   its fraction of blob coverage;
4. centre = ``sum(w * x) / sum(w)``, area = ``sum(w)`` (pixels; the weights are float32, as
   the float32 image gives them, and are summed in float64).

All blobs are processed at once, without a Python loop over them: each window is copied into a
square tile of a mosaic (the tiles stacked vertically, each window at its tile's top left with at
least ``GROW_PX + 1`` empty rows / columns after it), so one ``cv2.connectedComponentsWithStats``,
one ``cv2.dilate`` and one ``cv2.erode`` of the mosaic give every window's own result (no
component or dilation reaches a neighbouring tile; pixels outside a window count as blob for the
erosion, as ``cv2.erode``'s default border does for a window on its own). The Otsu thresholds come
from per-tile histograms (the same threshold as ``cv2.threshold``, which scans the same
between-class variance), the medians from per-tile sorts. Only the window growth of step 2 is a
loop, over the (at most 3) attempts, each on the blobs still touching their window's border.

Why the weighted centroid and not ``cv2.fitEllipse`` of the blob contour: the dots of real
targets are often small (7-10 px across in the ROS-Industrial 10x10 set), where a thresholded
contour has a couple of dozen integer-valued points and depends on the threshold, while the
coverage weights use every grey level of the edge pixels (each pixel integrates the blob over its
area, so the weighted centroid is the centroid of the blob's area up to noise). On supersampled
synthetic, slightly blurred and noisy dots of 8-20 px diameter viewed head-on its error is
0.007-0.014 px mean against 0.05-0.08 px for ``cv2.fitEllipse`` of the Otsu contour (5-7x), and
slightly below OpenCV's own blob centres (0.009-0.016 px).

Both estimate the centre of the *image ellipse*. The image of a circle's centre is not the
centre of the image ellipse under perspective (Heikkilä, "Geometric camera calibration using
circular control points", IEEE PAMI 22(10), 2000); :mod:`rigcal.detect.ellipse_bias` corrects
for that when the target geometry is known.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

GROW_PX = 2          # the weighted region: the thresholded component dilated by this many pixels
_MAX_ATTEMPTS = 3    # window growth steps (x1.5 each)
_MIN_CONTRAST_FRACTION = 0.2  # blob vs background contrast, as a fraction of the window's range
# The windows are processed together, stacked in a mosaic (see the module docstring): each window
# sits at the top left of a square tile with at least _SEP empty rows / columns below and right of
# it, so no 8-connected component and no dilation by GROW_PX reaches a neighbouring tile.
_SEP = GROW_PX + 1
_MOSAIC_PIXELS = 1 << 22  # tiles per batch are limited to about this many pixels (memory bound)
_DISC = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * GROW_PX + 1, 2 * GROW_PX + 1))
_SQUARE = np.ones((3, 3), np.uint8)
_FAILED, _DONE, _GROW = 0, 1, 2   # per-blob status of one attempt
_Attempt = tuple[NDArray[np.int8], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]


def refine_circle_centres(gray8: NDArray[np.uint8], grayf: NDArray[np.float32],
                          centres: NDArray[np.float64], spacing: NDArray[np.float64] | float,
                          dark: bool = True) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Weighted-centroid centres of the blobs at ``centres`` (see the module docstring).

    ``gray8``: the 8-bit image (for Otsu); ``grayf``: the same image at full precision (for the
    weights); ``spacing``: per blob (or one value) distance to the nearest neighbouring blob, px;
    ``dark``: dark blobs on a light background. Returns (centres (n, 2), areas (n,) px, ok (n,)):
    blobs that could not be refined keep their input centre, area NaN and ``ok = False``.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    s = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (len(c),))
    out = c.copy()
    area = np.full(len(c), np.nan)
    ok = np.zeros(len(c), bool)
    h_img, w_img = gray8.shape
    with np.errstate(invalid="ignore"):
        sx, sy = np.rint(c[:, 0]), np.rint(c[:, 1])   # round half to even, as Python's round()
        usable = np.isfinite(c).all(axis=1) & np.isfinite(s) & (s > 0) & \
            (sx >= 0) & (sx < w_img) & (sy >= 0) & (sy < h_img)
    idx = np.flatnonzero(usable)
    sx, sy = sx[idx].astype(np.int64), sy[idx].astype(np.int64)
    half = np.maximum(3, np.ceil(0.5 * s[idx])).astype(np.int64)
    for _ in range(_MAX_ATTEMPTS):
        if not idx.size:
            break
        status, got, got_area, got_ok = _refine_batched(gray8, grayf, c[idx], s[idx], sx, sy, half, dark)
        fin = status == _DONE
        area[idx[fin]] = got_area[fin]
        ok[idx[fin]] = got_ok[fin]
        take = fin & got_ok
        out[idx[take]] = got[take]
        grow = status == _GROW   # the blob touches its window's border: grow the window
        idx, sx, sy = idx[grow], sx[grow], sy[grow]
        half = np.ceil(1.5 * half[grow]).astype(np.int64)
    return out, area, ok


def _refine_batched(gray8: NDArray[np.uint8], grayf: NDArray[np.float32], centre: NDArray[np.float64],
                    spacing: NDArray[np.float64], sx: NDArray[np.int64], sy: NDArray[np.int64],
                    half: NDArray[np.int64], dark: bool) -> _Attempt:
    """:func:`_refine_windows` over batches of windows of bounded total size."""
    m = len(centre)
    side = np.minimum(2 * half + 1, max(gray8.shape)) + _SEP
    order = np.argsort(side, kind="stable")   # similar window sizes share a batch
    status = np.zeros(m, np.int8)
    got = np.zeros((m, 2))
    got_area = np.full(m, np.nan)
    got_ok = np.zeros(m, bool)
    tile_px = side[order].astype(np.int64) ** 2   # ascending: a batch's tiles have its last side
    start = 0
    while start < m:   # one batch for ordinary grids; several only for huge windows
        fits = (np.arange(1, m - start + 1) * tile_px[start:]) <= _MOSAIC_PIXELS
        stop = start + max(1, int(np.count_nonzero(fits)))
        b = order[start:stop]
        status[b], got[b], got_area[b], got_ok[b] = _refine_windows(
            gray8, grayf, centre[b], spacing[b], sx[b], sy[b], half[b], dark)
        start = stop
    return status, got, got_area, got_ok


def _refine_windows(gray8: NDArray[np.uint8], grayf: NDArray[np.float32], centre: NDArray[np.float64],
                    spacing: NDArray[np.float64], sx: NDArray[np.int64], sy: NDArray[np.int64],
                    half: NDArray[np.int64], dark: bool) -> _Attempt:
    """One attempt (steps 2-4 of the module docstring) for m blobs at once, windows of half side ``half``.

    Returns (status (m,): _FAILED / _DONE / _GROW, centres (m, 2), areas (m,), ok (m,)); a blob cut
    by the image border is _DONE with its visible area and ok False.
    """
    m = len(centre)
    h_img, w_img = gray8.shape
    x0, x1 = np.maximum(0, sx - half), np.minimum(w_img, sx + half + 1)
    y0, y1 = np.maximum(0, sy - half), np.minimum(h_img, sy + half + 1)
    pw, ph = x1 - x0, y1 - y0
    t = int(max(pw.max(), ph.max())) + _SEP
    r = np.arange(t)
    valid = (r < ph[:, None])[:, :, None] & (r < pw[:, None])[:, None, :]
    p8, pf = _tiles(gray8, y0, x0, t), _tiles(grayf, y0, x0, t)    # (m, t, t)
    thr = _otsu_thresholds(p8, valid)
    mask = ((p8 <= thr[:, None, None]) if dark else (p8 > thr[:, None, None])) & valid
    _, lab, stats, cents = cv2.connectedComponentsWithStats(mask.view(np.uint8).reshape(m * t, t),
                                                            connectivity=8)
    lab = lab.reshape(m, t, t)
    rows = np.arange(m)
    seed = lab[rows, sy - y0, sx - x0]
    lost = np.flatnonzero(seed == 0)
    if lost.size:   # the rounded centre is not on the blob: the nearest component, if near enough
        seed[lost] = _nearest_components(cents, stats, t, lost, centre - np.c_[x0, y0], spacing, m)
    status = np.full(m, _FAILED, np.int8)
    got = np.zeros((m, 2))
    got_area = np.full(m, np.nan)
    got_ok = np.zeros(m, bool)
    found = seed > 0
    bx, by, bw, bh = stats[seed, 0], stats[seed, 1] - rows * t, stats[seed, 2], stats[seed, 3]
    at_image_edge = ((bx == 0) & (x0 == 0)) | ((by == 0) & (y0 == 0)) | \
        ((bx + bw == pw) & (x1 == w_img)) | ((by + bh == ph) & (y1 == h_img))
    at_window_edge = (bx == 0) | (by == 0) | (bx + bw == pw) | (by + bh == ph)
    finish = found & (at_image_edge | ~at_window_edge)
    status[found & ~finish] = _GROW
    f = np.flatnonzero(finish)
    if f.size:
        c, a, good = _weighted_centroids(pf[f], lab[f], seed[f], valid[f], dark)
        f = f[good]
        status[f] = _DONE
        got[f] = c[good] + np.c_[x0[f], y0[f]]
        got_area[f] = a[good]
        got_ok[f] = ~at_image_edge[f]
    return status, got, got_area, got_ok


def _tiles(img: NDArray, y0: NDArray[np.int64], x0: NDArray[np.int64], t: int) -> NDArray:
    """(m, t, t) copies of ``img[y0:y0 + t, x0:x0 + t]``, the last row / column repeated beyond the image."""
    h, w = img.shape
    out = np.empty((len(y0), t, t), img.dtype)
    inside = (y0 + t <= h) & (x0 + t <= w)
    if t <= min(h, w) and inside.any():   # a strided view of the image: no index arrays
        out[inside] = np.lib.stride_tricks.sliding_window_view(img, (t, t))[y0[inside], x0[inside]]
    edge = ~inside if t <= min(h, w) else np.ones(len(y0), bool)
    if edge.any():
        r = np.arange(t)
        out[edge] = img[np.minimum(y0[edge, None] + r, h - 1)[:, :, None], np.minimum(x0[edge, None] + r, w - 1)[:, None, :]]
    return out


def _otsu_thresholds(p8: NDArray[np.uint8], valid: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(m,) Otsu threshold of each tile's valid pixels, as ``cv2.threshold(..., THRESH_OTSU)``.

    The level t maximising the between-class variance q1 q2 (mu1 - mu2)^2 of {I <= t} and {I > t}
    (the first maximum; 0 when no split has positive variance), from cumulative histograms: with
    n1, s1 the count and grey-level sum of {I <= t} and n, s those of the window, the variance is
    (s n1 - n s1)^2 / (n^3 n1 (n - n1)), and n^3 is the same for every t.
    """
    m = len(p8)
    hist = np.bincount((np.arange(m)[:, None, None] * 256 + p8)[valid], minlength=256 * m)
    hist = hist.reshape(m, 256).astype(np.float64)
    n1 = np.cumsum(hist, axis=1)                                  # pixels <= t
    s1 = np.cumsum(hist * np.arange(256.0), axis=1)
    n, s = n1[:, -1:], s1[:, -1:]
    d = n1 * (n - n1)                                             # 0: one-sided split, skipped as by OpenCV
    sigma = (s * n1 - n * s1) ** 2 / np.where(d > 0, d, np.inf)
    return np.argmax(sigma, axis=1)                               # all zero -> 0, as OpenCV


def _nearest_components(cents: NDArray[np.float64], stats: NDArray[np.int32], t: int, tiles: NDArray[np.int64],
                        points: NDArray[np.float64], spacing: NDArray[np.float64], m: int) -> NDArray[np.int32]:
    """Per tile in ``tiles``: the label of the component (of >= 3 px) whose centroid is nearest the
    tile's ``points`` (window coordinates) within max(0.25 * spacing, 1.5) px, or 0."""
    label = np.arange(1, len(stats))
    tile = stats[1:, 1] // t
    wanted = np.zeros(m, bool)
    wanted[tiles] = True
    keep = wanted[tile] & (stats[1:, 4] >= 3)
    label, tile = label[keep], tile[keep]
    d = np.hypot(cents[label, 0] - points[tile, 0], cents[label, 1] - tile * t - points[tile, 1])
    near = d <= np.maximum(0.25 * spacing[tile], 1.5)
    label, tile, d = label[near], tile[near], d[near]
    o = np.lexsort((label, d, tile))             # by tile, then distance (ties: the lowest label)
    label, tile = label[o], tile[o]
    first = np.ones(len(tile), bool)
    first[1:] = tile[1:] != tile[:-1]
    best = np.zeros(m, np.int32)
    best[tile[first]] = label[first]
    return best[tiles]


def _weighted_centroids(pf: NDArray[np.float32], lab: NDArray[np.int32], seed: NDArray[np.int32],
                        valid: NDArray[np.bool_], dark: bool
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Steps 3-4 of the module docstring in k tiles: (centres (k, 2) in tile coordinates, areas (k,), good (k,))."""
    k, t, _ = lab.shape
    comp = lab == seed[:, None, None]
    grown = cv2.dilate(comp.view(np.uint8).reshape(k * t, t), _DISC).reshape(k, t, t).view(bool)
    free = (lab == 0) & valid
    region = grown & (free | comp)
    background = free & ~grown
    # the core of larger blobs (edge pixels are mixed); outside the window counts as blob, as
    # cv2.erode's default border does for a window on its own
    core = cv2.erode((comp | ~valid).view(np.uint8).reshape(k * t, t), _SQUARE).reshape(k, t, t).view(bool) & comp
    use_core = (comp.sum(axis=(1, 2)) >= 9) & core.any(axis=(1, 2))
    inner = np.where(use_core[:, None, None], core, comp)
    fg = _masked_median(pf, inner).astype(np.float64)
    bg = _masked_median(pf, background).astype(np.float64)
    span = (np.where(valid, pf, -np.inf).max(axis=(1, 2)) - np.where(valid, pf, np.inf).min(axis=(1, 2)))
    contrast = (bg - fg) if dark else (fg - bg)
    good = (background.sum(axis=(1, 2)) >= 4) & (contrast > 0) & \
        ~(contrast < _MIN_CONTRAST_FRACTION * span.astype(np.float64))
    # float32 weights, as the float32 image gives them
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.clip((pf - bg.astype(np.float32)[:, None, None]) / (fg - bg).astype(np.float32)[:, None, None],
                    0.0, 1.0) * region
    w[~good] = 0.0
    total = w.sum(axis=(1, 2), dtype=np.float64)
    good &= total > 0
    r = np.arange(t, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        cx = (w.sum(axis=1, dtype=np.float64) @ r) / total
        cy = (w.sum(axis=2, dtype=np.float64) @ r) / total
    return np.c_[cx, cy], total, good


def _masked_median(values: NDArray[np.float32], mask: NDArray[np.bool_]) -> NDArray[np.float32]:
    """(k,) median of each tile's masked values, as ``np.median`` (mean of the middle two; NaN if none)."""
    k = len(values)
    v = np.where(mask, values, np.inf).reshape(k, -1)
    v.sort(axis=1)
    cnt = mask.reshape(k, -1).sum(axis=1)
    rows = np.arange(k)
    lo, hi = np.maximum(cnt - 1, 0) // 2, cnt // 2
    with np.errstate(invalid="ignore"):
        med = (v[rows, lo] + v[rows, np.minimum(hi, v.shape[1] - 1)]) / np.float32(2)
    return np.where(cnt > 0, med, np.float32(np.nan))


def blob_polarity(gray8: NDArray[np.uint8], centres: NDArray[np.float64],
                  spacing: NDArray[np.float64] | float) -> bool:
    """True if the blobs at ``centres`` are darker than their surroundings (majority vote).

    Each blob votes dark when its centre pixel is below the median of its window (half side
    max(3, ceil(spacing / 2)), clipped to the image); ties count as dark.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    s = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (len(c),))
    h, w = gray8.shape
    with np.errstate(invalid="ignore"):
        ix, iy = np.rint(c[:, 0]), np.rint(c[:, 1])
        use = np.isfinite(c).all(axis=1) & np.isfinite(s) & (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    if not use.any():
        return True
    ix, iy = ix[use].astype(np.int64), iy[use].astype(np.int64)
    half = np.maximum(3, np.ceil(0.5 * s[use])).astype(np.int64)
    x0, x1 = np.maximum(0, ix - half), np.minimum(w, ix + half + 1)
    y0, y1 = np.maximum(0, iy - half), np.minimum(h, iy + half + 1)
    t = int(max((x1 - x0).max(), (y1 - y0).max()))
    r = np.arange(t)
    valid = (r < (y1 - y0)[:, None])[:, :, None] & (r < (x1 - x0)[:, None])[:, None, :]
    patch = gray8[np.minimum(y0[:, None] + r, h - 1)[:, :, None], np.minimum(x0[:, None] + r, w - 1)[:, None, :]]
    median = _masked_median(patch.astype(np.float32), valid)   # exact: integer grey levels
    votes = np.where(gray8[iy, ix].astype(np.float32) < median, 1, -1).sum()
    return bool(votes >= 0)
