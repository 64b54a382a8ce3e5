"""Stage 2 from a Stage 1 calibration: choose the data, run a method, return the result (CalLab Stage 2/3).

The inputs come from a :class:`rigcal.result.Calibration`: its solved station poses ``T_cam0_object``
(and their covariance) and the robot readings ``T_world_tcp`` of the same stations — from the .pts
files, or given separately (a poses file, :mod:`rigcal.io.poses`).  In the generic ``A_s X = Z B_s``
form (:mod:`rigcal.handeye.closed_form`):

* eye-in-hand (camera rig on the TCP, target fixed): ``X = T_tcp_cam0``, ``Z = T_world_object``,
  ``B_s = T_object_cam0_s``;
* eye-to-hand (rig fixed, target on the TCP): ``X = T_tcp_object``, ``Z = T_world_cam0``,
  ``B_s = T_cam0_object_s``.

Methods: the closed forms (``tsai``, ``park``, ``horaud``, ``andreff``, ``daniilidis`` for AX = XB,
``shah``, ``li`` for AX = ZB), ``optimal`` (the adaptive SE(3) metric, :mod:`rigcal.handeye.optimal`,
the default) and ``reprojection`` (pixel errors, :mod:`rigcal.handeye.reprojection`).  Every method
is followed by Stage 3 (:mod:`rigcal.handeye.stage3`).  The result is a
:class:`rigcal.result.HandEyeResult`; the calibration is not changed (the job
:func:`rigcal.pipeline.jobs.run_handeye` attaches the result to ``Calibration.handeye``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from rigcal.arguments import check_options
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.init import InitialGuess
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1, inlier_dataset
from rigcal.errors import DegenerateDataError
from rigcal.geometry import dx_inverse_pose, invert_transform
from rigcal.handeye.closed_form import (
    AX_XB_METHODS,
    AX_ZB_METHODS,
    DegenerateMotionError,
    check_motion,
    solve_closed_form,
)
from rigcal.handeye.optimal import SOLVERS, OptimalResult, error_model_jacobians, optimal_handeye
from rigcal.handeye.reprojection import refine_reprojection
from rigcal.handeye.stage3 import positioning_accuracy
from rigcal.result import (  # the result types live in the base layer; re-exported here
    Calibration,
    HandEyeResult,
    check_calibration,
    frame_names,
)

Array = NDArray[np.float64]

__all__ = ["METHODS", "HandEyeOptions", "HandEyeResult", "HandEyeError", "handeye_inputs", "calibrate_handeye",
           "frame_names"]

METHODS = ("optimal",) + AX_XB_METHODS + AX_ZB_METHODS + ("reprojection",)


class HandEyeError(DegenerateDataError):
    """The data cannot determine the hand-eye transforms (the message says why)."""


@dataclass
class HandEyeOptions:
    method: str = "optimal"
    eye_to_hand: bool = False
    solver: str = "nelder-mead"            # optimal method: "nelder-mead" (CalLab's default) or "lm"
    estimate_pattern_scale: bool = False
    joint: bool = False                    # reprojection method: intrinsics and rig too
    camera_covariance: bool = True         # optimal method: the camera poses' covariance in the error model

    def __post_init__(self) -> None:
        # names as a user types them (--method Tsai, method="LM"); then every value checked here, at the boundary
        if isinstance(self.method, str):
            self.method = self.method.strip().lower()
        if isinstance(self.solver, str):
            self.solver = self.solver.strip().lower()
        self.check()

    def check(self) -> "HandEyeOptions":
        if self.method not in METHODS:
            raise HandEyeError(f"unknown hand-eye method {self.method!r}; choose one of {', '.join(METHODS)}",
                               option="method")
        if self.solver not in SOLVERS:
            raise HandEyeError(f"unknown solver {self.solver!r}; choose one of {', '.join(SOLVERS)}", option="solver")
        if self.estimate_pattern_scale and self.method not in ("optimal", "reprojection"):
            raise HandEyeError("the pattern scale can be estimated by the optimal and reprojection methods only")
        if self.joint and self.method != "reprojection":
            raise HandEyeError(f"joint refinement of the intrinsics and the rig applies to the reprojection method "
                               f"only, not to {self.method!r}", option="joint")
        return self


def handeye_inputs(cal: Calibration, eye_to_hand: bool = False, T_world_tcp: Sequence[Array | None] | None = None
                   ) -> tuple[Array, Array, Array, list[int]]:
    """``(A, B, B_cov, stations)`` from a calibration: the stations with both a solved pose and a reading.

    ``T_world_tcp`` overrides the calibration's readings (one entry per station, None where missing).
    ``B_cov`` (6n, 6n) is the Stage 1 joint covariance of the poses (correlated through the shared
    intrinsics) carried over to B (inverted poses for eye-in-hand).
    """
    readings = list(cal.T_world_tcp if T_world_tcp is None else T_world_tcp)
    if len(readings) != len(cal.station_names):
        raise HandEyeError(f"{len(readings)} robot poses for {len(cal.station_names)} stations")
    stations = [s for s, T in enumerate(cal.T_cam0_object) if T is not None and readings[s] is not None]
    if len(stations) < 3:
        raise HandEyeError(f"hand-eye calibration needs at least 3 stations with a solved pose and a robot "
                           f"reading; there are {len(stations)}")
    A = np.stack([np.asarray(readings[s], float) for s in stations])
    if np.allclose(A, A[0], atol=1e-12):
        raise HandEyeError(f"all {len(A)} robot readings are the same pose: the stations have no robot poses "
                           "(the .pts files' #World to TCP lines are placeholders?)", option="poses")
    T = np.stack([cal.T_cam0_object[s] for s in stations])
    cov = cal.stations_joint_covariance(stations)
    if eye_to_hand:
        return A, T, cov, stations
    B = invert_transform(T)
    if cov is not None:
        n = len(stations)
        J = dx_inverse_pose(T)                                           # (n, 6, 6), block-diagonal
        cov = np.einsum("aij,ajbk,blk->aibl", J, cov.reshape(n, 6, n, 6), J).reshape(6 * n, 6 * n)
    return A, B, cov, stations


def closed_form_for_setup(A: Array, B: Array, method: str, eye_to_hand: bool) -> tuple[Array, Array]:
    """A closed form in the formulation OpenCV documents for the setup, so results compare one to one.

    Eye-to-hand with an AX = XB method: the motions are formed on the camera side, i.e. the
    problem is solved for ``A' = A^-1``, ``B' = B^-1`` (``A'_s Z = X B'_s``), whose "X" is our Z =
    T_world_cam0 (OpenCV: pass base2gripper, get cam2base); X is then averaged from the stations.
    """
    if eye_to_hand and method in AX_XB_METHODS:
        Zp, Xp = solve_closed_form(invert_transform(A), invert_transform(B), method)
        return Xp, Zp
    return solve_closed_form(A, B, method)


def _profile_cost(A: Array, B: Array, X: Array, Z: Array) -> float:
    """``log sum|t|^2 + log sum|w|^2``: the pose-error likelihood with both sigmas profiled out."""
    e = error_model_jacobians(A, B, X, Z)[0]
    return math.log(float(np.sum(e[:, 3:] ** 2)) + 1e-300) + math.log(float(np.sum(e[:, :3] ** 2)) + 1e-300)


def _closed_form_start(A: Array, B: Array) -> tuple[Array, Array, str]:
    """The closed form (Shah, Park) with the lowest pose-error cost: the nonlinear methods' start."""
    best = None
    for m in ("shah", "park"):
        try:
            X, Z = solve_closed_form(A, B, m)
        except DegenerateMotionError:
            continue
        c = _profile_cost(A, B, X, Z)
        if best is None or c < best[0]:
            best = (c, X, Z, m)
    if best is None:
        raise HandEyeError("no closed-form method could start the nonlinear fit (degenerate motion)")
    return best[1], best[2], best[3]


