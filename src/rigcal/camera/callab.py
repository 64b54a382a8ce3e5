"""The CalLab polynomial distortion of normalised coordinates, its Jacobians and its inverse.

Model (DESIGN section 3; Weng, Cohen & Herniou, PAMI 1992; Heikkila & Silven, CVPR 1997).  For a point
``p = (X, Y, Z)`` in the camera frame (x right, y down, z forward) the normalised coordinates are
``x = X/Z, y = Y/Z`` with ``r^2 = x^2 + y^2``, and the distorted coordinates are::

    x_d = x + x * (k1 r^2 + k2 r^4 + k3 r^6) + g * (2 p1 x y + p2 (r^2 + 2 x^2)) + s1 r^2 + s2 r^4
    y_d = y + y * (k1 r^2 + k2 r^4 + k3 r^6) + g * (p1 (r^2 + 2 y^2) + 2 p2 x y) + s3 r^2 + s4 r^4
    g   = 1 + p3 r^2

and the pixel is ``u = fx x_d + skew y_d + cx``, ``v = fy y_d + cy`` with (0, 0) the centre of the
upper-left pixel.  k1..k3, p1, p2, s1..s4 are OpenCV's coefficients of the same names; p3 (4th order
decentering) has no OpenCV counterpart.

Each distortion *term* switches on a group of parameters:

============  =========
term          params
============  =========
radial3       k1
radial5       k2
radial7       k3
decentering2  p1, p2
decentering4  p3
thinprism2    s1, s3
thinprism4    s2, s4
============  =========

Every Jacobian function is named ``dx_<function>`` and sits beside the function it differentiates.
Array arguments are shape-checked at the boundary (:func:`rigcal.geometry.check_shape`, O(1)).  The
lens object :data:`CALLAB` (:mod:`rigcal.camera.lens`) puts this distortion behind the interface every
lens model of :mod:`rigcal.camera` shares.

>>> distort([[0.1, -0.05]], {"k1": -0.1}).round(6)
array([[ 0.099875, -0.049938]])
>>> undistort(distort([[0.1, -0.05]], {"k1": -0.1}), {"k1": -0.1})[0].round(12)
array([[ 0.1 , -0.05]])
"""

from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.camera.inversion import newton_invert_2d
from rigcal.errors import InputError
from rigcal.geometry import check_shape

Array = NDArray[np.float64]

DISTORTION_TERMS: dict[str, tuple[str, ...]] = {
    "radial3": ("k1",),
    "radial5": ("k2",),
    "radial7": ("k3",),
    "decentering2": ("p1", "p2"),
    "decentering4": ("p3",),
    "thinprism2": ("s1", "s3"),
    "thinprism4": ("s2", "s4"),
}
#: all distortion coefficients in their canonical order
DISTORTION_PARAMS: tuple[str, ...] = ("k1", "k2", "k3", "p1", "p2", "p3", "s1", "s2", "s3", "s4")
DEFAULT_TERMS: tuple[str, ...] = ("radial3", "radial5")


def check_terms(terms: Iterable[str]) -> tuple[str, ...]:
    """Validate distortion term names and return them in canonical order (duplicates removed).

    ``decentering4`` scales the decentering term, so it requires ``decentering2``.
    """
    terms = [t.strip() for t in terms if t.strip()]
    unknown = [t for t in terms if t not in DISTORTION_TERMS]
    if unknown:
        raise InputError(f"unknown distortion term(s) {', '.join(unknown)}; "
                         f"known: {', '.join(DISTORTION_TERMS)}")
    if "decentering4" in terms and "decentering2" not in terms:
        raise InputError("decentering4 multiplies the decentering2 term: enable decentering2 too")
    return tuple(t for t in DISTORTION_TERMS if t in terms)


def params_of_terms(terms: Iterable[str]) -> tuple[str, ...]:
    """Distortion coefficient names switched on by ``terms``, in canonical order."""
    on = {p for t in check_terms(terms) for p in DISTORTION_TERMS[t]}
    return tuple(p for p in DISTORTION_PARAMS if p in on)



def distort(xy: ArrayLike, coeffs: Mapping[str, float]) -> Array:
    """Distorted normalised coordinates ``(..., 2)`` of undistorted ones ``xy`` (..., 2) (module docstring model).

    ``coeffs`` maps coefficient names (:data:`DISTORTION_PARAMS`) to values; absent ones are zero.

    >>> distort([[0.1, 0.2]], {"k1": -0.2})            # (1 + k1 r^2) (x, y), r^2 = 0.05
    array([[0.099, 0.198]])
    """
    xy = check_shape(xy, (2,), "xy", "distort")
    return dx_distort(xy, coeffs, jacobians=False)[0]


