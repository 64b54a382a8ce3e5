"""Synthetic images of calibration targets seen through a known homography (tests, simulations).

``render_target(spec, H, size)`` draws ``spec`` as a camera would see it when target-plane point
``(x, y)`` (target units, the frame of ``spec.object_points()``) maps to pixel ``H @ (x, y, 1)``
(rigcal convention: (0, 0) = centre of the upper-left pixel). Each pixel is the mean of
``supersample``^2 samples at ``(i + (k + 0.5) / s - 0.5)`` inside it — a box-filter sensor, so
anti-aliased edges carry the subpixel position. Chessboards and dots are evaluated exactly in the
target plane; ChArUco boards are warped from ``CharucoBoard.generateImage`` at high resolution
(``cv2.warpPerspective`` at the supersampled resolution, then ``cv2.resize(INTER_AREA)``, an exact
box average). Optional Gaussian blur (optics) and noise.

Layouts: chessboard squares ``(i, j)``, ``i = -1..COLS-1``, ``j = -1..ROWS-1``, cover
``[i, i+1] x [j, j+1] * pitch``; square (-1, -1) — the one outside corner id 0 — is black, as
OpenCV's corner order expects. Dots are centred on the object points with radius ``radius``
(default 0.25 of the spacing), optionally one ``big_dot`` id with ``big_radius``.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates

from rigcal.camera import distort, undistort
from rigcal.detect.charuco import charuco_board
from rigcal.detect.patterns import PatternSpec
from rigcal.errors import InputError

Lens = tuple[NDArray[np.float64], dict[str, float]]   # (K 3x3, distortion coefficients by rigcal name)

DARK, LIGHT, SURROUND = 0.12, 0.88, 0.5
_ROWS_PER_CHUNK = 16
_LENS_STEP = 4


class _LensMap:
    """Pinhole pixels of distorted pixels, ``K undistort(K^-1 (u, v))``, for an image of ``size``.

    Undistorting every supersample by Newton's method would take a minute per image; the map is
    smooth, so it is undistorted on a grid of every ``_LENS_STEP`` pixels and interpolated with cubic
    splines (``scipy.ndimage.map_coordinates``; error below 1e-4 px for the lenses of the tests).
    """

    def __init__(self, lens: Lens, size: tuple[int, int]) -> None:
        K, coeffs = np.asarray(lens[0], dtype=float), lens[1]
        self.K = K
        s = _LENS_STEP
        gu = np.arange(-8 * s, size[0] + 8 * s + 1, s, dtype=float)   # margin: the spline's edge effects
        gv = np.arange(-8 * s, size[1] + 8 * s + 1, s, dtype=float)
        self.origin = (gu[0], gv[0])
        U, V = np.meshgrid(gu, gv)
        Ki = np.linalg.inv(K)
        xd = np.stack([Ki[0, 0] * U + Ki[0, 1] * V + Ki[0, 2], Ki[1, 1] * V + Ki[1, 2]], axis=-1)
        xy, _ = undistort(xd, coeffs)     # NaN beyond the fold: those samples see the surround
        self.x, self.y = xy[..., 0], xy[..., 1]

    def __call__(self, X: NDArray, Y: NDArray) -> tuple[NDArray, NDArray]:
        coords = [(Y - self.origin[1]) / _LENS_STEP, (X - self.origin[0]) / _LENS_STEP]
        x = map_coordinates(self.x, coords, order=3, mode="nearest")
        y = map_coordinates(self.y, coords, order=3, mode="nearest")
        K = self.K
        return K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]


def distort_pixels(uv: NDArray[np.float64], lens: Lens | None) -> NDArray[np.float64]:
    """Where the lens puts pinhole pixels ``uv`` (n, 2): ``K distort(K^-1 uv)`` — the renderer's truth."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    if lens is None:
        return uv.copy()
    K = np.asarray(lens[0], dtype=float)
    xy = (np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(K).T)[:, :2]
    xd = distort(xy, lens[1])
    return (np.c_[xd, np.ones(len(xd))] @ K.T)[:, :2]


def _plane_samples(H: NDArray[np.float64], w: int, y0: int, y1: int, ss: int,
                   lens: _LensMap | None = None) -> tuple[NDArray, NDArray]:
    """Target-plane coordinates of the supersamples of image rows y0..y1-1 (shape ((y1-y0)*ss, w*ss))."""
    o = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(w)[:, None] + o[None, :]).reshape(-1)
    ys = (np.arange(y0, y1)[:, None] + o[None, :]).reshape(-1)
    X, Y = np.meshgrid(xs, ys)
    if lens is not None:
        X, Y = lens(X, Y)
    Hi = np.linalg.inv(H)
    den = Hi[2, 0] * X + Hi[2, 1] * Y + Hi[2, 2]
    bx = (Hi[0, 0] * X + Hi[0, 1] * Y + Hi[0, 2]) / den
    by = (Hi[1, 0] * X + Hi[1, 1] * Y + Hi[1, 2]) / den
    return bx, by


