"""Model differencing: how differently do two models project the same world?

The idea is mrcal's (documentation page "Differencing"): two calibrations of one camera never share a
camera frame exactly — the frame is only defined through the observed boards, and a small turn of it
is indistinguishable from, e.g., a shift of the principal point — so comparing parameter values says
little.  Instead take a grid of pixels ``q`` in model A's image, unproject them with A (points at a
depth ``distance``, or rays for points at infinity), find the implied transformation between the two
camera frames, project with model B and look at ``project_B(R p(q)) - q`` over the image.

Here the implied transformation is a rotation ``R`` (3 parameters, as the issue asks: "fitting the
implied rotation between their camera frames"), found by Levenberg–Marquardt
(:func:`rigcal.solve.dense.dense_levenberg_marquardt`) minimising the reprojection error in B's
pixels over the grid, ``sum_q ||project_B(R p(q)) - q||^2``.  mrcal fits its implied transformation
in the space of unprojected vectors (optionally over a focus region); the pixel-space fit used here
is the maximum-likelihood one for isotropic pixel errors.  Because both models are intrinsics only and
a rotation acts on directions, a rotation-only difference does not depend on ``distance``: the
argument is kept for the interface (and the uncertainty, which in the boards frame does depend on
it).

When both models carry a covariance, :func:`model_difference` also gives

* ``sigma_combined`` — ``sqrt(sigma_A^2 + sigma_B^2)`` of the camera-frame projection std's
  (:mod:`rigcal.analysis.uncertainty`; RMS per axis) of the two models, what the issue asks to compare with;
* ``sigma_predicted`` — the RMS-per-axis std of the difference vector itself, propagated to first
  order through the whole construction including the rotation fit.  Without the rotation fit the
  two coincide (the difference is ``J_B dtheta_B - J_A dtheta_A``); with it, the part of the two
  models' errors that a rotation absorbs is removed, so ``sigma_predicted <= sigma_combined``, often by
  a large factor (the principal point's uncertainty is mostly a rotation).

Cross-validation (two halves of a data set, differenced) is :mod:`rigcal.analysis.crossvalidate`;
the PNG map of a difference is :func:`rigcal.report.figures.plot_difference`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.analysis.uncertainty import (
    camera_frame_points,
    check_covariance,
    nine_points,
    point_projection_covariance,
    std_from_covariance,
)
from rigcal.camera import CameraModel, pixel_grid
from rigcal.errors import DegenerateDataError, InputError
from rigcal.geometry import chain_left_rotation, check_shape, matrix_from_rotvec, rotation_angle
from rigcal.result import Calibration, ModelSet, check_models
from rigcal.arguments import check_distance
from rigcal.solve.dense import dense_levenberg_marquardt

Array = NDArray[np.float64]

__all__ = ["DiffResult", "difference_at", "model_difference", "diff_models"]


@dataclass
class DiffResult:
    """Result of :func:`model_difference`; pixels are model A's.

    ``vectors[j, i] = project_B(R p(q[j, i])) - q[j, i]`` (NaN where a point could not be unprojected
    by A or projected by B); ``R`` maps A's camera frame into B's (``p_B = R p_A``).
    """

    u: Array                    # (nu,) grid columns
    v: Array                    # (nv,) grid rows
    q: Array                    # (nv, nu, 2) grid pixels of A
    vectors: Array              # (nv, nu, 2) difference vectors (pixels)
    norms: Array                # (nv, nu)
    R: Array                    # (3, 3) rotation A -> B camera frame (identity without the fit)
    rms: float                  # RMS of the norms over the valid grid points
    max: float                  # largest norm
    nine: Array                 # (9, 2) the test pixels (uncertainty.nine_points)
    nine_vectors: Array         # (9, 2)
    nine_norms: Array           # (9,)
    distance: float | None
    fit_rotation: bool
    names: tuple[str, str] = ("A", "B")
    #: camera-frame projection std (RMS per axis) of A and B at the nine points (None without covariances)
    sigma_a: Array | None = None
    sigma_b: Array | None = None
    #: first-order std (RMS per axis) of the difference vector itself, the rotation fit included
    sigma_predicted: Array | None = None
    cov_predicted: Array | None = None          # (9, 2, 2)
    fit: dict[str, Any] = field(default_factory=dict)

    @property
    def rotation_deg(self) -> float:
        """Angle of the fitted rotation, degrees."""
        return float(np.rad2deg(rotation_angle(self.R)))

    @property
    def sigma_combined(self) -> Array | None:
        """``sqrt(sigma_A^2 + sigma_B^2)`` (9,) at the nine points, None without both covariances."""
        if self.sigma_a is None or self.sigma_b is None:
            return None
        return np.sqrt(self.sigma_a ** 2 + self.sigma_b ** 2)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no grid)."""
        sc = self.sigma_combined
        return {"names": list(self.names), "distance": self.distance, "fit_rotation": self.fit_rotation,
                "rotation_deg": self.rotation_deg, "rms": self.rms, "max": self.max,
                "nine": self.nine.tolist(), "nine_norms": self.nine_norms.tolist(),
                "sigma_combined": None if sc is None else sc.tolist(),
                "sigma_predicted": None if self.sigma_predicted is None else self.sigma_predicted.tolist()}


