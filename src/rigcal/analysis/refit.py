"""Refitting a camera model in another set of distortion terms, and how far two models project apart.

What a format that cannot hold every term needs (:mod:`rigcal.io.exporters` with ``approximate``):
the rays of a regular grid of pixels over the image (unprojected by the original model) must project
to the same pixels through the refitted model.  :func:`refit` solves that least-squares problem over
the refitted parameters; :func:`projection_error` gives the max and RMS pixel distance of two models
over a denser grid.  :func:`splined_refit` expresses any camera (a KB4 or omnidirectional lens a format
lacks) as the splined stereographic model, whose control values are linear in the projection: one
linear least-squares fit per knot layout, the coarsest layout within :data:`SPLINE_TARGET_PX` taken.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel, grid_shape, params_of_terms, pixel_grid

Array = NDArray[np.float64]

__all__ = ["restricted", "projection_error", "refit", "splined_refit", "SPLINE_TARGET_PX", "SPLINE_KNOTS_X"]

#: the splined refit stops at the first layout whose max pixel error over the image is below this
SPLINE_TARGET_PX = 0.01
#: knots across x of the layouts the splined refit tries, coarsest first
SPLINE_KNOTS_X = (16, 24, 32)


def restricted(camera: CameraModel, terms: Sequence[str], keep_skew: bool) -> CameraModel:
    """``camera`` with only ``terms`` (their coefficients kept) and, unless ``keep_skew``, zero skew."""
    terms = tuple(terms)
    return dataclasses.replace(camera, skew=camera.skew if keep_skew else 0.0, terms=terms,
                               distortion={p: camera.distortion.get(p, 0.0) for p in params_of_terms(terms)})


def projection_error(original: CameraModel, other: CameraModel, n_long: int = 257) -> tuple[float, float]:
    """Max and RMS pixel distance between ``original``'s pixels and ``other``'s projection of the same rays
    over a grid of pixel centres covering the image, ``n_long`` along its longer side."""
    uv = pixel_grid(original.image_size, grid_shape(original.image_size, n_long))[2].reshape(-1, 2)
    rays = original.unproject(uv)
    ok = np.all(np.isfinite(rays), axis=-1)
    d = np.linalg.norm(other.project(rays[ok]) - uv[ok], axis=-1)
    if d.size == 0 or not np.all(np.isfinite(d)):
        return float("inf"), float("inf")
    return float(d.max()), float(np.sqrt(np.mean(d * d)))


def refit(original: CameraModel, terms: Sequence[str], keep_skew: bool, n_long: int = 65
          ) -> tuple[CameraModel, tuple[str, ...]]:
    """Least-squares refit of a model with ``terms`` (and skew only if ``keep_skew``) to ``original``'s
    projection over the image; returns the model and the names of the refitted parameters."""
    start = restricted(original, terms, keep_skew)
    names = start.param_names
    free = [i for i, n in enumerate(names) if n != "skew" or keep_skew]
    uv = pixel_grid(original.image_size, grid_shape(original.image_size, n_long))[2].reshape(-1, 2)
    rays = original.unproject(uv)
    ok = np.all(np.isfinite(rays), axis=-1)
    rays, uv = rays[ok], uv[ok]
    theta0 = start.params

    def model(x: Array) -> CameraModel:
        th = theta0.copy()
        th[free] = x
        return start.with_params(th)

    def fun(x: Array) -> Array:
        return (model(x).project(rays) - uv).ravel()

    def jac(x: Array) -> Array:
        _, _, J = model(x).dx_project(rays)
        return J[..., free].reshape(-1, len(free))

    from scipy.optimize import least_squares  # scipy.optimize costs 0.35 s at start-up: only when a refit runs

    sol = least_squares(fun, theta0[free], jac=jac, method="lm", x_scale="jac", xtol=1e-15, ftol=1e-15,
                        gtol=1e-15, max_nfev=200)
    fitted = model(sol.x)
    return fitted, tuple(names[i] for i in free)


def splined_refit(original: CameraModel, n_long: int = 129) -> CameraModel:
    """``original`` (any lens model) as the splined stereographic model (:mod:`rigcal.camera.splined`) with
    the same ``fx, fy, cx, cy`` and no skew: the rays of a grid of pixels over the image (``n_long`` along
    its longer side, those ``original`` unprojects) are fitted by the spline's control values in linear
    least squares.  The knot field covers the rays' stereographic extent (``fov`` rounded up to a whole
    degree, 2 % margin); the layouts :data:`SPLINE_KNOTS_X` are tried coarsest first and the first whose
    max error (:func:`projection_error`) is within :data:`SPLINE_TARGET_PX` is returned, else the best."""
    uv = pixel_grid(original.image_size, grid_shape(original.image_size, n_long))[2].reshape(-1, 2)
    rays = original.unproject(uv)
    ok = np.all(np.isfinite(rays), axis=-1)
    rays, uv = rays[ok], uv[ok]
    X, Y, Z = rays[:, 0], rays[:, 1], rays[:, 2]
    s = np.linalg.norm(rays, axis=-1) + Z
    sx, sy = 2.0 * X / s, 2.0 * Y / s
    ext_x, ext_y = 1.02 * np.max(np.abs(sx)), 1.02 * np.max(np.abs(sy))
    fov = float(min(359.0, np.ceil(np.degrees(4.0 * np.arctan(ext_x / 2.0)))))
    u_max = 2.0 * np.tan(np.radians(fov) / 4.0)
    xd, yd = (uv[:, 0] - original.cx) / original.fx, (uv[:, 1] - original.cy) / original.fy
    best, best_err = None, np.inf
    for nx in SPLINE_KNOTS_X:
        h = 2.0 * u_max / (nx - 3)
        ny = min(100, int(np.ceil(2.0 * ext_y / h)) + 3)
        cam = CameraModel(original.width, original.height, original.fx, original.fy, original.cx, original.cy, 0.0,
                          terms=("spline",), distortion={}, name=original.name, model="splined",
                          lens_config={"nx": nx, "ny": ny, "fov_deg": fov})
        cam = dataclasses.replace(cam, distortion=cam.lens.coefficients_fitted_to(X, Y, Z, xd, yd))
        err = projection_error(original, cam)[0]
        if err < best_err:
            best, best_err = cam, err
        if err <= SPLINE_TARGET_PX:
            break
    return best