def _chessboard_value(spec: PatternSpec, bx: NDArray, by: NDArray) -> NDArray:
    p = spec.pitch
    i, j = np.floor(bx / p), np.floor(by / p)
    on_board = (i >= -1) & (i <= spec.cols - 1) & (j >= -1) & (j <= spec.rows - 1)
    black = on_board & ((i + j) % 2 == 0)
    inside_margin = (bx >= -2 * p) & (bx <= (spec.cols + 1) * p) & (by >= -2 * p) & (by <= (spec.rows + 1) * p)
    return np.where(black, DARK, np.where(inside_margin, LIGHT, SURROUND))


def _dots_background(spec: PatternSpec, bx: NDArray, by: NDArray) -> NDArray:
    """The light card behind the dots (1.5 spacings beyond the outer dots), surround elsewhere."""
    _, xyz = spec.object_points()
    s = spec.point_spacing
    lo, hi = xyz[:, :2].min(axis=0) - 1.5 * s, xyz[:, :2].max(axis=0) + 1.5 * s
    return np.where((bx >= lo[0]) & (bx <= hi[0]) & (by >= lo[1]) & (by <= hi[1]), LIGHT, SURROUND)


def _add_dots(img: NDArray, spec: PatternSpec, H: NDArray[np.float64], ss: int, radius: float,
              big_dot: int | None, big_radius: float) -> None:
    """Darken ``img`` by each dot's pixel coverage, evaluated only in the dot's image bounding box."""
    h, w = img.shape
    _, xyz = spec.object_points()
    r = np.full(len(xyz), radius)
    if big_dot is not None:
        r[big_dot] = big_radius
    o = (np.arange(ss) + 0.5) / ss - 0.5
    Hi = np.linalg.inv(H)
    for (cx, cy, _), rr in zip(xyz, r):
        sq = np.array([[cx - rr, cy - rr], [cx + rr, cy - rr], [cx + rr, cy + rr], [cx - rr, cy + rr]])
        p = sq @ H[:, :2].T + H[:, 2]
        if np.any(p[:, 2] <= 0):
            continue
        uv = p[:, :2] / p[:, 2:3]
        x0, y0 = np.maximum(np.floor(uv.min(axis=0)).astype(int) - 1, 0)
        x1, y1 = np.minimum(np.ceil(uv.max(axis=0)).astype(int) + 2, [w, h])
        if x1 <= x0 or y1 <= y0:
            continue
        xs = (np.arange(x0, x1)[:, None] + o[None, :]).reshape(-1)
        ys = (np.arange(y0, y1)[:, None] + o[None, :]).reshape(-1)
        X, Y = np.meshgrid(xs, ys)
        den = Hi[2, 0] * X + Hi[2, 1] * Y + Hi[2, 2]
        bx = (Hi[0, 0] * X + Hi[0, 1] * Y + Hi[0, 2]) / den - cx
        by = (Hi[1, 0] * X + Hi[1, 1] * Y + Hi[1, 2]) / den - cy
        cover = (bx * bx + by * by <= rr * rr).reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
        img[y0:y1, x0:x1] -= (LIGHT - DARK) * cover


def _charuco(spec: PatternSpec, H: NDArray[np.float64], size: tuple[int, int], ss: int,
             legacy: bool) -> NDArray:

    board = charuco_board(spec, legacy)
    px_per_square = 120
    margin = px_per_square  # white margin of one square around the board
    out_size = (spec.cols * px_per_square + 2 * margin, spec.rows * px_per_square + 2 * margin)
    board_img = board.generateImage(out_size, marginSize=margin, borderBits=1)
    unit = spec.pitch / px_per_square  # target units per board-image pixel
    # board-image pixel (i, j) has its centre at target ((i + 0.5) * unit - margin * unit, ...)
    B = np.array([[unit, 0, (0.5 - margin) * unit], [0, unit, (0.5 - margin) * unit], [0, 0, 1.0]])
    S = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1.0]])
    big = cv2.warpPerspective(board_img, S @ H @ B, (size[0] * ss, size[1] * ss), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=int(SURROUND * 255))
    small = cv2.resize(big.astype(np.float32), size, interpolation=cv2.INTER_AREA) / 255.0
    return DARK + (LIGHT - DARK) * small  # same contrast as the other targets