def _rotate_project(b: CameraModel, R: Array, p: Array) -> tuple[Array, Array]:
    """Pixels of ``R p`` in B and their Jacobian (N, 2, 3) w.r.t. a left rotation increment."""
    pr = p @ R.T
    uv, J_p, _ = b.dx_project(pr)
    return uv, chain_left_rotation(J_p, pr)


def _fit_rotation(b: CameraModel, p: Array, q: Array) -> tuple[Array, dict[str, Any]]:
    """The rotation minimising ``sum ||project_b(R p) - q||^2`` (LM on ``R <- exp([w]_x) R``)."""
    def residuals(R):
        return (b.project(p @ R.T) - q).ravel()

    def linearize(R):
        uv, J = _rotate_project(b, R, p)
        return (uv - q).ravel(), J.reshape(-1, 3)

    def retract(R, dw):
        return matrix_from_rotvec(dw) @ R

    R, report, _, _ = dense_levenberg_marquardt(linearize, residuals, retract, np.eye(3), max_iterations=50)
    return R, {"termination": report.termination, "converged": report.converged,
               "iterations": report.iterations, "points": len(p)}


def _difference_jacobians(a: CameraModel, b: CameraModel, R: Array, p_fit: Array, p_eval: Array,
                          fit_rotation: bool) -> tuple[Array, Array]:
    """``(L_A, L_B)`` (K, 2, P_A), (K, 2, P_B): the difference vectors at ``p_eval`` (A's camera frame) as
    linear functions of the two models' parameter errors, ``d = L_A dtheta_A + L_B dtheta_B``.

    The difference is ``e + G w`` with ``e = J_B dtheta_B - J_A dtheta_A`` (A's change moves the
    unprojected point so that A's pixel stays put: ``J_p,A dp = -J_A dtheta_A``, and at the fit
    ``J_p,B R`` equals ``J_p,A`` to first order) and ``w`` the rotation increment the fit picks,
    ``w = -(G^T G)^-1 G^T e_fit`` over the fit points.
    """
    def jac(points):
        _, _, Ja = a.dx_project(points)
        _, _, Jb = b.dx_project(points @ R.T)
        _, G = _rotate_project(b, R, points)
        return Ja, Jb, G

    Ja_e, Jb_e, G_e = jac(p_eval)
    La, Lb = -Ja_e, Jb_e                                        # (K, 2, P)
    if fit_rotation:
        Ja_f, Jb_f, G_f = (Ja_e, Jb_e, G_e) if p_fit is p_eval else jac(p_fit)
        Gf = G_f.reshape(-1, 3)
        H = np.linalg.pinv(Gf.T @ Gf) @ Gf.T                    # w = -H e_fit
        Wa = -H @ (-Ja_f.reshape(-1, Ja_f.shape[-1]))           # dw / dtheta_A (3, Pa)
        Wb = -H @ Jb_f.reshape(-1, Jb_f.shape[-1])              # dw / dtheta_B (3, Pb)
        La = La + G_e @ Wa
        Lb = Lb + G_e @ Wb
    return La, Lb


