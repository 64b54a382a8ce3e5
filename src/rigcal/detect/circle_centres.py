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
4. centre = ``sum(w * x) / sum(w)``, area = ``sum(w)`` (pixels).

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

import math

import cv2
import numpy as np
from numpy.typing import NDArray

GROW_PX = 2          # the weighted region: the thresholded component dilated by this many pixels
_MAX_ATTEMPTS = 3    # window growth steps (x1.5 each)
_MIN_CONTRAST_FRACTION = 0.2  # blob vs background contrast, as a fraction of the window's range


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
    for i in range(len(c)):
        got = _refine_one(gray8, grayf, c[i], s[i], dark)
        if got is not None:
            centre, area[i], ok[i] = got
            if ok[i]:
                out[i] = centre
    return out, area, ok


def _refine_one(gray8: NDArray[np.uint8], grayf: NDArray[np.float32], centre: NDArray[np.float64],
                spacing: float, dark: bool) -> tuple[NDArray[np.float64], float, bool] | None:
    """(centre, area, ok) of one blob; a blob cut by the image border gives its visible area, ok False."""
    if not (np.all(np.isfinite(centre)) and np.isfinite(spacing) and spacing > 0):
        return None
    h_img, w_img = gray8.shape
    cx, cy = float(centre[0]), float(centre[1])
    sx, sy = int(round(cx)), int(round(cy))
    if not (0 <= sx < w_img and 0 <= sy < h_img):
        return None
    half = max(3, int(math.ceil(0.5 * spacing)))
    for _ in range(_MAX_ATTEMPTS):
        x0, x1 = max(0, sx - half), min(w_img, sx + half + 1)
        y0, y1 = max(0, sy - half), min(h_img, sy + half + 1)
        p8 = gray8[y0:y1, x0:x1]
        t, _ = cv2.threshold(p8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        mask = (p8 <= t) if dark else (p8 > t)
        n, lab, stats, cents = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        seed = lab[sy - y0, sx - x0]
        if seed == 0:
            seed = _nearest_component(cents, stats, (cx - x0, cy - y0), 0.25 * spacing)
            if seed == 0:
                return None
        bx, by, bw, bh = stats[seed, :4]
        ph, pw = p8.shape
        at_image_edge = (bx == 0 and x0 == 0) or (by == 0 and y0 == 0) or \
            (bx + bw == pw and x1 == w_img) or (by + bh == ph and y1 == h_img)
        at_window_edge = bx == 0 or by == 0 or bx + bw == pw or by + bh == ph
        if at_image_edge or not at_window_edge:
            got = _weighted_centroid(grayf[y0:y1, x0:x1], lab, int(seed), dark, x0, y0)
            if got is None:
                return None
            return got[0], got[1], not at_image_edge
        half = int(math.ceil(1.5 * half))
    return None


def _nearest_component(cents: NDArray[np.float64], stats: NDArray[np.int32],
                       point: tuple[float, float], radius: float) -> int:
    """Label of the component (not background) whose centroid is nearest ``point`` within radius, or 0."""
    if len(cents) < 2:
        return 0
    d = np.hypot(cents[1:, 0] - point[0], cents[1:, 1] - point[1])
    d[stats[1:, 4] < 3] = np.inf
    k = int(np.argmin(d))
    return k + 1 if d[k] <= max(radius, 1.5) else 0


def _weighted_centroid(pf: NDArray[np.float32], lab: NDArray[np.int32], seed: int, dark: bool,
                       x0: int, y0: int) -> tuple[NDArray[np.float64], float] | None:
    comp = (lab == seed).astype(np.uint8)
    k = 2 * GROW_PX + 1
    grown = cv2.dilate(comp, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))).astype(bool)
    region = grown & ((lab == 0) | (lab == seed))
    background = (lab == 0) & ~grown
    if background.sum() < 4:
        return None
    inner = comp.astype(bool)
    if inner.sum() >= 9:  # use the core of larger blobs: edge pixels are mixed
        core = cv2.erode(comp, np.ones((3, 3), np.uint8)).astype(bool)
        if core.any():
            inner = core
    fg = float(np.median(pf[inner]))
    bg = float(np.median(pf[background]))
    contrast = (bg - fg) if dark else (fg - bg)
    if contrast <= 0 or contrast < _MIN_CONTRAST_FRACTION * float(pf.max() - pf.min()):
        return None
    w = np.clip((pf - bg) / (fg - bg), 0.0, 1.0) * region
    total = float(w.sum())
    if total <= 0:
        return None
    ys, xs = np.indices(pf.shape, dtype=np.float64)
    centre = np.array([(w * xs).sum() / total + x0, (w * ys).sum() / total + y0])
    return centre, total


def blob_polarity(gray8: NDArray[np.uint8], centres: NDArray[np.float64],
                  spacing: NDArray[np.float64] | float) -> bool:
    """True if the blobs at ``centres`` are darker than their surroundings (majority vote)."""
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    s = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (len(c),))
    h, w = gray8.shape
    votes = 0
    for (x, y), sp in zip(c, s):
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(sp)):
            continue
        ix, iy = int(round(x)), int(round(y))
        if not (0 <= ix < w and 0 <= iy < h):
            continue
        half = max(3, int(math.ceil(0.5 * sp)))
        patch = gray8[max(0, iy - half): iy + half + 1, max(0, ix - half): ix + half + 1]
        votes += 1 if float(gray8[iy, ix]) < float(np.median(patch)) else -1
    return votes >= 0
