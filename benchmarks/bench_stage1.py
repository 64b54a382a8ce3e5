"""Benchmark of rigcal's Stage 1 against OpenCV, side by side in one process on the same simulated data.

What is measured (every figure comes from data made by :func:`rigcal.simulate.simulate_scene`: planar
10 x 7 target, terms ``radial3, radial5`` (k1, k2), Gaussian pixel noise sigma = 0.3 px):

1. **Speed, one camera**, N = 10 ... 1000 views of (at most) 70 points.  rigcal's full Stage 1 —
   closed-form initialisation, Levenberg–Marquardt, covariance — is ``calibrate_stage1(ds,
   Stage1Options(reject=False))`` (and, as an extra column, with outlier rejection on).  OpenCV gets
   exactly the same points (float32 ``(n, 1, 3)`` / ``(n, 1, 2)`` lists) and the same model
   (``CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST``: k1, k2 only; zero skew is OpenCV's default) with its
   default termination criteria: ``cv2.calibrateCamera`` with its own initialisation (OpenCV's
   default, no guess), the same call given rigcal's closed-form intrinsics as
   ``CALIB_USE_INTRINSIC_GUESS`` (computed outside the timing), and ``cv2.calibrateCameraExtended``
   (which, like rigcal, also computes standard deviations).  Each time is the median of several
   repeats after one untimed warm-up call of the same tool on the same data.  The cost of one LM
   iteration of rigcal is timed separately: linearise, accumulate the normal equations, one damped
   Schur solve, retract, residuals — the work of one accepted iteration.
   ``calibrateCameraExtended`` grows much faster than linearly in N (it inverts a dense matrix over
   all view poses), so above ``--extended-max-n`` views it is run once, without warm-up, in a child
   process that is stopped after ``--extended-timeout`` seconds (reported as "> T").
2. **Speed, stereo rig** at N = 100 stations: rigcal's ``calibrate_stage1`` on the two-camera data
   set against OpenCV's pipeline ``calibrateCamera`` per camera (each on all its views) followed by
   ``stereoCalibrate`` (``CALIB_USE_INTRINSIC_GUESS``, so the intrinsics are refined jointly).  OpenCV's
   stereo needs the same object points in both views, so it gets the stations both cameras see and,
   per station, the intersection of the point ids.
3. **Accuracy against the Cramér–Rao bound**, 20 stations, many seeds.  For each seed the errors of
   fx, fy, cx, cy, k1 (per camera) and of the rig (rotation vector of ``R_est R_true^T`` in rad,
   translation components) are divided by the seed's CRB standard deviation at the truth
   (:func:`rigcal.analysis.crb.cramer_rao_covariance`) and by the estimator's own reported standard
   deviation.  Reported: ``RMS(error / CRB)`` (efficiency; 1 is the bound) and the standard deviation
   over seeds of ``error / reported std`` (1 means honest error bars).  OpenCV's estimates are divided
   by the same CRB (the bound of rigcal's problem: all points).
4. **Robustness**: 3 % gross outliers (10..50 px).  rigcal with its default rejection; reported are
   the fraction of injected outliers removed, the fraction of good points removed and
   ``RMS(error / clean CRB)`` (the CRB of the good points only).  OpenCV (which has no rejection) on
   the same contaminated data for contrast.

The tables go into the ``## Stage 1`` section of BENCHMARKS.md (between the markers
``<!-- bench_stage1:start -->`` / ``<!-- bench_stage1:end -->``; other sections are left alone).

Usage::

    .venv/bin/python benchmarks/bench_stage1.py                # full run, writes BENCHMARKS.md
    .venv/bin/python benchmarks/bench_stage1.py --quick        # smoke run in seconds, prints only
    .venv/bin/python benchmarks/bench_stage1.py --out PATH     # write elsewhere
"""

from __future__ import annotations

import argparse
import datetime as dt
import gc
import multiprocessing as mp
import os
import platform
import queue
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import cv2
import numpy as np
import scipy
from numpy.typing import NDArray
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

import rigcal
from rigcal import geometry as geo
from rigcal.analysis.crb import cramer_rao_covariance
from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.init import initialise
from rigcal.calib.stage1 import Stage1Options, build_problem, calibrate_stage1, state_from
from rigcal.dataset import Dataset
from rigcal.result import Calibration
from rigcal.simulate import SceneTruth, simulate_scene
from rigcal.solve.lm import BlockLayout, build_normal_equations, solve_damped

Array = NDArray[np.float64]

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sections import write_section as _write_section  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "BENCHMARKS.md"
START_MARKER = "<!-- bench_stage1:start -->"
END_MARKER = "<!-- bench_stage1:end -->"

SIGMA = 0.3
TERMS = ("radial3", "radial5")
INTRINSICS = ("fx", "fy", "cx", "cy", "k1")
RIG = ("rx", "ry", "rz", "tx", "ty", "tz")
#: OpenCV flags for rigcal's model: k1, k2 only (zero skew is OpenCV's default)
CV_FLAGS = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
#: acceptance figures of the issue
MAX_RATIO = 0.5
RATIO_CHECKED_N = (100, 1000)          # the ratio is an acceptance figure at these N
MAX_RMS_CRB = 1.1
MAX_RMS_CRB_OUTLIERS = 1.2
SPREAD_RANGE = (0.85, 1.15)
MIN_OUTLIERS_REMOVED = 0.95
MAX_GOOD_REMOVED = 0.005


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Config:
    """Sizes of the benchmark (the full run or the ``--quick`` smoke run)."""

    quick: bool
    speed_n: tuple[int, ...]
    stereo_n: int
    accuracy_stations: int
    accuracy_seeds_mono: int
    accuracy_seeds_stereo: int
    robust_seeds_mono: int
    robust_seeds_stereo: int
    extended_max_n: int
    extended_timeout: float

    def repeats(self, n_views: int) -> int:
        """Timed repeats (median taken) for a data set of ``n_views`` views."""
        if self.quick:
            return 2
        return 9 if n_views <= 30 else 7 if n_views <= 100 else 5


