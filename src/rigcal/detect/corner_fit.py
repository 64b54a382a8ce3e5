"""Subpixel X-corners by fitting a blurred two-line junction to the pixels around each corner.

Near a chessboard corner the image is two straight edges crossing at the corner ``c``, dark and light
sectors alternating, seen through the lens blur.  For edges at angles ``t1``, ``t2`` (the signed
distance of pixel ``q`` to edge k is ``d_k = n_k . (q - c)``, ``n_k = (-sin t_k, cos t_k)``) and a
Gaussian blur of ``s`` pixels, the model of a pixel is

    f(q) = m + gx dx + gy dy + A erf(d_1 / (sqrt(2) s)) erf(d_2 / (sqrt(2) s)),

``(dx, dy) = q - q0`` its offset from the window centre ``q0``, so that ``m, gx, gy`` take up a
linear illumination gradient and ``A`` (signed) the contrast.  The product of the two error functions
is the exact blurred junction when the edges are perpendicular; when they are not (a tilted board) it
still has the junction's point symmetry about ``c``, so that the fitted ``c`` stays unbiased.  The nine
parameters are fitted to the pixels of a circular window by Levenberg-Marquardt, all corners at once
(batched 9x9 normal equations; the discs padded to the largest with zero weight), and a window whose
corner ended more than a pixel from its centre is re-centred once.
This is the maximum-likelihood corner under white pixel noise — it uses every pixel of the window
with its proper weight, where ``cornerSubPix`` (Förstner) weighs pixels by their squared gradient,
and a saddle fit (Lucchese & Mitra 2002, "Using saddle points for subpixel feature detection in
camera calibration targets") fits a quadric to a smoothed patch.

The start: the edges from the second circular harmonic of the intensity on a ring around the start
point (a junction has four sectors: ``f(phi) ~ m + B cos(2 phi - psi)``, edges at ``(psi + pi/2)/2``
and 90 degrees on), ``s = 1`` px.  Measured choice of the window (half size 0.3 of the corner
spacing, as for cornerSubPix in :mod:`rigcal.detect.subpix`): see BENCHMARKS.md, "Corner accuracy".

Pixel centres at integer coordinates (rigcal convention).  Returns, besides the corners, the fit's
RMS residual relative to ``|A|``: a poor fit (another structure in the window, a corner that is not
a two-line junction) is reported for :mod:`rigcal.detect.consistency` to drop.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates
from scipy.special import erf

_N_PARAMS = 9          # cx, cy, t1, t2, s, m, A, gx, gy
_ITERATIONS = 30
_STEP_TOL = 1e-3      # px: a corner whose LM step moves it less has converged (errors are ~1e-2)
_WINDOW_BANDS = (6, 9, 12)   # half windows <= 6, 7-9, 10-12, > 12 px are fitted in separate batches
_COARSE_TOL = 0.01    # px: the same on every other row and column of the window (the coarse pass)
_RING_SAMPLES = 32
_SQRT2 = np.sqrt(2.0)
_SQRT2_PI = np.sqrt(2.0 / np.pi)
RECENTRE_PX = 1.0     # px: a fit this far from its window's centre pixel is fitted again, re-centred
MIN_HALF = 3          # px: smaller windows hold too few edge pixels for nine parameters
MIN_CONTRAST_SHARE = 0.5   # of the window's grey-level range, for the fitted contrast 2|A|
MAX_REL_RMS = 0.25    # fit RMS over |A|: real corners 0.01-0.07 (bundled set), a flat or noisy patch more
MAX_BLUR = 6.0         # px: a fit that wants more blur than this found no junction


def _window_offsets(half: int) -> NDArray[np.float64]:
    """(p, 2) integer offsets (dx, dy) of the disc of radius ``half + 0.5`` pixels."""
    r = np.arange(-half, half + 1)
    dx, dy = np.meshgrid(r, r)
    keep = dx * dx + dy * dy <= (half + 0.5) ** 2
    return np.c_[dx[keep], dy[keep]].astype(float)


def _start_angles(img: NDArray[np.float64], c: NDArray[np.float64], radius: float | NDArray
                  ) -> tuple[NDArray, NDArray, NDArray]:
    """Edge angles t1, t1 + 90 deg and contrast A from the ring profile's second harmonic; (n,) each."""
    phi = 2 * np.pi * np.arange(_RING_SAMPLES) / _RING_SAMPLES
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (len(c),))[:, None]
    x = c[:, 0:1] + radius * np.cos(phi)
    y = c[:, 1:2] + radius * np.sin(phi)
    f = map_coordinates(img, [y.ravel(), x.ravel()], order=1, mode="nearest").reshape(x.shape)
    a2 = np.sum((f - f.mean(axis=1, keepdims=True)) * np.exp(-2j * phi), axis=1)
    psi = -np.angle(a2)
    b = 2 * np.abs(a2) / _RING_SAMPLES
    t1 = 0.5 * (psi + np.pi / 2)
    return t1, t1 + np.pi / 2, np.pi / 4 * b


