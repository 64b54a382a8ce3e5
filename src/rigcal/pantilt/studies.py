"""Simulation studies of the pan-tilt calibration (issue 15's acceptance; docs/pantilt.md's tables are
written by ``benchmarks/bench_pantilt.py`` from these).

* :func:`parameter_study`: many simulated calibrations (truth about the design, 60 configurations,
  pixel noise); per parameter the error over its reported std.
* :func:`triangulation_study`: new points about 1 m from the head, observed with noise, triangulated
  with each calibration; the error against the reported std (pixel noise and the calibration's
  covariance), and against the error the true parameters give.
* :func:`two_point_comparison`: the same head calibrated from two different unknown points (seed 004's
  Table I): the parameters' differences over their combined std.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.io.pantilt import Design, PanTiltObservations
from rigcal.pantilt.calibrate import PanTiltCalibration, calibrate_pantilt, robot_internal, to_internal
from rigcal.pantilt.model import camera_frames, project
from rigcal.pantilt.plan import biclops_design, perturbed_truth, plan_configurations, simulate_observations
from rigcal.pantilt.triangulate import triangulate_pantilt

Array = NDArray[np.float64]

POINT_SPREAD_MM = 30.0


def simulated_calibration(design: Design, seed: int, n: int = 60, noise_px: float = 0.5,
                          point_offset: Array | None = None) -> tuple[dict, Array, PanTiltCalibration]:
    """(truth, true point, calibration) of one simulated run."""
    truth = perturbed_truth(design, seed)
    offset = np.random.default_rng(seed).normal(0, POINT_SPREAD_MM, 3) if point_offset is None else point_offset
    X = design.point + offset
    obs = simulate_observations(design, truth, X, n, noise_px, seed)
    return truth, X, calibrate_pantilt(design, obs)


@dataclass
class ParameterStudy:
    names: list[str]
    z: Array                 # (seeds, parameters): (estimate - truth) / reported std
    point_error_mm: Array    # (seeds,)


def parameter_study(n_seeds: int = 50, design: Design | None = None, noise_px: float = 0.5) -> ParameterStudy:
    design = design or biclops_design()
    zs, perr, names = [], [], None
    for seed in range(n_seeds):
        truth, X, cal = simulated_calibration(design, seed, noise_px=noise_px)
        row, nm = [], []
        for c in cal.cameras:
            for k, v in cal.cameras[c].items():
                s = cal.std[c][k]
                if s:
                    row.append((v - truth[c][k]) / s)
                    nm.append(f"{c}.{k}")
        row += list((cal.points[""] - X) / cal.point_std[""])
        nm += ["point.X", "point.Y", "point.Z"]
        names = names or nm
        zs.append(row)
        perr.append(float(np.linalg.norm(cal.points[""] - X)))
    return ParameterStudy(names, np.array(zs), np.array(perr))


def new_points(truth: dict, plan: PanTiltObservations, distance: float, rng: np.random.Generator,
               spread: float = 40.0) -> tuple[PanTiltObservations, Array]:
    """Per configuration of a two-camera plan a new point ``distance`` mm in front of the head (along the
    mean optical axis from the midpoint of the camera centres, +-``spread`` mm), and its exact pixels."""
    n = len(plan.config) // 2
    pts = np.zeros((n, 3))
    for k in range(n):
        centres, axes = [], []
        for i in (2 * k, 2 * k + 1):
            th = to_internal(truth[plan.camera[i]])
            R, t = camera_frames(th, robot_internal(plan.robot[i:i + 1]), np.radians(plan.pan[i:i + 1]),
                                 np.radians(plan.tilt[i:i + 1]))
            centres.append(R[0] @ np.array([th["u0"] / th["px"], th["v0"] / th["py"], -th["f"]]) + t[0])
            axes.append(R[0][:, 2])
        a = axes[0] + axes[1]
        pts[k] = 0.5 * (centres[0] + centres[1]) + distance * a / np.linalg.norm(a) + rng.normal(0, spread, 3)
    obs = copy.deepcopy(plan)
    obs.point = [""] * len(obs.config)
    for i in range(len(obs.config)):
        obs.uv[i] = project(to_internal(truth[obs.camera[i]]), robot_internal(obs.robot[i:i + 1]),
                            np.radians(obs.pan[i:i + 1]), np.radians(obs.tilt[i:i + 1]), pts[i // 2][None],
                            jacobians=False)[0][0]
    return obs, pts


@dataclass
class TriangulationStudy:
    z: Array                 # (points, 3): error / reported std
    error: Array             # (points, 3) with the calibration
    error_truth: Array       # (points, 3) with the true parameters (pixel noise only)
    std: Array               # (points, 3) reported
    std_pixels: Array        # (points, 3) the pixel-noise part alone


def triangulation_study(n_seeds: int = 20, n_points: int = 100, distance: float = 1000.0, noise_px: float = 1.0,
                        design: Design | None = None) -> TriangulationStudy:
    design = design or biclops_design()
    out: dict[str, list] = {k: [] for k in ("z", "error", "error_truth", "std", "std_pixels")}
    for seed in range(n_seeds):
        truth, X, cal = simulated_calibration(design, seed)
        plan = plan_configurations(design, X, n_points, seed + 500, params=truth).observations
        rng = np.random.default_rng(seed + 77)
        obs, pts = new_points(truth, plan, distance, rng)
        obs.uv = obs.uv + rng.normal(0, noise_px, obs.uv.shape)
        tri = triangulate_pantilt(cal, obs, pixel_sigma=noise_px)
        pix = triangulate_pantilt(cal, obs, pixel_sigma=noise_px, with_calibration_covariance=False)
        true_cal = copy.deepcopy(cal)
        true_cal.cameras = truth
        tt = triangulate_pantilt(true_cal, obs, pixel_sigma=noise_px, with_calibration_covariance=False)
        e = tri.X - pts
        out["z"].append(e / tri.std)
        out["error"].append(e)
        out["error_truth"].append(tt.X - pts)
        out["std"].append(tri.std)
        out["std_pixels"].append(pix.std)
    return TriangulationStudy(*(np.concatenate(out[k]) for k in ("z", "error", "error_truth", "std", "std_pixels")))


@dataclass
class TwoPointComparison:
    names: list[str]
    a: Array
    b: Array
    std_a: Array
    std_b: Array
    points: tuple[Array, Array]
    true_points: tuple[Array, Array]
    point_std: tuple[Array, Array]

    @property
    def z(self) -> Array:
        return (self.a - self.b) / np.sqrt(self.std_a ** 2 + self.std_b ** 2)


def two_point_comparison(seed: int = 0, design: Design | None = None,
                         offset_b: tuple[float, float, float] = (200.0, 300.0, -100.0)) -> TwoPointComparison:
    """One true head calibrated from the design's point and from a second point ``offset_b`` mm away."""
    design = design or biclops_design()
    truth = perturbed_truth(design, seed)
    cals, Xs = [], []
    for k, off in enumerate((np.zeros(3), np.asarray(offset_b, dtype=float))):
        X = design.point + off
        obs = simulate_observations(design, truth, X, 60, 0.5, seed + 100 * k)
        d = copy.deepcopy(design)
        d.point = X + np.random.default_rng(seed + k).normal(0, POINT_SPREAD_MM, 3)   # a guess, not the truth
        cals.append(calibrate_pantilt(d, obs))
        Xs.append(X)
    names, a, b, sa, sb = [], [], [], [], []
    for c in cals[0].cameras:
        for k in cals[0].cameras[c]:
            if cals[0].std[c][k] and cals[1].std[c][k]:
                names.append(f"{c}.{k}")
                a.append(cals[0].cameras[c][k])
                b.append(cals[1].cameras[c][k])
                sa.append(cals[0].std[c][k])
                sb.append(cals[1].std[c][k])
    return TwoPointComparison(names, np.array(a), np.array(b), np.array(sa), np.array(sb),
                              (cals[0].points[""], cals[1].points[""]), (Xs[0], Xs[1]),
                              (cals[0].point_std[""], cals[1].point_std[""]))