def make_config(quick: bool, extended_max_n: int, extended_timeout: float) -> Config:
    """The full benchmark of the issue, or a smoke run of a few seconds."""
    if quick:
        return Config(True, (10, 30), 10, 20, 8, 5, 4, 3, min(extended_max_n, 30), extended_timeout)
    return Config(False, (10, 30, 100, 300, 1000), 100, 20, 300, 200, 100, 60, extended_max_n,
                  extended_timeout)


# --------------------------------------------------------------------------------------------
# formatting
# --------------------------------------------------------------------------------------------

def sig3(x: float) -> str:
    """``x`` with 3 significant digits, positional notation (``nan`` for a missing value)."""
    if x is None or not np.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    x = float(f"{float(x):.3g}")                     # round to 3 significant digits first
    decimals = max(0, 2 - int(np.floor(np.log10(abs(x)))))
    return f"{x:.{decimals}f}"


def ms(seconds: float) -> str:
    """Seconds as milliseconds with 3 significant digits."""
    return sig3(1e3 * seconds)


def pct(fraction: float) -> str:
    """A fraction as a percentage with 3 significant digits."""
    return sig3(100.0 * fraction) + " %"


def verdict(ok: bool) -> str:
    """Mark of an acceptance check."""
    return "pass" if ok else "**FAIL**"


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# timing
# --------------------------------------------------------------------------------------------

def median_times(fns: dict[str, Callable[[], Any]], repeats: int) -> dict[str, tuple[float, Any]]:
    """Median wall time (s) and last result of each function, ``repeats`` timed calls after one warm-up.

    The calls are interleaved (round robin: every function once per repeat) so that a slow spell of
    the machine hits every tool alike instead of biasing one ratio.
    """
    results = {name: fn() for name, fn in fns.items()}          # warm-up, untimed
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            gc.collect()
            t0 = time.perf_counter()
            results[name] = fn()
            times[name].append(time.perf_counter() - t0)
    return {name: (statistics.median(times[name]), results[name]) for name in fns}


def _extended_child(obj: list, img: list, size: tuple[int, int], results: Any) -> None:
    """Child process: time one ``calibrateCameraExtended`` call and send the time."""
    results.put(("started", 0.0))
    t0 = time.perf_counter()
    cv2.calibrateCameraExtended(obj, img, size, None, None, flags=CV_FLAGS)
    results.put(("done", time.perf_counter() - t0))


def time_extended_in_child(obj: list, img: list, size: tuple[int, int], timeout: float) -> tuple[float, bool]:
    """One ``calibrateCameraExtended`` call in a child process, stopped after ``timeout`` seconds.

    Returns the time and whether the call finished (if not, the time is the timeout: a lower bound).
    """
    ctx = mp.get_context("spawn")
    results = ctx.Queue()
    proc = ctx.Process(target=_extended_child, args=(obj, img, size, results), daemon=True)
    proc.start()
    try:
        results.get(timeout=120.0)                      # the child has imported cv2 and got the data
        _, seconds = results.get(timeout=timeout)
        finished = True
    except queue.Empty:
        seconds, finished = timeout, False
    if proc.is_alive():
        proc.terminate()
    proc.join()
    return seconds, finished


# --------------------------------------------------------------------------------------------
# data for OpenCV
# --------------------------------------------------------------------------------------------

def cv_views(ds: Dataset, camera: int) -> tuple[list[NDArray[np.float32]], list[NDArray[np.float32]]]:
    """Object (n, 1, 3) and image (n, 1, 2) float32 arrays of every non-empty view of ``camera``."""
    views = [st.views[camera] for st in ds.stations if st.views[camera].n_points > 0]
    obj = [v.object_points.astype(np.float32).reshape(-1, 1, 3) for v in views]
    img = [v.image_points.astype(np.float32).reshape(-1, 1, 2) for v in views]
    return obj, img


@dataclass
class StereoViews:
    """What ``cv2.stereoCalibrate`` gets: stations both cameras see, common point ids only."""

    obj: list[NDArray[np.float32]]
    img0: list[NDArray[np.float32]]
    img1: list[NDArray[np.float32]]

    @property
    def n_points(self) -> int:
        return sum(len(o) for o in self.obj)


def cv_stereo_views(ds: Dataset) -> StereoViews:
    """Per station seen by both cameras, the points of the intersection of the two views' point ids."""
    obj, img0, img1 = [], [], []
    for st in ds.stations:
        v0, v1 = st.views[0], st.views[1]
        if v0.n_points == 0 or v1.n_points == 0:
            continue
        _, i0, i1 = np.intersect1d(v0.point_ids, v1.point_ids, return_indices=True)
        if len(i0) < 4:
            continue
        obj.append(v0.object_points[i0].astype(np.float32).reshape(-1, 1, 3))
        img0.append(v0.image_points[i0].astype(np.float32).reshape(-1, 1, 2))
        img1.append(v1.image_points[i1].astype(np.float32).reshape(-1, 1, 2))
    return StereoViews(obj, img0, img1)


# --------------------------------------------------------------------------------------------
# the two tools, with a common view of their estimates
# --------------------------------------------------------------------------------------------

@dataclass
class Estimate:
    """What is compared with the truth: per camera fx, fy, cx, cy, k1 and the rig ``T_cam_cam0``.

    ``std`` optionally holds the estimator's own standard deviations under the labels of
    :func:`labels` (``left.fx``, ``right.rig.rx``, ...).
    """

    intrinsics: list[dict[str, float]]
    T_cam_cam0: list[Array]
    std: dict[str, float] = field(default_factory=dict)