def _projected_diff_cov(a: CameraModel, cov_a: Array, b: CameraModel, cov_b: Array, R: Array,
                        p_fit: Array, p_eval: Array, fit_rotation: bool) -> Array:
    """First-order covariance (K, 2, 2) of the difference vectors at ``p_eval`` (A's camera frame), of
    independent models (:func:`_difference_jacobians`)."""
    La, Lb = _difference_jacobians(a, b, R, p_fit, p_eval, fit_rotation)
    return (np.einsum("kip,pq,kjq->kij", La, cov_a, La) + np.einsum("kip,pq,kjq->kij", Lb, cov_b, Lb))


def difference_at(a: CameraModel, b: CameraModel, pixels: ArrayLike, cov_a: ArrayLike, cov_b: ArrayLike,
                  fit_rotation: bool = True, factor: bool = False) -> tuple[Array, Array, Array]:
    """The difference of two models of one camera at chosen pixels of A, with its full covariance.

    ``pixels`` (K, 2) are unprojected by A (rays), the rotation ``R`` (A's frame into B's) is fitted
    over them as :func:`model_difference` does over its grid, and the difference vectors
    ``project_B(R p(q)) - q`` (K, 2) are returned with ``R`` and their joint first-order covariance
    (2K, 2K) from the two models' covariances (independent calibrations; the rotation fit included).
    Only pixels both models can handle take part: NaN rows elsewhere (and zero covariance).  With
    ``factor`` the third value is ``G`` (2K, P_A + P_B) with ``C = G G^T`` instead (a test of the
    difference then needs only the thin SVD of G, not an eigen decomposition of C)."""
    q = check_shape(pixels, (2,), "pixels", "difference_at", leading=1)
    ca, cb = check_covariance(a, cov_a), check_covariance(b, cov_b)
    p = camera_frame_points(a, q, None)
    ok = np.all(np.isfinite(p), axis=1)
    ok[ok] &= np.all(np.isfinite(b.project(p[ok])), axis=1)
    if ok.sum() < 3:
        raise DegenerateDataError("fewer than 3 pixels can be unprojected by A and projected by B")
    R = _fit_rotation(b, p[ok], q[ok])[0] if fit_rotation else np.eye(3)
    vec = np.full_like(q, np.nan)
    vec[ok] = b.project(p[ok] @ R.T) - q[ok]
    p_ok = p[ok]
    L_a, L_b = _difference_jacobians(a, b, R, p_ok, p_ok, fit_rotation)
    La, Lb = L_a.reshape(-1, L_a.shape[-1]), L_b.reshape(-1, L_b.shape[-1])
    K = len(q)
    if factor:
        # C = G G^T with G = [L_A C_A^(1/2), L_B C_B^(1/2)] (symmetric square roots; a covariance is PSD)
        def root(C):
            w, V = np.linalg.eigh(0.5 * (C + C.T))
            return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T
        G = np.zeros((2 * K, La.shape[1] + Lb.shape[1]))
        G[np.repeat(ok, 2)] = np.concatenate([La @ root(ca), Lb @ root(cb)], axis=1)
        return vec, R, G
    C_ok = La @ ca @ La.T + Lb @ cb @ Lb.T
    C = np.zeros((2 * K, 2 * K))
    rows = np.flatnonzero(np.repeat(ok, 2))
    C[np.ix_(rows, rows)] = 0.5 * (C_ok + C_ok.T)
    return vec, R, C


