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
parameters are fitted to the pixels of a circular window by Levenberg-Marquardt, all corners of a
window size at once (batched 9x9 normal equations), and the window is re-centred once on the result.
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
_STEP_TOL = 1e-4      # px: a corner whose LM step moves it less has converged
_RING_SAMPLES = 32
_SQRT2 = np.sqrt(2.0)
_SQRT2_PI = np.sqrt(2.0 / np.pi)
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


def _start_angles(img: NDArray[np.float64], c: NDArray[np.float64], radius: float
                  ) -> tuple[NDArray, NDArray, NDArray]:
    """Edge angles t1, t1 + 90 deg and contrast A from the ring profile's second harmonic; (n,) each."""
    phi = 2 * np.pi * np.arange(_RING_SAMPLES) / _RING_SAMPLES
    x = c[:, 0:1] + radius * np.cos(phi)
    y = c[:, 1:2] + radius * np.sin(phi)
    f = map_coordinates(img, [y.ravel(), x.ravel()], order=1, mode="nearest").reshape(x.shape)
    a2 = np.sum((f - f.mean(axis=1, keepdims=True)) * np.exp(-2j * phi), axis=1)
    psi = -np.angle(a2)
    b = 2 * np.abs(a2) / _RING_SAMPLES
    t1 = 0.5 * (psi + np.pi / 2)
    return t1, t1 + np.pi / 2, np.pi / 4 * b


def _model(theta: NDArray, q: NDArray, d: NDArray, jac: bool):
    """Model values (n, p) and, when ``jac``, the Jacobian (n, p, 9) at parameters ``theta`` (n, 9).

    ``q`` (n, p, 2): pixel coordinates; ``d`` (p, 2): their offsets from the window centre.
    """
    cx, cy, t1, t2, s, m, A, gx, gy = (theta[:, k:k + 1] for k in range(_N_PARAMS))
    qx, qy = q[..., 0] - cx, q[..., 1] - cy
    s1, c1, s2, c2 = np.sin(t1), np.cos(t1), np.sin(t2), np.cos(t2)
    d1 = -s1 * qx + c1 * qy
    d2 = -s2 * qx + c2 * qy
    e1, e2 = erf(d1 / (_SQRT2 * s)), erf(d2 / (_SQRT2 * s))
    f = m + gx * d[:, 0] + gy * d[:, 1] + A * e1 * e2
    if not jac:
        return f, None
    g1 = _SQRT2_PI / s * np.exp(-0.5 * (d1 / s) ** 2)     # d erf(d / (sqrt2 s)) / d d
    g2 = _SQRT2_PI / s * np.exp(-0.5 * (d2 / s) ** 2)
    a1, a2 = A * g1 * e2, A * e1 * g2                        # df / d d1, df / d d2
    J = np.empty(f.shape + (_N_PARAMS,))
    J[..., 0] = a1 * s1 + a2 * s2                            # d d_k / d cx = sin t_k
    J[..., 1] = -a1 * c1 - a2 * c2
    J[..., 2] = a1 * (-c1 * qx - s1 * qy)
    J[..., 3] = a2 * (-c2 * qx - s2 * qy)
    J[..., 4] = -(a1 * d1 + a2 * d2) / s                     # d erf(d/(sqrt2 s)) / ds = -(d/s) g
    J[..., 5] = 1.0
    J[..., 6] = e1 * e2
    J[..., 7] = d[:, 0]
    J[..., 8] = d[:, 1]
    return f, J


def _levenberg_marquardt(theta: NDArray, q: NDArray, d: NDArray, z: NDArray) -> tuple[NDArray, NDArray]:
    """Batched LM on the corners' own 9x9 problems; a corner leaves the batch when its step stops
    moving the corner by more than ``_STEP_TOL`` px.  Returns the parameters and final costs (n,)."""
    theta = theta.copy()
    f, J = _model(theta, q, d, True)
    r = z - f
    cost = np.einsum("np,np->n", r, r)
    lam = np.full(len(theta), 1e-3)
    active = np.arange(len(theta))
    eye = np.eye(_N_PARAMS)
    for _ in range(_ITERATIONS):
        Ja, ra = J[active] if len(active) < len(theta) else J, r[active]
        JtJ = np.matmul(Ja.transpose(0, 2, 1), Ja)
        g = np.matmul(Ja.transpose(0, 2, 1), ra[..., None])
        diag = np.einsum("nii->ni", JtJ)
        Ad = JtJ + (lam[active, None] * (diag + 1e-12))[:, :, None] * eye
        try:
            step = np.linalg.solve(Ad, g)[..., 0]
        except np.linalg.LinAlgError:      # a degenerate window (flat patch): least squares, corner by corner
            step = np.stack([np.linalg.lstsq(a_, b_, rcond=None)[0][:, 0] for a_, b_ in zip(Ad, g)])
        trial = theta[active] + step
        trial[:, 4] = np.abs(trial[:, 4]) + 1e-3          # the blur stays positive
        f_t, J_t = _model(trial, q[active], d, True)
        r_t = z[active] - f_t
        cost_t = np.einsum("np,np->n", r_t, r_t)
        better = np.isfinite(cost_t) & (cost_t < cost[active])
        idx = active[better]
        theta[idx], J[idx], r[idx], cost[idx] = trial[better], J_t[better], r_t[better], cost_t[better]
        lam[active] = np.where(better, lam[active] / 3, lam[active] * 4)
        moving = (np.max(np.abs(step[:, :2]), axis=1) > _STEP_TOL) & (lam[active] < 1e6)
        active = active[moving]
        if not len(active):
            break
    return theta, cost


def _fit_group(img: NDArray[np.float64], start: NDArray[np.float64], half: int
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Fit the junction model to the corners ``start`` (n, 2) sharing the half window ``half``;
    corners whose fit ends more than half a pixel from their window's centre pixel are fitted
    again in a window re-centred there."""
    h, w = img.shape
    d = _window_offsets(half)

    def window(centre: NDArray) -> tuple[NDArray, NDArray]:
        q = centre[:, None, :] + d[None, :, :]                                   # (n, p, 2)
        qi = np.clip(q, 0, [w - 1, h - 1]).astype(np.intp)
        return q, img[qi[..., 1], qi[..., 0]]

    centre = np.rint(start)
    q, z = window(centre)
    t1, t2, A = _start_angles(img, start, 0.6 * half)
    theta0 = np.c_[start, t1, t2, np.ones(len(start)), z.mean(axis=1), A, np.zeros((len(start), 2))]
    theta, cost = _levenberg_marquardt(theta0, q, d, z)
    c = theta[:, :2]
    again = np.flatnonzero(np.all(np.isfinite(c), axis=1) & np.any(np.rint(c) != centre, axis=1))
    if len(again):
        moved = np.rint(c[again]) - centre[again]   # the gradient terms are relative to the window centre
        t = theta[again].copy()
        t[:, 5] += t[:, 7] * moved[:, 0] + t[:, 8] * moved[:, 1]
        q2, z2 = window(centre[again] + moved)
        theta[again], cost[again] = _levenberg_marquardt(t, q2, d, z2)
    c = theta[:, :2].copy()
    rel_rms = np.sqrt(cost / len(d)) / np.maximum(np.abs(theta[:, 6]), 1e-12)
    spread = np.ptp(z, axis=1)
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
    for size in np.unique(half[inside]):
        sel = np.flatnonzero(inside & (half == size))
        c, r, good = _fit_group(img, pts[sel], int(size))
        out[sel[good]] = c[good]
        rel[sel] = r
        ok[sel] = good
    return out, rel, ok