def estimate_from_rigcal(cal: Calibration) -> Estimate:
    """rigcal's result with its reported standard deviations."""
    intr, std = [], {}
    for c, cam in enumerate(cal.cameras):
        p = dict(zip(cam.param_names, cam.params.tolist()))
        intr.append({k: p[k] for k in INTRINSICS})
        cstd = cal.camera_std(c)
        std.update({f"{cal.camera_names[c]}.{k}": cstd[k] for k in INTRINSICS})
        if c > 0:
            std.update({f"{cal.camera_names[c]}.rig.{k}": v for k, v in zip(RIG, cal.rig_std(c))})
    return Estimate(intr, [np.asarray(T) for T in cal.T_cam_cam0], std)


def intrinsics_from_cv(K: Array, D: Array) -> dict[str, float]:
    """fx, fy, cx, cy, k1 of an OpenCV camera matrix and distortion vector."""
    D = np.asarray(D).ravel()
    return {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
            "k1": float(D[0])}


def cv_calibrate(obj: list, img: list, size: tuple[int, int], K_guess: Array | None = None
                 ) -> tuple[Array, Array]:
    """``cv2.calibrateCamera`` with rigcal's model; with ``K_guess`` it starts from that camera matrix."""
    if K_guess is None:
        _, K, D, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=CV_FLAGS)
    else:
        _, K, D, _, _ = cv2.calibrateCamera(obj, img, size, K_guess.copy(), np.zeros(5),
                                            flags=CV_FLAGS | cv2.CALIB_USE_INTRINSIC_GUESS)
    return K, D


def cv_calibrate_extended(obj: list, img: list, size: tuple[int, int]) -> tuple[Array, Array, Array]:
    """``cv2.calibrateCameraExtended``: camera matrix, distortion and the intrinsics' std
    (order fx, fy, cx, cy, k1, k2, p1, p2, k3, ...)."""
    out = cv2.calibrateCameraExtended(obj, img, size, None, None, flags=CV_FLAGS)
    return out[1], out[2], np.asarray(out[5]).ravel()


def cv_stereo(ds: Dataset, sv: StereoViews) -> tuple[Array, Array, Array, Array, Array, Array]:
    """OpenCV's stereo pipeline: ``calibrateCamera`` per camera, then ``stereoCalibrate`` refining all.

    Returns K0, D0, K1, D1 and R, T (which map camera-0 points into camera 1, as rigcal's
    ``T_cam_cam0[1]``).
    """
    K0, D0 = cv_calibrate(*cv_views(ds, 0), ds.image_size(0))
    K1, D1 = cv_calibrate(*cv_views(ds, 1), ds.image_size(1))
    return cv_stereo_refine(sv, ds.image_size(0), K0, D0, K1, D1)


def cv_stereo_refine(sv: StereoViews, size: tuple[int, int], K0: Array, D0: Array, K1: Array, D1: Array
                     ) -> tuple[Array, Array, Array, Array, Array, Array]:
    """``cv2.stereoCalibrate`` from the given intrinsics, refining them jointly with the rig."""
    out = cv2.stereoCalibrate(sv.obj, sv.img0, sv.img1, K0.copy(), D0.copy(), K1.copy(), D1.copy(), size,
                              flags=CV_FLAGS | cv2.CALIB_USE_INTRINSIC_GUESS)
    _, K0, D0, K1, D1, R, T = out[:7]
    return K0, D0, K1, D1, np.asarray(R), np.asarray(T).ravel()


def estimate_from_cv_stereo(result: tuple[Array, ...]) -> Estimate:
    """An :class:`Estimate` of OpenCV's stereo result."""
    K0, D0, K1, D1, R, T = result
    return Estimate([intrinsics_from_cv(K0, D0), intrinsics_from_cv(K1, D1)],
                    [np.eye(4), geo.transform_from_Rt(R, T)])


# --------------------------------------------------------------------------------------------
# errors against the truth and the Cramér–Rao bound
# --------------------------------------------------------------------------------------------

def labels(camera_names: Sequence[str]) -> list[str]:
    """Labels of the compared parameters: ``<cam>.fx`` ... ``<cam>.k1`` per camera, ``<cam>.rig.rx`` ..."""
    out = [f"{name}.{k}" for name in camera_names for k in INTRINSICS]
    out += [f"{name}.rig.{k}" for name in camera_names[1:] for k in RIG]
    return out


def errors(est: Estimate, truth: SceneTruth) -> Array:
    """Estimate minus truth in the order of :func:`labels` (rig rotation: rotvec of R_est R_true^T)."""
    e = [est.intrinsics[c][k] - truth.cameras[c].params[truth.cameras[c].param_names.index(k)]
         for c in range(truth.n_cameras) for k in INTRINSICS]
    for c in range(1, truth.n_cameras):
        Te, Tt = est.T_cam_cam0[c], truth.T_cam_cam0[c]
        e += list(geo.rotvec_from_matrix(Te[:3, :3] @ Tt[:3, :3].T)) + list(Te[:3, 3] - Tt[:3, 3])
    return np.asarray(e, dtype=float)


def crb_std(ds: Dataset, truth: SceneTruth, keep: NDArray[np.bool_] | None = None) -> Array:
    """CRB standard deviations at the truth in the order of :func:`labels` (``keep``: points used)."""
    names, cov = cramer_rao_covariance(ds, truth.cameras, truth.T_cam_cam0, truth.T_cam0_object, SIGMA,
                                       keep=keep)
    std = dict(zip(names, cov.global_std))
    return np.array([std[k] for k in labels(ds.camera_names)])


def reported_std(est: Estimate, camera_names: Sequence[str]) -> Array:
    """The estimator's own standard deviations in the order of :func:`labels`."""
    return np.array([est.std.get(k, np.nan) for k in labels(camera_names)])


