"""A ball on a 3-D path seen by a calibrated rig, rendered frame by frame (``rigcal simulate --track``).

The rig is simulated and calibrated like any rigcal scene (:func:`rigcal.simulate.simulate_scene`,
then Stage 1), so the tracker gets a real calibration with its errors; the images are rendered with
the *true* cameras.  The ball (a sphere of ``diameter``) is rendered exactly as its silhouette cone:
a pixel's sub-samples are inside when their ray is within ``asin(R / |C|)`` of the direction of the
centre C; rays come from the local affine inverse of the camera's distortion at the ball (over a
ball's few pixels the distortion is affine to far below 0.01 px).  4 x 4 sub-samples per pixel,
Gaussian noise of ``noise`` grey levels.  Paths (cam0 frame, about the middle of the rig's view):
``helix``, ``line``, ``scurve``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel, dx_distort

Array = NDArray[np.float64]

PATHS = ("helix", "line", "scurve")
SUPERSAMPLE = 4


def path_positions(kind: str, n_frames: int, fps: float, centre: Array, size: float) -> tuple[Array, Array]:
    """Positions and velocities (n, 3) of a path of ``size`` (target units) about ``centre``."""
    t = np.arange(n_frames) / fps
    T = n_frames / fps
    s = 2 * np.pi * t / T
    if kind == "helix":
        turns = 3.0
        w = turns * 2 * np.pi / T                                       # angular rate (rad/s)
        p = np.stack([size * np.cos(turns * s), size * np.sin(turns * s), size * (t / T - 0.5)], 1)
        v = np.stack([-size * w * np.sin(turns * s), size * w * np.cos(turns * s), np.full_like(s, size / T)], 1)
    elif kind == "line":
        d = np.array([1.0, 0.3, 0.5]) / np.linalg.norm([1.0, 0.3, 0.5])
        p = (t / T - 0.5)[:, None] * 2 * size * d
        v = np.tile(2 * size * d / T, (n_frames, 1))
    elif kind == "scurve":
        p = np.stack([size * np.sin(s), size * (t / T - 0.5) * 2, 0.5 * size * np.sin(2 * s)], 1)
        v = np.stack([size * np.cos(s) * 2 * np.pi / T, np.full_like(s, 2 * size / T),
                      0.5 * size * np.cos(2 * s) * 4 * np.pi / T], 1)
    else:
        raise ValueError(f"unknown path {kind!r}; the paths are {', '.join(PATHS)}")
    return p + centre, v


def render_ball(camera: CameraModel, C: Array, radius: float, background: float = 30.0, ball: float = 220.0,
                noise: float = 2.0, rng: np.random.Generator | None = None) -> NDArray[np.uint8]:
    """The image (h, w) uint8 of a ball of ``radius`` centred at ``C`` (3,) in the camera frame."""
    rng = rng or np.random.default_rng()
    h, w = camera.height, camera.width
    img = np.full((h, w), background)
    dist = float(np.linalg.norm(C))
    if C[2] > radius:
        xc = C[:2] / C[2]
        _, J, _ = dx_distort(xc, camera.distortion)
        A = np.array([[camera.fx, camera.skew], [0.0, camera.fy]]) @ J
        pc = camera.project(C)
        r_px = 1.5 * np.abs(np.linalg.eigvals(A)).max() * radius / C[2] + 3
        u0, u1 = int(max(np.floor(pc[0] - r_px), 0)), int(min(np.ceil(pc[0] + r_px), w - 1))
        v0, v1 = int(max(np.floor(pc[1] - r_px), 0)), int(min(np.ceil(pc[1] + r_px), h - 1))
        if u1 > u0 and v1 > v0:
            S = SUPERSAMPLE
            off = (np.arange(S) + 0.5) / S - 0.5
            uu = (np.arange(u0, u1 + 1)[None, :, None, None] + off[None, None, None, :])
            vv = (np.arange(v0, v1 + 1)[:, None, None, None] + off[None, None, :, None])
            du, dv = np.broadcast_arrays(uu - pc[0], vv - pc[1])
            Ainv = np.linalg.inv(A)
            x = xc[0] + Ainv[0, 0] * du + Ainv[0, 1] * dv
            y = xc[1] + Ainv[1, 0] * du + Ainv[1, 1] * dv
            cos = (x * C[0] + y * C[1] + C[2]) / (np.sqrt(x * x + y * y + 1) * dist)
            inside = cos >= np.sqrt(max(1 - (radius / dist) ** 2, 0.0))
            cover = inside.mean(axis=(2, 3))
            img[v0:v1 + 1, u0:u1 + 1] = background + (ball - background) * cover
    img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