def _model(theta: NDArray, centre: NDArray, d: NDArray, jac: bool, dtype: type = np.float32):
    """Model values (n, p) and, when ``jac``, the Jacobian (n, 9, p) at parameters ``theta`` (n, 9).

    Pixel k of corner i is at ``centre[i] + d[k]``: ``centre`` (n, 2) the window's centre pixel,
    ``d`` (p, 2) the offsets. Computed in ``dtype``, float32 by default (relative to the window
    centre, so that no large coordinate loses precision: 1e-6 px of a 10 px offset).
    """
    f32 = dtype
    off = (centre - theta[:, :2]).astype(f32)                  # window centre - corner, small
    t1, t2, s, m, A, gx, gy = (theta[:, k:k + 1].astype(f32) for k in range(2, _N_PARAMS))
    dx, dy = d[:, 0].astype(f32), d[:, 1].astype(f32)
    qx, qy = dx + off[:, 0:1], dy + off[:, 1:2]                # pixel - corner
    s1, c1, s2, c2 = np.sin(t1), np.cos(t1), np.sin(t2), np.cos(t2)
    k = f32(1.0 / _SQRT2) / s
    u1 = (c1 * qy - s1 * qx) * k                               # d_1 / (sqrt2 s)
    u2 = (c2 * qy - s2 * qx) * k
    e1, e2 = erf(u1), erf(u2)
    e12 = e1 * e2
    f = m + gx * dx + gy * dy + A * e12
    if not jac:
        return f, None
    gs = f32(_SQRT2_PI) / s
    a1 = (A * gs) * np.exp(-u1 * u1) * e2                     # df / d d1 (d erf(d/(sqrt2 s))/dd = g)
    a2 = (A * gs) * np.exp(-u2 * u2) * e1                     # df / d d2
    J = np.empty((f.shape[0], _N_PARAMS, f.shape[1]), dtype=f32)
    J[:, 0] = a1 * s1 + a2 * s2                               # d d_k / d cx = sin t_k
    J[:, 1] = -a1 * c1 - a2 * c2
    J[:, 2] = a1 * (-c1 * qx - s1 * qy)
    J[:, 3] = a2 * (-c2 * qx - s2 * qy)
    J[:, 4] = -(a1 * u1 + a2 * u2) * f32(_SQRT2)               # -(d/s) g, with d/s = sqrt2 u
    J[:, 5] = 1.0
    J[:, 6] = e12
    J[:, 7] = dx
    J[:, 8] = dy
    return f, J


def _levenberg_marquardt(theta: NDArray, centre: NDArray, d: NDArray, z: NDArray, wts: NDArray,
                         tol: float = 1e-4) -> tuple[NDArray, NDArray]:
    """Batched LM on the corners' own 9x9 problems; pixel weights ``wts`` (n, p) are 1 inside a
    corner's disc, 0 in the padding.  A corner leaves the batch when its step stops moving it by
    more than ``tol`` px.  Returns the parameters and final costs (n,)."""
    theta = theta.copy()
    f, J = _model(theta, centre, d, True)
    r = wts * (z - f)
    J *= wts[:, None, :]
    cost = np.einsum("np,np->n", r, r, dtype=np.float64)
    lam = np.full(len(theta), 1e-3)
    active = np.arange(len(theta))
    eye = np.eye(_N_PARAMS)
    for _ in range(_ITERATIONS):
        Ja, ra = (J[active], r[active]) if len(active) < len(theta) else (J, r)
        JtJ = np.matmul(Ja, Ja.transpose(0, 2, 1)).astype(np.float64)
        g = np.matmul(Ja, ra[..., None]).astype(np.float64)
        diag = np.einsum("nii->ni", JtJ)
        Ad = JtJ + (lam[active, None] * (diag + 1e-12))[:, :, None] * eye
        try:
            step = np.linalg.solve(Ad, g)[..., 0]
        except np.linalg.LinAlgError:      # a degenerate window (flat patch): least squares, corner by corner
            step = np.stack([np.linalg.lstsq(a_, b_, rcond=None)[0][:, 0] for a_, b_ in zip(Ad, g)])
        full = len(active) == len(theta)
        trial = theta[active] + step
        trial[:, 4] = np.abs(trial[:, 4]) + 1e-3          # the blur stays positive
        f_t, J_t = _model(trial, centre if full else centre[active], d, True)
        w_a = wts if full else wts[active]
        r_t = w_a * ((z if full else z[active]) - f_t)
        cost_t = np.einsum("np,np->n", r_t, r_t, dtype=np.float64)
        better = np.isfinite(cost_t) & (cost_t < cost[active])
        idx = active[better]
        theta[idx], r[idx], cost[idx] = trial[better], r_t[better], cost_t[better]
        J_t *= w_a[:, None, :]
        if full and better.all():
            J = J_t
        else:
            J[idx] = J_t[better]
        lam[active] = np.where(better, lam[active] / 3, lam[active] * 4)
        moving = (np.max(np.abs(step[:, :2]), axis=1) > tol) & (lam[active] < 1e6)
        active = active[moving]
        if not len(active):
            break
    return theta, cost


