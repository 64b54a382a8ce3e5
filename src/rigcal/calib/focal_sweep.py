"""A start for planar views that Zhang's closed form cannot give: strong distortion, small boards.

Zhang's closed form (:func:`rigcal.calib.init.zhang_intrinsics`) treats each view's homography as the
image of a plane through a pinhole.  A strong lens bends the image of a small board seen near the
image's corners (20 % radial displacement there, say), and the homographies' constraints on
``B = K^-T K^-1`` then contradict each other: ``B`` comes out indefinite and no K follows, although the
views are far from parallel.  OpenCV starts such a lens from
``initCameraMatrix2D`` (the principal point at the centre, the focal length from ``|1/f^2|`` in least
squares) and lets the distortion converge.

Here the focal length is searched, with the first radial coefficient alongside:

1. candidates: :data:`N_FOCAL` focal lengths log-spaced over :data:`F_RANGE` half-diagonals of the image
   (fx = fy, the principal point at the image centre), and any given K (``extra``);
2. per candidate, :data:`ROUNDS` rounds of alternation: undistort the pixels with the current k1
   (zero at first), the views' homographies and poses under the candidate's K (Zhang's section 3.1),
   then k1, k2, k3 by linear least squares from the poses' ideal points ``x`` to the observed distorted
   ones, ``x_d - x = (k1 |x|^2 + k2 |x|^4 + k3 |x|^6) x`` (a candidate whose fit folds where the views are
   drops out; three coefficients follow a strong lens, a rational one too, closely enough for its poses);
3. the :data:`REFINED` candidates whose poses and coefficients reproject with the smallest RMS are refined by a
   few Levenberg-Marquardt iterations on at most :data:`MAX_VIEWS` views, and the one with the smallest
   cost starts the calibration.

The alternation is vectorised over all views; it costs a few milliseconds per candidate.  The views'
plane normals under a pinhole tell whether the target planes are parallel, where no focal length is
determined at all (:func:`planes_parallel`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.bundle import IntrinsicsOptions, RigProblem, RigState
from rigcal.calib.planar_views import padded, poses_from_homographies
from rigcal.camera import CameraModel
from rigcal.errors import ConvergenceError
from rigcal.solve import levenberg_marquardt, robust_rms_norm

Array = NDArray[np.float64]

__all__ = ["F_RANGE", "ITERATIONS", "MAX_VIEWS", "N_FOCAL", "PARALLEL_DEG", "REFINED", "ROUNDS", "planes_parallel",
           "sweep_focal"]

#: the searched focal lengths, in half-diagonals of the image (fields of view of about 160 to 10 degrees)
F_RANGE = (0.2, 12.0)
N_FOCAL = 25
#: alternation rounds per candidate
ROUNDS = 6
#: the best candidates of the alternation refined by LM, on at most MAX_VIEWS views, ITERATIONS each
REFINED = 6
MAX_VIEWS = 20
ITERATIONS = 15
#: target planes whose normals all lie within this angle are parallel (the focal length undetermined)
PARALLEL_DEG = 2.0


def planes_parallel(H: Array, image_size: tuple[int, int]) -> bool:
    """True when the views' target planes (homographies ``H`` (n, 3, 3) of plane points to pixels) are
    parallel to each other within :data:`PARALLEL_DEG`.

    A plane's vanishing line in the image is ``l = H^-T e3`` (the image of the plane's line at infinity); in
    the camera frame its normal is ``n ~ K^T l``.  Parallel planes share the vanishing line, so ``K0^T l``
    for any ``K0`` (here the principal point at the centre, f the half-diagonal) is the same direction for
    all of them, however wrong ``K0``: the test needs no calibration."""
    w, h = image_size
    f = 0.5 * float(np.hypot(w, h))
    K0 = np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
    lines = np.linalg.solve(np.swapaxes(H, 1, 2), np.broadcast_to([0.0, 0.0, 1.0], (len(H), 3))[..., None])[..., 0]
    n = lines @ K0
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    c = np.clip(np.abs(n @ n[0]), -1.0, 1.0)
    return bool(np.degrees(np.arccos(np.min(c))) < PARALLEL_DEG)


def _alternate(cam: CameraModel, xy: list[Array], uv_all: Array, src: Array, mask: Array,
               rounds: int = ROUNDS, refit: bool = True) -> tuple[float, CameraModel, Array]:
    """Poses and k1, k2 of a candidate camera by alternation (module docstring, step 2); without ``refit``
    the camera is kept and only the poses follow.  Returns the pixel RMS at the end (inf when the candidate
    breaks down), the camera and the poses."""
    K = cam.K
    d_obs = cam.normalised_from_pixels(uv_all)
    splits = np.cumsum([len(q) for q in xy])[:-1]
    T = np.zeros((0, 4, 4))
    for _ in range(rounds):
        ray = cam.unproject(uv_all)
        with np.errstate(divide="ignore", invalid="ignore"):
            und = ray[:, :2] / ray[:, 2:3]
        bad = ~np.all(np.isfinite(und), axis=1)
        if bad.any():
            if refit:
                return float("inf"), cam, T
            und[bad] = d_obs[bad]        # the poses only: a pixel beyond the model's inverse as it is
        ideal = und @ K[:2, :2].T + K[:2, 2]
        _, dst, _ = padded(xy, np.split(ideal, splits))
        T = poses_from_homographies(K, geo.homography_dlt(src, dst, mask))
        p = np.einsum("vij,vnj->vni", T[:, :3, :2], src) + T[:, None, :3, 3]
        z = p[..., 2][mask]
        if not np.all(np.isfinite(p[mask])) or np.any(z <= 0):
            return float("inf"), cam, T
        if not refit:
            break
        x = p[..., :2][mask] / z[:, None]
        r2 = np.sum(x * x, axis=1)[:, None]
        names = [n for n in ("k1", "k2", "k3") if n in cam.distortion]
        A = np.stack([(x * r2 ** (i + 1)).ravel() for i in range(len(names))], axis=1)
        k, *_ = np.linalg.lstsq(A, (d_obs - x).ravel(), rcond=None)
        trial = dataclasses.replace(cam, distortion={**cam.distortion, **dict(zip(names, k.tolist()))}, inverse=None)
        if not _monotone(trial, float(r2.max())):
            return float("inf"), cam, T
        cam = trial
    P = np.einsum("vij,vnj->vni", T[:, :3, :2], src)[mask] + np.repeat(T[:, :3, 3], mask.sum(axis=1), axis=0)
    e = cam.project(P) - uv_all
    rms = robust_rms_norm(np.linalg.norm(e, axis=1))
    return (rms if np.isfinite(rms) else float("inf")), cam, T


def _monotone(cam: CameraModel, r2_max: float) -> bool:
    """The radial map ``r (1 + k1 r^2 + k2 r^4)`` keeps growing up to ``r^2 = r2_max`` (no fold where the
    views are)."""
    k1, k2, k3 = (cam.distortion.get(k, 0.0) for k in ("k1", "k2", "k3"))
    s = np.linspace(0.0, r2_max, 64)
    return bool(np.all(1.0 + 3.0 * k1 * s + 5.0 * k2 * s * s + 7.0 * k3 * s ** 3 > 0.0))


def _refined(cam: CameraModel, xy: list[Array], uv: list[Array], T: Array, sub: Array,
             iterations: int = ITERATIONS) -> tuple[float, CameraModel, float]:
    """A few LM iterations (:data:`ITERATIONS`) of fx, fy, cx, cy, the radial coefficients and the poses of
    the views ``sub`` from ``cam`` and ``T``: the final cost (inf when the solve breaks down), the camera and
    the robust RMS of the residual norms (from their median: a few gross points do not count)."""
    X = np.concatenate([np.c_[xy[i], np.zeros(len(xy[i]))] for i in sub])
    U = np.concatenate([uv[i] for i in sub])
    block = np.concatenate([np.full(len(xy[i]), k) for k, i in enumerate(sub)])
    M = IntrinsicsOptions().free_map(cam)
    prob = RigProblem([cam], [M], block, np.zeros(len(block), np.int64), X, U, n_blocks=len(sub))
    state = RigState([cam.params], np.eye(3)[None], np.zeros((1, 3)), T[sub, :3, :3].copy(), T[sub, :3, 3].copy())
    try:
        st, rep, ne = levenberg_marquardt(prob, state, max_iterations=iterations)
    except ConvergenceError:
        return float("inf"), cam, float("inf")
    th = st.theta[0]
    if not (np.all(np.isfinite(th)) and th[0] > 0 and th[1] > 0 and np.isfinite(rep.final_cost)):
        return float("inf"), cam, float("inf")
    return float(rep.final_cost), cam.with_params(th), robust_rms_norm(np.linalg.norm(ne.residuals, axis=1))


def _probe(template: CameraModel, terms: tuple[str, ...]) -> CameraModel:
    """``template`` with those of ``terms`` its lens has, their coefficients zero, and no skew."""
    lens = template.lens
    radial = tuple(t for t in terms if t in lens.terms_table)
    return dataclasses.replace(template, terms=lens.check_terms(radial),
                               distortion={p: 0.0 for p in lens.params_of_terms(radial)}, skew=0.0, inverse=None)


def _subset(n: int, most: int = MAX_VIEWS) -> Array:
    """At most ``most`` view indices spread over ``n`` views."""
    return np.unique(np.linspace(0, n - 1, min(most, n)).round().astype(int))


def sweep_focal(template: CameraModel, xy: list[Array], uv: list[Array], extra: list[Array] | None = None
                ) -> tuple[CameraModel, Array]:
    """The start of a camera from planar views by the focal-length search (module docstring).

    ``template`` gives the image size, lens model and terms; ``xy`` the views' plane points (n_i, 2),
    ``uv`` their pixels; ``extra`` more candidate camera matrices (Zhang's).  Returns the camera (fx,
    fy, cx, cy of the best candidate and its k1 where the model has one; its other coefficients zero)
    and ``T_cam_plane`` (n, 4, 4) of every view under it."""
    w, h = template.width, template.height
    half_diag = 0.5 * float(np.hypot(w, h))
    probe = _probe(template, ("radial3", "radial5", "radial7"))
    src, _, mask = padded(xy, uv)
    uv_all = np.concatenate(uv)
    starts = [np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])
              for f in half_diag * np.geomspace(F_RANGE[0], F_RANGE[1], N_FOCAL)] + list(extra or [])
    found = []
    for K in starts:
        cam = dataclasses.replace(probe, fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]),
                                  cy=float(K[1, 2]))
        rms, fit, T = _alternate(cam, xy, uv_all, src, mask, ROUNDS if probe.distortion else 1)
        if np.isfinite(rms):
            found.append((rms, fit, T))
    if not found:
        cam = dataclasses.replace(template, fx=half_diag, fy=half_diag, cx=(w - 1) / 2, cy=(h - 1) / 2)
        return cam, poses_from_homographies(cam.K, geo.homography_dlt(src, padded(xy, uv)[1], mask))
    # the alternation's fit is a radial model only: the best few are refined by LM and judged by their cost
    found.sort(key=lambda x: x[0])
    sub = _subset(len(xy))
    best = None
    for _, fit, T in found[:REFINED]:
        _, cam, rms = _refined(fit, xy, uv, T, sub)
        if best is None or rms < best[0]:
            best = (rms, cam, T)
    cost, found, T = best
    if np.isfinite(cost):
        # every view's pose from its homography of the pixels undistorted by the refined camera
        _, _, T = _alternate(found, xy, uv_all, src, mask, rounds=1, refit=False)
    coeffs = {p: found.distortion.get(p, 0.0) for p in template.distortion}
    cam = dataclasses.replace(template, fx=found.fx, fy=found.fy, cx=found.cx, cy=found.cy, skew=0.0,
                              distortion=coeffs, inverse=None)
    return cam, T
