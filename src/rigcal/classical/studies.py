"""Seed 001's Monte Carlo: how errors in the sensor data reach each method's extrinsics.

Tiscareño et al. perturb the camera data that DLT and Tsai take as known (pixel pitch dx, dy and
image centre Cx, Cy) by +-5 % Gaussian errors and compare the resulting errors of the camera's
translation and rotation for DLT, Tsai and Zhang (their Table 1).  :func:`sensor_error_monte_carlo`
repeats the experiment with rigcal's implementations on a simulated camera of their set-up (1280 x 1024,
dx = dy = 0.0067 mm, radial distortion k1 = 0.0015 mm^-2 in Tsai's model, f = 16 mm) looking at a
3-D target (two perpendicular 8 x 8 grids of 20 mm pitch) from six positions about 0.7 m away:

* Tsai (non-coplanar) on the first view, with the sensor data perturbed by ``error`` (2 sigma);
* the DLT (linear) on the first view: it takes no sensor data, so its error is the pixel noise and
  the distortion it ignores;
* Zhang: rigcal's Stage 1 on all six views (radial terms to the 7th order).  Nothing is taken as
  known, unless ``zhang_distortion_error`` (the seed's protocol for Zhang: "a radial lens distortion"
  error): the radial coefficients are then held fixed at their true values times ``1 + e`` (e Gaussian,
  ``error`` at 2 sigma), as a Zhang calibration given a wrong distortion would be.

Returns the errors (estimate - truth) of the first view's pose per method, (trials, 6): translation
(target units) then the rotation vector of ``R_est R_true^T`` in degrees.  docs/classical.md shows the
table beside the seed's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.init import initialise
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.classical.dlt import dlt_calibrate
from rigcal.classical.tsai import SensorData, _distort, tsai_calibrate
from rigcal.dataset import Dataset, Station, View

Array = NDArray[np.float64]

SEED_SENSOR = SensorData(dx=0.0067, dy=0.0067, Ncx=1280, Nfx=1280, Cx=640, Cy=512)
SEED_F_MM = 16.0
SEED_K1 = 0.0015
#: rigcal's radial coefficients of that lens (the series of the inverse of Tsai's model, TsaiResult.camera)
_KF = SEED_K1 * SEED_F_MM ** 2
TRUE_RADIAL = {"k1": -_KF, "k2": 3 * _KF ** 2, "k3": -12 * _KF ** 3}


def _target() -> Array:
    g = np.arange(8) * 20.0 - 70
    a, b = np.meshgrid(g, g)
    return np.concatenate([np.stack([a.ravel(), b.ravel(), np.zeros(64)], 1),
                           np.stack([a.ravel(), np.zeros(64), b.ravel() + 80], 1)])


def _pixels(X: Array, T: Array) -> Array:
    s = SEED_SENSOR
    p = X @ T[:3, :3].T + T[:3, 3]
    Xd, Yd, _, _ = _distort(SEED_F_MM * p[:, 0] / p[:, 2], SEED_F_MM * p[:, 1] / p[:, 2], SEED_K1)
    return np.stack([Xd / s.dxp + s.Cx, Yd / s.dy + s.Cy], 1)


def sensor_error_monte_carlo(trials: int = 200, error: float = 0.05, pixel_sigma: float = 0.2,
                             seed: int = 0, zhang_distortion_error: bool = False) -> dict[str, Array]:
    """The experiment of the module docstring: ``{"dlt", "tsai", "zhang"}`` -> (trials, 6) pose errors."""
    rng = np.random.default_rng(seed)
    X = _target()
    views = [geo.transform_from_Rt(geo.matrix_from_rotvec(rng.normal(0, 0.25, 3) + [0.3, 0, 0]),
                                   [rng.normal(0, 20), rng.normal(0, 20), 700 + rng.normal(0, 60)]) for _ in range(6)]
    T_ref = views[0]

    def pose_error(T: Array) -> Array:
        return np.r_[T[:3, 3] - T_ref[:3, 3], np.degrees(geo.rotvec_from_matrix(T[:3, :3] @ T_ref[:3, :3].T))]

    out: dict[str, list[Array]] = {"dlt": [], "tsai": [], "zhang": []}
    sd = error / 2.0
    for _ in range(trials):
        uvs = [_pixels(X, T) + rng.normal(0, pixel_sigma, (len(X), 2)) for T in views]
        sensor = SEED_SENSOR.perturbed(**{k: 1 + rng.normal(0, sd) for k in ("dx", "dy", "Cx", "Cy")})
        out["tsai"].append(pose_error(tsai_calibrate(X, uvs[0], sensor).T_cam_world))
        out["dlt"].append(pose_error(dlt_calibrate(X, uvs[0]).T_cam_world))
        data = Dataset([Station([View(X, uv, (1280, 1024))], name=f"v{i}") for i, uv in enumerate(uvs)], ["cam0"])
        terms = ("radial3", "radial5", "radial7")
        if zhang_distortion_error:
            guess = initialise(data, terms)
            cam = guess.cameras[0]
            wrong = {k: v * (1 + rng.normal(0, sd)) for k, v in TRUE_RADIAL.items()}
            guess.cameras[0] = CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, terms=terms,
                                           distortion=wrong, name=cam.name)
            cal = calibrate_stage1(data, Stage1Options(terms=terms, reject=False,
                                                       intrinsics=IntrinsicsOptions(fixed=tuple(TRUE_RADIAL))),
                                   initial=guess)
        else:
            cal = calibrate_stage1(data, Stage1Options(terms=terms, reject=False))
        out["zhang"].append(pose_error(cal.T_cam0_object[0]))
    return {m: np.array(v) for m, v in out.items()}


def table_markdown(errors: dict[str, Array]) -> str:
    """The seed's Table 1 layout: mean and std of each pose error per method."""
    names = ["Tx (mm)", "Ty (mm)", "Tz (mm)", "Rx (deg)", "Ry (deg)", "Rz (deg)"]
    lines = ["| | DLT mean | DLT std | Tsai mean | Tsai std | Zhang mean | Zhang std |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for i, n in enumerate(names):
        lines.append(f"| {n} | " + " | ".join(f"{errors[m][:, i].mean():.4g} | {errors[m][:, i].std():.4g}"
                                              for m in ("dlt", "tsai", "zhang")) + " |")
    return "\n".join(lines)