def _distortion_components(x: Array, y: Array, c: Mapping[str, float], params: tuple[str, ...],
                           jacobians: bool) -> tuple:
    """Core of :func:`dx_distort` on component arrays; skips the term groups that are absent.

    A group is computed when any of its coefficients is a key of ``c`` or is named in ``params``
    (coefficients absent from both are zero).  Returns ``(xd, yd, j00, j01, j10, j11, Jc)`` with
    ``Jc`` a list of ``(d xd/d c, d yd/d c)`` pairs in the order of ``params`` (None without Jacobians).
    """
    on = set(c) | set(params)
    get = lambda k: float(c.get(k, 0.0))  # noqa: E731
    xx, yy = x * x, y * y
    xy2 = 2.0 * x * y
    r2 = xx + yy
    xd, yd = x.copy(), y.copy()
    j00 = np.ones_like(x) if jacobians else None
    j11 = np.ones_like(x) if jacobians else None
    j01 = np.zeros_like(x) if jacobians else None
    j10 = np.zeros_like(x) if jacobians else None
    need_r4 = bool(on & {"k2", "k3", "s2", "s4"})
    r4 = r2 * r2 if need_r4 else None
    cols: dict[str, tuple] = {}
    if on & {"k1", "k2", "k3"}:
        k1, k2, k3 = get("k1"), get("k2"), get("k3")
        radial = k1 * r2
        drad = np.full_like(x, k1)                            # d radial / d r2
        if "k2" in on:
            radial = radial + k2 * r4
            drad = drad + 2 * k2 * r2
        if "k3" in on:
            r6 = r4 * r2
            radial = radial + k3 * r6
            drad = drad + 3 * k3 * r4
        xd += x * radial
        yd += y * radial
        if jacobians:
            j00 += radial + 2 * xx * drad
            j11 += radial + 2 * yy * drad
            cross = xy2 * drad
            j01 += cross
            j10 += cross
            cols["k1"] = (x * r2, y * r2)
            if "k2" in on:
                cols["k2"] = (x * r4, y * r4)
            if "k3" in on:
                cols["k3"] = (x * r6, y * r6)
    if on & {"p1", "p2", "p3"}:
        p1, p2, p3 = get("p1"), get("p2"), get("p3")
        tx, ty = r2 + 2 * xx, r2 + 2 * yy
        dec_x = p1 * xy2 + p2 * tx
        dec_y = p1 * ty + p2 * xy2
        g = 1.0 + p3 * r2
        xd += g * dec_x
        yd += g * dec_y
        if jacobians:
            m = 2 * p1 * x + 2 * p2 * y
            j00 += g * (2 * p1 * y + 6 * p2 * x) + 2 * p3 * x * dec_x
            j01 += g * m + 2 * p3 * y * dec_x
            j10 += g * m + 2 * p3 * x * dec_y
            j11 += g * (6 * p1 * y + 2 * p2 * x) + 2 * p3 * y * dec_y
            cols["p1"] = (g * xy2, g * ty)
            cols["p2"] = (g * tx, g * xy2)
            cols["p3"] = (r2 * dec_x, r2 * dec_y)
    if on & {"s1", "s2", "s3", "s4"}:
        s1, s2, s3, s4 = get("s1"), get("s2"), get("s3"), get("s4")
        xd += s1 * r2 + (s2 * r4 if need_r4 else 0.0)
        yd += s3 * r2 + (s4 * r4 if need_r4 else 0.0)
        if jacobians:
            dprx = s1 + 2 * s2 * r2
            dpry = s3 + 2 * s4 * r2
            j00 += 2 * x * dprx
            j01 += 2 * y * dprx
            j10 += 2 * x * dpry
            j11 += 2 * y * dpry
            zero = np.zeros_like(x)
            cols["s1"] = (r2, zero)
            cols["s3"] = (zero, r2)
            if need_r4:
                cols["s2"] = (r4, zero)
                cols["s4"] = (zero, r4)
    if not jacobians:
        return xd, yd, None, None, None, None, None
    zero = np.zeros_like(x)
    Jc = []
    for name in params:
        if name not in DISTORTION_PARAMS:
            raise InputError(f"unknown distortion coefficient {name!r}")
        Jc.append(cols.get(name, (zero, zero)))
    return xd, yd, j00, j01, j10, j11, Jc


