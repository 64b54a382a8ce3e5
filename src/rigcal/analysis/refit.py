"""Refitting a camera model in another set of distortion terms, and how far two models project apart.

What a format that cannot hold every term needs (:mod:`rigcal.io.exporters` with ``approximate``):
the rays of a regular grid of pixels over the image (unprojected by the original model) must project
to the same pixels through the refitted model.  :func:`refit` solves that least-squares problem over
the refitted parameters; :func:`projection_error` gives the max and RMS pixel distance of two models
over a denser grid.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.camera import CameraModel, grid_shape, params_of_terms, pixel_grid

Array = NDArray[np.float64]

__all__ = ["restricted", "projection_error", "refit"]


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