def outlier_mask(ds: Dataset, truth: SceneTruth) -> NDArray[np.bool_]:
    """Per observation of ``ds.observations()``: is it an injected outlier?"""
    obs = ds.observations()
    if not truth.outliers:
        return np.zeros(len(obs), bool)
    span = int(max(obs.point_id.max(), max(p for _, _, p in truth.outliers))) + 1
    key = (obs.station * ds.n_cameras + obs.camera) * span + obs.point_id
    o = np.asarray(truth.outliers, dtype=np.int64)
    return np.isin(key, (o[:, 0] * ds.n_cameras + o[:, 1]) * span + o[:, 2])


def dropped_mask(cal: Calibration) -> NDArray[np.bool_]:
    """Per observation: did rigcal's rejection drop it (same set as ``cal.dropped``)?"""
    located = np.array([T is not None for T in cal.T_cam0_object])
    return ~cal.inlier & located[cal.observations.station]


def rms(z: Array) -> Array:
    """RMS over seeds (axis 0), ignoring failed seeds (NaN)."""
    return np.sqrt(np.nanmean(np.asarray(z) ** 2, axis=0))


def spread(z: Array) -> Array:
    """Standard deviation over seeds (axis 0), ignoring failed seeds (NaN; all NaN gives NaN)."""
    z = np.asarray(z, dtype=float)
    n = np.sum(np.isfinite(z), axis=0)
    mean = np.nansum(z, axis=0) / np.maximum(n, 1)
    var = np.nansum((z - mean) ** 2, axis=0) / np.maximum(n - 1, 1)
    return np.where(n >= 2, np.sqrt(var), np.nan)


# --------------------------------------------------------------------------------------------
# section 1: speed, one camera
# --------------------------------------------------------------------------------------------

@dataclass
class SpeedRow:
    """Times (s) and solver figures of one N of the single-camera speed benchmark."""

    n_views: int
    n_points: int
    view_points: tuple[int, int]      # fewest and most points in a view
    repeats: int
    rigcal: float
    rigcal_reject: float
    cv: float
    cv_guess: float
    cv_extended: float
    cv_extended_finished: bool
    cv_extended_single_run: bool
    iterations: int
    termination: str
    per_iteration: float


def lm_iteration(ds: Dataset) -> Callable[[], Array]:
    """A function doing one LM iteration's work of rigcal on ``ds`` (from its closed-form start)."""
    init = initialise(ds, TERMS)
    station_ids = [s for s, T in enumerate(init.T_cam0_object) if T is not None]
    prob, _ = build_problem(ds.observations(), ds.n_stations, init.cameras, station_ids, IntrinsicsOptions())
    state = state_from(init.cameras, init.T_cam_cam0, [init.T_cam0_object[s] for s in station_ids])
    layout = BlockLayout.of(prob.block, prob.n_blocks)

    def one_iteration() -> Array:
        r, Jg, Jb = prob.linearize(state)
        ne = build_normal_equations(r, Jg, Jb, layout)
        dg, db = solve_damped(ne, 1e-3)
        return prob.residuals(prob.retract(state, dg, db))

    return one_iteration


def speed_row(n_views: int, cfg: Config, progress: Progress, task: Any) -> SpeedRow:
    """Time every tool on one simulated single-camera data set of ``n_views`` views."""
    ds, _ = simulate_scene(n_stations=n_views, terms=TERMS, pixel_sigma=SIGMA, planar=True, seed=1000 + n_views)
    reps = cfg.repeats(n_views)
    obj, img = cv_views(ds, 0)
    size = ds.image_size(0)
    K_guess = initialise(ds, TERMS).cameras[0].K

    fns: dict[str, Callable[[], Any]] = {
        "rigcal": lambda: calibrate_stage1(ds, Stage1Options(terms=TERMS, reject=False)),
        "rigcal_reject": lambda: calibrate_stage1(ds, Stage1Options(terms=TERMS, reject=True)),
        "cv": lambda: cv_calibrate(obj, img, size),
        "cv_guess": lambda: cv_calibrate(obj, img, size, K_guess),
        "iteration": lm_iteration(ds),
    }
    single = n_views > cfg.extended_max_n
    if not single:
        fns["cv_ext"] = lambda: cv_calibrate_extended(obj, img, size)
    progress.update(task, description=f"speed N={n_views}: {reps} rounds of every tool")
    t = median_times(fns, reps)
    if single:
        progress.update(task, description=f"speed N={n_views}: calibrateCameraExtended (child process)")
        t_ext, ext_done = time_extended_in_child(obj, img, size, cfg.extended_timeout)
    else:
        t_ext, ext_done = t["cv_ext"][0], True
    cal = t["rigcal"][1]
    sizes = [len(o) for o in obj]
    return SpeedRow(n_views, sum(sizes), (min(sizes), max(sizes)), reps, t["rigcal"][0], t["rigcal_reject"][0],
                    t["cv"][0], t["cv_guess"][0], t_ext, ext_done, single, cal.solver.iterations,
                    cal.solver.termination, t["iteration"][0])