def _sigmas_from_errors(e: Array, n_par: int = 12) -> tuple[float, float]:
    n = len(e)
    dof = 6.0 * n / max(6.0 * n - n_par, 1.0)
    return (math.sqrt(dof * float(np.sum(e[:, 3:] ** 2)) / (3 * n)),
            math.sqrt(dof * float(np.sum(e[:, :3] ** 2)) / (3 * n)))


def calibrate_handeye(cal: Calibration, options: HandEyeOptions | None = None,
                      T_world_tcp: Sequence[Array | None] | None = None) -> HandEyeResult:
    """Hand-eye calibration (Stage 2) and positioning accuracy (Stage 3) from a Stage 1 calibration.

    ``cal`` is a :class:`rigcal.result.Calibration` (its station poses ``T_cam0_object`` and their
    covariance); ``T_world_tcp`` (one (4, 4) reading or None per station) overrides its robot
    readings.  Returns the :class:`rigcal.result.HandEyeResult` (X, Z with the frames of the set-up,
    module docstring); ``cal`` is left unchanged (attach the result with ``cal.handeye = result``,
    as :func:`rigcal.pipeline.jobs.run_handeye` does).  Raises :class:`HandEyeError` for unusable
    data: fewer than 3 stations, degenerate motion (all rotation axes parallel, too little
    rotation), an unknown method.
    """
    check_calibration(cal, "calibrate_handeye")
    check_options(options, HandEyeOptions, "calibrate_handeye", "e.g. rigcal.HandEyeOptions(method='optimal')")
    try:
        return _calibrate_handeye(cal, options, T_world_tcp)
    except DegenerateMotionError as e:
        raise HandEyeError(str(e)) from e