def model_difference(a: CameraModel, b: CameraModel, distance: float | None = None,
                     grid: tuple[int, int] = (20, 15), fit_rotation: bool = True, *,
                     cov_a: ArrayLike | None = None, cov_b: ArrayLike | None = None,
                     names: tuple[str, str] = ("A", "B")) -> DiffResult:
    """Difference of two models of one camera over A's image (mrcal's differencing; module docstring).

    ``grid = (nu, nv)`` pixels ``q`` of A from the first to the last pixel centre are unprojected by
    A to ``p(q)`` at depth ``distance`` (None: rays, points at infinity).  With ``fit_rotation`` the
    rotation ``R`` minimising ``sum ||project_B(R p(q)) - q||^2`` is fitted (LM on 3 parameters),
    else ``R = I``; the result holds ``project_B(R p(q)) - q`` on the grid and at the nine test
    points (:func:`rigcal.analysis.uncertainty.nine_points` of A; they are not part of the fit).  With
    ``cov_a`` and ``cov_b`` (each the (P, P) covariance of the model's ``params``) it also gives both
    models' projection std at the nine points and the predicted std of the difference.
    """
    if a.width != b.width or a.height != b.height:
        raise InputError(f"the models have different image sizes ({a.width}x{a.height} and "
                         f"{b.width}x{b.height})")
    u, v, q = pixel_grid(a.image_size, grid)
    qf = q.reshape(-1, 2)
    p = camera_frame_points(a, qf, distance)
    ok = np.all(np.isfinite(p), axis=1)
    ok[ok] &= np.all(np.isfinite(b.project(p[ok])), axis=1)
    if ok.sum() < 3:
        raise DegenerateDataError("fewer than 3 grid points can be unprojected by A and projected by B")
    R, fit = (_fit_rotation(b, p[ok], qf[ok]) if fit_rotation else (np.eye(3), {}))
    vec = np.full_like(qf, np.nan)
    vec[ok] = b.project(p[ok] @ R.T) - qf[ok]
    norms = np.linalg.norm(vec, axis=1)
    q9 = nine_points(a)
    p9 = camera_frame_points(a, q9, distance)
    vec9 = b.project(p9 @ R.T) - q9
    result = DiffResult(u=u, v=v, q=q, vectors=vec.reshape(q.shape), norms=norms.reshape(q.shape[:2]), R=R,
                        rms=float(np.sqrt(np.mean(norms[ok] ** 2))), max=float(np.max(norms[ok])),
                        nine=q9, nine_vectors=vec9, nine_norms=np.linalg.norm(vec9, axis=1),
                        distance=None if distance is None or math.isinf(distance) else float(distance),
                        fit_rotation=bool(fit_rotation), names=tuple(names), fit=fit)
    if cov_a is not None and cov_b is not None:
        ca, cb = check_covariance(a, cov_a), check_covariance(b, cov_b)
        result.sigma_a = std_from_covariance(point_projection_covariance(a, ca, p9))[0]
        result.sigma_b = std_from_covariance(point_projection_covariance(b, cb, p9 @ R.T))[0]
        C = _projected_diff_cov(a, ca, b, cb, R, p[ok], p9, fit_rotation)
        result.cov_predicted = C
        result.sigma_predicted = std_from_covariance(C)[0]
    return result


def diff_models(models_a: "ModelSet | Calibration", models_b: "ModelSet | Calibration",
                camera_a: int | str | None = None, camera_b: int | str | None = None,
                distance: float | None = None, grid: tuple[int, int] = (20, 15),
                fit_rotation: bool = True) -> DiffResult:
    """:func:`model_difference` of one camera of each of two calibrations or :class:`ModelSet` s
    (covariances used when both have one).

    ``camera_b`` defaults to the camera of B with A's camera's name, else to the same index.
    Raises ValueError naming the choices for an unknown camera.
    """
    check_models(models_a, "diff_models", "models_a")
    check_models(models_b, "diff_models", "models_b")
    distance = check_distance(distance, "diff_models")
    models_a, models_b = ModelSet.of(models_a), ModelSet.of(models_b)
    ca = models_a.camera_index(camera_a)
    if camera_b is None:
        name = models_a.camera_names[ca]
        cb = models_b.camera_names.index(name) if name in models_b.camera_names else models_b.camera_index(ca)
    else:
        cb = models_b.camera_index(camera_b)
    cov_a, cov_b = models_a.covariances[ca], models_b.covariances[cb]
    both = cov_a is not None and cov_b is not None
    return model_difference(models_a.cameras[ca], models_b.cameras[cb], distance, grid, fit_rotation,
                            cov_a=cov_a if both else None, cov_b=cov_b if both else None,
                            names=(models_a.camera_names[ca], models_b.camera_names[cb]))