def speed_section(rows: list[SpeedRow], cfg: Config) -> str:
    """Markdown of the single-camera speed benchmark."""
    lo, hi = min(r.view_points[0] for r in rows), max(r.view_points[1] for r in rows)
    t1 = table(
        ["N views", "points", "repeats", "rigcal Stage 1 (ms)", "rigcal + rejection (ms)",
         "cv2.calibrateCamera (ms)", "cv2.calibrateCamera, rigcal's K as guess (ms)",
         "cv2.calibrateCameraExtended (ms)"],
        [[str(r.n_views), str(r.n_points), str(r.repeats), ms(r.rigcal), ms(r.rigcal_reject), ms(r.cv),
          ms(r.cv_guess),
          (ms(r.cv_extended) if r.cv_extended_finished else f"> {ms(r.cv_extended)}")
          + (" (1 run, stopped)" if not r.cv_extended_finished else " (1 run)" if r.cv_extended_single_run
             else "")] for r in rows])
    t2 = table(
        ["N views", "rigcal / calibrateCamera", f"acceptance (N = 100, 1000): ≤ {MAX_RATIO}",
         "rigcal / calibrateCamera (guess)",
         "rigcal / calibrateCameraExtended", "(rigcal + rejection) / calibrateCamera", "LM iterations",
         "termination", "time per LM iteration (ms)", "per iteration / N (µs)"],
        [[str(r.n_views), sig3(r.rigcal / r.cv),
          verdict(r.rigcal / r.cv <= MAX_RATIO) if r.n_views in RATIO_CHECKED_N else "–",
          sig3(r.rigcal / r.cv_guess),
          (sig3(r.rigcal / r.cv_extended) if r.cv_extended_finished else f"< {sig3(r.rigcal / r.cv_extended)}"),
          sig3(r.rigcal_reject / r.cv), str(r.iterations), r.termination, ms(r.per_iteration),
          sig3(1e6 * r.per_iteration / r.n_views)] for r in rows])
    return "\n\n".join([
        "### 1. Speed, one camera",
        "Same points for both tools (planar 10 x 7 target, k1 + k2, σ = 0.3 px; views show "
        f"{lo}..{hi} points, the rest of the target is outside the image). "
        "rigcal: `calibrate_stage1(ds, Stage1Options(reject=False))` = closed-form init + LM + covariance; "
        "`+ rejection` is the default `reject=True` (Cauchy pre-solve and re-solves). "
        "OpenCV: `CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST`, default criteria; `calibrateCamera` with its own "
        "initialisation (the default, no guess), the same with `CALIB_USE_INTRINSIC_GUESS` from rigcal's "
        "closed-form intrinsics (computed outside the timing), and `calibrateCameraExtended` (also returns "
        "standard deviations, as rigcal does). "
        "Median of the given number of repeats after one warm-up call each, the tools interleaved "
        "(one call of each per round); `calibrateCameraExtended` "
        f"above N = {cfg.extended_max_n} is a single run in a child process stopped after "
        f"{sig3(cfg.extended_timeout)} s.",
        t1,
        "Ratios (< 1: rigcal is faster). The time per LM iteration is one iteration's work (linearise, "
        "normal equations, damped Schur solve, retract, residuals), median over the repeats; "
        "per iteration / N constant means linear cost.",
        t2,
    ])


# --------------------------------------------------------------------------------------------
# section 2: speed, stereo
# --------------------------------------------------------------------------------------------

@dataclass
class StereoSpeed:
    """Times (s) of the stereo benchmark."""

    n_stations: int
    points_rigcal: int
    points_cv_stereo: int
    stations_cv_stereo: int
    repeats: int
    rigcal: float
    rigcal_reject: float
    iterations: int
    cv_left: float
    cv_right: float
    cv_stereo: float

    @property
    def cv_total(self) -> float:
        return self.cv_left + self.cv_right + self.cv_stereo


def stereo_speed(cfg: Config, progress: Progress, task: Any) -> StereoSpeed:
    """Time rigcal and OpenCV's stereo pipeline on one simulated rig data set."""
    n = cfg.stereo_n
    ds, _ = simulate_scene(n_stations=n, n_cameras=2, terms=TERMS, pixel_sigma=SIGMA, seed=2000 + n)
    reps = cfg.repeats(n)
    sv = cv_stereo_views(ds)
    views = [cv_views(ds, 0), cv_views(ds, 1)]
    size = ds.image_size(0)
    K0, D0 = cv_calibrate(*views[0], ds.image_size(0))        # stereoCalibrate's start (timed below)
    K1, D1 = cv_calibrate(*views[1], ds.image_size(1))
    progress.update(task, description=f"stereo speed: {reps} rounds of every tool")
    t = median_times({
        "rigcal": lambda: calibrate_stage1(ds, Stage1Options(terms=TERMS, reject=False)),
        "rigcal_reject": lambda: calibrate_stage1(ds, Stage1Options(terms=TERMS, reject=True)),
        "cv_left": lambda: cv_calibrate(*views[0], ds.image_size(0)),
        "cv_right": lambda: cv_calibrate(*views[1], ds.image_size(1)),
        "cv_stereo": lambda: cv_stereo_refine(sv, size, K0, D0, K1, D1),
    }, reps)
    return StereoSpeed(n, len(ds.observations()), 2 * sv.n_points, len(sv.obj), reps, t["rigcal"][0],
                       t["rigcal_reject"][0], t["rigcal"][1].solver.iterations, t["cv_left"][0],
                       t["cv_right"][0], t["cv_stereo"][0])


def stereo_speed_section(s: StereoSpeed) -> str:
    """Markdown of the stereo speed benchmark."""
    t = table(
        ["N stations", "rigcal (ms)", "rigcal + rejection (ms)", "LM iterations",
         "cv2.calibrateCamera left (ms)", "cv2.calibrateCamera right (ms)", "cv2.stereoCalibrate (ms)",
         "OpenCV total (ms)", "ratio rigcal / OpenCV total", f"≤ {MAX_RATIO}? (as for one camera)"],
        [[str(s.n_stations), ms(s.rigcal), ms(s.rigcal_reject), str(s.iterations), ms(s.cv_left),
          ms(s.cv_right), ms(s.cv_stereo), ms(s.cv_total), sig3(s.rigcal / s.cv_total),
          verdict(s.rigcal / s.cv_total <= MAX_RATIO)]])
    return "\n\n".join([
        "### 2. Speed, stereo rig",
        f"rigcal: `calibrate_stage1` on the two-camera data set ({s.points_rigcal} image points, every view). "
        "OpenCV: `calibrateCamera` per camera on all its views, then `stereoCalibrate` with "
        "`CALIB_USE_INTRINSIC_GUESS | CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST` (refines both cameras' "
        f"intrinsics and the rig jointly) on the {s.stations_cv_stereo} stations both cameras see, "
        f"common point ids only ({s.points_cv_stereo} image points, {s.points_cv_stereo // 2} per camera). "
        "OpenCV total = sum of the three medians; "
        f"median of {s.repeats} interleaved rounds after a warm-up each.",
        t,
    ])


