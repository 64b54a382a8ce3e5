"""The camera-projector pipelines of seed 001, as deterministic functions of their perturbed inputs.

A pipeline calibrates the camera (``dlc``: the DLT of the first view of the 3-D target; ``tsai``: Tsai's
non-coplanar method on it, with the sensor data ``dx, dy, Cu, Cv`` as inputs; ``zhang``: rigcal's Stage
1 on every view, radial terms to the 7th order, in the Monte Carlo started from the noise-free
calibration, :func:`nominal_zhang_guess`), then the projector by DLT through that camera (the
camera's pixels of the projected points back-projected onto their known planes give the 3-D points
the projector's exact pixels are matched with), and measures:

* ``Tx Ty Tz`` (mm), ``Rx Ry Rz`` (degrees): the camera's pose error in the world (translation
  difference; rotation vector of ``R_est R_true^T``); ``Tx_p ... Rz_p`` the projector's;
* ``Xc Yc``: the mean error of the test points on z = 0 back-projected from their true camera pixels
  through the estimated camera; ``Xp Yp`` through the estimated projector; ``Xcp Ycp`` triangulated
  from both pixels with both estimates (the scanner's measurement).

Inputs (:data:`INPUTS`): ``pixel_sigma`` (px) the camera's pixel noise on every observation; relative
errors of ``dx dy Cu Cv`` (Tsai's sensor data) and of ``k1`` (Zhang given the distortion: its radial
terms held at the truth's times ``1 + e``).  A pipeline's value is ``evaluate(scene, pipeline, inputs)``
for a concrete draw of the inputs (:class:`Draw`), so the Monte Carlo and the first-order propagation
(finite differences, :mod:`rigcal.montecarlo.firstorder`) run the same code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.init import InitialGuess, initialise
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import CameraModel
from rigcal.classical.dlt import dlt_calibrate
from rigcal.classical.tsai import tsai_calibrate
from rigcal.dataset import Dataset, Station, View
from rigcal.measure.triangulation import triangulate_rays
from rigcal.montecarlo.scene import Scene, plane_intersection, tsai_rays

Array = NDArray[np.float64]

QUANTITIES = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz", "Tx_p", "Ty_p", "Tz_p", "Rx_p", "Ry_p", "Rz_p",
              "Xc", "Yc", "Xp", "Yp", "Xcp", "Ycp")
#: the pipelines and the inputs each takes (beside the pixel noise every one has)
PIPELINES: dict[str, tuple[str, ...]] = {
    "dlc-dlc": (),
    "tsai-dlc": ("dx", "dy", "Cu", "Cv"),
    "zhang-dlc": ("k1",),
}
RELATIVE_INPUTS = ("dx", "dy", "Cu", "Cv", "k1")
ZHANG_TERMS = ("radial3", "radial5", "radial7")


@dataclass
class Draw:
    """One trial's inputs: relative errors of the scalar inputs, and the pixel noise of the target views
    (views, 128, 2) and of the camera's observations of the projected points (P, 2)."""

    factors: dict[str, float] = field(default_factory=dict)
    noise_target: Array | None = None
    noise_projected: Array | None = None


@dataclass
class CameraEstimate:
    """What a camera calibration gives the rest of the pipeline: its pose and a back-projection."""

    T_cam_world: Array
    rays: object           # callable (uv (n, 2)) -> normalised rays (n, 2)
    measure_rays: object = None    # the rays the measurement uses (default: ``rays``)

    def measuring(self, uv: Array) -> Array:
        return (self.measure_rays or self.rays)(uv)


