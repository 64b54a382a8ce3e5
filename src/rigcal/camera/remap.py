"""Resampling an image through a map of source pixels, on OpenCV's fixed-point grid.

An undistortion (or any warp) is a map ``src[v, u] = (u_s, v_s)``: output pixel (u, v) takes the
input's value at the source position (u_s, v_s), interpolated bilinearly.  OpenCV's ``cv2.remap``
quantises every source position to 1/32 pixel (``INTER_TAB_SIZE`` = 32) before it interpolates;
with a float32 map the rounding is done on the float32 value.  :func:`fixed_point_map` rounds the
float64 positions directly, ``round(32 u_s)`` as ``cv2.initUndistortRectifyMap(..., CV_16SC2)``
does, so that an image undistorted here equals ``cv2.undistort`` with the same camera pixel for
pixel (a float32 map would round a few positions the other way, 2-3 grey levels at a sharp edge).

Pixel convention: pixel (u, v) is the centre of the pixel in column u, row v (docs/conventions.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["REMAP_SUBPIXELS", "fixed_point_map", "remap_image"]

#: source positions are quantised to 1/REMAP_SUBPIXELS pixel (OpenCV's INTER_TAB_SIZE)
REMAP_SUBPIXELS = 32
# far outside any image: where the map has no source (non-finite), the border value is taken
_OUTSIDE = -(2 ** 14)


def fixed_point_map(src: NDArray) -> tuple[NDArray[np.int16], NDArray[np.uint16]]:
    """OpenCV's fixed-point remap tables of the source positions ``src`` (h, w, 2), float (u, v).

    Returns ``(xy, frac)``: ``xy`` (h, w, 2) int16 the integer parts ``floor(round(32 u) / 32)``,
    ``frac`` (h, w) uint16 the table index ``32 (round(32 v) mod 32) + (round(32 u) mod 32)`` (the
    layout of ``CV_16SC2`` maps, for ``cv2.remap(image, xy, frac, ...)``).  Non-finite positions and
    positions beyond the int16 range point far outside the image (the border value).
    """
    src = np.asarray(src, dtype=float)
    q = np.rint(src * REMAP_SUBPIXELS)
    limit = 32000 * REMAP_SUBPIXELS
    q = np.where(np.isfinite(q) & (np.abs(q) < limit), q, _OUTSIDE * REMAP_SUBPIXELS).astype(np.int64)
    xy = (q >> 5).astype(np.int16)         # 5 = log2(REMAP_SUBPIXELS): floor division on the integers
    frac = ((q[..., 1] & (REMAP_SUBPIXELS - 1)) * REMAP_SUBPIXELS + (q[..., 0] & (REMAP_SUBPIXELS - 1)))
    return xy, frac.astype(np.uint16)


def remap_image(image: NDArray, src: NDArray, interpolation: int | None = None) -> NDArray:
    """``image`` resampled at the source positions ``src`` (h, w, 2) (bilinear by default; pixels
    without a source get 0).  The output has ``src``'s size and the image's type and channels."""
    import cv2  # image resampling only

    interp = cv2.INTER_LINEAR if interpolation is None else interpolation
    if interp == cv2.INTER_NEAREST:     # the nearest pixel: whole-pixel positions, no fraction table
        xy, _ = fixed_point_map(np.rint(np.asarray(src, dtype=float)))
        return cv2.remap(np.asarray(image), xy, None, interp, borderMode=cv2.BORDER_CONSTANT)
    xy, frac = fixed_point_map(src)
    return cv2.remap(np.asarray(image), xy, frac, interp, borderMode=cv2.BORDER_CONSTANT)
