"""Tsai's camera calibration: the radial alignment constraint, then f, Tz and k1, then the full refinement.

R. Y. Tsai, "A versatile camera calibration technique for high-accuracy 3D machine vision metrology using
off-the-shelf TV cameras and lenses", IEEE J. Robotics and Automation RA-3(4), 323-344, 1987.

The model maps a world point ``(xw, yw, zw)`` to the frame-buffer pixel ``(Xf, Yf)``::

    (x, y, z) = R (xw, yw, zw) + T                      camera frame (T_cam_world = [R | T])
    Xu = f x / z,  Yu = f y / z                          undistorted sensor coordinates (mm)
    Xu = Xd (1 + k1 r^2),  Yu = Yd (1 + k1 r^2),  r^2 = Xd^2 + Yd^2     radial lens distortion
    Xf = sx Xd / dx' + Cx,  Yf = Yd / dy + Cy,  dx' = dx Ncx / Nfx

with the *sensor data* known beforehand (:class:`SensorData`): ``dx, dy`` the sensor element pitch (mm),
``Ncx`` the sensor elements in x, ``Nfx`` the pixels per line sampled by the frame grabber, ``Cx, Cy``
the image centre (pixels) and ``sx`` the horizontal scale factor (known for coplanar points, estimated
from non-coplanar ones).  Distortion is radial and parallel to the line from the centre to the point,
so the direction of ``(Xd, Yd)`` is that of ``(x, y)``: the *radial alignment constraint*
``Xd / Yd = x / y``, linear in the rotation rows and ``Tx`` scaled by ``1 / Ty``:

* coplanar (``zw = 0``): ``[Yd xw, Yd yw, Yd, -Xd xw, -Xd yw] a = Xd``,
  ``a = (r1, r2, Tx, r4, r5) / Ty``; ``Ty^2`` from the 2x2 submatrix, its sign from a point far
  from the centre, the rest of R by orthonormality (Tsai's section IV.B.1);
* non-coplanar: ``[Yd xw, Yd yw, Yd zw, Yd, -Xd xw, -Xd yw, -Xd zw] a = Xd`` with ``Xd`` at
  ``sx = 1``, ``a = (sx r1, sx r2, sx r3, sx Tx, r4, r5, r6) / Ty``; ``|Ty| = 1 / ||a5..7||`` and
  ``sx = |Ty| ||a1..3||`` (section IV.B.2).

Then ``f`` and ``Tz`` by linear least squares ignoring distortion, ``[y_i, -Yd_i] (f, Tz) = w_i Yd_i``,
``(f, Tz, k1)`` by nonlinear least squares on ``Yd (1 + k1 r^2) = f y / z`` (Tsai's stage 2), and
finally rigcal's addition, the maximum-likelihood refinement of every parameter on the pixel residuals
(rotation, T, f, k1, sx for non-coplanar data, optionally the centre), with its covariance.  A planar
point set that is not at ``zw = 0`` is moved into its plane's frame first and the pose moved back.

The sensor data enter every step (``Xd`` and ``Yd`` come from them); errors in them propagate into the
pose and f as Tiscareño et al. study (docs/classical.md reproduces their Monte Carlo).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal import geometry as geo
from rigcal.calib.init import target_plane_frame
from rigcal.camera import CameraModel
from rigcal.errors import ConvergenceError, DegenerateDataError, FormatError, InputError
from rigcal.solve import SolverReport, covariance_after_solve
from rigcal.solve.dense import dense_levenberg_marquardt
from rigcal.textread import read_toml

Array = NDArray[np.float64]

MIN_POINTS_COPLANAR = 5
MIN_POINTS_NONCOPLANAR = 7
NEWTON_ITERATIONS = 30


@dataclass(frozen=True)
class SensorData:
    """The camera's sensor data Tsai's method takes as known (module docstring)."""

    dx: float          # mm, centre-to-centre distance of sensor elements in x
    dy: float          # mm, in y
    Ncx: float         # sensor elements in x
    Nfx: float         # pixels in a line as sampled by the frame grabber
    Cx: float          # pixels, image centre
    Cy: float
    sx: float = 1.0    # horizontal scale factor (estimated for non-coplanar points)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"sensor data: {f.name} must be a finite number, got {v!r}")
            if f.name not in ("Cx", "Cy") and v <= 0:
                raise InputError(f"sensor data: {f.name} must be > 0, got {v!r}")

    @property
    def dxp(self) -> float:
        """``dx' = dx Ncx / Nfx`` (mm per frame-buffer pixel in x)."""
        return self.dx * self.Ncx / self.Nfx

    def perturbed(self, **factors: float) -> "SensorData":
        """A copy with some fields multiplied by factors, e.g. ``perturbed(dx=1.05)``."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        for k, v in factors.items():
            d[k] = d[k] * v
        return SensorData(**d)

    @classmethod
    def from_toml(cls, path: str | Path) -> "SensorData":
        """Read ``dx, dy, Ncx, Nfx, Cx, Cy`` (and optional ``sx``) from a TOML file (top level or a
        ``[sensor]`` table); a missing, unknown or non-numeric key is a :class:`FormatError`."""
        p = Path(path)
        data = read_toml(p)
        if isinstance(data.get("sensor"), dict):
            data = data["sensor"]
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise FormatError(p, None, f"unknown sensor data {', '.join(unknown)}; the keys are {', '.join(names)}")
        missing = [n for n in names[:6] if n not in data]
        if missing:
            raise FormatError(p, None, f"missing sensor data {', '.join(missing)} (Tsai's method needs dx, dy, Ncx, "
                                       f"Nfx, Cx, Cy; sx is optional)")
        try:
            return cls(**data)
        except InputError as e:
            raise FormatError(p, None, str(e)) from None


@dataclass
class TsaiResult:
    """A Tsai calibration (module docstring): pose ``T_cam_world``, ``f`` (mm), ``k1`` (1/mm^2), ``sx``,
    the centre used, the pixel residuals (predicted - measured) and, after the refinement, the
    covariance of ``names`` (rx ry rz tx ty tz f k1 [sx] [Cx Cy]; rotations as left perturbations)."""

    T_cam_world: Array
    f: float
    k1: float
    sensor: SensorData
    coplanar: bool
    residuals: Array = field(repr=False)
    names: list[str] = field(default_factory=list)
    covariance: Array | None = field(default=None, repr=False)
    report: SolverReport | None = None

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.residuals ** 2, axis=1))))

    def std(self) -> dict[str, float]:
        """Standard deviation of each refined parameter (empty before the refinement)."""
        if self.covariance is None:
            return {}
        return dict(zip(self.names, np.sqrt(np.maximum(np.diag(self.covariance), 0.0)).tolist()))

    def project(self, X: ArrayLike) -> Array:
        """Pixels (n, 2) of world points ``X`` (n, 3) through the Tsai model."""
        return _project(self._params(), self.sensor, np.asarray(X, dtype=float), with_jacobian=False)[0]

    def _params(self) -> "_Params":
        return _Params(self.T_cam_world[:3, :3], self.T_cam_world[:3, 3], self.f, self.k1, self.sensor.sx,
                       self.sensor.Cx, self.sensor.Cy)

    def camera(self, image_size: tuple[int, int], name: str = "cam0") -> CameraModel:
        """rigcal's camera model of this result: the pinhole part exactly (``fx = f sx / dx'``,
        ``fy = f / dy``, centre ``(Cx, Cy)``), the distortion as the series of the inverse of Tsai's
        radial model, ``r_d = r_u - k1 r_u^3 + 3 k1^2 r_u^5 - 12 k1^3 r_u^7 + ...`` in normalised
        units (``k1' = -k1 f^2``, ``k2' = 3 k1^2 f^4``, ``k3' = -12 k1^3 f^6``): exact to the seventh order."""
        s = self.sensor
        kf = self.k1 * self.f ** 2
        return CameraModel(int(image_size[0]), int(image_size[1]), self.f * s.sx / s.dxp, self.f / s.dy, s.Cx, s.Cy,
                           terms=("radial3", "radial5", "radial7"),
                           distortion={"k1": -kf, "k2": 3 * kf ** 2, "k3": -12 * kf ** 3}, name=name)


@dataclass
class _Params:
    R: Array
    T: Array
    f: float
    k1: float
    sx: float
    Cx: float
    Cy: float


def _sensor_coordinates(uv: Array, sensor: SensorData, sx: float) -> tuple[Array, Array]:
    """``(Xd, Yd)`` (mm) of pixels (n, 2): ``Xd = dx' (Xf - Cx) / sx``, ``Yd = dy (Yf - Cy)``."""
    return sensor.dxp * (uv[:, 0] - sensor.Cx) / sx, sensor.dy * (uv[:, 1] - sensor.Cy)


def _distort(Xu: Array, Yu: Array, k1: float) -> tuple[Array, Array, Array, Array]:
    """``(Xd, Yd)`` with ``Xu = Xd (1 + k1 rd^2)``, and ``q = 1 / (1 + k1 rd^2)``, ``rd``.

    ``ru = rd (1 + k1 rd^2)`` is solved for ``rd`` by Newton's method from ``rd = ru`` (vectorised);
    NaN where it has no root near ``ru`` (strong barrel distortion beyond its fold)."""
    ru = np.hypot(Xu, Yu)
    rd = ru.copy()
    for _ in range(NEWTON_ITERATIONS):
        g = rd + k1 * rd ** 3 - ru
        step = g / (1.0 + 3.0 * k1 * rd ** 2)
        rd = rd - step
        if np.all(np.abs(step) <= 1e-15 * np.maximum(ru, 1e-300)):
            break
    q = 1.0 / (1.0 + k1 * rd ** 2)
    bad = ~np.isfinite(q) | (1.0 + 3.0 * k1 * rd ** 2 <= 0)
    q = np.where(bad, np.nan, q)
    return Xu * q, Yu * q, q, rd


def _project(p: _Params, sensor: SensorData, X: Array, with_jacobian: bool, free_centre: bool = False,
             free_sx: bool = False) -> tuple[Array, Array | None]:
    """Pixels (n, 2) and, optionally, their Jacobian (2n, k) with respect to
    ``(w, T, f, k1[, sx][, Cx, Cy])`` (w the left rotation perturbation, rows interleaved u, v)."""
    q0 = X @ p.R.T                                      # R X
    pc = q0 + p.T
    x, y, z = pc[:, 0], pc[:, 1], pc[:, 2]
    Xu, Yu = p.f * x / z, p.f * y / z
    Xd, Yd, q, rd = _distort(Xu, Yu, p.k1)
    dxp = sensor.dxp
    uv = np.stack([p.sx * Xd / dxp + p.Cx, Yd / sensor.dy + p.Cy], axis=1)
    if not with_jacobian:
        return uv, None
    n = len(X)
    h = 1.0 / (1.0 + 3.0 * p.k1 * rd ** 2)              # d rd / d ru
    A = -2.0 * p.k1 * q ** 3 * h                          # (d q / d ru) / ru
    dXd = np.stack([q + A * Xu * Xu, A * Xu * Yu], axis=-1)      # d Xd / d (Xu, Yu)
    dYd = np.stack([A * Xu * Yu, q + A * Yu * Yu], axis=-1)
    dq_dk1 = -rd ** 2 * q ** 2 * (1.0 - 2.0 * p.k1 * rd ** 2 * h)
    # d (Xu, Yu) / d (x, y, z) = f / z [[1, 0, -x/z], [0, 1, -y/z]]
    Jn = np.zeros((n, 2, 3))
    Jn[:, 0, 0] = p.f / z
    Jn[:, 1, 1] = p.f / z
    Jn[:, 0, 2] = -p.f * x / z ** 2
    Jn[:, 1, 2] = -p.f * y / z ** 2
    Jd = np.stack([dXd, dYd], axis=1)                     # (n, 2, 2) d (Xd, Yd) / d (Xu, Yu)
    scale = np.array([p.sx / dxp, 1.0 / sensor.dy])
    J_pc = scale[None, :, None] * (Jd @ Jn)              # d uv / d p_cam (n, 2, 3)
    cols = [geo.chain_left_rotation(J_pc, q0), J_pc]     # w, T
    dU_df = np.stack([x / z, y / z], axis=-1)            # d (Xu, Yu) / d f
    cols.append((scale[None, :] * np.einsum("nij,nj->ni", Jd, dU_df))[:, :, None])
    cols.append((scale[None, :] * np.stack([Xu * dq_dk1, Yu * dq_dk1], axis=-1))[:, :, None])
    if free_sx:
        cols.append(np.stack([Xd / dxp, np.zeros(n)], axis=-1)[:, :, None])
    if free_centre:
        cols.append(np.broadcast_to(np.eye(2), (n, 2, 2)))
    J = np.concatenate(cols, axis=2)
    return uv, J.reshape(2 * n, -1)


def _rotation_from_rows(r1: Array, r2: Array) -> Array:
    """The rotation nearest to the rows r1, r2 and their cross product (SVD orthonormalisation)."""
    R = np.stack([r1, r2, np.cross(r1, r2)])
    U, _, Vt = np.linalg.svd(R)
    R = U @ Vt
    return R if np.linalg.det(R) > 0 else U @ np.diag([1, 1, -1]) @ Vt


def _radial_alignment(Xw: Array, Xd: Array, Yd: Array, coplanar: bool) -> tuple[Array, Array, float]:
    """R (3, 3), (Tx, Ty) and sx from the radial alignment constraint (module docstring)."""
    if coplanar:
        M = np.column_stack([Yd * Xw[:, 0], Yd * Xw[:, 1], Yd, -Xd * Xw[:, 0], -Xd * Xw[:, 1]])
    else:
        M = np.column_stack([Yd * Xw[:, 0], Yd * Xw[:, 1], Yd * Xw[:, 2], Yd, -Xd * Xw[:, 0], -Xd * Xw[:, 1],
                             -Xd * Xw[:, 2]])
    a, _, rank, sv = np.linalg.lstsq(M, Xd, rcond=None)
    if rank < M.shape[1] or sv[-1] <= 1e-12 * sv[0]:
        raise DegenerateDataError("Tsai: the radial alignment equations are degenerate (points too few or too "
                                  "regular, or the world origin on the camera's y axis: move it off the centre)")
    far = int(np.argmax(Xd ** 2 + Yd ** 2))
    if coplanar:
        a1, a2, a3, a4, a5 = a
        C = np.array([[a1, a2], [a4, a5]])
        if np.count_nonzero(np.abs(C) > 1e-15 * np.abs(C).max()) == 4:
            Sr = float(np.sum(C ** 2))
            D = a1 * a5 - a4 * a2
            Ty2 = (Sr - math.sqrt(max(Sr ** 2 - 4 * D ** 2, 0.0))) / (2 * D ** 2)
        else:                    # a row or column of C is zero: the other two elements give Ty
            nz = C[np.abs(C) > 1e-15 * np.abs(C).max()]
            Ty2 = 1.0 / float(np.sum(nz ** 2))
        Ty = math.sqrt(Ty2)
        for sign in (1.0, -1.0):
            t = sign * Ty
            r1, r2, r4, r5, Tx = a1 * t, a2 * t, a4 * t, a5 * t, a3 * t
            xs = r1 * Xw[far, 0] + r2 * Xw[far, 1] + Tx
            ys = r4 * Xw[far, 0] + r5 * Xw[far, 1] + t
            if np.sign(xs) == np.sign(Xd[far]) and np.sign(ys) == np.sign(Yd[far]):
                break
        Ty = t
        r3 = math.sqrt(max(1.0 - r1 ** 2 - r2 ** 2, 0.0))
        r6 = -math.copysign(1.0, r1 * r4 + r2 * r5) * math.sqrt(max(1.0 - r4 ** 2 - r5 ** 2, 0.0))
        R = _rotation_from_rows(np.array([r1, r2, r3]), np.array([r4, r5, r6]))
        return R, np.array([Tx, Ty]), 1.0
    Ty_abs = 1.0 / float(np.linalg.norm(a[4:7]))
    for sign in (1.0, -1.0):
        t = sign * Ty_abs
        sx = Ty_abs * float(np.linalg.norm(a[0:3]))
        r123, Tx, r456 = a[0:3] * t / sx, a[3] * t / sx, a[4:7] * t
        xs = r123 @ Xw[far] + Tx
        ys = r456 @ Xw[far] + t
        if np.sign(xs) == np.sign(Xd[far]) and np.sign(ys) == np.sign(Yd[far]):
            break
    return _rotation_from_rows(r123, r456), np.array([Tx, t]), sx


def _f_tz(Xw: Array, Yd: Array, R: Array, Ty: float) -> tuple[float, float]:
    """``f`` and ``Tz`` ignoring distortion: ``[y_i, -Yd_i] (f, Tz) = w_i Yd_i`` (least squares)."""
    yi = Xw @ R[1] + Ty
    wi = Xw @ R[2]
    (f, Tz), *_ = np.linalg.lstsq(np.column_stack([yi, -Yd]), wi * Yd, rcond=None)
    return float(f), float(Tz)


def _stage2(Xw: Array, Yd: Array, Xd: Array, R: Array, T: Array, f: float) -> tuple[float, float, float]:
    """``(f, Tz, k1)`` minimising ``Yd (1 + k1 r^2) - f y / z`` (mm on the sensor), from ``k1 = 0``."""
    y = Xw @ R[1] + T[1]
    w = Xw @ R[2]
    r2 = Xd ** 2 + Yd ** 2

    def linearize(s):
        f_, Tz, k1 = s
        z = w + Tz
        r = Yd * (1 + k1 * r2) - f_ * y / z
        J = np.column_stack([-y / z, f_ * y / z ** 2, Yd * r2])
        return r, J

    s, _, _, _ = dense_levenberg_marquardt(linearize, lambda s: linearize(s)[0], lambda s, d: s + d,
                                           np.array([f, T[2], 0.0]), max_iterations=100)
    return float(s[0]), float(s[1]), float(s[2])


def tsai_calibrate(X: ArrayLike, uv: ArrayLike, sensor: SensorData, refine: bool = True,
                   refine_centre: bool = False) -> TsaiResult:
    """Tsai's calibration of world points ``X`` (n, 3) seen at pixels ``uv`` (n, 2) (module docstring).

    Coplanar points (on any plane) use the coplanar method and keep ``sensor.sx``; non-coplanar points
    estimate ``sx``.  ``refine`` runs the final maximum-likelihood refinement on the pixels (with the
    covariance); ``refine_centre`` frees ``Cx, Cy`` in it too.  Raises
    :class:`~rigcal.errors.DegenerateDataError` for too few or degenerate points.
    """
    X = np.asarray(X, dtype=float)
    uv = np.asarray(uv, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3 or uv.shape != (len(X), 2):
        raise InputError(f"Tsai: points must be (n, 3) and pixels (n, 2), got {X.shape} and {uv.shape}")
    if not (np.isfinite(X).all() and np.isfinite(uv).all()):
        raise InputError("Tsai: the points must be finite numbers")
    T_plane_world, coplanar = target_plane_frame(X) if len(X) >= 3 else (np.eye(4), True)
    need = MIN_POINTS_COPLANAR if coplanar else MIN_POINTS_NONCOPLANAR
    if len(X) < need:
        raise DegenerateDataError(f"Tsai: {len(X)} points; the {'coplanar' if coplanar else 'non-coplanar'} method "
                                  f"needs at least {need}")
    Xw = geo.transform_points(T_plane_world, X) if coplanar else X
    if coplanar:
        Xw = Xw.copy()
        Xw[:, 2] = 0.0
    Xd, Yd = _sensor_coordinates(uv, sensor, sensor.sx if coplanar else 1.0)
    R, (Tx, Ty), sx = _radial_alignment(Xw, Xd, Yd, coplanar)
    f, Tz = _f_tz(Xw, Yd, R, Ty)
    if f < 0:                                    # the third row's sign: flip r3, r6 (and so r7, r8)
        R = _rotation_from_rows(R[0] * [1, 1, -1], R[1] * [1, 1, -1])
        f, Tz = _f_tz(Xw, Yd, R, Ty)
    if not (f > 0 and Tz > 0):
        raise DegenerateDataError(f"Tsai: no camera in front of the points fits them (f = {f:.4g}, Tz = {Tz:.4g}); "
                                  "check the sensor data and the point correspondences")
    sensor_used = sensor if coplanar else sensor.perturbed(sx=sx / sensor.sx)
    Xd, Yd = _sensor_coordinates(uv, sensor_used, sensor_used.sx)
    T = np.array([Tx, Ty, Tz])
    f, Tz, k1 = _stage2(Xw, Yd, Xd, R, T, f)
    T[2] = Tz
    p = _Params(R, T, f, k1, sensor_used.sx, sensor.Cx, sensor.Cy)
    names, cov, report = [], None, None
    if refine:
        p, names, cov, report = _refine(p, sensor_used, Xw, uv, free_sx=not coplanar, free_centre=refine_centre)
    sensor_out = SensorData(sensor.dx, sensor.dy, sensor.Ncx, sensor.Nfx, p.Cx, p.Cy, p.sx)
    T_cam_plane = geo.transform_from_Rt(p.R, p.T)
    T_cam_world = T_cam_plane @ T_plane_world if coplanar else T_cam_plane
    residuals = _project(p, sensor_out, Xw, with_jacobian=False)[0] - uv
    if not np.isfinite(residuals).all():
        raise ConvergenceError("Tsai: the fitted distortion folds the image (no inverse at some points)")
    return TsaiResult(T_cam_world, p.f, p.k1, sensor_out, coplanar, residuals, names, cov, report)


def _refine(p: _Params, sensor: SensorData, Xw: Array, uv: Array, free_sx: bool, free_centre: bool):
    """Maximum-likelihood refinement of every parameter on the pixel residuals (dense LM)."""
    names = ["rx", "ry", "rz", "tx", "ty", "tz", "f", "k1"] + (["sx"] if free_sx else []) + \
        (["Cx", "Cy"] if free_centre else [])

    def linearize(s: _Params):
        pred, J = _project(s, sensor, Xw, True, free_centre, free_sx)
        return (pred - uv).ravel(), J

    def residuals(s: _Params):
        return (_project(s, sensor, Xw, False)[0] - uv).ravel()

    def retract(s: _Params, d: Array) -> _Params:
        i = 8
        sx = s.sx
        if free_sx:
            sx, i = s.sx + d[i], i + 1
        Cx, Cy = (s.Cx + d[i], s.Cy + d[i + 1]) if free_centre else (s.Cx, s.Cy)
        return _Params(geo.matrix_from_rotvec(d[:3]) @ s.R, s.T + d[3:6], s.f + d[6], s.k1 + d[7], sx, Cx, Cy)

    s, report, r, J = dense_levenberg_marquardt(linearize, residuals, retract, p, max_iterations=200)
    if not report.converged:
        raise ConvergenceError(f"Tsai: the refinement did not converge ({report.termination})")
    cov = covariance_after_solve(J, r).global_cov if len(r) > J.shape[1] else None
    return s, names, cov, report