def render_target(spec: PatternSpec, H: NDArray[np.float64], size: tuple[int, int], supersample: int = 4,
                  radius: float | None = None, big_dot: int | None = None, big_radius: float | None = None,
                  blur: float = 0.0, noise: float = 0.0, seed: int | None = None,
                  dtype: type = np.uint8, charuco_legacy: bool = False, lens: Lens | None = None) -> NDArray:
    """An image (height, width) of ``spec`` through ``H`` (module docstring).

    ``blur``: Gaussian sigma in px; ``noise``: Gaussian noise sigma as a fraction of full scale;
    ``dtype``: uint8, uint16 (full 16-bit range) or float32 (0..1); ``charuco_legacy``: draw a
    ChArUco board in OpenCV's pre-4.6 layout (``CharucoBoard.setLegacyPattern``); ``lens``:
    ``(K, coefficients)`` of a distorting lens (rigcal's model, :func:`rigcal.camera.distort`) in
    front of the pinhole camera whose image of the plane is ``H`` — pixel ``K distort(K^-1 H X)``
    sees target point X (:func:`distort_pixels` gives the true corners); chessboards only.
    """
    if lens is not None and spec.kind != "chessboard":
        raise InputError(f"render_target: a distorting lens is drawn for chessboards only, not {spec.kind}")
    w, h = int(size[0]), int(size[1])
    H = np.asarray(H, dtype=float)
    ss = int(supersample)
    if spec.kind == "charuco":
        img = _charuco(spec, H, (w, h), ss, charuco_legacy)
    else:
        r = radius if radius is not None else 0.25 * spec.point_spacing
        rb = big_radius if big_radius is not None else 2.0 * r
        img = np.empty((h, w))
        lens_map = _LensMap(lens, (w, h)) if lens is not None else None
        for y0 in range(0, h, _ROWS_PER_CHUNK):
            y1 = min(h, y0 + _ROWS_PER_CHUNK)
            bx, by = _plane_samples(H, w, y0, y1, ss, lens_map)
            v = _chessboard_value(spec, bx, by) if spec.kind == "chessboard" else _dots_background(spec, bx, by)
            img[y0:y1] = v.reshape(y1 - y0, ss, w, ss).mean(axis=(1, 3))
        if spec.kind != "chessboard":
            _add_dots(img, spec, H, ss, r, big_dot, rb)
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    img = np.clip(img, 0.0, 1.0)
    if dtype == np.float32:
        return img.astype(np.float32)
    full = 65535 if dtype == np.uint16 else 255
    return np.round(img * full).astype(dtype)


def similarity_homography(angle_deg: float, scale: float, centre_px: tuple[float, float],
                          target_centre: tuple[float, float],
                          tilt: tuple[float, float] = (0.0, 0.0)) -> NDArray[np.float64]:
    """A homography that puts ``target_centre`` at ``centre_px``, rotated, scaled (px per unit), tilted.

    ``tilt`` adds the projective terms (per target unit) of a target that recedes from the camera.
    """
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    T = np.array([[1, 0, -target_centre[0]], [0, 1, -target_centre[1]], [0, 0, 1.0]])
    P = np.array([[1, 0, 0], [0, 1, 0], [tilt[0], tilt[1], 1.0]])
    R = np.array([[c * scale, -s * scale, centre_px[0]], [s * scale, c * scale, centre_px[1]], [0, 0, 1.0]])
    return R @ P @ T


def pinhole_homography(K: NDArray[np.float64], R: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``H = K [r1 r2 t]``: the target plane z = 0 seen by a pinhole camera ``x_cam = R X + t``."""
    R = np.asarray(R, dtype=float)
    return np.asarray(K, dtype=float) @ np.c_[R[:, 0], R[:, 1], np.asarray(t, dtype=float).reshape(3)]


def render_board_views(spec: PatternSpec, size: tuple[int, int], K: NDArray[np.float64],
                       coeffs: dict[str, float], n_views: int, blur: float, noise_grey: float,
                       seed: int = 0, distance: tuple[float, float] = (0.9, 1.25),
                       tilt_rad: float = 0.5) -> list[tuple[NDArray[np.uint8], NDArray[np.float64]]]:
    """``n_views`` 8-bit images of a chessboard through a distorting camera, each with its true corners.

    The board faces the camera (its centre on the optical axis, shifted by up to 5 % of the
    distance sideways), tilted about x and y by up to ``tilt_rad`` and turned about z by up to 0.6 of
    it, at a distance of ``distance`` times the one where the board spans 60 % of the image width;
    ``lens = (K, coeffs)`` (:func:`render_target`), Gaussian ``blur`` (px) and pixel noise of
    ``noise_grey`` grey levels (of 255). Returns ``[(image, truth (n_points, 2) px in id order)]``.
    Seeded: the same arguments give the same images.
    """
    rng = np.random.default_rng(seed)
    _, xyz = spec.object_points()
    centre = 0.5 * (xyz.min(axis=0) + xyz.max(axis=0))
    span = float(np.ptp(xyz[:, 0])) + 2 * spec.pitch
    z0 = K[0, 0] * span / (0.6 * size[0])
    out = []
    for k in range(n_views):
        rv = rng.uniform(-tilt_rad, tilt_rad, 3) * np.array([1.0, 1.0, 0.6])
        R, _ = cv2.Rodrigues(rv)
        z = z0 * rng.uniform(*distance)
        t = np.r_[rng.uniform(-0.05, 0.05, 2) * z, z] - R @ centre
        H = pinhole_homography(K, R, t)
        img = render_target(spec, H, size, blur=blur, noise=noise_grey / 255.0, seed=seed * 1000 + k,
                            lens=(K, coeffs))
        p = np.c_[xyz[:, :2], np.ones(len(xyz))] @ H.T
        out.append((img, distort_pixels(p[:, :2] / p[:, 2:3], (K, coeffs))))
    return out