# --------------------------------------------------------------------------------------------
# section 3: accuracy against the Cramér–Rao bound
# --------------------------------------------------------------------------------------------

@dataclass
class Accuracy:
    """Normalised errors per seed (rows) and parameter (columns, :func:`labels`)."""

    labels: list[str]
    seeds: int
    z_crb: Array                    # rigcal error / CRB
    z_std: Array                    # rigcal error / rigcal's reported std
    z_cv_crb: Array                 # OpenCV error / CRB (rigcal's problem, at the truth)
    z_cv_std: Array                 # OpenCV error / OpenCV's reported std (one camera only)
    failures_rigcal: int = 0
    failures_cv: int = 0


def accuracy_seed(seed: int, n_cameras: int, cfg: Config) -> tuple[Array, Array, Array, Array, bool, bool]:
    """Normalised errors of rigcal and OpenCV on one clean simulated scene (NaN where a tool failed)."""
    ds, truth = simulate_scene(n_stations=cfg.accuracy_stations, n_cameras=n_cameras, terms=TERMS,
                               pixel_sigma=SIGMA, seed=seed)
    crb = crb_std(ds, truth)
    nan = np.full(len(crb), np.nan)
    z_crb = z_std = z_cv = z_cv_std = nan
    ok_rig = ok_cv = True
    try:
        est = estimate_from_rigcal(calibrate_stage1(ds, Stage1Options(terms=TERMS, reject=False)))
        e = errors(est, truth)
        z_crb, z_std = e / crb, e / reported_std(est, ds.camera_names)
    except Exception:                                      # noqa: BLE001 - counted and reported
        ok_rig = False
    try:
        if n_cameras == 1:
            K, D, sd = cv_calibrate_extended(*cv_views(ds, 0), ds.image_size(0))
            est_cv = Estimate([intrinsics_from_cv(K, D)], [np.eye(4)],
                              {f"{ds.camera_names[0]}.{k}": float(v) for k, v in zip(INTRINSICS, sd)})
            e = errors(est_cv, truth)
            z_cv, z_cv_std = e / crb, e / reported_std(est_cv, ds.camera_names)
        else:
            z_cv = errors(estimate_from_cv_stereo(cv_stereo(ds, cv_stereo_views(ds))), truth) / crb
    except cv2.error:
        ok_cv = False
    return z_crb, z_std, z_cv, z_cv_std, ok_rig, ok_cv


def accuracy(n_cameras: int, seeds: int, cfg: Config, progress: Progress, task: Any) -> Accuracy:
    """Normalised errors of both tools over ``seeds`` clean scenes."""
    rows = []
    for seed in range(seeds):
        rows.append(accuracy_seed(seed, n_cameras, cfg))
        progress.advance(task)
    cols = list(zip(*rows))
    names = ["left"] if n_cameras == 1 else ["left", "right"]
    return Accuracy(labels(names), seeds, *(np.array(c) for c in cols[:4]),
                    failures_rigcal=int(np.sum(~np.array(cols[4]))), failures_cv=int(np.sum(~np.array(cols[5]))))


def accuracy_section(mono: Accuracy, stereo: Accuracy, cfg: Config) -> str:
    """Markdown of the accuracy benchmark."""
    lo, hi = SPREAD_RANGE

    def rows(a: Accuracy, with_cv_std: bool) -> list[list[str]]:
        r_rig, s_rig, r_cv, s_cv = rms(a.z_crb), spread(a.z_std), rms(a.z_cv_crb), spread(a.z_cv_std)
        out = []
        for j, name in enumerate(a.labels):
            ok = r_rig[j] <= MAX_RMS_CRB and lo <= s_rig[j] <= hi
            row = [name, sig3(r_rig[j]), sig3(s_rig[j]), verdict(ok), sig3(r_cv[j])]
            out.append(row + [sig3(s_cv[j])] if with_cv_std else row)
        return out

    head = ["parameter", "rigcal RMS(err / CRB)", "rigcal std(err / reported std)",
            f"rigcal: RMS ≤ {MAX_RMS_CRB}, std in {lo}..{hi}?"]
    t_mono = table(head + ["OpenCV calibrateCameraExtended RMS(err / CRB)",
                           "OpenCV std(err / its stdDeviationsIntrinsics)"], rows(mono, True))
    t_stereo = table(head + ["OpenCV calibrateCamera + stereoCalibrate RMS(err / CRB)"], rows(stereo, False))
    note = (f"Sampling uncertainty (1 σ) of these figures: about {pct(1 / np.sqrt(2 * mono.seeds))} "
            f"(one camera, {mono.seeds} seeds) and {pct(1 / np.sqrt(2 * stereo.seeds))} "
            f"(stereo, {stereo.seeds} seeds) relative.")
    fails = (f"Failed seeds: one camera rigcal {mono.failures_rigcal}, OpenCV {mono.failures_cv}; "
             f"stereo rigcal {stereo.failures_rigcal}, OpenCV {stereo.failures_cv}.")
    return "\n\n".join([
        "### 3. Accuracy against the Cramér–Rao bound",
        f"{cfg.accuracy_stations} stations, σ = {SIGMA} px, clean data, rigcal with `reject=False`. Per seed, "
        "error = estimate − truth (rig rotation: rotation vector of R_est R_trueᵀ, rad; translation "
        "components); CRB = `cramer_rao_covariance` at the true cameras and poses (all points). "
        "RMS(err / CRB) = 1 is the bound; std(err / reported std) = 1 means honest error bars. "
        "OpenCV's errors are divided by the same CRB.  " + note + " " + fails,
        f"**One camera, {mono.seeds} seeds**",
        t_mono,
        f"**Stereo rig, {stereo.seeds} seeds** (OpenCV's R, T map left-camera points into the right "
        "camera, as rigcal's `T_cam_cam0[1]`; OpenCV's stereo uses only the points both cameras see)",
        t_stereo,
    ])


