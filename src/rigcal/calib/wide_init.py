"""Initial intrinsics and view poses of a wide lens (fisheye, omnidirectional), where Zhang's
homographies of pixels fail: beyond 90 degrees off axis a pixel is no projective image of the target.

The lens with its base coefficients (:meth:`rigcal.camera.lens.Lens.base_coefficients`: KB4 with
k = 0 is the equidistant projection, omni with xi = 1 and no distortion) and the principal point at the
image centre leaves one unknown, the focal length ``f``.  For each trial ``f`` every pixel is unprojected
to its unit ray ``b``; a planar target's points ``x = (X, Y, 1)`` then satisfy ``b ~ H x`` with
``H = [r1 r2 t]`` (a 3-D target's ``b ~ [R t] (X, Y, Z, 1)``), a DLT on rays: the rows of
``b x (H x) = 0`` (all three: a ray at 90 degrees has b_z = 0), which hold for directions behind the
image plane too.  The pose follows as in Zhang's section 3.1, the view is reprojected through the
lens, and ``f`` is chosen by the median over views of the RMS reprojection error: a coarse
logarithmic search over ``0.05 .. 2`` image diagonals, then a finer one around the best.  The bundle
adjustment then estimates everything (the principal point, fy, the coefficients).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.camera import CameraModel

Array = NDArray[np.float64]

#: the coarse search: this many focal lengths, log-spaced over (F_LO, F_HI) image diagonals
N_COARSE = 40
F_LO, F_HI = 0.05, 2.0
#: the fine search: this many over the coarse step either side of the best
N_FINE = 21


def _rows(b: Array, a: Array) -> Array:
    """The DLT rows of ``b x (M a) = 0`` for rays ``b`` (V, n, 3) and object coordinates ``a`` (V, n, k):
    (V, 3 n, 3 k) in the unknowns ``(m1, m2, m3)`` (the rows of M)."""
    V, n, k = a.shape
    z = np.zeros_like(a)
    b1, b2, b3 = (b[..., i:i + 1] for i in range(3))
    r1 = np.concatenate([z, -b3 * a, b2 * a], axis=-1)
    r2 = np.concatenate([b3 * a, z, -b1 * a], axis=-1)
    r3 = np.concatenate([-b2 * a, b1 * a, z], axis=-1)
    return np.stack([r1, r2, r3], axis=2).reshape(V, 3 * n, 3 * k)


def _normaliser(xy: Array, mask: Array) -> Array:
    """Per view, the similarity (V, d+1, d+1) moving the valid points' centroid to 0 and their RMS
    distance to sqrt(d) (Hartley)."""
    m = mask[..., None]
    cnt = mask.sum(axis=1)[:, None]
    c = (xy * m).sum(axis=1) / cnt
    rms = np.sqrt((((xy - c[:, None]) ** 2).sum(-1) * mask).sum(1) / cnt[:, 0])
    d = xy.shape[-1]
    s = np.sqrt(d) / np.maximum(rms, 1e-300)
    T = np.zeros((len(xy), d + 1, d + 1))
    T[:, np.arange(d), np.arange(d)] = s[:, None]
    T[:, :d, d] = -s[:, None] * c
    T[:, d, d] = 1.0
    return T


def poses_from_rays(b: Array, obj: Array, mask: Array, planar: bool) -> Array:
    """``T_cam_object`` (V, 4, 4) of views from unit rays ``b`` (V, n, 3) through their points ``obj``
    (V, n, 2) target-plane coordinates (``planar``) or (V, n, 3); ``mask`` (V, n) marks the valid points."""
    T = _normaliser(obj, mask)
    a = np.concatenate([obj, np.ones(obj.shape[:-1] + (1,))], axis=-1) @ np.swapaxes(T, 1, 2)
    A = _rows(b, a * mask[..., None])
    _, vec = np.linalg.eigh(np.einsum("vri,vrj->vij", A, A))
    k = a.shape[-1]
    M = vec[:, :, 0].reshape(-1, 3, k) @ T              # in the original object coordinates
    if planar:
        lam = 2.0 / (np.linalg.norm(M[:, :, 0], axis=1) + np.linalg.norm(M[:, :, 1], axis=1))
    else:
        lam = 1.0 / np.cbrt(np.linalg.det(M[:, :, :3]))
    M = M * lam[:, None, None]
    # the sign puts the points in front along their rays: b . (M a) > 0
    a0 = np.concatenate([obj, np.ones(obj.shape[:-1] + (1,))], axis=-1)
    side = np.einsum("vni,vni->v", b, np.einsum("vij,vnj->vni", M, a0) * mask[..., None])
    M = M * np.where(side < 0, -1.0, 1.0)[:, None, None]
    if planar:
        r1, r2, t = M[:, :, 0], M[:, :, 1], M[:, :, 2]
        Q = np.stack([r1, r2, np.cross(r1, r2)], axis=2)
    else:
        Q, t = M[:, :, :3], M[:, :, 3]
    U, _, Vt = np.linalg.svd(Q)
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= d[:, None]
    return geo.transform_from_Rt(U @ Vt, t)


def _reprojection_rms(camera: CameraModel, T: Array, obj3: Array, uv: Array, mask: Array) -> Array:
    """Per view, the RMS pixel error of the points ``obj3`` (V, n, 3) seen from poses ``T`` (V, 4, 4)."""
    p = np.einsum("vij,vnj->vni", T[:, :3, :3], obj3) + T[:, None, :3, 3]
    e = camera.project(p) - uv
    sq = np.where(mask, np.sum(e * e, axis=-1), 0.0)
    sq = np.where(np.isfinite(sq), sq, 1e12)            # a point the trial cannot image counts as far off
    return np.sqrt(sq.sum(1) / mask.sum(1))


def initialise_wide(template: CameraModel, obj: Array, uv: Array, mask: Array, planar: bool
                    ) -> tuple[CameraModel, Array, float]:
    """``(camera, T_cam_object (V, 4, 4), median RMS px)`` of one wide-lens camera (module docstring).

    ``template`` gives the image size, lens model, terms and name (its intrinsics are replaced);
    ``obj`` (V, n, 2) target-plane or (V, n, 3) target coordinates, ``uv`` (V, n, 2) pixels, ``mask``
    (V, n) the valid points of the zero-padded views."""
    w, h = template.width, template.height
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    diag = float(np.hypot(w, h))
    base = template.lens.base_coefficients()
    coeffs = {p: base.get(p, 0.0) for p in template.distortion}
    obj3 = obj if not planar else np.concatenate([obj, np.zeros(obj.shape[:-1] + (1,))], axis=-1)

    def trial(f: float) -> tuple[float, CameraModel, Array]:
        cam = CameraModel(w, h, f, f, cx, cy, 0.0, template.terms, dict(coeffs), template.name, model=template.model,
                          lens_config=dict(template.lens_config))
        rays = cam.unproject(np.where(mask[..., None], uv, [[cx, cy]]), normalize=True)
        ok = mask & np.isfinite(rays).all(-1)
        if np.any(ok.sum(1) < (4 if planar else 6)):
            return np.inf, cam, np.zeros((len(obj), 4, 4))
        T = poses_from_rays(np.where(ok[..., None], rays, 0.0), obj, ok, planar)
        return float(np.median(_reprojection_rms(cam, T, obj3, uv, mask))), cam, T

    coarse = np.geomspace(F_LO * diag, F_HI * diag, N_COARSE)
    scores = [trial(f)[0] for f in coarse]
    best = coarse[int(np.argmin(scores))]
    step = coarse[1] / coarse[0]
    fine = np.geomspace(best / step, best * step, N_FINE)
    results = [trial(f) for f in fine]
    i = int(np.argmin([r[0] for r in results]))
    rms, cam, T = results[i]
    return cam, T, rms
