"""Volumetric calibration of a rig from robot-carried 3-D points (Perez, Cho & Asfour, IJARS 2009).

A robot drives a marked point (its TCP) through the workspace; each camera records the pixel of the
point at every position, the robot its world coordinates.  Per camera that is a non-coplanar 3-D/2-D
point set, so each camera starts from its own DLT (:mod:`rigcal.classical.dlt`), and one
maximum-likelihood bundle adjustment (Stage 1 on a single *station* whose object frame is the world)
then refines every camera's intrinsics and distortion and the rig, with outlier rejection and the
covariance of everything.  The result is a normal :class:`rigcal.result.Calibration`: camera 0 is the
rig frame, ``T_cam0_object[0]`` is ``T_cam0_world``, so every other command works on it.

New points are reconstructed from their pixels in two or more cameras by
:func:`rigcal.measure.triangulation.triangulate` (maximum likelihood, distortion exact, with the
covariance from the pixel noise and the calibration) or by the seed's linear form,
:func:`stereo_reconstruct`: with each camera's projection matrix (m34 = 1), every camera gives two
equations linear in (X, Y, Z), ``(m1 - u m3) . (X, 1) = 0`` and ``(m2 - v m3) . (X, 1) = 0``, four for a
stereo pair, solved by least squares (distortion ignored).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.classical.dlt import check_dlt_points
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import DegenerateDataError, InputError
from rigcal.io.pointcsv import UNITS, PointTable
from rigcal.result import Calibration

Array = NDArray[np.float64]

#: the CSVs must give the same world point per row to within this fraction of the workspace size
SAME_POINT_TOL = 1e-6


def volumetric_dataset(tables: Sequence[PointTable], names: Sequence[str] | None = None,
                       image_sizes: Sequence[tuple[int, int] | None] | None = None,
                       units: str | None = None) -> Dataset:
    """One station (named ``world``) with a view per camera: the rows each camera saw, ids = row index.

    The tables must have the same number of rows and the same world points row by row (the rows are
    the correspondence); their length units must agree (``units`` overrides what the headers say, or
    fills it in); an image size comes from ``image_sizes`` or the table's header.  Raises
    :class:`~rigcal.errors.InputError` naming the file for any mismatch.
    """
    if len(tables) < 1:
        raise InputError("volumetric: give one point CSV per camera")
    names = list(names) if names is not None else [f"cam{i}" for i in range(len(tables))]
    if len(names) != len(tables) or len(set(names)) != len(names):
        raise InputError("volumetric: one distinct camera name per CSV")
    ref = tables[0]
    declared = {t.units for t in tables if t.units is not None}
    if units is None and len(declared) > 1:
        raise InputError(f"volumetric: the CSVs declare different units ({', '.join(sorted(declared))}); give "
                         f"the length unit or make them agree", option="units")
    target = units or next((t.units for t in tables if t.units is not None), None)

    def scale_of(t: PointTable) -> float:
        return UNITS[t.units] / UNITS[target] if (target and t.units) else 1.0

    X_ref = ref.X * scale_of(ref)
    span = float(np.ptp(X_ref, axis=0).max()) if len(X_ref) else 0.0
    views = []
    for i, t in enumerate(tables):
        where = str(t.path) if t.path is not None else f"CSV {i + 1}"
        if len(t.X) != len(ref.X):
            raise InputError(f"{where}: {len(t.X)} rows, but {ref.path or 'the first CSV'} has {len(ref.X)}: every "
                             f"camera's CSV needs one row per point position, in the same order")
        X = t.X * scale_of(t)
        diff = np.abs(X - X_ref)
        if np.any(diff > SAME_POINT_TOL * max(span, 1e-300)):
            row = int(np.argmax(diff.max(axis=1)))
            unit = f" {target}" if target else ""
            if np.allclose(t.X, ref.X, rtol=0, atol=SAME_POINT_TOL * max(float(np.ptp(ref.X, axis=0).max()), 1e-300)):
                raise InputError(f"{where}: its world points are the first CSV's numbers, but in "
                                 f"{t.units or target or 'no unit'} against {ref.units or target or 'no unit'} (a CSV "
                                 "without a '# units:' line is taken in the unit given): give each CSV its units line")
            raise InputError(f"{where}: row {row + 1} has world point {np.round(X[row], 6).tolist()}{unit} but the "
                             f"first CSV has {np.round(X_ref[row], 6).tolist()}{unit}: the CSVs must share the world "
                             "frame and the row order")
        size = (image_sizes[i] if image_sizes is not None and image_sizes[i] is not None else t.image_size)
        if size is None:
            raise InputError(f"{where}: no image size: give '# image size: W H' in the file, or the image size",
                                 option="image_size")
        seen = t.seen
        if seen.sum() < 6:
            raise DegenerateDataError(f"{where}: the camera saw {int(seen.sum())} point positions; a camera needs at "
                                      f"least 6 (not all on one plane)")
        check_dlt_points(X[seen], t.uv[seen], where)     # each camera starts from its DLT: 3-D spread needed
        views.append(View(X[seen], t.uv[seen], (int(size[0]), int(size[1])),
                          point_ids=np.flatnonzero(seen).astype(np.int64), image_path=None))
    return Dataset([Station(views, None, "world")], names)


def calibrate_volumetric(tables: Sequence[PointTable], terms: tuple[str, ...] = (),
                         names: Sequence[str] | None = None,
                         image_sizes: Sequence[tuple[int, int] | None] | None = None, units: str | None = None,
                         estimate_skew: bool = False, reject: bool = True) -> Calibration:
    """Calibrate the rig of ``tables`` (module docstring): the DLT of each camera, then Stage 1's
    maximum-likelihood refinement with the distortion ``terms``.  Returns a
    :class:`~rigcal.result.Calibration` whose single station is the world frame."""
    data = volumetric_dataset(tables, names, image_sizes, units)
    options = Stage1Options(terms=tuple(terms), intrinsics=IntrinsicsOptions(estimate_skew=estimate_skew),
                            reject=reject)
    cal = calibrate_stage1(data, options)
    cal.provenance.update(method="volumetric (DLT per camera, then Stage 1 on one world station)",
                          inputs=[str(t.path) for t in tables if t.path is not None],
                          units=units or next((t.units for t in tables if t.units), None))
    return cal


def projection_matrices(cal: Calibration, station: int = 0) -> list[Array]:
    """Per camera ``K [R | t]`` (3, 4) of ``T_cam_cam0 @ T_cam0_object[station]`` (distortion dropped),
    scaled so that ``m34 = 1`` as the seed writes them."""
    T0 = np.asarray(cal.T_cam0_object[station], dtype=float)
    out = []
    for cam, Tc in zip(cal.cameras, cal.T_cam_cam0):
        P = cam.K @ (np.asarray(Tc, dtype=float) @ T0)[:3]
        out.append(P / P[2, 3])
    return out


def stereo_reconstruct(P: Sequence[ArrayLike], uv: ArrayLike) -> Array:
    """World points (M, 3) from their pixels ``uv`` (C, M, 2) in C >= 2 cameras with projection matrices
    ``P`` (C of (3, 4)), by the seed's linear least squares (module docstring; NaN pixels: not seen).
    Points seen by fewer than 2 cameras are NaN."""
    P = np.asarray(P, dtype=float)
    uv = np.asarray(uv, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (3, 4) or uv.shape[0] != len(P) or uv.ndim != 3 or uv.shape[2] != 2:
        raise InputError(f"stereo_reconstruct: P must be (C, 3, 4) and uv (C, M, 2), got {P.shape} and {uv.shape}")
    C, M = uv.shape[:2]
    seen = np.isfinite(uv).all(axis=2).T                              # (M, C)
    u, v = np.nan_to_num(uv[..., 0]).T, np.nan_to_num(uv[..., 1]).T   # (M, C)
    A = np.concatenate([P[None, :, 0, :] - u[..., None] * P[None, :, 2, :],
                        P[None, :, 1, :] - v[..., None] * P[None, :, 2, :]], axis=1)   # (M, 2C, 4)
    A = A * np.concatenate([seen, seen], axis=1)[..., None]
    X = np.full((M, 3), np.nan)
    ok = seen.sum(axis=1) >= 2
    if ok.any():
        lhs, rhs = A[ok, :, :3], -A[ok, :, 3]
        X[ok] = np.linalg.solve(np.swapaxes(lhs, 1, 2) @ lhs, np.einsum("mki,mk->mi", lhs, rhs)[..., None])[..., 0]
    return X
