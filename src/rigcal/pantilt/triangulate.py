"""Triangulation of points with calibrated pan-tilt cameras, at any robot reading and pan/tilt angles.

Per configuration the point X (robot base) minimises the pixel error over the cameras that see it
(Gauss-Newton from the midpoint of the rays; seed 004's use of the calibrated head).  Covariance,
first order at the solution with ``H = d uv / d X`` (2C, 3) and ``H_theta = d uv / d theta`` over the
calibration's estimated parameters: ``sigma^2 (H^T H)^-1`` from the pixel noise plus ``G Sigma G^T``,
``G = (H^T H)^-1 H^T H_theta``, from the calibration's own covariance Sigma (the same in every
configuration: it does not average out over repeated measurements).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.errors import DegenerateDataError, InputError
from rigcal.io.pantilt import PanTiltObservations
from rigcal.pantilt.calibrate import PanTiltCalibration, robot_internal, to_internal
from rigcal.pantilt.model import DISTORTION, PARAMS, camera_frames, project

Array = NDArray[np.float64]

ITERATIONS = 20


@dataclass
class PanTiltPoints:
    """Per configuration label: the point (3,), its covariance (3, 3) and the pixel RMS."""

    configs: list[str]
    X: Array
    cov: Array
    rms_px: Array

    @property
    def std(self) -> Array:
        return np.sqrt(np.maximum(np.einsum("nii->ni", self.cov), 0.0))


def _camera_rays(cal: PanTiltCalibration, camera: str, robot: Array, pan: Array, tilt: Array, uv: Array
                 ) -> tuple[Array, Array]:
    """Centres (N, 3) and unit directions (N, 3) in the base of the rays through pixels ``uv`` (N, 2),
    ignoring distortion (for the start only)."""
    th = cal.theta(camera)
    R, t = camera_frames(th, robot, pan, tilt)
    f, u0, v0, px, py = (th[k] for k in ("f", "u0", "v0", "px", "py"))
    centre3 = np.array([u0 / px, v0 / py, -f])
    # the ray through the pixel goes from the centre to the sensor point (u/px, v/py, 0)
    d3 = np.column_stack([uv[:, 0] / px - centre3[0], uv[:, 1] / py - centre3[1], np.full(len(uv), f)])
    d = np.einsum("nij,nj->ni", R, d3)
    return np.einsum("nij,j->ni", R, centre3) + t, d / np.linalg.norm(d, axis=1, keepdims=True)


def triangulate_pantilt(cal: PanTiltCalibration, obs: PanTiltObservations, pixel_sigma: float | None = None,
                        with_calibration_covariance: bool = True) -> PanTiltPoints:
    """One point per configuration label of ``obs`` (rows of two or more cameras), module docstring."""
    sigma = cal.sigma_px if pixel_sigma is None else float(pixel_sigma)
    labels = list(dict.fromkeys(obs.config))
    unknown = sorted(set(obs.camera) - set(cal.cameras))
    if unknown:
        raise InputError(f"camera {unknown[0]!r} is not one of the calibration's ({', '.join(cal.cameras)})")
    robot_all = robot_internal(obs.robot)
    pan_all, tilt_all = np.radians(obs.pan), np.radians(obs.tilt)
    rows = {lab: [i for i, c in enumerate(obs.config) if c == lab] for lab in labels}
    for lab, idx in rows.items():
        if len({obs.camera[i] for i in idx}) < 2:
            raise DegenerateDataError(f"config {lab}: seen by one camera only (triangulation needs two)")
    # the start: the midpoint of the first two rays of every configuration
    starts = []
    for lab in labels:
        cs, ds = [], []
        for i in rows[lab][:2]:
            c, d = _camera_rays(cal, obs.camera[i], robot_all[i:i + 1], pan_all[i:i + 1], tilt_all[i:i + 1],
                                obs.uv[i:i + 1])
            cs.append(c[0])
            ds.append(d[0])
        A = sum(np.eye(3) - np.outer(d, d) for d in ds)
        b = sum((np.eye(3) - np.outer(d, d)) @ c for c, d in zip(cs, ds))
        starts.append(np.linalg.solve(A, b))
    X = np.array(starts)
    point_of_row = np.array([labels.index(c) for c in obs.config])
    cams = list(cal.cameras)
    free = cal.free_names
    col = {n: k for k, n in enumerate(free)}

    def terms(X: Array, jac_theta: bool):
        r = np.zeros((len(obs.config), 2))
        H = np.zeros((len(obs.config), 2, 3))
        Ht = np.zeros((len(obs.config), 2, len(free))) if jac_theta else None
        for name in cams:
            sel = np.flatnonzero(np.array(obs.camera) == name)
            if not sel.size:
                continue
            names = PARAMS + (DISTORTION if cal.distortion.get(name) else ())
            uv, Jt, JX = project(to_internal(cal.cameras[name]), robot_all[sel], pan_all[sel], tilt_all[sel],
                                 X[point_of_row[sel]], True, names)
            r[sel] = uv - obs.uv[sel]
            H[sel] = JX
            if jac_theta:
                for k, p in enumerate(names):
                    if f"{name}.{p}" in col:
                        Ht[sel, :, col[f"{name}.{p}"]] = Jt[:, :, k]
        return r, H, Ht

    for _ in range(ITERATIONS):
        r, H, _ = terms(X, False)
        N = np.zeros((len(labels), 3, 3))
        g = np.zeros((len(labels), 3))
        np.add.at(N, point_of_row, np.einsum("nki,nkj->nij", H, H))
        np.add.at(g, point_of_row, np.einsum("nki,nk->ni", H, r))
        dX = -np.linalg.solve(N, g[..., None])[..., 0]
        X = X + dX
        if np.max(np.abs(dX)) < 1e-10 * (1 + np.max(np.abs(X))):
            break
    r, H, Ht = terms(X, with_calibration_covariance)
    N = np.zeros((len(labels), 3, 3))
    np.add.at(N, point_of_row, np.einsum("nki,nkj->nij", H, H))
    Ninv = np.linalg.inv(N)
    cov = sigma ** 2 * Ninv
    if with_calibration_covariance:
        HtHt = np.zeros((len(labels), 3, len(free)))
        np.add.at(HtHt, point_of_row, np.einsum("nki,nkj->nij", H, Ht))
        G = -Ninv @ HtHt
        cov = cov + G @ cal.covariance @ np.swapaxes(G, 1, 2)
    sq = np.zeros(len(labels))
    counts = np.zeros(len(labels))
    np.add.at(sq, point_of_row, np.sum(r ** 2, axis=1))
    np.add.at(counts, point_of_row, 1)
    return PanTiltPoints(labels, X, cov, np.sqrt(sq / counts))
