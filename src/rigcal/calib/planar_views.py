"""Planar views as arrays: the views of one camera padded into batches, and their poses from homographies.

Shared by the closed-form start (:mod:`rigcal.calib.init`) and the focal-length search
(:mod:`rigcal.calib.focal_sweep`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo

Array = NDArray[np.float64]

__all__ = ["padded", "poses_from_homographies"]


def padded(views_xy: list[Array], views_uv: list[Array]) -> tuple[Array, Array, Array]:
    """``(src (V, n, d), dst (V, n, 2), mask (V, n))``: the views' points zero-padded to one length."""
    n = max(len(x) for x in views_xy)
    V = len(views_xy)
    src = np.zeros((V, n, views_xy[0].shape[1]))
    dst = np.zeros((V, n, 2))
    mask = np.zeros((V, n), bool)
    for i, (x, u) in enumerate(zip(views_xy, views_uv)):
        src[i, :len(x)] = x
        dst[i, :len(u)] = u
        mask[i, :len(x)] = True
    return src, dst, mask


def poses_from_homographies(K: Array, H: Array) -> Array:
    """``T_cam_plane`` (n, 4, 4) from homographies ``H ~ K [r1 r2 t]`` (Zhang 1998, section 3.1).

    The rotation is the nearest orthonormal matrix to ``[r1 r2 r1 x r2]``; the sign is chosen so that
    the target lies in front of the camera (t_z > 0).
    """
    M = np.linalg.inv(K) @ H
    lam = 2.0 / (np.linalg.norm(M[:, :, 0], axis=1) + np.linalg.norm(M[:, :, 1], axis=1))
    M = M * lam[:, None, None]
    M = M * np.sign(M[:, 2:3, 2:3] + 1e-300)
    r1, r2, t = M[:, :, 0], M[:, :, 1], M[:, :, 2]
    Q = np.stack([r1, r2, np.cross(r1, r2)], axis=2)
    U, _, Vt = np.linalg.svd(Q)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= d[:, None]
    return geo.transform_from_Rt(U @ Vt, t)
