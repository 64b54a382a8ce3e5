"""Correct circle centres for the perspective bias of the ellipse centre (Heikkilä 2000).

A circle of the target plane projects to an ellipse whose centre is *not* the projection of the
circle's centre (Heikkilä, "Geometric camera calibration using circular control points", IEEE
PAMI 22(10):1066-1077, 2000, section 3). The error grows with the circle's radius and the tilt
of the target; it is systematic, so calibration does not average it away.

Given the (biased) measured centres ``m_i`` of circles with known target centres ``X_i``:

1. fit the homography ``H`` (target plane -> image) to ``(X_i, m_i)`` (normalised DLT);
2. estimate each circle's radius on the target from its image area ``A_i``:
   ``R_i = sqrt(A_i / (pi * |det J_H(X_i)|))`` (``J_H`` the Jacobian of ``H``), so that no circle
   size needs to be declared (the large origin dot of a grid gets its own radius);
3. map the circle ``(X_i, R_i)`` as a conic, ``C' = H^-T C H^-1`` (Hartley & Zisserman, Multiple
   View Geometry, 2nd ed., result 2.13), take the centre of ``C'`` and the bias
   ``b_i = centre(C') - H(X_i)``;
4. corrected centre = ``m_i - b_i``; refit ``H`` and repeat (twice is plenty: the bias is a small,
   smooth function of ``H``).

This is a first-order correction: the local perspective is taken from one homography, so lens
distortion's own (tiny, for dots a few pixels across) contribution to the bias is ignored.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal.geometry import homography_dlt

ITERATIONS = 2


def apply_homography(H: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, 2) points mapped by a 3x3 homography."""
    p = np.asarray(xy, dtype=float) @ H[:, :2].T + H[:, 2]
    return p[:, :2] / p[:, 2:3]


def homography_jacobian_det(H: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n,) determinant of the 2x2 Jacobian of ``x -> H x`` at each point (sign = handedness)."""
    p = np.asarray(xy, dtype=float) @ H[:, :2].T + H[:, 2]
    w = p[:, 2]
    J = (H[None, :2, :2] * w[:, None, None] - p[:, :2, None] * H[None, 2, None, :2]) / (w ** 2)[:, None, None]
    return np.linalg.det(J)


def ellipse_centre_bias(H: NDArray[np.float64], centres_xy: NDArray[np.float64],
                        radii: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, 2) image-ellipse centre minus projected circle centre, for circles (centre, radius) of the plane."""
    a, b = np.asarray(centres_xy, dtype=float).T
    r = np.asarray(radii, dtype=float)
    n = len(a)
    C = np.zeros((n, 3, 3))
    C[:, 0, 0] = C[:, 1, 1] = 1.0
    C[:, 0, 2] = C[:, 2, 0] = -a
    C[:, 1, 2] = C[:, 2, 1] = -b
    C[:, 2, 2] = a * a + b * b - r * r
    Hi = np.linalg.inv(H)
    Ci = Hi.T[None] @ C @ Hi[None]
    # centre of the conic [[A B D] [B C E] [D E F]]: [[A B] [B C]] u = -[D E]
    centre = np.linalg.solve(Ci[:, :2, :2], -Ci[:, :2, 2:3])[:, :, 0]
    return centre - apply_homography(H, np.c_[a, b])


def correct_projection_bias(measured: NDArray[np.float64], areas: NDArray[np.float64],
                            object_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """Measured ellipse centres (n, 2) corrected to projected circle centres (module docstring).

    ``areas``: blob areas in px (NaN where unknown: those points get the bias of their
    neighbours' median radius); ``object_xy``: (n, 2) circle centres on the target. Needs n >= 4
    points not on a line; returns the input unchanged otherwise.
    """
    m = np.asarray(measured, dtype=float).reshape(-1, 2)
    X = np.asarray(object_xy, dtype=float).reshape(-1, 2)
    A = np.asarray(areas, dtype=float).reshape(-1)
    if len(m) < 4 or not np.any(np.isfinite(A)):
        return m.copy()
    corrected = m.copy()
    for _ in range(ITERATIONS):
        H = homography_dlt(X, corrected)
        if not np.all(np.isfinite(H)):
            return m.copy()
        det = np.abs(homography_jacobian_det(H, X))
        R = np.sqrt(A / (np.pi * det))
        R = np.where(np.isfinite(R), R, np.nanmedian(R))
        bias = ellipse_centre_bias(H, X, R)
        if not np.all(np.isfinite(bias)):
            return m.copy()
        corrected = m - bias
    return corrected