def dx_distort(xy: ArrayLike, coeffs: Mapping[str, float], jacobians: bool = True,
               params: Iterable[str] = DISTORTION_PARAMS) -> tuple[Array, Array | None, Array | None]:
    """Distortion and its Jacobians.

    Returns ``(xy_d, J_xy, J_c)``: ``xy_d`` (..., 2); ``J_xy = d xy_d / d xy`` (..., 2, 2);
    ``J_c = d xy_d / d c`` (..., 2, len(params)) for the coefficients named in ``params`` (default:
    all of :data:`DISTORTION_PARAMS`, in that order).

    >>> xy_d, J_xy, J_c = dx_distort([0.1, 0.2], {"k1": -0.2}, params=("k1",))
    >>> J_xy.shape, J_c.round(6).tolist()                 # d xy_d / d k1 = r^2 (x, y)
    ((2, 2), [[0.005], [0.01]])
    """
    xy = check_shape(xy, (2,), "xy", "dx_distort")
    params = tuple(params)
    xd, yd, j00, j01, j10, j11, Jc = _distortion_components(xy[..., 0], xy[..., 1], coeffs, params,
                                                            jacobians)
    out = np.stack([xd, yd], axis=-1)
    if not jacobians:
        return out, None, None
    J_xy = np.stack([np.stack([j00, j01], -1), np.stack([j10, j11], -1)], -2)
    J_c = np.zeros(xy.shape[:-1] + (2, len(params)))
    for j, (cx_, cy_) in enumerate(Jc):
        J_c[..., 0, j] = cx_
        J_c[..., 1, j] = cy_
    return out, J_xy, J_c


def radial_fold_radius(coeffs: Mapping[str, float]) -> float:
    """Smallest undistorted radius where the radial map ``r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` stops growing.

    The smallest positive root s = r^2 of ``1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3`` (inf when there is
    none): beyond it the radial distortion folds back, and a distorted point has more than one (or a
    spurious) undistorted solution.
    """
    k1, k2, k3 = (float(coeffs.get(k, 0.0)) for k in ("k1", "k2", "k3"))
    roots = np.roots(np.trim_zeros([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0], "f"))
    s = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and r.real > 0]
    return float(np.sqrt(min(s))) if s else float("inf")


#: points per chunk of :func:`undistort`
UNDISTORT_CHUNK = 16384


def radial_slope_radius(coeffs: Mapping[str, float], slope: float) -> float:
    """Smallest undistorted radius where the slope of the radial map ``d r_d / d r`` falls to ``slope``
    (``1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 = slope``, s = r^2; inf when it never does).  ``slope = 0`` is
    :func:`radial_fold_radius`."""
    k1, k2, k3 = (float(coeffs.get(k, 0.0)) for k in ("k1", "k2", "k3"))
    coeffs_s = np.trim_zeros([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0 - slope], "f")
    if len(coeffs_s) < 2:
        return float("inf")
    roots = np.roots(coeffs_s)
    s = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and r.real > 0]
    return float(np.sqrt(min(s))) if s else float("inf")


def undistort(xy_d: ArrayLike, coeffs: Mapping[str, float], max_iterations: int = 50,
              tol: float = 1e-26) -> tuple[Array, Array]:
    """Invert :func:`distort` by Newton's method on all points at once.

    Returns ``(xy, converged)``; ``converged`` (...,) is False where the squared residual stayed above
    ``1e6 * tol`` (default: 1e-10 in x, y, about 1e-7 px), e.g. far outside the region where the
    polynomial is invertible, and where Newton landed beyond the fold of the distortion
    (:func:`radial_fold_radius`, or a Jacobian of :func:`distort` with a non-positive determinant: a
    spurious solution on the far branch, as with strong barrel distortion and k2 > 0); those points
    are returned as NaN rather than as a silently wrong value.  ``xy_d`` is (..., 2); ``xy`` (..., 2),
    ``converged`` (...,).

    >>> xy, ok = undistort(distort([[0.1, 0.2]], {"k1": -0.2}), {"k1": -0.2})
    >>> xy.round(12), ok
    (array([[0.1, 0.2]]), array([ True]))
    """
    xy_d = check_shape(xy_d, (2,), "xy_d", "undistort")
    shape = xy_d.shape[:-1]
    flat = xy_d.reshape(-1, 2)
    if flat.shape[0] > UNDISTORT_CHUNK:
        # chunks whose temporaries stay in the CPU cache: 2-3x faster on large batches, same values
        parts = [undistort(flat[a:a + UNDISTORT_CHUNK], coeffs, max_iterations, tol)
                 for a in range(0, flat.shape[0], UNDISTORT_CHUNK)]
        return (np.concatenate([p[0] for p in parts]).reshape(shape + (2,)),
                np.concatenate([p[1] for p in parts]).reshape(shape))
    # Newton on the points still above the tolerance only (most converge in 3 or 4 steps); NaN where it
    # fails or lands on a fold, and beyond the radial fold (the far branch)
    x, y = newton_invert_2d(lambda a, b: _distortion_components(a, b, coeffs, (), True)[:6],
                            xy_d[..., 0].ravel(), xy_d[..., 1].ravel(), max_iterations, tol)
    with np.errstate(invalid="ignore"):
        conv = np.isfinite(x) & np.isfinite(y) & (x * x + y * y < radial_fold_radius(coeffs) ** 2)
    x[~conv] = np.nan
    y[~conv] = np.nan
    return np.stack([x, y], axis=-1).reshape(shape + (2,)), conv.reshape(shape)
