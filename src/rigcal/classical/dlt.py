"""The Direct Linear Transformation (DLT): one camera's 3x4 projection matrix from 3-D/2-D points.

A world point ``X`` (3,) and its pixel ``(u, v)`` satisfy ``lambda (u, v, 1)^T = P (X, 1)^T`` with
``P = K [R | t]`` (``K`` upper triangular with skew, ``T_cam_world = [R | t]``).  Eliminating
``lambda`` gives two equations per point, linear in the 12 entries of P (Abdel-Aziz & Karara, 1971;
Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., section 7.1)::

    X m11 + Y m12 + Z m13 + m14 - u (X m31 + Y m32 + Z m33 + m34) = 0
    X m21 + Y m22 + Z m23 + m24 - v (X m31 + Y m32 + Z m33 + m34) = 0

P has 11 degrees of freedom (its scale is free), so at least 6 points are needed, and they must not
lie on one plane (a plane determines a homography only) nor, with the camera centre, on a twisted
cubic.  Two ways to fix the scale:

* ``"svd"``: minimise ``||A p||`` subject to ``||p|| = 1`` over the 12 entries, after Hartley's
  normalisation of both point sets (centroid to 0, mean distance sqrt(3) resp. sqrt(2)): the right
  singular vector of the smallest singular value (MVG algorithm 7.1).
* ``"m34"``: ``m34 = 1`` and ordinary least squares over the other 11 (the form of Perez et al.,
  "Volumetric calibration of stereo camera in visual servo based robot control", IJARS 2009, eq. (5)).
  Solved by SVD on isotropically scaled coordinates (a pure scaling keeps ``m34`` and the minimiser).
  It fails when the world origin lies on the camera's principal plane (the true m34 is 0); ``"svd"``
  has no such case.

Both minimise an algebraic error, not the pixel error, and ignore distortion: :func:`refine_dlt` then
runs the maximum-likelihood bundle adjustment of Stage 1 from the DLT start (any distortion terms),
which also gives the covariance.  :func:`decompose_projection` splits P into K (with skew), R and t by
the RQ decomposition (MVG section 6.2.4).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.init import InitialGuess
from rigcal.calib.init import decompose_projection as init_decompose_projection
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import DegenerateDataError, InputError
from rigcal.result import Calibration

Array = NDArray[np.float64]

MIN_POINTS = 6
#: the 3-D points are coplanar when the smallest principal extent is below this fraction of the largest
COPLANAR_TOL = 1e-6
#: the DLT system is degenerate when its second-smallest singular value is below this fraction of the
#: largest (a one-parameter family of solutions: e.g. points on a twisted cubic through the centre)
RANK_TOL = 1e-10
METHODS = ("svd", "m34")


def check_dlt_points(X: ArrayLike, uv: ArrayLike, where: str = "DLT") -> tuple[Array, Array]:
    """``X`` (n, 3) and ``uv`` (n, 2) as float arrays, checked: same n >= 6, finite, not coplanar.

    Raises :class:`~rigcal.errors.InputError` for shapes and values and
    :class:`~rigcal.errors.DegenerateDataError` (with the reason) for too few or coplanar points.
    """
    X = np.asarray(X, dtype=float)
    uv = np.asarray(uv, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"{where}: the 3-D points must have shape (n, 3), got {X.shape}")
    if uv.shape != (len(X), 2):
        raise InputError(f"{where}: the image points must have shape ({len(X)}, 2) (one per 3-D point), got "
                         f"{uv.shape}")
    if not (np.isfinite(X).all() and np.isfinite(uv).all()):
        raise InputError(f"{where}: the points must be finite numbers")
    if len(X) < MIN_POINTS:
        raise DegenerateDataError(f"{where}: {len(X)} points; the 11 parameters of a projection matrix need at "
                                  f"least {MIN_POINTS} points")
    s = np.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    if s[0] <= 0 or s[2] <= COPLANAR_TOL * s[0]:
        kind = "the same position" if s[0] <= 0 else ("one line" if s[1] <= COPLANAR_TOL * s[0] else "one plane")
        raise DegenerateDataError(f"{where}: the 3-D points lie on {kind}; a projection matrix needs points that "
                                  f"span 3-D (for a planar target use Zhang's method, rigcal calibrate, or "
                                  f"Tsai's coplanar method)")
    return X, uv


def _similarity(p: Array) -> Array:
    """Hartley's normalisation of points (n, d): centroid to 0, mean distance sqrt(d); (d+1, d+1)."""
    d = p.shape[1]
    c = p.mean(axis=0)
    s = np.sqrt(d) / max(float(np.mean(np.linalg.norm(p - c, axis=1))), 1e-300)
    T = np.eye(d + 1)
    T[:d, :d] *= s
    T[:d, d] = -s * c
    return T


