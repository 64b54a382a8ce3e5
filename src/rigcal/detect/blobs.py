"""Single-target detectors for measuring: a ball (a disc brighter or darker than its surround) and a
bright spot (a laser or LED point), each with a sub-pixel centre.

* :func:`detect_spot`: the brightest connected region — pixels above ``max - fraction (max -
  background)`` connected to the image's maximum — grown by 3 pixels for the spot's tails, and its
  intensity-weighted centroid over the background (the centre of mass of the light, the usual
  laser-spot estimator).
* :func:`detect_ball`: the disc around the image's most extreme pixel (bright or dark), in a window
  of its size: the region beyond the level halfway between background and disc; its centre is the
  centroid of the *coverage* ``(I - background) / (disc - background)`` over the window, which uses
  the anti-aliased edge pixels and so is sub-pixel.

Both take a grayscale image (h, w) of any numeric type and return ``(u, v)`` pixels (the centre of the
upper-left pixel is (0, 0)) or None when there is no target.  OpenCV does the image work
(thresholds, connected components).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def _gray(image: NDArray) -> Array:
    g = np.asarray(image)
    if g.ndim == 3:
        g = g.mean(axis=2)
    if g.ndim != 2:
        raise ValueError(f"a grayscale image (h, w) is needed, got shape {g.shape}")
    return g.astype(np.float64)


def detect_spot(image: NDArray, fraction: float = 0.5, min_contrast: float = 10.0) -> tuple[float, float] | None:
    """The sub-pixel centre of the brightest spot (module docstring), or None (contrast below ``min_contrast``)."""
    import cv2  # connected components

    g = _gray(image)
    background = float(np.median(g))
    peak = float(g.max())
    if peak - background < min_contrast:
        return None
    mask = (g >= peak - fraction * (peak - background)).astype(np.uint8)
    _, labels = cv2.connectedComponents(mask, connectivity=8)
    iy, ix = np.unravel_index(int(np.argmax(g)), g.shape)
    core = (labels == labels[iy, ix]).astype(np.uint8)
    # the light of the spot's tails too: the region grown by 3 pixels, weights not clipped at the
    # background (its noise then averages out instead of biasing the centroid)
    region = cv2.dilate(core, np.ones((7, 7), np.uint8)).astype(bool)
    vv, uu = np.nonzero(region)
    w = g[vv, uu] - background
    total = w.sum()
    if total <= 0:
        return None
    return float((w * uu).sum() / total), float((w * vv).sum() / total)


def detect_ball(image: NDArray, diameter_px: float | None = None, min_area: int = 12,
                min_contrast: float = 20.0) -> tuple[float, float] | None:
    """The sub-pixel centre of a ball (module docstring), or None when no disc of ``min_area`` pixels
    stands out by ``min_contrast`` grey levels.  The disc's polarity (brighter or darker than the
    background) is the one of the image's most extreme pixel."""
    import cv2  # connected components

    g = _gray(image)
    background = float(np.median(g[::8, ::8]))
    hi, lo = float(g.max()), float(g.min())
    bright = hi - background >= background - lo
    peak = hi if bright else lo
    if abs(peak - background) < min_contrast:
        return None
    iy, ix = np.unravel_index(int(np.argmax(g) if bright else np.argmin(g)), g.shape)
    half = int(np.ceil(diameter_px)) + 4 if diameter_px else 40
    ya, yb = max(iy - half, 0), min(iy + half + 1, g.shape[0])
    xa, xb = max(ix - half, 0), min(ix + half + 1, g.shape[1])
    win = g[ya:yb, xa:xb]
    level = 0.5 * (peak + background)
    mask = (win >= level) if bright else (win <= level)
    _, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    inside = labels == labels[iy - ya, ix - xa]
    if inside.sum() < min_area or inside[0].any() or inside[-1].any() or inside[:, 0].any() or inside[:, -1].any():
        return None                      # too small, or not a disc within its window (a wall, an edge)
    disc = float(np.median(win[inside]))
    if disc == background:
        return None
    # coverage over the disc and a 2-pixel ring (its anti-aliased edge); not clipped at 0, so that the
    # background noise averages out instead of pulling the centre towards the window's middle
    ring = cv2.dilate(inside.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    cover = np.where(ring, np.minimum((win - background) / (disc - background), 1.0), 0.0)
    total = cover.sum()
    vv, uu = np.mgrid[ya:yb, xa:xb]
    return float((cover * uu).sum() / total), float((cover * vv).sum() / total)