def _calibrate_handeye(cal: Calibration, options: HandEyeOptions | None,
                       T_world_tcp: Sequence[Array | None] | None) -> HandEyeResult:
    t0 = time.perf_counter()
    opt = (options or HandEyeOptions()).check()
    A, B, B_cov, stations = handeye_inputs(cal, opt.eye_to_hand, T_world_tcp)
    check_motion(A, B)
    setup = "eye-to-hand" if opt.eye_to_hand else "eye-in-hand"
    names = [cal.station_names[s] for s in stations]
    res = HandEyeResult(setup=setup, method=opt.method, X=np.eye(4), Z=np.eye(4), stations=names)
    object_scale = (1.0, 1.0, 1.0)
    if opt.method in AX_XB_METHODS + AX_ZB_METHODS:
        X, Z = closed_form_for_setup(A, B, opt.method, opt.eye_to_hand)
        e = error_model_jacobians(A, B, X, Z)[0]
        sig_t, sig_r = _sigmas_from_errors(e)
        res.X, res.Z, res.sigma_t, res.sigma_r = X, Z, sig_t, sig_r
        res.solver = {"termination": "closed form", "converged": True}
        robot_e = e
    elif opt.method == "optimal":
        X0, Z0, start = _closed_form_start(A, B)
        o: OptimalResult = optimal_handeye(A, B, X0, Z0, B_cov=B_cov if opt.camera_covariance else None,
                                           solver=opt.solver, estimate_scale=opt.estimate_pattern_scale)
        res.X, res.Z, res.sigma_t, res.sigma_r = o.X, o.Z, o.sigma_t, o.sigma_r
        res.names, res.covariance = o.names, o.covariance
        res.solver = dict(o.report.to_dict(), solver=o.solver, start=start, ratio_iterations=o.ratio_iterations,
                          ratio_converged=o.ratio_converged, camera_covariance=B_cov is not None and
                          opt.camera_covariance)
        if opt.estimate_pattern_scale:
            res.pattern_scale = {"scale": o.scale, "std": o.std()["pattern.scale"]}
            object_scale = (o.scale, o.scale, o.scale)
        robot_e = o.robot_errors
    else:
        X0, Z0, start = _closed_form_start(A, B)
        r = refine_reprojection(cal, A, stations, X0, Z0, eye_to_hand=opt.eye_to_hand, joint=opt.joint,
                                estimate_pattern_scale=opt.estimate_pattern_scale)
        res.X, res.Z = r.X, r.Z
        res.names, res.covariance = list(r.names), r.covariance
        res.solver = dict(r.report.to_dict(), solver="lm", start=start, rms_px=r.rms, joint=opt.joint)
        if r.pattern_scale is not None:
            sx, sy = (float(v) for v in r.pattern_scale)
            std = r.std()
            res.pattern_scale = {"sx": sx, "sy": sy, "sx_std": std.get("pattern.sx"), "sy_std": std.get("pattern.sy")}
            object_scale = (sx, sy, 1.0)
        if opt.joint:
            # X, Z belong to the jointly fitted cameras: Stage 3 sees the stations through them too
            res.cameras = list(r.cameras)
            cal = _with_joint_cameras(cal, r.cameras, r.T_cam_cam0, stations, object_scale)
            B = _station_poses(cal, stations, opt.eye_to_hand)
        e = error_model_jacobians(A, B, r.X, r.Z)[0]
        res.sigma_t, res.sigma_r = _sigmas_from_errors(e)
        robot_e = e
    res.stage3 = positioning_accuracy(cal, stations, A, res.X, res.Z, robot_e, res.sigma_t, res.sigma_r,
                                      eye_to_hand=opt.eye_to_hand, object_scale=object_scale)
    _sanity_checks(cal, res, stations)
    res.seconds = time.perf_counter() - t0
    return res


