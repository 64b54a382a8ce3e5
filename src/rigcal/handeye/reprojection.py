"""The reprojection hand-eye method: X and Z (optionally intrinsics, rig, pattern scale) by pixel residuals.

This is CalLab's Stage 2 option "Minimize projection errors" (CalLab/CalDe manual, Stage 2): instead
of comparing poses, the hand-eye transforms are chosen so that the camera poses *implied by the robot*
reproject the target points onto the detected image points.  With independent Gaussian pixel noise
and exact robot readings this is the maximum-likelihood estimate.  Optionally the camera intrinsics
and the rig extrinsics are refined jointly, and the unknown dimensions of the pattern are estimated
(Strobl & Hirzinger, "More accurate camera and hand-eye calibrations with unknown grid pattern
dimensions", ICRA 2008): a planar grid printed with a slightly wrong scale (printer, paper) biases
the camera's focal length and distance; the robot's metric translations make the absolute scale
observable, so ``sx, sy`` can be estimated together with X and Z.

Frames and conventions (DESIGN section 2): ``T_a_b`` maps frame-b points into frame a.  The hand-eye
problem is written in the generic ``A_s X = Z B_s`` form, ``A_s = T_world_tcp_s`` the robot reading of
station ``s``:

* eye-in-hand (rig on the TCP, target fixed): ``X = T_tcp_cam0``, ``Z = T_world_object``,
  ``B_s = T_object_cam0_s``, so the station pose implied by the robot is
  ``T_cam0_object_s = X^-1 A_s^-1 Z``;
* eye-to-hand (rig fixed, target on the TCP): ``X = T_tcp_object``, ``Z = T_world_cam0``,
  ``B_s = T_cam0_object_s = Z^-1 A_s X``.

Observation ``m`` (station s, camera c, object point ``x``) is predicted as::

    p_cam0 = T_cam0_object_s(X, Z, A_s) @ S x,      S = diag(sx, sy, 1)
    p_cam  = T_cam_cam0[c] @ p_cam0                 (identity for camera 0: the gauge)
    uv     = project_c(p_cam)

and the residual is ``uv - uv_observed`` (pixels).

Perturbations (the same as the Stage 1 bundle adjustment and the optimal SE(3) method, so the
covariances are comparable): a pose ``T = (R, t)`` is updated by ``(w, d)`` as ``R <- exp([w]x) R``,
``t <- t + d`` (w in rad, d in length units).  The Jacobian of ``R p`` with respect to ``w`` is then
``-[R p]x``, and that of ``R^T (p - t)`` (an inverted pose) is ``R^T [p - t]x`` for ``w`` and
``-R^T`` for ``d``.  Intrinsics enter through Stage 1's free map ``theta = theta0 + M z``.

Parameter order and names: ``X.rx X.ry X.rz X.tx X.ty X.tz Z.rx ... Z.tz``; with ``joint`` each
camera's free intrinsics (``left.fx``, ...; :attr:`Calibration.free_maps`, ``CameraModel.param_names``)
and the rig extrinsics of cameras 1.. (``right.rig.rx`` ... ``right.rig.tz``); then ``pattern.sx
pattern.sy`` when the pattern scale is estimated.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigcal import geometry as geo
from rigcal.calib.stage1 import CalibrationError
from rigcal.camera import CameraModel
from rigcal.errors import DegenerateDataError, InputError
from rigcal.result import Calibration
from rigcal.solve import covariance_after_solve, dense_levenberg_marquardt, scaled_inverse
from rigcal.solve.lm import SolverReport

Array = NDArray[np.float64]

__all__ = ["ReprojectionResult", "ReprojectionState", "ReprojectionProblem", "build_reprojection_problem",
           "refine_reprojection"]

_POSE_KEYS = ("rx", "ry", "rz", "tx", "ty", "tz")
MIN_STATIONS = 3


@dataclass
class ReprojectionState:
    """Current parameter values of the reprojection problem.

    ``R_X, t_X`` and ``R_Z, t_Z``: rotation (3, 3) and translation (3,) of X and Z; ``theta``: per camera
    the full intrinsic vector (``CameraModel.param_names``); ``R_rig`` (n_cam, 3, 3), ``t_rig`` (n_cam, 3):
    ``T_cam_cam0`` of every camera; ``scale`` (2,): ``sx, sy``.
    """

    R_X: Array
    t_X: Array
    R_Z: Array
    t_Z: Array
    theta: list[Array]
    R_rig: Array
    t_rig: Array
    scale: Array

    @property
    def X(self) -> Array:
        return geo.transform_from_Rt(self.R_X, self.t_X)

    @property
    def Z(self) -> Array:
        return geo.transform_from_Rt(self.R_Z, self.t_Z)

    def T_cam_cam0(self) -> list[Array]:
        return list(geo.transform_from_Rt(self.R_rig, self.t_rig))


@dataclass
class ReprojectionProblem:
    """Pixel residuals and their analytic Jacobian over the used observations.

    ``block`` (M,) indexes each observation's robot reading in ``A`` (n, 4, 4); ``camera`` (M,) its
    camera; ``object_points`` (M, 3) nominal target points; ``image_points`` (M, 2) detected pixels.
    The residual vector is ``(uv - uv_observed).ravel()`` (2M,), i.e. u, v of observation 0, then 1, ...
    """

    cameras: list[CameraModel]
    camera_names: list[str]
    free_maps: list[Array]
    A: Array
    block: NDArray[np.int64]
    camera: NDArray[np.int64]
    object_points: Array
    image_points: Array
    eye_to_hand: bool = False
    joint: bool = False
    estimate_pattern_scale: bool = False
    _rows: list[NDArray[np.int64]] = field(default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self._rows = [np.flatnonzero(self.camera == c) for c in range(len(self.cameras))]
        self._RA = self.A[self.block, :3, :3]           # (M, 3, 3) R of A per observation
        self._tA = self.A[self.block, :3, 3]            # (M, 3)
        n_cam = len(self.cameras)
        o = 12
        self.intrinsic_offsets: list[int] = []
        self.rig_offsets: list[int] = []
        if self.joint:
            for M in self.free_maps:
                self.intrinsic_offsets.append(o)
                o += M.shape[1]
            for _ in range(1, n_cam):
                self.rig_offsets.append(o)
                o += 6
        self.scale_offset = o if self.estimate_pattern_scale else -1
        self.n_parameters = o + (2 if self.estimate_pattern_scale else 0)

    # ------------------------------------------------------------------ names and state
    def names(self) -> list[str]:
        """Parameter names in the order of the Jacobian's columns (module docstring)."""
        names = [f"X.{k}" for k in _POSE_KEYS] + [f"Z.{k}" for k in _POSE_KEYS]
        if self.joint:
            for cam, name, Mf in zip(self.cameras, self.camera_names, self.free_maps):
                pn = cam.param_names
                names += [f"{name}.{pn[int(np.argmax(Mf[:, j] != 0))]}" for j in range(Mf.shape[1])]
            for name in self.camera_names[1:]:
                names += [f"{name}.rig.{k}" for k in _POSE_KEYS]
        if self.estimate_pattern_scale:
            names += ["pattern.sx", "pattern.sy"]
        return names

    def state(self, X: Array, Z: Array, T_cam_cam0: Sequence[Array], scale: ArrayLike = (1.0, 1.0)
              ) -> ReprojectionState:
        """A state from 4x4 ``X``, ``Z``, the rig and the pattern scale; intrinsics from ``cameras``."""
        Tr = np.stack([np.asarray(T, float) for T in T_cam_cam0])
        return ReprojectionState(X[:3, :3].copy(), X[:3, 3].copy(), Z[:3, :3].copy(), Z[:3, 3].copy(),
                                 [c.params for c in self.cameras], Tr[:, :3, :3].copy(), Tr[:, :3, 3].copy(),
                                 np.asarray(scale, float).copy())

    # ------------------------------------------------------------------ model
    def _points(self, s: ReprojectionState) -> tuple[Array, Array, Array, Array]:
        """``(a, b, p0, p)``: the lever arms of the two rotations, p_cam0 and p_cam (each (M, 3)).

        Eye-in-hand: ``a = R_Z S x`` (world), ``b = A^-1 (R_Z S x + t_Z) - t_X`` (tcp),
        ``p0 = R_X^T b``.  Eye-to-hand: ``a = R_X S x`` (tcp), ``b = A (R_X S x + t_X) - t_Z`` (world),
        ``p0 = R_Z^T b``.
        """
        Sx = self.object_points * np.array([s.scale[0], s.scale[1], 1.0])
        if not self.eye_to_hand:
            a = Sx @ s.R_Z.T
            q = np.einsum("mji,mj->mi", self._RA, a + s.t_Z - self._tA)       # A^-1 z
            b = q - s.t_X
            p0 = b @ s.R_X                                                    # R_X^T b
        else:
            a = Sx @ s.R_X.T
            w = np.einsum("mij,mj->mi", self._RA, a + s.t_X) + self._tA       # A xo
            b = w - s.t_Z
            p0 = b @ s.R_Z                                                    # R_Z^T b
        p = np.empty_like(p0)
        for c, rows in enumerate(self._rows):
            p[rows] = p0[rows] @ s.R_rig[c].T + s.t_rig[c]
        return a, b, p0, p

    def residuals(self, s: ReprojectionState) -> Array:
        """Pixel residuals ``(2M,)``."""
        _, _, _, p = self._points(s)
        r = np.empty_like(self.image_points)
        for c, rows in enumerate(self._rows):
            if rows.size:
                r[rows] = self.cameras[c].with_params(s.theta[c]).project(p[rows]) - self.image_points[rows]
        return r.ravel()

    def linearize(self, s: ReprojectionState) -> tuple[Array, Array]:
        """Residuals ``(2M,)`` and the analytic Jacobian ``(2M, n)`` (columns in :meth:`names` order).

        With ``J_p = d uv / d p_cam`` from :meth:`CameraModel.dx_project`, ``G = J_p R_c R^T`` (R the
        inverted rotation: R_X eye-in-hand, R_Z eye-to-hand) and ``H = G A_R^T`` (eye-in-hand) or
        ``G A_R`` (eye-to-hand), ``b``, ``a`` as in :meth:`_points`:

        * inverted pose:   ``d uv / d w = G [b]x``,  ``d uv / d d = -G``;
        * the other pose:  ``d uv / d w = -H [a]x``, ``d uv / d d = H``;
        * pattern scale:   ``d uv / d sx = H R[:, 0] x_0``, ``d uv / d sy = H R[:, 1] x_1`` (R of the
          pose that carries the target: Z eye-in-hand, X eye-to-hand);
        * rig of camera c: ``d uv / d w_c = -J_p [R_c p0]x``, ``d uv / d d_c = J_p``;
        * intrinsics:      ``d uv / d z_c = J_theta M_c``.
        """
        a, b, p0, p = self._points(s)
        M = len(self.block)
        r = np.empty((M, 2))
        J = np.zeros((M, 2, self.n_parameters))
        R_inv, R_tgt = (s.R_Z, s.R_X) if self.eye_to_hand else (s.R_X, s.R_Z)
        # columns of the inverted pose and of the other one
        inv_cols, other_cols = ((slice(6, 12), slice(0, 6)) if self.eye_to_hand
                                else (slice(0, 6), slice(6, 12)))
        for c, rows in enumerate(self._rows):
            if not rows.size:
                continue
            cam = self.cameras[c].with_params(s.theta[c])
            uv, J_p, J_th = cam.dx_project(p[rows])
            r[rows] = uv - self.image_points[rows]
            G = J_p @ (s.R_rig[c] @ R_inv.T)                                   # d uv / d b
            if self.eye_to_hand:
                H = np.einsum("mkj,mji->mki", G, self._RA[rows])               # d uv / d (tcp point)
            else:
                H = np.einsum("mkj,mij->mki", G, self._RA[rows])               # d uv / d (world point)
            Jc = np.empty((len(rows), 2, 12))
            Jc[:, :, :3] = -geo.chain_left_rotation(G, b[rows])                # G [b]x
            Jc[:, :, 3:6] = -G
            Jc[:, :, 6:9] = geo.chain_left_rotation(H, a[rows])                # -H [a]x
            Jc[:, :, 9:12] = H
            J[rows, :, inv_cols] = Jc[:, :, :6]
            J[rows, :, other_cols] = Jc[:, :, 6:]
            if self.joint:
                o, F = self.intrinsic_offsets[c], self.free_maps[c].shape[1]
                J[rows, :, o:o + F] = J_th @ self.free_maps[c]
                if c > 0:
                    ro = self.rig_offsets[c - 1]
                    J[rows, :, ro:ro + 3] = geo.chain_left_rotation(J_p, p[rows] - s.t_rig[c])
                    J[rows, :, ro + 3:ro + 6] = J_p
            if self.estimate_pattern_scale:
                x = self.object_points[rows]
                so = self.scale_offset
                J[rows, :, so] = (H @ R_tgt[:, 0]) * x[:, None, 0]
                J[rows, :, so + 1] = (H @ R_tgt[:, 1]) * x[:, None, 1]
        return r.ravel(), J.reshape(2 * M, self.n_parameters)

    def retract(self, s: ReprojectionState, dx: Array) -> ReprojectionState:
        """Apply a step ``dx`` (n,) in :meth:`names` order (left-perturbation rotations)."""
        R_X = geo.matrix_from_rotvec(dx[0:3]) @ s.R_X
        t_X = s.t_X + dx[3:6]
        R_Z = geo.matrix_from_rotvec(dx[6:9]) @ s.R_Z
        t_Z = s.t_Z + dx[9:12]
        theta = [t.copy() for t in s.theta]
        R_rig, t_rig = s.R_rig.copy(), s.t_rig.copy()
        if self.joint:
            for c, o in enumerate(self.intrinsic_offsets):
                Mf = self.free_maps[c]
                theta[c] = theta[c] + Mf @ dx[o:o + Mf.shape[1]]
            for c, ro in enumerate(self.rig_offsets, start=1):
                R_rig[c] = geo.matrix_from_rotvec(dx[ro:ro + 3]) @ R_rig[c]
                t_rig[c] = t_rig[c] + dx[ro + 3:ro + 6]
        scale = s.scale.copy()
        if self.estimate_pattern_scale:
            scale = scale + dx[self.scale_offset:self.scale_offset + 2]
        return ReprojectionState(R_X, t_X, R_Z, t_Z, theta, R_rig, t_rig, scale)


