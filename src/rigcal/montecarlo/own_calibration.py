"""Monte Carlo over a user's own rigcal calibration: does its reported uncertainty match reality?

The ``calibration`` pipeline of a scenario (``[pipelines.calibration] file = "result.json"``) takes a
calibration result (any model, any rig, with or without a board warp) as the truth of a simulation:

* the *truth* is the calibration itself: its cameras, rig extrinsics ``T_cam_cam0`` and station poses;
* the *data* of a trial are the calibration's own inlier observations with their pixels replaced by
  the truth's predictions, ``observed + residual`` (rigcal's residual is projected minus observed),
  plus Gaussian noise of ``pixel_sigma`` per axis (default: the calibration's own estimate
  ``sqrt(sigma2)``, the residual variance it reports);
* each trial re-runs Stage 1 with the calibration's settings (model, terms, fixed parameters, skew,
  board warp; no outlier rejection: the points are the inliers and the noise is Gaussian), warm-started
  at the truth, and records the errors ``estimate - truth`` of every free intrinsic parameter of every
  camera (``cam0.fx``, ``cam0.k1``, ...) and of every other camera's rig pose (``cam1.Tx`` ... ``cam1.Rz``:
  translation difference in target units, rotation vector of ``R_est R_true^T`` in degrees, the
  perturbation Stage 1's covariance is expressed in) and, when the board's warp was estimated, of its
  coefficients (``board.warp1``, ...: target units).

The first-order std of the same scenario is the calibration's covariance, ``sigma2 (J^T J)^-1``, scaled
to the trials' noise, ``pixel_sigma^2 / sigma2``.  Monte Carlo std over first-order std near 1 says the
reported uncertainty is what repeated calibrations would show; far from 1 (a poorly constrained
parameter, a strongly nonlinear model) it says where the first-order figure cannot be trusted.  A
regularised model (the splined one) is the exception by construction: for the control values the data
barely reach, its covariance is the prior's own spread (``fx c / 1000``), which the trials, drawing the
pixel noise alone, do not sample; their std is smaller there.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.init import InitialGuess
from rigcal.calib.problem import held_value
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1, inlier_dataset
from rigcal.dataset import Dataset
from rigcal.errors import InputError
from rigcal.result import Calibration

Array = NDArray[np.float64]

POSE_NAMES = ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")


def options_of(cal: Calibration) -> Stage1Options:
    """The Stage 1 options the calibration was made with (its ``settings``), without outlier rejection."""
    s = cal.settings
    warp = s.get("board_warp")
    return Stage1Options(model=str(s.get("model", "callab")), camera_models=dict(s.get("camera_models") or {}),
                         terms=None if s.get("terms") is None else tuple(s["terms"]),   # [] is a pinhole
                         camera_terms={str(n): tuple(t) for n, t in (s.get("camera_terms") or {}).items()},
                         intrinsics=IntrinsicsOptions(estimate_skew=bool(s.get("estimate_skew", False)),
                                                      fix_principal_point=bool(s.get("fix_principal_point", False)),
                                                      fix_aspect_ratio=bool(s.get("fix_aspect_ratio", False)),
                                                      principal_point=held_value(s, "principal_point",
                                                                                 "fix_principal_point"),
                                                      aspect_ratio=held_value(s, "aspect_ratio", "fix_aspect_ratio"),
                                                      fixed=tuple(s.get("fixed") or ())),
                         reject=False, board_warp=str(warp["kind"]) if isinstance(warp, dict) else "none")


@dataclass
class CalibrationTrials:
    """Everything a trial needs, built once per calibration file (and per worker process)."""

    calibration: Calibration
    options: Stage1Options
    initial: InitialGuess
    #: the trials' points: rows of the calibration's observations (inliers of solved stations), in
    #: dataset order (station, camera), with the truth's pixels
    rows: NDArray[np.int64]
    predicted: Array                       # (M, 2)
    stations: list[int]                    # the calibration's stations that take part, in order
    names: tuple[str, ...]                 # the quantities
    index: list[tuple[int, str, int]]      # per quantity: (camera, "intrinsic" | "pose" | "warp", column)

    @property
    def sigma(self) -> float:
        """The calibration's own estimate of the pixel noise per axis."""
        return float(np.sqrt(self.calibration.covariance.sigma2))

    def dataset(self, noise: Array | None) -> Dataset:
        """The trial's data: the truth's pixels plus ``noise`` (M, 2)."""
        return inlier_dataset(self.calibration, self.predicted if noise is None else self.predicted + noise)[0]

    def errors(self, estimate: Calibration) -> Array:
        """(Q,) the quantities of an estimate: its errors against the truth (module docstring)."""
        truth = self.calibration
        out = np.empty(len(self.names))
        for q, (c, kind, j) in enumerate(self.index):
            if kind == "intrinsic":
                out[q] = estimate.cameras[c].params[j] - truth.cameras[c].params[j]
            elif kind == "warp":
                out[q] = (estimate.settings["board_warp"]["coefficients"][j]
                          - truth.settings["board_warp"]["coefficients"][j])
            else:
                T, T0 = np.asarray(estimate.T_cam_cam0[c]), np.asarray(truth.T_cam_cam0[c])
                e = np.r_[T[:3, 3] - T0[:3, 3], np.degrees(geo.rotvec_from_matrix(T[:3, :3] @ T0[:3, :3].T))]
                out[q] = e[j]
        return out

    def trial(self, noise: Array | None) -> Array:
        """One trial's quantities (Q,): Stage 1 on the noisy data, warm-started at the truth."""
        est = calibrate_stage1(self.dataset(noise), self.options, initial=self.initial)
        return self.errors(est)

    def first_order_std(self, sigma: float) -> Array:
        """(Q,) the calibration's covariance scaled to ``sigma`` per axis (module docstring)."""
        cal = self.calibration
        scale = sigma / self.sigma if self.sigma > 0 else 0.0
        out = np.empty(len(self.names))
        intr = [np.sqrt(np.clip(np.diag(cal.camera_covariance(c)), 0, None)) for c in range(len(cal.cameras))]
        for q, (c, kind, j) in enumerate(self.index):
            if kind == "intrinsic":
                out[q] = intr[c][j]
            elif kind == "warp":
                out[q] = cal.settings["board_warp"]["std"][j]
            else:
                rt = cal.rig_std(c)                                  # rx ry rz (rad) tx ty tz
                out[q] = rt[3 + j] if j < 3 else np.degrees(rt[j - 3])
        return out * scale