def _fit_all(img: NDArray[np.float64], start: NDArray[np.float64], half: NDArray[np.int64]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Fit the junction model to the corners ``start`` (n, 2), each over its disc of half size
    ``half`` (n,), all in one batch (the discs padded to the largest, with zero weight); corners whose
    fit ends more than ``RECENTRE_PX`` from their window's centre pixel are fitted again in a window
    re-centred on them."""
    h, w = img.shape
    d = _window_offsets(int(half.max()))
    wts = (np.sum(d * d, axis=1)[None, :] <= (half[:, None] + 0.5) ** 2).astype(np.float32)     # (n, p)
    n_px = wts.sum(axis=1)

    def window(centre: NDArray) -> NDArray:
        """(n, p) float32 pixel values of the windows around ``centre`` (n, 2)."""
        q = (centre[:, None, :] + d[None, :, :]).astype(np.intp)                 # (n, p, 2)
        np.clip(q, 0, [w - 1, h - 1], out=q)
        return img[q[..., 1], q[..., 0]].astype(np.float32)

    centre = np.rint(start)
    z = window(centre)
    t1, t2, A = _start_angles(img, start, 0.6 * half)
    m0 = np.sum(wts * z, axis=1, dtype=np.float64) / n_px
    theta0 = np.c_[start, t1, t2, np.ones(len(start)), m0, A, np.zeros((len(start), 2))]
    # coarse to fine: the first iterations, which move the corner, the edges and the blur most, on a
    # quarter of the pixels (even dx and dy); then all pixels from there
    sub = np.flatnonzero((d[:, 0] % 2 == 0) & (d[:, 1] % 2 == 0))
    theta0, _ = _levenberg_marquardt(theta0, centre, d[sub], z[:, sub], wts[:, sub], _COARSE_TOL)
    theta, cost = _levenberg_marquardt(theta0, centre, d, z, wts, _STEP_TOL)
    c = theta[:, :2]
    again = np.flatnonzero(np.all(np.isfinite(c), axis=1) & (np.max(np.abs(c - centre), axis=1) > RECENTRE_PX))
    if len(again):
        moved = np.rint(c[again]) - centre[again]   # the gradient terms are relative to the window centre
        t = theta[again].copy()
        t[:, 5] += t[:, 7] * moved[:, 0] + t[:, 8] * moved[:, 1]
        centre[again] += moved
        z2 = window(centre[again])
        z[again] = z2
        theta[again], cost[again] = _levenberg_marquardt(t, centre[again], d, z2, wts[again], _STEP_TOL)
    c = theta[:, :2].copy()
    rel_rms = np.sqrt(cost / n_px) / np.maximum(np.abs(theta[:, 6]), 1e-12)
    zin = np.where(wts > 0, z, np.nan)
    spread = np.nanmax(zin, axis=1) - np.nanmin(zin, axis=1)
    # a junction: its two-sided contrast 2|A| spans most of the window's grey levels, and fits them
    ok = np.all(np.isfinite(c), axis=1) & (theta[:, 4] < MAX_BLUR) & \
        (np.max(np.abs(c - start), axis=1) <= half) & (spread > 0) & \
        (2 * np.abs(theta[:, 6]) >= MIN_CONTRAST_SHARE * spread) & (rel_rms < MAX_REL_RMS)
    return c, rel_rms, ok


def fit_x_corners(img: NDArray, points: NDArray[np.float64], half: NDArray[np.int64]
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Corners ``points`` (n, 2) refined by the junction fit over half windows ``half`` (n,).

    ``img``: 2-D image (any real dtype; the fit is scale-free).  Returns ``(corners, rel_rms, ok)``:
    the refined corners (n, 2; the start where ``ok`` is False), each fit's RMS residual over its
    contrast (n,), and whether the fit converged inside its window to a junction (n,).  Points whose
    window leaves the image are not fitted (``ok`` False).
    """
    img = np.asarray(img, dtype=np.float64)
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    half = np.broadcast_to(np.asarray(half, dtype=np.int64), (len(pts),))
    out, rel, ok = pts.copy(), np.full(len(pts), np.inf), np.zeros(len(pts), bool)
    h, w = img.shape
    inside = np.all(np.isfinite(pts), axis=1) & (half >= MIN_HALF)
    inside[inside] &= (pts[inside, 0] - half[inside] - 1 >= 0) & (pts[inside, 1] - half[inside] - 1 >= 0) & \
        (pts[inside, 0] + half[inside] + 1 <= w - 1) & (pts[inside, 1] + half[inside] + 1 <= h - 1)
    # a batch per band of window sizes, so that a small window is not padded to the largest one
    band = np.searchsorted(_WINDOW_BANDS, half)
    for b in np.unique(band[inside]):
        sel = np.flatnonzero(inside & (band == b))
        c, r, good = _fit_all(img, pts[sel], half[sel])
        out[sel[good]] = c[good]
        rel[sel] = r
        ok[sel] = good
    return out, rel, ok