@dataclass
class ReprojectionResult:
    """The reprojection hand-eye estimate.

    ``X``, ``Z`` (4x4) in the ``A X = Z B`` convention of the mode (module docstring); ``cameras`` and
    ``T_cam_cam0`` are the input ones unless ``joint``; ``pattern_scale`` (2,) ``sx, sy`` multiplying the
    object points' x and y, None unless estimated; ``covariance`` ``sigma2 (J^T J)^-1`` over the free
    parameters in ``names`` order (rotations in rad as left perturbations, translations in length
    units); ``sigma2`` the per-coordinate pixel variance ``2 cost / (m - n)``; ``residuals`` (M, 2) of the
    used observations (``used`` (len(cal.observations),) marks them, in that order).
    """

    X: Array
    Z: Array
    cameras: list[CameraModel]
    T_cam_cam0: list[Array]
    pattern_scale: Array | None
    names: list[str]
    covariance: Array
    sigma2: float
    residuals: Array
    used: NDArray[np.bool_]
    report: SolverReport

    @property
    def rms(self) -> float:
        """RMS of the residual norms (pixels)."""
        return float(np.sqrt(np.mean(np.sum(self.residuals ** 2, axis=1))))

    def std(self) -> dict[str, float]:
        """Standard deviation of every free parameter, by name."""
        return dict(zip(self.names, np.sqrt(np.clip(np.diag(self.covariance), 0, None)).tolist()))