def build_trials(cal: Calibration) -> CalibrationTrials:
    """:class:`CalibrationTrials` of a calibration (module docstring)."""
    obs = cal.observations
    _, stations, rows = inlier_dataset(cal)
    predicted = obs.image_points[rows] + cal.residuals[rows]
    poses = [np.asarray(cal.T_cam0_object[s], dtype=float) for s in stations]
    rig = [np.asarray(T, dtype=float) for T in cal.T_cam_cam0]
    warp = cal.settings.get("board_warp")
    # an estimated warp: its coefficients and the board extent they are normalised over (the extent of
    # all the calibration's points, which the inliers alone may not span)
    initial = InitialGuess(list(cal.cameras), rig, poses, [[T @ P for P in poses] for T in rig],
                           np.asarray(warp["coefficients"], float) if isinstance(warp, dict) else None,
                           tuple(np.asarray(e, float) for e in warp["extent"]) if isinstance(warp, dict) else None)
    names, index = [], []
    for c, (cam, cname) in enumerate(zip(cal.cameras, cal.camera_names)):
        free = np.flatnonzero(np.any(cal.free_maps[c] != 0, axis=1))
        for j in free.tolist():
            names.append(f"{cname}.{cam.param_names[j]}")
            index.append((c, "intrinsic", j))
        if c > 0:
            for j, p in enumerate(POSE_NAMES):
                names.append(f"{cname}.{p}")
                index.append((c, "pose", j))
    for j in range(len(warp["coefficients"]) if isinstance(warp, dict) else 0):
        names.append(f"board.warp{j + 1}")
        index.append((0, "warp", j))
    return CalibrationTrials(cal, options_of(cal), initial, rows, predicted, stations, tuple(names), index)


def trials_of_file(path: str) -> CalibrationTrials:
    """:func:`build_trials` of a calibration JSON (cached: a worker reads it once, and again when the file
    changes)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as e:
        raise InputError(f"{path}: cannot read the calibration ({e.strerror})") from None
    try:
        return _trials_of_file(str(p), st.st_mtime_ns, st.st_size)
    except InputError as e:
        if str(path) in str(e):
            raise
        raise InputError(f"{path}: {e}") from None


@functools.lru_cache(maxsize=2)
def _trials_of_file(path: str, mtime_ns: int, size: int) -> CalibrationTrials:
    return build_trials(Calibration.load_json(Path(path)))