def _design_matrix(X: Array, uv: Array) -> Array:
    """The (2n, 12) matrix A of the module docstring's equations, rows interleaved u, v."""
    n = len(X)
    Xh = np.hstack([X, np.ones((n, 1))])
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xh
    A[0::2, 8:12] = -uv[:, :1] * Xh
    A[1::2, 4:8] = Xh
    A[1::2, 8:12] = -uv[:, 1:] * Xh
    return A


def normalise_projection(P: ArrayLike) -> Array:
    """P scaled so that ``||P[2, :3]|| = 1`` and ``det(P[:, :3]) > 0`` (then ``P[2] . (X, 1)`` is the
    depth of X): one representative of the projective scale, for comparing matrices."""
    P = np.asarray(P, dtype=float)
    scale = np.linalg.norm(P[2, :3])
    if scale <= 0:
        raise DegenerateDataError("the projection matrix has no finite camera (its third row is zero on 3-D)")
    P = P / scale
    return -P if np.linalg.det(P[:, :3]) < 0 else P


def dlt_projection_matrix(X: ArrayLike, uv: ArrayLike, method: str = "svd") -> Array:
    """The 3x4 projection matrix of points ``X`` (n, 3) seen at pixels ``uv`` (n, 2), by the DLT.

    ``method`` is ``"svd"`` (normalised homogeneous least squares) or ``"m34"`` (m34 = 1, ordinary
    least squares); see the module docstring.  Returned normalised (:func:`normalise_projection`).
    Raises :class:`~rigcal.errors.DegenerateDataError` for < 6, coplanar or otherwise degenerate points.

    >>> K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    >>> X = np.array([[0, 0, 5], [1, 0, 6], [0, 1, 5.5], [1, 1, 7], [-1, 0.5, 6], [0.5, -1, 5], [0.2, 0.3, 8.0]])
    >>> x = X @ K.T
    >>> P = dlt_projection_matrix(X, x[:, :2] / x[:, 2:])
    >>> np.allclose(P, np.hstack([K, np.zeros((3, 1))]) / 1.0, atol=1e-8)
    True
    """
    if method not in METHODS:
        raise InputError(f"unknown DLT method {method!r}; the methods are {', '.join(METHODS)}", option="method")
    X, uv = check_dlt_points(X, uv)
    TX, Tu = _similarity(X), _similarity(uv)
    if method == "svd":
        Xn = X @ TX[:3, :3].T + TX[:3, 3]
        un = uv @ Tu[:2, :2].T + Tu[:2, 2]
        _, s, Vt = np.linalg.svd(_design_matrix(Xn, un), full_matrices=False)
        if s[-2] <= RANK_TOL * s[0]:
            raise DegenerateDataError("DLT: the points do not determine a unique projection matrix (a critical "
                                      "configuration: e.g. points and camera centre on a twisted cubic)")
        Pn = Vt[-1].reshape(3, 4)
    else:
        # a pure scaling of both point sets leaves m34 and the least-squares minimiser unchanged
        sX, su = TX[0, 0], Tu[0, 0]
        A = _design_matrix(X * sX, uv * su)
        b = -A[:, 11]
        M, _, rank, sv = np.linalg.lstsq(A[:, :11], b, rcond=None)
        if rank < 11 or sv[-1] <= RANK_TOL * sv[0]:
            raise DegenerateDataError("DLT (m34 = 1): the points do not determine the 11 parameters (degenerate "
                                      "configuration, or the world origin on the camera's principal plane: "
                                      "use method svd)")
        Pn = np.append(M, 1.0).reshape(3, 4)
        Tu, TX = np.diag([su, su, 1.0]), np.diag([sX, sX, sX, 1.0])
    return normalise_projection(np.linalg.solve(Tu, Pn) @ TX)