def build_reprojection_problem(cal: Calibration, A: ArrayLike, stations: Sequence[int], *,
                               eye_to_hand: bool = False, joint: bool = False,
                               estimate_pattern_scale: bool = False
                               ) -> tuple[ReprojectionProblem, NDArray[np.bool_]]:
    """Validate the inputs and build the problem over the inlier observations of ``stations``.

    ``A`` (n, 4, 4) are the robot readings ``T_world_tcp`` of ``stations`` (n indices into
    ``cal.station_names``).  Returns the problem and the mask ``used`` over ``cal.observations``.
    Raises ValueError for fewer than 3 stations, shape mismatches, repeated or unknown stations,
    stations without a Stage 1 pose, or too few observations.
    """
    stations = [int(s) for s in np.asarray(stations, dtype=np.int64).reshape(-1)]
    if len(stations) < MIN_STATIONS:
        raise DegenerateDataError(f"the reprojection hand-eye method needs at least {MIN_STATIONS} stations, "
                                  f"got {len(stations)}")
    if len(set(stations)) != len(stations):
        raise InputError("a station is listed more than once")
    n_st = len(cal.station_names)
    bad = [s for s in stations if not 0 <= s < n_st]
    if bad:
        raise InputError(f"station index(es) {bad} out of range: the calibration has {n_st} stations")
    no_pose = [cal.station_names[s] for s in stations if cal.T_cam0_object[s] is None]
    if no_pose:
        raise InputError(f"station(s) {no_pose} have no pose in the calibration (not located in Stage 1)")
    A = np.asarray(A, dtype=float)
    if A.ndim != 3 or A.shape[1:] != (4, 4):
        raise InputError(f"A must be (n, 4, 4) robot poses T_world_tcp, got shape {A.shape}")
    if len(A) != len(stations):
        raise InputError(f"{len(A)} robot poses A for {len(stations)} stations")
    geo.check_transform(A, name="A (T_world_tcp)")
    n_cam = len(cal.cameras)
    if len(cal.T_cam_cam0) != n_cam or len(cal.free_maps) != n_cam or len(cal.camera_names) != n_cam:
        raise InputError("the calibration's cameras, camera_names, T_cam_cam0 and free_maps differ in length")
    obs = cal.observations
    if len(cal.inlier) != len(obs):
        raise InputError(f"{len(cal.inlier)} inlier flags for {len(obs)} observations")
    block_of_station = -np.ones(n_st, np.int64)
    block_of_station[stations] = np.arange(len(stations))
    used = np.isin(obs.station, stations) & np.asarray(cal.inlier, bool)
    idx = np.flatnonzero(used)
    prob = ReprojectionProblem(list(cal.cameras), list(cal.camera_names),
                               [np.asarray(M, float) for M in cal.free_maps],
                               A, block_of_station[obs.station[idx]], obs.camera[idx].astype(np.int64),
                               obs.object_points[idx], obs.image_points[idx], eye_to_hand=eye_to_hand,
                               joint=joint, estimate_pattern_scale=estimate_pattern_scale)
    if joint:
        empty = [cal.camera_names[c] for c, rows in enumerate(prob._rows) if rows.size == 0]
        if empty:
            raise DegenerateDataError(f"camera(s) {empty} have no observations at these stations: their "
                                      "intrinsics cannot be refined with the hand-eye transforms", option="joint")
    if 2 * len(idx) <= prob.n_parameters:
        raise DegenerateDataError(f"{len(idx)} observations cannot determine {prob.n_parameters} parameters")
    return prob, used