# --------------------------------------------------------------------------------------------
# section 4: robustness
# --------------------------------------------------------------------------------------------

@dataclass
class Robustness:
    """Outlier bookkeeping (summed over seeds) and normalised errors against the clean CRB."""

    labels: list[str]
    seeds: int
    injected: int = 0
    injected_removed: int = 0
    good: int = 0
    good_removed: int = 0
    worst_seed_removed: float = 1.0
    z_crb: list[Array] = field(default_factory=list)
    z_cv_crb: list[Array] = field(default_factory=list)
    failures_rigcal: int = 0
    failures_cv: int = 0


def robustness(n_cameras: int, seeds: int, cfg: Config, progress: Progress, task: Any) -> Robustness:
    """rigcal (default rejection) and OpenCV on scenes with 3 % gross outliers."""
    names = ["left"] if n_cameras == 1 else ["left", "right"]
    out = Robustness(labels(names), seeds)
    for seed in range(seeds):
        ds, truth = simulate_scene(n_stations=cfg.accuracy_stations, n_cameras=n_cameras, terms=TERMS,
                                   pixel_sigma=SIGMA, outlier_fraction=0.03, seed=seed)
        bad = outlier_mask(ds, truth)
        crb = crb_std(ds, truth, keep=~bad)
        try:
            cal = calibrate_stage1(ds, Stage1Options(terms=TERMS, reject=True))
            dropped = dropped_mask(cal)
            out.injected += int(bad.sum())
            out.injected_removed += int((dropped & bad).sum())
            out.good += int((~bad).sum())
            out.good_removed += int((dropped & ~bad).sum())
            out.worst_seed_removed = min(out.worst_seed_removed, float((dropped & bad).sum() / max(bad.sum(), 1)))
            out.z_crb.append(errors(estimate_from_rigcal(cal), truth) / crb)
        except Exception:                                  # noqa: BLE001 - counted and reported
            out.failures_rigcal += 1
        try:
            if n_cameras == 1:
                est_cv = Estimate([intrinsics_from_cv(*cv_calibrate(*cv_views(ds, 0), ds.image_size(0)))],
                                  [np.eye(4)])
            else:
                est_cv = estimate_from_cv_stereo(cv_stereo(ds, cv_stereo_views(ds)))
            out.z_cv_crb.append(errors(est_cv, truth) / crb)
        except cv2.error:
            out.failures_cv += 1
        progress.advance(task)
    return out


def robustness_section(mono: Robustness, stereo: Robustness) -> str:
    """Markdown of the robustness benchmark."""
    def summary(name: str, r: Robustness) -> list[str]:
        f_out = r.injected_removed / max(r.injected, 1)
        f_good = r.good_removed / max(r.good, 1)
        return [name, str(r.seeds), str(r.injected), pct(f_out), pct(r.worst_seed_removed),
                verdict(f_out >= MIN_OUTLIERS_REMOVED), pct(f_good), verdict(f_good < MAX_GOOD_REMOVED),
                str(r.failures_rigcal)]

    t_sum = table(["rig", "seeds", "injected outliers", "outliers removed", "worst seed",
                   f"≥ {pct(MIN_OUTLIERS_REMOVED)}?", "good points removed", f"< {pct(MAX_GOOD_REMOVED)}?",
                   "rigcal failures"],
                  [summary("one camera", mono), summary("stereo", stereo)])

    def params(r: Robustness, cv_name: str) -> str:
        z, zc = rms(np.array(r.z_crb)), rms(np.array(r.z_cv_crb))
        return table(["parameter", "rigcal RMS(err / clean CRB)", f"≤ {MAX_RMS_CRB_OUTLIERS}?",
                      f"{cv_name} RMS(err / clean CRB)"],
                     [[n, sig3(z[j]), verdict(z[j] <= MAX_RMS_CRB_OUTLIERS), sig3(zc[j])]
                      for j, n in enumerate(r.labels)])

    return "\n\n".join([
        "### 4. Robustness to 3 % gross outliers",
        "`simulate_scene(outlier_fraction=0.03)`: 3 % of the points moved by 10..50 px; 20 stations, "
        "σ = 0.3 px. rigcal with its default rejection (`reject=True`). Outliers removed = injected "
        "outliers among the dropped points / injected; good points removed = dropped non-outliers / "
        "non-outliers (both summed over seeds; worst seed = lowest per-seed fraction of outliers removed). "
        "Clean CRB = the Cramér–Rao bound of the good points only. OpenCV has no rejection and is shown "
        f"for contrast (failed seeds: one camera {mono.failures_cv}, stereo {stereo.failures_cv}).",
        t_sum,
        f"**One camera, {mono.seeds} seeds**",
        params(mono, "OpenCV calibrateCamera"),
        f"**Stereo rig, {stereo.seeds} seeds**",
        params(stereo, "OpenCV calibrateCamera + stereoCalibrate"),
    ])


# --------------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------------