def _station_poses(cal: Calibration, stations: list[int], eye_to_hand: bool) -> Array:
    """B of :func:`handeye_inputs` for ``stations``: ``T_cam0_object``, inverted for eye-in-hand."""
    T = np.stack([np.asarray(cal.T_cam0_object[s], float) for s in stations])
    return T if eye_to_hand else invert_transform(T)


def _with_joint_cameras(cal: Calibration, cameras: list, T_cam_cam0: list, stations: list[int],
                        object_scale: Sequence[float]) -> Calibration:
    """A copy of ``cal`` with the jointly fitted cameras and rig, and its station poses re-solved through
    them (every intrinsic held; the inliers of Stage 1; the object points times ``object_scale``), so
    that Stage 3's B and reprojection are those of the model X, Z were fitted with."""
    data, ids, _ = inlier_dataset(cal)
    scale = np.asarray(object_scale, float)
    for st in data.stations:
        for v in st.views:
            v.object_points = v.object_points * scale
    poses = [np.asarray(cal.T_cam0_object[s], float) for s in ids]
    rig = [np.asarray(T, float) for T in T_cam_cam0]
    start = InitialGuess(list(cameras), rig, poses, [[T @ P for P in poses] for T in rig])
    held = IntrinsicsOptions(camera_fixed={c.name: tuple(c.param_names) for c in cameras})
    solved = calibrate_stage1(data, Stage1Options(model=cameras[0].model, terms=cameras[0].terms, reject=False,
                                                  intrinsics=held), initial=start)
    T_cam0_object = list(cal.T_cam0_object)
    for k, s in enumerate(ids):
        T_cam0_object[s] = solved.T_cam0_object[k]
    return dataclasses.replace(cal, cameras=list(cameras), T_cam_cam0=rig, T_cam0_object=T_cam0_object)


#: a right set-up with the right units has world->TCP errors far below these
IMPLAUSIBLE_ROTATION_DEG = 5.0
IMPLAUSIBLE_TRANSLATION_FRACTION = 0.1     # of the median camera-target distance


def _sanity_checks(cal: Calibration, res: HandEyeResult, stations: list[int]) -> None:
    """Warnings for results that cannot be right, or whose std cannot be trusted (in ``res.warnings``)."""
    s3 = res.stage3
    if s3 is None:
        return
    dist = float(np.median([np.linalg.norm(cal.T_cam0_object[s][:3, 3]) for s in stations]))
    t_rms = float(np.sqrt(np.mean(s3.translation_error ** 2)))
    r_rms = float(np.sqrt(np.mean(s3.rotation_error_deg ** 2)))
    if r_rms > IMPLAUSIBLE_ROTATION_DEG or t_rms > IMPLAUSIBLE_TRANSLATION_FRACTION * dist:
        res.implausible = True
        res.warnings.append(
            f"implausible robot errors: RMS {t_rms:.4g} (length units) and {r_rms:.3g} deg, with the target "
            f"{dist:.4g} from the camera: check the set-up (camera on the TCP or fixed in the world) and the "
            "units of the robot poses (lengths, angles) and of the target")
    stage1 = cal.rms
    if res.method == "reprojection" and s3.reprojection_rms_measured.size and \
            float(np.sqrt(np.nanmean(s3.reprojection_rms_measured ** 2))) > 2.0 * stage1:
        res.warnings.append(
            "the robot's errors show in the reprojection method's pixels "
            f"(RMS {float(np.sqrt(np.nanmean(s3.reprojection_rms_measured ** 2))):.3g} px through X, Z against "
            f"{stage1:.3g} px in Stage 1): its std are made robust to them (per-station sandwich), which with "
            "few stations still underestimates them (about 2x at 15 stations); the optimal method models the "
            "robot's errors")
