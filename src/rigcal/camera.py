"""Camera models: pinhole intrinsics with the CalLab distortion terms, projection with Jacobians.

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
Array arguments are shape-checked at the boundary (:func:`rigcal.geometry.check_shape`, O(1)): a wrong
shape raises :class:`rigcal.errors.InputError` (a ``ValueError``) naming the function and what it got.
This module imports only :mod:`rigcal.geometry` and :mod:`rigcal.errors` of rigcal (numpy; OpenCV only
to resample images).

>>> cam = CameraModel(640, 480, fx=500.0, fy=500.0, cx=319.5, cy=239.5, terms=("radial3",),
...                   distortion={"k1": -0.1})
>>> uv = cam.project([[0.1, -0.05, 1.0], [0.0, 0.0, 2.0]])
>>> uv.round(3)
array([[369.438, 214.531],
       [319.5  , 239.5  ]])
>>> np.allclose(cam.project(cam.unproject(uv)), uv)
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.errors import InputError, shown
from rigcal.geometry import check_shape
from rigcal.inverse_model import DEFAULT_TOL_PX, InverseModel, fit_inverse_model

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
#: the linear (pinhole) intrinsics in their canonical order
PINHOLE_PARAMS: tuple[str, ...] = ("fx", "fy", "cx", "cy", "skew")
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


# --------------------------------------------------------------------------------------------
# regular grids of pixels over an image
# --------------------------------------------------------------------------------------------

#: the two spans of :func:`pixel_grid`: first to last pixel centre, or the whole image to its edges
GRID_EXTENTS = ("centres", "edges")


def pixel_grid(image_size: tuple[int, int], grid: tuple[int, int], extent: str = "centres"
               ) -> tuple[Array, Array, Array]:
    """A regular ``nu x nv`` grid of pixel positions over an image of ``image_size = (width, height)``.

    ``grid = (nu, nv)`` (each >= 2) samples along u and v.  ``extent="centres"`` spans the first to
    the last pixel centre, ``u`` in ``[0, width - 1]``; ``extent="edges"`` the whole image,
    ``[-0.5, width - 0.5]`` (pixel (0, 0) is the centre of the upper-left pixel).  Returns
    ``(u (nu,), v (nv,), uv (nv, nu, 2))`` with ``uv[j, i] = (u[i], v[j])``: row by row from the
    top, so ``uv.reshape(-1, 2)`` runs along u first.

    >>> u, v, uv = pixel_grid((640, 480), (3, 2))
    >>> u, v
    (array([  0. , 319.5, 639. ]), array([  0., 479.]))
    >>> uv.shape, uv[1, 2].tolist()
    ((2, 3, 2), [639.0, 479.0])
    >>> pixel_grid((640, 480), (2, 2), extent="edges")[0].tolist()
    [-0.5, 639.5]
    """
    nu, nv = int(grid[0]), int(grid[1])
    if nu < 2 or nv < 2:
        raise InputError(f"the grid needs at least 2 x 2 points, got {nu}x{nv}")
    if extent not in GRID_EXTENTS:
        raise InputError(f"extent must be one of {', '.join(GRID_EXTENTS)}, got {extent!r}")
    w, h = float(image_size[0]), float(image_size[1])
    lo, hi_w, hi_h = (0.0, w - 1.0, h - 1.0) if extent == "centres" else (-0.5, w - 0.5, h - 0.5)
    u = np.linspace(lo, hi_w, nu)
    v = np.linspace(lo, hi_h, nv)
    uu, vv = np.meshgrid(u, v)
    return u, v, np.stack([uu, vv], axis=-1)


def grid_shape(image_size: tuple[int, int], n_long: int) -> tuple[int, int]:
    """``(nu, nv)``: ``n_long`` samples along the image's longer side and the other in proportion (>= 2).

    >>> grid_shape((640, 480), 65), grid_shape((480, 640), 65)
    ((65, 49), (49, 65))
    """
    w, h = int(image_size[0]), int(image_size[1])
    n_long = int(n_long)
    if w >= h:
        return n_long, max(2, int(round(n_long * h / w)))
    return max(2, int(round(n_long * w / h))), n_long


# --------------------------------------------------------------------------------------------
# distortion of normalised coordinates
# --------------------------------------------------------------------------------------------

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
    tx, ty = xy_d[..., 0].ravel(), xy_d[..., 1].ravel()
    x, y = tx.copy(), ty.copy()
    # Newton on the points still above the tolerance only (most converge in 3 or 4 steps); the 2x2
    # Jacobian of the distortion solved in closed form, on component arrays
    active = np.arange(x.size)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for _ in range(max_iterations):
            xa, ya = x[active], y[active]
            fx, fy, j00, j01, j10, j11, _ = _distortion_components(xa, ya, coeffs, (), True)
            ex, ey = fx - tx[active], fy - ty[active]
            todo = ~(ex * ex + ey * ey < tol)
            if not todo.any():
                break
            det = j00 * j11 - j01 * j10
            x[active] = np.where(todo, xa - (j11 * ex - j01 * ey) / det, xa)
            y[active] = np.where(todo, ya - (j00 * ey - j10 * ex) / det, ya)
            active = active[todo]
        fx, fy, j00, j01, j10, j11, _ = _distortion_components(x, y, coeffs, (), True)
        conv = (fx - tx) ** 2 + (fy - ty) ** 2 < 1e6 * tol
        conv &= np.isfinite(x) & np.isfinite(y)
        conv &= j00 * j11 - j01 * j10 > 0           # on the invertible branch, before the fold
        conv &= x * x + y * y < radial_fold_radius(coeffs) ** 2
    x[~conv] = np.nan
    y[~conv] = np.nan
    return np.stack([x, y], axis=-1).reshape(shape + (2,)), conv.reshape(shape)


# --------------------------------------------------------------------------------------------
# the camera model object
# --------------------------------------------------------------------------------------------

MAX_IMAGE_SIDE = 100_000   # px: larger than any sensor; a bigger value is a typo or a hostile file
#: the inverse model covers the image up to the radius where the radial map's slope falls to this
INVERSE_MIN_SLOPE = 0.25


def check_camera(camera: "CameraModel", where: str = "camera") -> "CameraModel":
    """Return ``camera`` after checking it can be a camera: image size whole numbers in
    1..100000 px, focal lengths finite and positive, principal point, skew and every distortion
    coefficient finite.  The one validator every reader uses (rigcal JSON, OpenCV, mrcal, Kalibr,
    ROS, .par, Bouguet); ``where`` starts the message (``"camera left"``).

    >>> check_camera(CameraModel(width=640, height=480, fx=-5.0, fy=500.0, cx=320.0, cy=240.0))
    Traceback (most recent call last):
    ...
    rigcal.errors.InputError: camera: fx must be a finite positive number of pixels, got -5.0
    """
    for key in ("width", "height"):
        v = getattr(camera, key)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 < v <= MAX_IMAGE_SIDE:
            raise InputError(f"{where}: {key} must be a whole number of pixels in 1..{MAX_IMAGE_SIDE}, got {v!r}")
    for key in ("fx", "fy"):
        v = getattr(camera, key)
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{where}: {key} must be a finite positive number of pixels, got {v!r}")
    for key in ("cx", "cy", "skew"):
        if not math.isfinite(getattr(camera, key)):
            raise InputError(f"{where}: {key} must be finite, got {getattr(camera, key)!r}")
    bad = [k for k, v in camera.distortion.items() if not math.isfinite(v)]
    if bad:
        raise InputError(f"{where}: distortion coefficient {bad[0]} must be finite, got {camera.distortion[bad[0]]!r}")
    return camera


@dataclass
class CameraModel:
    """Intrinsics of one camera: pinhole ``fx, fy, cx, cy, skew`` and the distortion ``terms``.

    ``distortion`` maps coefficient names (see :data:`DISTORTION_PARAMS`) to values; coefficients
    not switched on by ``terms`` are zero.  ``width``/``height`` are the image size in pixels.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0
    terms: tuple[str, ...] = DEFAULT_TERMS
    distortion: dict[str, float] = field(default_factory=dict)
    name: str = "cam0"
    #: the fitted inverse model (:meth:`fit_inverse_model`), or None
    inverse: InverseModel | None = None

    def __post_init__(self) -> None:
        self.terms = check_terms(self.terms)
        extra = set(self.distortion) - set(params_of_terms(self.terms))
        nonzero = [p for p in extra if self.distortion[p] != 0.0]
        if nonzero:
            raise InputError(f"distortion coefficient(s) {nonzero} given but their term is not enabled")
        self.distortion = {p: float(self.distortion.get(p, 0.0)) for p in params_of_terms(self.terms)}

    # ----- parameter vector -----
    @property
    def param_names(self) -> tuple[str, ...]:
        """Names of the parameter vector: the pinhole parameters then the enabled coefficients."""
        return PINHOLE_PARAMS + params_of_terms(self.terms)

    @property
    def params(self) -> Array:
        """Parameter vector in the order of :attr:`param_names`."""
        return np.array([self.fx, self.fy, self.cx, self.cy, self.skew]
                        + [self.distortion[p] for p in params_of_terms(self.terms)])

    def with_params(self, params: ArrayLike) -> "CameraModel":
        """A copy of this model with the parameter vector replaced."""
        params = np.asarray(params, dtype=float)
        names = self.param_names
        if params.shape != (len(names),):
            raise InputError(f"with_params: expected {len(names)} parameters, got shape {params.shape}")
        d = dict(zip(names, params.tolist()))
        # new parameters: an inverse model fitted to the old ones no longer applies
        return dataclasses.replace(self, fx=d["fx"], fy=d["fy"], cx=d["cx"], cy=d["cy"], skew=d["skew"],
                                   distortion={p: d[p] for p in params_of_terms(self.terms)}, inverse=None)

    @property
    def K(self) -> Array:
        """3x3 camera matrix ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def image_size(self) -> tuple[int, int]:
        return (self.width, self.height)

    # ----- projection -----
    def project(self, p_cam: ArrayLike) -> Array:
        """Pixels ``(..., 2)`` of points ``p_cam`` (..., 3) in the camera frame; points with Z <= 0 give NaN.

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=())
        >>> cam.project([[0.1, -0.1, 1.0], [1.0, 0.0, -1.0]])
        array([[369.5, 189.5],
               [  nan,   nan]])
        >>> cam.project(np.zeros((5, 2)))
        Traceback (most recent call last):
        ...
        rigcal.errors.InputError: project: points must have shape (..., 3), got (5, 2)
        """
        return self._dx_project(check_shape(p_cam, (3,), "points", "project"), jacobians=False)[0]

    def dx_project(self, p_cam: ArrayLike, jacobians: bool = True
                   ) -> tuple[Array, Array | None, Array | None]:
        """Projection of camera-frame points ``p_cam`` (..., 3) and its Jacobians.

        Returns ``(uv, J_p, J_theta)``: ``uv`` (..., 2); ``J_p = d uv / d p_cam`` (..., 2, 3);
        ``J_theta = d uv / d params`` (..., 2, P) in the order of :attr:`param_names`.
        With ``A = [[fx, skew], [0, fy]]``: ``J_p = A J_xy J_n`` where ``J_n = d (X/Z, Y/Z) / d p``, and
        the distortion columns of ``J_theta`` are ``A J_c``.  Points with Z <= 0 give NaN.
        ``jacobians=False`` returns ``(uv, None, None)``.

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=())
        >>> uv, J_p, J_theta = cam.dx_project([0.0, 0.0, 2.0])
        >>> J_p                                    # d u / d X = fx / Z
        array([[250.,   0.,  -0.],
               [  0., 250.,  -0.]])
        >>> J_theta.shape, cam.param_names
        ((2, 5), ('fx', 'fy', 'cx', 'cy', 'skew'))
        """
        return self._dx_project(check_shape(p_cam, (3,), "points", "dx_project"), jacobians)

    def project_components(self, X: Array, Y: Array, Z: Array, jacobians: bool = True) -> tuple:
        """:meth:`dx_project` on points given as component arrays ``X, Y, Z`` (one shape, any).

        Returns ``(u, v, J_p, J_theta)``: the pixel components; ``J_p = ((du/dX, du/dY, du/dZ),
        (dv/dX, dv/dY, dv/dZ))``; ``J_theta`` a list over :attr:`param_names` of ``(du/d theta,
        dv/d theta)`` pairs, where a derivative that is the same for every point (0 or 1) is a float.
        Without ``jacobians``, ``J_p`` and ``J_theta`` are None.  Component arrays keep every derivative
        contiguous, for callers that lay the Jacobians out their own way (the bundle adjustment's
        view-padded normal equations); points with Z <= 0 give NaN.
        """
        inv_z = 1.0 / np.where(Z <= 0, np.nan, Z)
        x = X * inv_z
        y = Y * inv_z
        dist_params = params_of_terms(self.terms)
        xd, yd, j00, j01, j10, j11, Jc = _distortion_components(x, y, self.distortion, dist_params, jacobians)
        fx, fy, sk = self.fx, self.fy, self.skew
        u = fx * xd + sk * yd + self.cx
        v = fy * yd + self.cy
        if not jacobians:
            return u, v, None, None
        # A @ J_xy with A = [[fx, skew], [0, fy]], written out (2x2 per point), then times J_n
        a00 = fx * j00 + sk * j10
        a01 = fx * j01 + sk * j11
        a10 = fy * j10
        a11 = fy * j11
        J_p = ((a00 * inv_z, a01 * inv_z, -(a00 * x + a01 * y) * inv_z),
               (a10 * inv_z, a11 * inv_z, -(a10 * x + a11 * y) * inv_z))
        J_theta: list[tuple] = [(xd, 0.0), (0.0, yd), (1.0, 0.0), (0.0, 1.0), (yd, 0.0)]
        J_theta += [(fx * cx_ + sk * cy_, fy * cy_) for cx_, cy_ in Jc]
        return u, v, J_p, J_theta

    def _dx_project(self, p: Array, jacobians: bool) -> tuple[Array, Array | None, Array | None]:
        """:meth:`dx_project` on a checked float array ``p`` (..., 3)."""
        u, v, J_c, J_th = self.project_components(p[..., 0], p[..., 1], p[..., 2], jacobians)
        uv = np.empty(p.shape[:-1] + (2,))
        uv[..., 0] = u
        uv[..., 1] = v
        if not jacobians:
            return uv, None, None
        J_p = np.empty(p.shape[:-1] + (2, 3))
        for i in range(2):
            for j in range(3):
                J_p[..., i, j] = J_c[i][j]
        J_theta = np.empty(p.shape[:-1] + (2, len(J_th)))
        for k, (du, dv) in enumerate(J_th):
            J_theta[..., 0, k] = du
            J_theta[..., 1, k] = dv
        return uv, J_p, J_theta

    def normalised_from_pixels(self, uv: ArrayLike) -> Array:
        """Distorted normalised coordinates ``(x_d, y_d)`` (..., 2) of pixels ``uv`` (..., 2): the inverse affine map.

        >>> CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5).normalised_from_pixels([369.5, 189.5])
        array([ 0.1, -0.1])
        """
        uv = check_shape(uv, (2,), "pixels", "normalised_from_pixels")
        yd = (uv[..., 1] - self.cy) / self.fy
        xd = (uv[..., 0] - self.cx - self.skew * yd) / self.fx
        return np.stack([xd, yd], axis=-1)

    def unproject(self, uv: ArrayLike, inverse_model: bool = False) -> Array:
        """Rays ``(..., 3)`` in the camera frame, with z = 1, through pixels ``uv`` (..., 2).

        Iterative undistortion (:func:`undistort`, to about 1e-7 px); NaN where it does not converge.
        ``inverse_model=True`` back-projects in closed form with the fitted inverse model
        (:attr:`inverse`, accurate to its ``max_error_px``; NaN beyond its fitted radius).

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=("radial3",), distortion={"k1": -0.1})
        >>> cam.unproject([[319.5, 239.5]])
        array([[0., 0., 1.]])
        >>> cam.unproject(np.zeros((5, 3)))
        Traceback (most recent call last):
        ...
        rigcal.errors.InputError: unproject: pixels must have shape (..., 2), got (5, 3)
        """
        uv = check_shape(uv, (2,), "pixels", "unproject")
        ray = np.empty(uv.shape[:-1] + (3,))
        if inverse_model:
            x, y = self.unproject_components(uv[..., 0], uv[..., 1])
            ray[..., 0], ray[..., 1] = x, y
        else:
            ray[..., :2] = undistort(self.normalised_from_pixels(uv), self.distortion)[0]
        ray[..., 2] = 1.0
        return ray

    def unproject_components(self, u: Array, v: Array) -> tuple[Array, Array]:
        """Undistorted normalised ``(x, y)`` (1-D) of pixel components ``u, v`` by the inverse model (closed form).

        Raises :class:`InputError` when the camera has no inverse model or one fitted to other parameters."""
        inv = self.inverse
        if inv is None:
            raise InputError(f"camera {self.name}: no inverse model (fit one at calibration time)")
        inv.check_fits(self.params, f"camera {self.name}")
        return inv.unproject_components(u, v)

    def fit_inverse_model(self, tol_px: float = DEFAULT_TOL_PX) -> "CameraModel":
        """This camera with :attr:`inverse` fitted over the whole image (:mod:`rigcal.inverse_model`).

        The tables are filled from the exact undistortion; the forward check (``|project(unproject(uv))
        - uv|``) runs on a grid of 257 x 257 pixels offset from the tables' nodes, plus the image border.
        Read ``inverse.max_error_px`` for what was reached (the finest tables when ``tol_px`` is not)."""
        w, h = self.width, self.height
        corners = self.normalised_from_pixels([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
        s_max = float(np.max(np.sum(corners ** 2, axis=1))) * (1.0 + 1e-9)
        radial = {k: self.distortion[k] for k in ("k1", "k2", "k3") if k in self.distortion}
        # the model stops where the radial map flattens (slope d r_d / d r_u below INVERSE_MIN_SLOPE, before
        # its fold): there one pixel spans many undistorted ones and no calibration constrains the lens
        r_slope = radial_slope_radius(radial, INVERSE_MIN_SLOPE)
        if np.isfinite(r_slope):
            r_d = float(distort([[r_slope, 0.0]], radial)[0, 0])
            s_max = min(s_max, r_d * r_d)

        def radial_inverse(r_d: Array) -> Array:
            xy, _ = undistort(np.stack([r_d, np.zeros_like(r_d)], axis=-1), radial)
            return xy[:, 0]

        def undistort_exact(u: Array, v: Array) -> tuple[Array, Array]:
            xy, _ = undistort(self.normalised_from_pixels(np.stack([u, v], axis=-1)), self.distortion)
            return xy[:, 0], xy[:, 1]

        n = 257
        t = (np.arange(n) + 0.37) / n
        uc, vc = np.meshgrid(-0.5 + t * w, -0.5 + t * h)
        edge = np.linspace(0.0, 1.0, 4 * n)
        uc = np.concatenate([uc.ravel(), -0.5 + edge * w, -0.5 + edge * w, np.full(4 * n, -0.5), np.full(4 * n, w - 0.5)])
        vc = np.concatenate([vc.ravel(), np.full(4 * n, -0.5), np.full(4 * n, h - 0.5), -0.5 + edge * h, -0.5 + edge * h])
        uv_check = np.stack([uc, vc], axis=-1)

        def forward_error_px(model: InverseModel) -> Array:
            x, y = model.unproject_components(uc, vc)
            back = self.project(np.stack([x, y, np.ones_like(x)], axis=-1))
            return np.linalg.norm(back - uv_check, axis=1)

        has_grid = any(t.startswith(("decentering", "thinprism")) for t in self.terms) and any(
            self.distortion.get(k, 0.0) != 0.0 for k in ("p1", "p2", "p3", "s1", "s2", "s3", "s4"))
        model = fit_inverse_model(self.params, (w, h), radial_inverse, undistort_exact, forward_error_px, s_max,
                                  has_grid, tol_px)
        return dataclasses.replace(self, inverse=model)

    def undistort_points(self, uv: ArrayLike) -> Array:
        """Pixels (..., 2) of an ideal (distortion-free) camera with the same ``K`` seeing the rays of ``uv`` (..., 2).

        >>> cam = CameraModel(640, 480, 500.0, 500.0, 319.5, 239.5, terms=("radial3",), distortion={"k1": -0.1})
        >>> cam.undistort_points(cam.project([0.2, 0.1, 1.0])).round(9)
        array([419.5, 289.5])
        """
        uv = check_shape(uv, (2,), "pixels", "undistort_points")
        ray = self.unproject(uv)
        x, y = ray[..., 0], ray[..., 1]
        return np.stack([self.fx * x + self.skew * y + self.cx, self.fy * y + self.cy], axis=-1)

    def undistort_image(self, image: NDArray, interpolation: int | None = None) -> NDArray:
        """Resample ``image`` (h, w) or (h, w, channels) into the ideal pinhole camera with this ``K`` (cv2.remap)."""
        import cv2  # image resampling only; the model itself is rigcal's

        image = np.asarray(image)
        if image.ndim not in (2, 3):
            raise InputError(f"undistort_image: image must have shape (h, w) or (h, w, channels), got {image.shape}")
        h, w = image.shape[:2]
        vv, uu = np.mgrid[0:h, 0:w].astype(float)
        yd = (vv - self.cy) / self.fy
        xd = (uu - self.cx - self.skew * yd) / self.fx
        xyd = distort(np.stack([xd, yd], -1), self.distortion)
        map_u = (self.fx * xyd[..., 0] + self.skew * xyd[..., 1] + self.cx).astype(np.float32)
        map_v = (self.fy * xyd[..., 1] + self.cy).astype(np.float32)
        return cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR if interpolation is None else interpolation)

    # ----- serialisation -----
    def to_dict(self) -> dict:
        d = {"name": self.name, "model": "callab", "width": int(self.width), "height": int(self.height),
             "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "skew": self.skew,
             "terms": list(self.terms), "distortion": dict(self.distortion)}
        if self.inverse is not None:
            d["inverse_model"] = self.inverse.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping, where: str | None = None) -> "CameraModel":
        """The camera of :meth:`to_dict`'s mapping; anything malformed raises :class:`InputError` naming the
        entry (``where``, default ``camera NAME``): a missing or non-numeric parameter, a size that is no
        whole number, a model other than ``callab``, an unknown term, a coefficient that is not a number
        or belongs to no term.  Values are then checked by :func:`check_camera`."""
        if not isinstance(d, Mapping):
            raise InputError(f"{where or 'camera'}: a JSON {type(d).__name__}, not an object")
        where = where or f"camera {d.get('name', '')!s}"
        for key in ("width", "height", "fx", "fy", "cx", "cy"):
            if key not in d:
                raise InputError(f"{where}: {key} is missing")
        for key in ("width", "height"):         # a fractional or boolean size is no image size
            v = d[key]
            if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
                raise InputError(f"{where}: {key} must be a whole number of pixels, got {shown(v)}")
        for key in ("fx", "fy", "cx", "cy", "skew"):
            if key in d and (isinstance(d[key], bool) or not isinstance(d[key], (int, float))):
                raise InputError(f"{where}: {key} must be a number, got {shown(d[key])}")
        model = d.get("model", "callab")
        if model != "callab":
            raise InputError(f"{where}: model {shown(model)} is not a camera model rigcal knows (callab)")
        terms = d.get("terms", DEFAULT_TERMS)
        if not isinstance(terms, (list, tuple)) or not all(isinstance(t, str) for t in terms):
            raise InputError(f"{where}: terms must be a list of names, got {shown(terms)}")
        unknown = [t for t in terms if t not in DISTORTION_TERMS]
        if unknown:
            raise InputError(f"{where}: terms: {shown(unknown[0])} is not a distortion term "
                             f"({', '.join(DISTORTION_TERMS)})")
        dist = d.get("distortion", {})
        if not isinstance(dist, Mapping):
            raise InputError(f"{where}: distortion must be an object of coefficients, got {shown(dist)}")
        allowed = {p for t in terms for p in DISTORTION_TERMS[t]}
        for k, v in dist.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(f"{where}: distortion {k} must be a number, got {shown(v)}")
            if k not in allowed:
                raise InputError(f"{where}: distortion {k} is a coefficient of none of the terms "
                                 f"{', '.join(terms) or '(none)'}")
        name = d.get("name", "cam0")
        if not isinstance(name, str):
            raise InputError(f"{where}: name must be a string, got {shown(name)}")
        inverse = d.get("inverse_model")
        return cls(width=int(d["width"]), height=int(d["height"]), fx=float(d["fx"]), fy=float(d["fy"]),
                   cx=float(d["cx"]), cy=float(d["cy"]), skew=float(d.get("skew", 0.0)),
                   terms=tuple(terms), distortion={k: float(v) for k, v in dist.items()}, name=name,
                   inverse=None if inverse is None else InverseModel.from_dict(inverse, f"{where}: inverse_model"))
