"""Spheres fitted to measured points, and the length of a sphere bar (seed 001's validation artefact).

The fit is algebraic, then geometric: the algebraic sphere ``|x|^2 + D.x + E = 0`` by linear least
squares (centre ``-D/2``, radius ``sqrt(|D|^2/4 - E)``: exact for exact points, biased by noise), then
Gauss-Newton on the geometric residuals ``|x_i - c| - r`` (the maximum-likelihood sphere for isotropic
Gaussian point noise), with the covariance of centre and radius ``s^2 (J^T J)^-1`` (s^2 the residuals'
variance).  The form error is the spread of the radial residuals, ``max - min`` (ISO 10360's form
error of a sphere fitted by least squares).  A sphere bar: two spheres fitted separately; its length
is the distance of the centres, with its std from the two centres' covariances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.errors import DegenerateDataError, InputError

Array = NDArray[np.float64]

ITERATIONS = 50


@dataclass
class SphereFit:
    centre: Array          # (3,)
    radius: float
    cov: Array             # (4, 4) of (centre, radius)
    form_error: float      # max - min of the radial residuals
    rms: float             # RMS of the radial residuals
    n_points: int

    @property
    def diameter(self) -> float:
        return 2.0 * self.radius

    @property
    def diameter_std(self) -> float:
        return 2.0 * float(np.sqrt(max(self.cov[3, 3], 0.0)))

    @property
    def centre_std(self) -> Array:
        return np.sqrt(np.maximum(np.diag(self.cov)[:3], 0.0))


def algebraic_sphere(X: ArrayLike) -> tuple[Array, float]:
    """Centre and radius of the algebraic least-squares sphere of points ``X`` (n, 3)."""
    X = np.asarray(X, dtype=float)
    A = np.column_stack([X, np.ones(len(X))])
    b = -np.sum(X * X, axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = -0.5 * sol[:3]
    r2 = float(c @ c - sol[3])
    if not r2 > 0:
        raise DegenerateDataError("the points do not lie near a sphere (the algebraic fit has no real radius)")
    return c, float(np.sqrt(r2))


def fit_sphere(X: ArrayLike) -> SphereFit:
    """The geometric least-squares sphere of points ``X`` (n, 3), n >= 5, not coplanar (module docstring)."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"sphere fit: points must be (n, 3), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError("sphere fit: the points must be finite numbers")
    if len(X) < 5:
        raise DegenerateDataError(f"a sphere fit needs at least 5 points, got {len(X)}")
    sv = np.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    if sv[2] < 1e-9 * sv[0]:
        raise DegenerateDataError("the points are coplanar: they determine no sphere")
    c, r = algebraic_sphere(X)
    for _ in range(ITERATIONS):
        d = X - c
        dist = np.linalg.norm(d, axis=1)
        res = dist - r
        J = np.column_stack([-d / dist[:, None], -np.ones(len(X))])
        step, *_ = np.linalg.lstsq(J, -res, rcond=None)
        c, r = c + step[:3], r + step[3]
        if np.max(np.abs(step)) < 1e-13 * (1.0 + abs(r)):
            break
    d = X - c
    dist = np.linalg.norm(d, axis=1)
    res = dist - r
    J = np.column_stack([-d / dist[:, None], -np.ones(len(X))])
    s2 = float(res @ res) / max(len(X) - 4, 1)
    cov = s2 * np.linalg.inv(J.T @ J)
    return SphereFit(c, float(r), cov, float(res.max() - res.min()), float(np.sqrt(np.mean(res ** 2))), len(X))


@dataclass
class SphereBar:
    spheres: tuple[SphereFit, SphereFit]
    length: float
    length_std: float


def fit_sphere_bar(X1: ArrayLike, X2: ArrayLike) -> SphereBar:
    """The two spheres of a sphere bar and the distance of their centres, with its std."""
    a, b = fit_sphere(X1), fit_sphere(X2)
    d = b.centre - a.centre
    L = float(np.linalg.norm(d))
    u = d / L
    var = float(u @ (a.cov[:3, :3] + b.cov[:3, :3]) @ u)
    return SphereBar((a, b), L, float(np.sqrt(max(var, 0.0))))


def split_two_clusters(X: ArrayLike) -> tuple[Array, Array]:
    """Points of two well-separated spheres split in two (2-means along the largest spread)."""
    X = np.asarray(X, dtype=float)
    axis = np.linalg.svd(X - X.mean(axis=0), full_matrices=False)[2][0]
    t = (X - X.mean(axis=0)) @ axis
    labels = t > 0
    for _ in range(20):
        ca, cb = X[~labels].mean(axis=0), X[labels].mean(axis=0)
        new = np.linalg.norm(X - cb, axis=1) < np.linalg.norm(X - ca, axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
    if labels.all() or not labels.any():
        raise DegenerateDataError("the points do not fall into two spheres")
    return X[~labels], X[labels]