def decompose_projection(P: ArrayLike) -> tuple[Array, Array]:
    """``K`` (3, 3; ``K[2, 2] = 1``, positive focal lengths, skew free) and ``T_cam_world`` (4, 4) of a
    projection matrix ``P ~ K [R | t]``, by the RQ decomposition of ``P[:, :3]``.

    >>> K = np.array([[800.0, 2.0, 320], [0, 790, 240], [0, 0, 1]])
    >>> from rigcal.geometry import matrix_from_rotvec, transform_from_Rt
    >>> T = transform_from_Rt(matrix_from_rotvec([0.1, -0.2, 0.05]), [0.1, 0.2, 3.0])
    >>> K2, T2 = decompose_projection(3.0 * K @ T[:3])
    >>> bool(np.allclose(K2, K) and np.allclose(T2, T))
    True
    """
    return init_decompose_projection(normalise_projection(P))   # Stage 1's RQ split (calib/init.py)


def project_with_matrix(P: ArrayLike, X: ArrayLike) -> Array:
    """Pixels (n, 2) of points ``X`` (n, 3) through the projection matrix ``P`` (3, 4)."""
    P = np.asarray(P, dtype=float)
    x = np.asarray(X, dtype=float) @ P[:, :3].T + P[:, 3]
    return x[:, :2] / x[:, 2:]


@dataclass
class DLTResult:
    """A DLT calibration: the matrix, its decomposition and the fit (pixel residuals ``uv_pred - uv``)."""

    P: Array
    K: Array
    T_cam_world: Array
    method: str
    residuals: Array = field(repr=False)

    @property
    def rms_px(self) -> float:
        """Root mean square of the residual norms in pixels."""
        return float(np.sqrt(np.mean(np.sum(self.residuals ** 2, axis=1))))

    def camera(self, image_size: tuple[int, int], name: str = "cam0") -> CameraModel:
        """The pinhole camera of K (with its skew, no distortion) for an image of ``image_size``."""
        K = self.K
        return CameraModel(int(image_size[0]), int(image_size[1]), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                           float(K[1, 2]), skew=float(K[0, 1]), terms=(), name=name)


def dlt_calibrate(X: ArrayLike, uv: ArrayLike, method: str = "svd") -> DLTResult:
    """:func:`dlt_projection_matrix`, decomposed (:func:`decompose_projection`), with its pixel residuals."""
    P = dlt_projection_matrix(X, uv, method)
    K, T = decompose_projection(P)
    X, uv = np.asarray(X, dtype=float), np.asarray(uv, dtype=float)
    return DLTResult(P, K, T, method, project_with_matrix(P, X) - uv)


def refine_dlt(X: ArrayLike, uv: ArrayLike, image_size: tuple[int, int], terms: tuple[str, ...] = (),
               method: str = "svd", estimate_skew: bool = True, reject: bool = False,
               name: str = "cam0") -> Calibration:
    """The DLT, then the maximum-likelihood refinement of all parameters (intrinsics with skew, the
    ``terms`` of distortion, the pose) by Stage 1's bundle adjustment: a
    :class:`rigcal.result.Calibration` of one camera and one station (object frame = the world of X),
    with the covariance of every parameter.  ``reject`` turns on Stage 1's outlier rejection."""
    X, uv = check_dlt_points(X, uv)
    start = dlt_calibrate(X, uv, method)
    cam = start.camera(image_size, name)
    cam = CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.skew, tuple(terms), name=name)
    data = Dataset([Station([View(X, uv, (int(image_size[0]), int(image_size[1])))], name="dlt")], [name])
    guess = InitialGuess([cam], [np.eye(4)], [start.T_cam_world], [[start.T_cam_world]])
    options = Stage1Options(terms=tuple(terms), intrinsics=IntrinsicsOptions(estimate_skew=estimate_skew),
                            reject=reject)
    return calibrate_stage1(data, options, initial=guess)