def acceptance_section(speed: list[SpeedRow], acc_mono: Accuracy, acc_stereo: Accuracy,
                       rob_mono: Robustness, rob_stereo: Robustness) -> str:
    """Summary of the issue's acceptance figures, each with its threshold and verdict."""
    lo, hi = SPREAD_RANGE
    rows: list[list[str]] = []
    for r in speed:
        if r.n_views in RATIO_CHECKED_N:
            x = r.rigcal / r.cv
            rows.append([f"time rigcal / cv2.calibrateCamera, one camera, N = {r.n_views}", sig3(x),
                         f"≤ {MAX_RATIO}", verdict(x <= MAX_RATIO)])
    for name, a in (("one camera", acc_mono), ("stereo", acc_stereo)):
        worst = float(np.nanmax(rms(a.z_crb)))
        s = spread(a.z_std)
        rows.append([f"max RMS(err / CRB), {name}", sig3(worst), f"≤ {MAX_RMS_CRB}", verdict(worst <= MAX_RMS_CRB)])
        rows.append([f"std(err / reported std), {name}: range over parameters",
                     f"{sig3(np.nanmin(s))}..{sig3(np.nanmax(s))}", f"{lo}..{hi}",
                     verdict(bool(np.nanmin(s) >= lo and np.nanmax(s) <= hi))])
    for name, r in (("one camera", rob_mono), ("stereo", rob_stereo)):
        f_out = r.injected_removed / max(r.injected, 1)
        f_good = r.good_removed / max(r.good, 1)
        worst = float(np.nanmax(rms(np.array(r.z_crb))))
        rows.append([f"outliers removed, {name}", pct(f_out), f"≥ {pct(MIN_OUTLIERS_REMOVED)}",
                     verdict(f_out >= MIN_OUTLIERS_REMOVED)])
        rows.append([f"good points removed, {name}", pct(f_good), f"< {pct(MAX_GOOD_REMOVED)}",
                     verdict(f_good < MAX_GOOD_REMOVED)])
        rows.append([f"max RMS(err / clean CRB) with 3 % outliers, {name}", sig3(worst),
                     f"≤ {MAX_RMS_CRB_OUTLIERS}", verdict(worst <= MAX_RMS_CRB_OUTLIERS)])
    return "\n\n".join(["### Acceptance figures", table(["figure", "value", "required", "verdict"], rows)])


def cpu_model() -> str:
    """The CPU's model name (Linux), else ``platform.processor()``."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def header(cfg: Config, seconds: float) -> str:
    """Machine, versions, date and how to reproduce."""
    date = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    quick = ("\n\n> **Quick smoke run (`--quick`): few seeds and small N — not acceptance figures.**"
             if cfg.quick else "")
    return (
        "## Stage 1: rigcal vs OpenCV\n\n"
        f"Generated {date} by `benchmarks/bench_stage1.py` in {sig3(seconds)} s. Reproduce with "
        "`.venv/bin/python benchmarks/bench_stage1.py` (`--quick` for a smoke run, `--out PATH` to write "
        "elsewhere).\n\n"
        f"Machine: {platform.platform()}, {platform.machine()}, {cpu_model()}, `os.cpu_count()` = "
        f"{os.cpu_count()}; Python {platform.python_version()}, numpy {np.__version__}, scipy "
        f"{scipy.__version__}, OpenCV (cv2) {cv2.__version__} (`cv2.getNumThreads()` = {cv2.getNumThreads()}), "
        f"rigcal {rigcal.__version__}. Both tools run in the same process, one after the other, on the "
        "same simulated data." + quick
    )


def write_section(path: Path, section: str) -> None:
    """This benchmark's section of ``path`` (see :func:`sections.write_section`)."""
    _write_section(path, section, START_MARKER, END_MARKER)


def run(cfg: Config, console: Console) -> str:
    """Run every section and return the Markdown of the ``## Stage 1`` section."""
    t0 = time.perf_counter()
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("speed", total=len(cfg.speed_n))
        speed = []
        for n in cfg.speed_n:
            speed.append(speed_row(n, cfg, progress, task))
            progress.advance(task)
        task = progress.add_task("stereo speed", total=1)
        st_speed = stereo_speed(cfg, progress, task)
        progress.advance(task)
        acc_mono = accuracy(1, cfg.accuracy_seeds_mono, cfg, progress,
                            progress.add_task("accuracy, one camera", total=cfg.accuracy_seeds_mono))
        acc_stereo = accuracy(2, cfg.accuracy_seeds_stereo, cfg, progress,
                              progress.add_task("accuracy, stereo", total=cfg.accuracy_seeds_stereo))
        rob_mono = robustness(1, cfg.robust_seeds_mono, cfg, progress,
                              progress.add_task("outliers, one camera", total=cfg.robust_seeds_mono))
        rob_stereo = robustness(2, cfg.robust_seeds_stereo, cfg, progress,
                                progress.add_task("outliers, stereo", total=cfg.robust_seeds_stereo))
    parts = [header(cfg, time.perf_counter() - t0),
             acceptance_section(speed, acc_mono, acc_stereo, rob_mono, rob_stereo),
             speed_section(speed, cfg), stereo_speed_section(st_speed),
             accuracy_section(acc_mono, acc_stereo, cfg), robustness_section(rob_mono, rob_stereo)]
    return "\n\n".join(parts) + "\n"


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="smoke run in seconds (few seeds, small N); prints the tables and writes only "
                        "if --out is given")
    p.add_argument("--out", type=Path, default=None,
                   help=f"Markdown file whose Stage 1 section is written (default {DEFAULT_OUT.name} in "
                        "the project root; none with --quick)")
    p.add_argument("--process", action="store_true",
                   help="only the whole-process and scale sections (benchmarks/bench_process.py; they are also "
                        "part of the full run)")
    p.add_argument("--extended-max-n", type=int, default=300,
                   help="largest N at which calibrateCameraExtended is timed with repeats (default 300)")
    p.add_argument("--extended-timeout", type=float, default=60.0,
                   help="seconds after which the single calibrateCameraExtended run above "
                        "--extended-max-n is stopped (default 60)")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point."""
    args = parse_args(argv)
    import bench_process  # the whole-process and scale sections (issue 12)
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if args.process:
        print(bench_process.run(args.quick, out))
        return 0
    cfg = make_config(args.quick, args.extended_max_n, args.extended_timeout)
    console = Console(stderr=True)
    section = run(cfg, console)
    if out is None:
        print(section)
    else:
        write_section(out, section)
        console.print(f"wrote the Stage 1 section of {out}")
    print(bench_process.run(args.quick, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