#: residual RMS above this multiple of Stage 1's: the robot's errors show in the pixels
ROBOT_ERROR_RMS_RATIO = 1.5


def _cluster_robust(J: Array, r: Array, block: NDArray[np.int64]) -> Array:
    """Covariance robust to errors shared by all points of a station (a robot pose error).

    The least-squares covariance ``sigma^2 (J^T J)^-1`` assumes independent pixel errors; an error
    of the robot reading moves every point of its station together.  The cluster-robust
    ("sandwich") estimate ``(J^T J)^-1 (sum_s g_s g_s^T) (J^T J)^-1 * G / (G - 1)``, with
    ``g_s = J_s^T r_s`` the gradient of station s's residuals and G stations, holds whatever the
    correlation within a station (Liang & Zeger, Biometrika 1986).
    """
    st = np.repeat(np.asarray(block), 2)                      # two residuals (u, v) per observation
    G = int(st.max()) + 1
    g = np.zeros((G, J.shape[1]))
    np.add.at(g, st, J * r[:, None])
    bread = scaled_inverse(J.T @ J)
    return bread @ (g.T @ g) @ bread * (G / max(G - 1, 1))


def _consider_intrinsics(cal: Calibration, A: ArrayLike, stations: Sequence[int], state: "ReprojectionState",
                         eye_to_hand: bool, estimate_pattern_scale: bool, cov: Array) -> Array:
    """Add the Stage 1 intrinsics' and rig's uncertainty to the covariance of a fit that held them fixed.

    With the fixed parameters theta (covariance Sigma_theta from Stage 1) the estimate a = (X, Z [, s])
    moves by ``G dtheta``, ``G = -(J_a^T J_a)^-1 J_a^T J_theta`` (both Jacobians of the pixel residuals),
    so ``Cov(a) = sigma^2 (J_a^T J_a)^-1 + G Sigma_theta G^T`` (the "consider" covariance; Stage 1 and
    this fit share the pixels, which this first-order bound treats as independent).  Without it
    the std of X are several times too small (the intrinsics' errors pass straight into X).
    """
    full, _ = build_reprojection_problem(cal, A, stations, eye_to_hand=eye_to_hand, joint=True,
                                         estimate_pattern_scale=estimate_pattern_scale)
    names = full.names()
    st = full.state(state.X, state.Z, cal.T_cam_cam0, state.scale if estimate_pattern_scale else (1.0, 1.0))
    _, J = full.linearize(st)
    a = [k for k, nm in enumerate(names) if nm.startswith(("X.", "Z.", "pattern."))]
    th = [k for k in range(len(names)) if k not in a]
    index = {nm: k for k, nm in enumerate(cal.covariance.names)}
    if not th or any(names[k] not in index for k in th):
        return cov
    g = [index[names[k]] for k in th]
    S_theta = cal.covariance.matrix[np.ix_(g, g)]
    Ja, Jt = J[:, a], J[:, th]
    G = -np.linalg.solve(Ja.T @ Ja, Ja.T @ Jt)
    return cov + G @ S_theta @ G.T