def _camera(scene: Scene, pipeline: str, draw: Draw, zhang_initial=None) -> CameraEstimate:
    spec = scene.spec
    uv = [u + (0.0 if draw.noise_target is None else draw.noise_target[k]) for k, u in enumerate(scene.uv_target)]
    f = draw.factors
    if pipeline == "dlc-dlc":
        r = dlt_calibrate(scene.X_target, uv[0])
        Kinv = np.linalg.inv(r.K)
        return CameraEstimate(r.T_cam_world, lambda p: (np.column_stack([p, np.ones(len(p))]) @ Kinv.T)[:, :2])
    if pipeline == "tsai-dlc":
        sensor = spec.sensor.perturbed(dx=1.0 + f.get("dx", 0.0), dy=1.0 + f.get("dy", 0.0),
                                       Cx=1.0 + f.get("Cu", 0.0), Cy=1.0 + f.get("Cv", 0.0))
        r = tsai_calibrate(scene.X_target, uv[0], sensor)
        # seed 001's protocol (SceneSpec.tsai_measures_nominal): the scanner then works with its nominal
        # camera data and the calibrated f, k1, pose — for the projector's points and the measurements
        used = spec.sensor if spec.tsai_measures_nominal else r.sensor
        return CameraEstimate(r.T_cam_world, lambda p: tsai_rays(used, r.f, r.k1, p, r.sensor.sx))
    if pipeline == "zhang-dlc":
        data = Dataset([Station([View(scene.X_target, u, (spec.width, spec.height))], name=f"v{i}")
                        for i, u in enumerate(uv)], ["cam0"])
        if "k1" in f:
            guess = initialise(data, ZHANG_TERMS)
            c = guess.cameras[0]
            wrong = {k: v * (1.0 + f["k1"]) for k, v in scene.camera_model.distortion.items()}
            guess.cameras[0] = CameraModel(c.width, c.height, c.fx, c.fy, c.cx, c.cy, terms=ZHANG_TERMS,
                                           distortion=wrong, name=c.name)
            cal = calibrate_stage1(data, Stage1Options(terms=ZHANG_TERMS, reject=False,
                                                       intrinsics=IntrinsicsOptions(fixed=("k1", "k2", "k3"))),
                                   initial=guess)
        else:
            cal = calibrate_stage1(data, Stage1Options(terms=ZHANG_TERMS, reject=False), initial=zhang_initial)
        cam = cal.cameras[0]
        return CameraEstimate(np.asarray(cal.T_cam0_object[0], dtype=float), lambda p: cam.unproject(p)[:, :2])
    raise KeyError(pipeline)


def pose_error(T: Array, T_true: Array) -> Array:
    """(6,): translation difference (mm), then the rotation vector of ``R R_true^T`` in degrees."""
    return np.r_[T[:3, 3] - T_true[:3, 3], np.degrees(geo.rotvec_from_matrix(T[:3, :3] @ T_true[:3, :3].T))]


def downstream(scene: Scene, cam: CameraEstimate, draw: Draw) -> Array:
    """The projector's DLT through the camera estimate, and every quantity (:data:`QUANTITIES`)."""
    uv_pc = scene.uv_projected + (0.0 if draw.noise_projected is None else draw.noise_projected)
    X_est = plane_intersection(cam.rays(uv_pc), cam.T_cam_world, scene.plane_z)
    proj = dlt_calibrate(X_est, scene.proj_uv)
    T_pw = proj.T_cam_world
    # measurement errors on the test points (z = 0)
    z = scene.spec.test_z
    Xc = plane_intersection(cam.measuring(scene.uv_test_cam), cam.T_cam_world, z)
    Kp_inv = np.linalg.inv(proj.K)
    rays_p = (np.column_stack([scene.uv_test_proj, np.ones(len(scene.uv_test_proj))]) @ Kp_inv.T)[:, :2]
    Xp = plane_intersection(rays_p, T_pw, z)
    Xcp = triangulate_rays([cam.measuring(scene.uv_test_cam), rays_p], np.stack([cam.T_cam_world, T_pw]))
    truth = scene.X_test
    err = [np.mean(E[:, k] - truth[:, k]) for E in (Xc, Xp, Xcp) for k in (0, 1)]
    return np.r_[pose_error(cam.T_cam_world, scene.T_cam_world), pose_error(T_pw, scene.T_proj_world), err]


def nominal_zhang_guess(scene: Scene) -> InitialGuess:
    """Stage 1's start for every Zhang trial: the noise-free calibration of the scene (its cameras and
    view poses).  A trial's data differ from it by the noise, so LM starts next to its optimum and
    skips the homographies (about half the time of a cold start; the optimum is the same)."""
    spec = scene.spec
    data = Dataset([Station([View(scene.X_target, u, (spec.width, spec.height))], name=f"v{i}")
                    for i, u in enumerate(scene.uv_target)], ["cam0"])
    cal = calibrate_stage1(data, Stage1Options(terms=ZHANG_TERMS, reject=False))
    poses = [np.asarray(T, dtype=float) for T in cal.T_cam0_object]
    return InitialGuess([cal.cameras[0]], [np.eye(4)], poses, [poses])


def evaluate(scene: Scene, pipeline: str, draw: Draw, zhang_initial: InitialGuess | None = None) -> Array:
    """The quantities (:data:`QUANTITIES`) of one run of ``pipeline`` on ``draw`` (``zhang_initial``: Stage
    1's start for ``zhang-dlc``, e.g. :func:`nominal_zhang_guess`; default a cold start)."""
    return downstream(scene, _camera(scene, pipeline, draw, zhang_initial), draw)