def refine_reprojection(cal: Calibration, A: ArrayLike, stations: Sequence[int], X0: ArrayLike,
                        Z0: ArrayLike, *, eye_to_hand: bool = False, joint: bool = False,
                        estimate_pattern_scale: bool = False, max_iterations: int = 100
                        ) -> ReprojectionResult:
    """Hand-eye X, Z minimising the pixel reprojection errors (CalLab Stage 2 "Minimize projection errors").

    Parameters
    ----------
    cal:
        The Stage 1 calibration: cameras, rig ``T_cam_cam0``, ``free_maps`` and the observations;
        the observations of ``stations`` with ``cal.inlier`` true are used, for every camera of the rig.
    A:
        (n, 4, 4) robot readings ``T_world_tcp`` of ``stations`` (in that order).
    stations:
        n >= 3 distinct indices into ``cal.station_names``, each with a Stage 1 pose.
    X0, Z0:
        Initial 4x4 X and Z, e.g. from a linear AX = ZB method.  Eye-in-hand ``X = T_tcp_cam0``,
        ``Z = T_world_object``; eye-to-hand ``X = T_tcp_object``, ``Z = T_world_cam0``.
    eye_to_hand:
        The rig is fixed and the target rides on the TCP.
    joint:
        Refine each camera's free intrinsics (Stage 1's free maps: fixed parameters stay fixed) and the
        rig extrinsics of cameras 1.. together with X and Z (all at once).
    estimate_pattern_scale:
        Estimate the factors ``sx, sy`` of the target's x and y dimensions (start 1), the point
        ``S x = (sx x_0, sy x_1, x_2)`` (Strobl & Hirzinger, "More accurate camera and hand-eye
        calibrations with unknown grid pattern dimensions", ICRA 2008).
    max_iterations:
        LM iteration limit; reaching it is reported (``report.termination``) and warned.

    Returns
    -------
    ReprojectionResult
        With the covariance ``sigma2 (J^T J)^-1`` of the free parameters (rotations as left
        perturbations ``R <- exp([w]x) R`` in rad, translations additive), ``sigma2 = 2 cost / (m - n)``.

    The model, per observation (station s, camera c, object point x)::

        uv = project_c(T_cam_cam0[c] @ T_cam0_object_s @ S x)
        T_cam0_object_s = X^-1 A_s^-1 Z     (eye-in-hand)
        T_cam0_object_s = Z^-1 A_s X        (eye-to-hand)

    minimised in least squares over the pixels by the dense Levenberg–Marquardt of
    :mod:`rigcal.solve.dense` with analytic Jacobians (:meth:`ReprojectionProblem.linearize`).
    """
    prob, used = build_reprojection_problem(cal, A, stations, eye_to_hand=eye_to_hand, joint=joint,
                                            estimate_pattern_scale=estimate_pattern_scale)
    X0 = geo.check_transform(X0, name="X0", leading=0)
    Z0 = geo.check_transform(Z0, name="Z0", leading=0)
    state = prob.state(X0, Z0, cal.T_cam_cam0)
    r0 = prob.residuals(state)
    if not np.all(np.isfinite(r0)):
        raise InputError("with X0, Z0 some target points lie behind a camera: the start is too far off")
    state, report, r, J = dense_levenberg_marquardt(prob.linearize, prob.residuals, prob.retract, state,
                                                    max_iterations=max_iterations)
    if not report.converged:
        warnings.warn(f"reprojection hand-eye: {report.termination} after {report.iterations} iterations",
                      RuntimeWarning, stacklevel=2)
    try:
        after = covariance_after_solve(J, r)            # sigma2 = 2 cost / (m - n), sigma2 (J^T J)^-1
    except np.linalg.LinAlgError as e:
        raise CalibrationError("the hand-eye parameters are not all observable from these stations (singular "
                               "normal matrix): add stations with rotations about different axes") from e
    cov, sigma2 = after.global_cov, after.sigma2
    robot_errors = np.sqrt(np.mean(r ** 2) * 2.0) > ROBOT_ERROR_RMS_RATIO * cal.rms
    if robot_errors:
        cov = _cluster_robust(J, r, prob.block)
    if not joint:
        cov = _consider_intrinsics(cal, A, stations, state, eye_to_hand, estimate_pattern_scale, cov)
    cameras = ([c.with_params(t) for c, t in zip(prob.cameras, state.theta)] if joint else list(cal.cameras))
    T_rig = state.T_cam_cam0() if joint else [np.asarray(T, float).copy() for T in cal.T_cam_cam0]
    return ReprojectionResult(X=state.X, Z=state.Z, cameras=cameras, T_cam_cam0=T_rig,
                              pattern_scale=state.scale.copy() if estimate_pattern_scale else None,
                              names=prob.names(), covariance=cov, sigma2=float(sigma2),
                              residuals=r.reshape(-1, 2), used=used, report=report)
