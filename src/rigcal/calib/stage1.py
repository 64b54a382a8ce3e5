"""Stage 1 end to end: initialise, bundle-adjust, reject outliers, compute covariances.

Outlier rejection automates the CalLab manual's rule ("refine the point set until the maximum pixel
error amounts to approx. three times the image RMS error"): after each solve, every point — including
those dropped before — is tested against ``k`` times the robust RMS of the residual norms; the solve
is repeated on the points that pass until the set no longer changes.  Re-testing dropped points means
a good point dropped while the fit was still pulled by gross errors comes back.  The first solve with
rejection uses a Cauchy loss so that gross errors hardly pull the fit at all.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from rigcal.arguments import check_options
from rigcal.calib.board_warp import board_extent, check_warp_kind
from rigcal.calib.bundle import IntrinsicsOptions, RigProblem, RigState
from rigcal.calib.init import InitialGuess, initialise
from rigcal.calib.problem import BoardWarpSpec, all_residuals, build_problem, inlier_dataset, state_from
from rigcal.calib.sanity import check_distinct_stations, drop_impossible_points
from rigcal.calib.term_choice import choose_terms
from rigcal.camera import CameraModel, lens_model
from rigcal.dataset import Dataset, Observations, check_dataset
from rigcal.errors import ArgumentTypeError, ConvergenceError, InputError
from rigcal.result import Calibration, DroppedPoint, ParameterCovariance
from rigcal.solve import cauchy_weights, covariance_after_solve, levenberg_marquardt, robust_rms_norm
from rigcal.solve.lm import BlockLayout, NormalEquations
from rigcal.solve.lm import _data_normal_equations as lm_data_normal_equations

Array = NDArray[np.float64]

# the problem's pieces (calib.problem) stay importable from here, where they lived before
__all__ = ["BoardWarpSpec", "CalibrationError", "Stage1Options", "all_residuals", "build_problem", "calibrate_stage1",
           "inlier_dataset", "parse_model_spec", "state_from"]


MIN_STATION_POINTS = 4   # fewer points leave a station's 6-parameter pose (nearly) undetermined
ROBUST_ITERATIONS = 10   # LM iterations of the Cauchy-weighted pre-solve before hard rejection
#: the Cauchy pre-solve runs only when a residual exceeds this many robust RMS: a gross error, which pulls
#: the least-squares fit; the tail of a clean (Gaussian) set, 3-5 RMS, is rejected from the LS fit itself
GROSS_FACTOR = 10.0
#: relative cost decrease at which the least-squares solve before the first rejection test stops: its
#: residuals are then final to far below a pixel's thousandth, and the solve after the test (or, when
#: nothing is rejected, a warm continuation) converges fully
PRE_TEST_COST_TOL = 1e-6


class CalibrationError(ConvergenceError):
    """The calibration could not be carried out on these data."""


def parse_model_spec(spec: str) -> tuple[str, dict[str, str]]:
    """``(default model, {camera name: model})`` of a ``model`` option: one model for every camera
    (``"kb4"``, ``"splined:12x11:200"``) or per camera, ``"left=kb4,right=callab"``, where an entry without
    a name sets the model of the cameras not named (default ``callab``).  InputError for an unknown model,
    a camera named twice or an empty entry."""
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"camera model must be a name such as callab or kb4, got {spec!r}", option="model")
    if "=" not in spec:
        lens_model(spec.strip())
        return spec.strip(), {}
    default, per_camera, default_given = "callab", {}, False
    for entry in spec.split(","):
        name, eq, model = (x.strip() for x in entry.partition("="))
        if not (model if eq else name):
            raise InputError(f"camera model {spec!r}: an empty entry (NAME=MODEL, or MODEL for the other cameras)",
                             option="model")
        if not eq:
            if default_given:
                raise InputError(f"camera model {spec!r}: two models for the cameras not named ({default!r}, "
                                 f"{name!r})", option="model")
            default, default_given = name, True
        elif not name:
            raise InputError(f"camera model {spec!r}: {entry.strip()!r} names no camera", option="model")
        elif name in per_camera:
            raise InputError(f"camera model {spec!r}: camera {name!r} is given twice", option="model")
        else:
            per_camera[name] = model
    for m in (default, *per_camera.values()):
        lens_model(m)
    return default, per_camera


#: ``Stage1Options(terms=AUTO)``: the distortion terms chosen from the data (:mod:`rigcal.calib.term_choice`)
AUTO = "auto"


@dataclass
class Stage1Options:
    """What Stage 1 estimates and how: the lens ``model`` (:data:`rigcal.camera.MODEL_NAMES`; per camera
    ``"left=kb4,right=callab"``, :func:`parse_model_spec`) with its distortion ``terms`` (None: the
    model's default terms; given, they are those of the cameras of the default model, the others take
    their model's default; ``"auto"``: chosen per camera from the data, :mod:`rigcal.calib.term_choice`),
    ``camera_terms`` per camera name over those, the intrinsics options, outlier rejection."""

    terms: tuple[str, ...] | str | None = None
    intrinsics: IntrinsicsOptions | None = None
    reject: bool = True
    reject_k: float = 3.0
    max_reject_rounds: int = 10
    max_iterations: int = 100
    model: str = "callab"
    #: the board's flatness estimated jointly: "none", "paraboloid" (2 coefficients) or "cubic5"
    board_warp: str = "none"
    #: per camera name, a lens model over ``model``'s (for names a spec string cannot hold: ',' or '=')
    camera_models: dict[str, str] = field(default_factory=dict)
    #: per camera name, its distortion terms over ``terms`` (what the automatic choice settles on)
    camera_terms: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = self.terms
        if not (t is None or isinstance(t, str) or (isinstance(t, (list, tuple)) and all(isinstance(x, str) for x in t))):
            raise ArgumentTypeError(f"Stage1Options takes terms as a list of distortion terms (e.g. ('radial3', "
                                    f"'radial5')), 'auto' or None, not {type(t).__name__} {t!r:.40}", option="terms")
        if self.intrinsics is not None and not isinstance(self.intrinsics, IntrinsicsOptions):
            raise ArgumentTypeError(f"Stage1Options takes intrinsics as an IntrinsicsOptions (rigcal.calib.bundle), "
                                    f"not {type(self.intrinsics).__name__}", option="intrinsics")
        if not isinstance(self.model, str):
            raise ArgumentTypeError(f"Stage1Options takes model as a text (e.g. 'callab', 'kb4', "
                                    f"'left=kb4,right=callab'), not {type(self.model).__name__}", option="model")
        default, self._per_camera = parse_model_spec(self.model)
        for name, m in self.camera_models.items():
            lens_model(m)
            self._per_camera[str(name)] = m
        lens = lens_model(default)
        self._default_model = default
        if isinstance(self.terms, str):
            if self.terms.strip().lower() != AUTO:
                raise InputError(f"terms must be a list of distortion terms or 'auto', got {self.terms!r}",
                                 option="terms")
            self.terms = AUTO
        else:
            self.terms = lens.check_terms(lens.default_terms if self.terms is None else self.terms)
        self.camera_terms = {str(n): tuple(lens_model(self.model_for(str(n))).check_terms(t))
                             for n, t in self.camera_terms.items()}
        self.board_warp = check_warp_kind(self.board_warp)
        k = self.reject_k
        if isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k) or k < 1.0:
            raise InputError(f"reject_k must be a finite number >= 1 (a multiple of the RMS residual), got {k!r}",
                             option="reject_k")
        for name in ("max_iterations", "max_reject_rounds"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "max_iterations" else 0):
                raise InputError(f"{name} must be a whole number >= {1 if name == 'max_iterations' else 0}, "
                                 f"got {v!r}", option=name)

    @property
    def auto_terms(self) -> bool:
        """True when the distortion terms are chosen from the data (``terms="auto"``)."""
        return self.terms == AUTO

    def model_for(self, camera: str) -> str:
        """The lens model of the camera named ``camera``."""
        return self._per_camera.get(camera, self._default_model)

    def terms_for(self, camera: str) -> tuple[str, ...]:
        """The distortion terms of the camera named ``camera`` (the class docstring; with ``"auto"`` the
        terms the choice starts from, ``Lens.auto_start_terms``)."""
        if camera in self.camera_terms:
            return tuple(self.camera_terms[camera])
        model = self.model_for(camera)
        lens = lens_model(model)
        if self.auto_terms:
            return tuple(lens.auto_start_terms)
        if model == self._default_model:
            return tuple(self.terms)
        return tuple(lens.check_terms(lens.default_terms))

    def check_cameras(self, names: list[str]) -> None:
        """InputError when the per-camera models name a camera the data do not have."""
        unknown = sorted(set(self._per_camera) - set(names))
        if unknown:
            raise InputError(f"camera model for {', '.join(map(repr, unknown))}: no such camera (the cameras are "
                             f"{', '.join(names)})", option="model")


def _updated_normal_equations(obs: Observations, n_stations: int, cameras: list[CameraModel],
                              iopt: IntrinsicsOptions, state: RigState, ids: list[int], ne, keep_old, keep_new,
                              r_all: Array, warp: BoardWarpSpec | None = None):
    """``(ids, normal equations, r_all)`` of the solve over ``keep_new`` at ``state``, from those over
    ``keep_old`` (``ne``, at the same state): the terms of the points the test dropped taken out and of
    those it took back put in, each a sum over its observations (a rejection round changes a few points;
    re-linearising every point would cost a full pass).  The solve uses them only when its stations are
    ``ids`` (no station left with fewer than MIN_STATION_POINTS, none added): the blocks are then the same."""
    in_ids = np.isin(obs.station, ids)
    out = NormalEquations(ne.U.copy(), ne.V.copy(), ne.W.copy(), ne.e_g.copy(), ne.e_b.copy(), ne.cost,
                          ne.n_residuals)
    block = {s: b for b, s in enumerate(ids)}
    for mask, sign in ((keep_old & ~keep_new & in_ids, -1.0), (keep_new & ~keep_old & in_ids, 1.0)):
        if not mask.any():
            continue
        with_points = set(np.unique(obs.station[mask]).tolist())
        sub_ids = [s for s in ids if s in with_points]
        sub = [block[s] for s in sub_ids]
        prob, _ = build_problem(obs, n_stations, cameras, sub_ids, iopt, mask, warp)
        st = RigState(state.theta, state.R_cam_cam0, state.t_cam_cam0, state.R_cam0_object[sub],
                      state.t_cam0_object[sub], state.warp)
        part, _, _ = lm_data_normal_equations(prob, st, BlockLayout.of(prob.block, prob.n_blocks), None)
        out.U += sign * part.U
        out.e_g += sign * part.e_g
        out.V[sub] += sign * part.V
        out.W[sub] += sign * part.W
        out.e_b[sub] += sign * part.e_b
        out.cost += sign * part.cost
        out.n_residuals += int(sign) * part.n_residuals
    return list(ids), out, r_all


def _seeded_guess(dataset: Dataset, options: Stage1Options,
                  progress: Callable[[str], None] | None) -> InitialGuess | None:
    """The start of a lens model that is seeded by a simpler one (``Lens.seed_model``; the splined model
    by KB4): Stage 1 with each camera's seed model (its own model where it has none), then per seeded
    camera the lens coefficients fitted to the seed's projection of the observed points (in the seed's
    camera frame), the seed's fx, fy, cx, cy and every pose kept; the other cameras start from their
    seed calibration.  None when the seed's calibration fails (the models' own initialisation is used)."""
    names = list(dataset.camera_names)
    models = [options.model_for(n) for n in names]
    seeds = [lens_model(m).seed_model or m for m in models]
    seed_terms = {}
    for n, m, sm in zip(names, models, seeds):
        seed_lens = lens_model(sm)
        wanted = [t for t in options.terms_for(n) if t in seed_lens.terms_table]
        if sm == m:                                   # not seeded: fitted in its own terms
            seed_terms[n] = tuple(options.terms_for(n))
        elif wanted and sm == "callab":               # the target's polynomial terms, in the seed
            wanted = [t for t in wanted if t != "decentering4"]
            if any(t.startswith("rational") for t in options.terms_for(n)):
                # a denominator: the seed's polynomial up to r^7 comes closer to it
                wanted += ["radial3", "radial5", "radial7"]
            seed_terms[n] = tuple(seed_lens.check_terms(wanted))
    seed_options = dataclasses.replace(options, model="callab", camera_models=dict(zip(names, seeds)),
                                       terms=None, intrinsics=None, camera_terms=seed_terms)

    def told(text: str) -> None:
        if progress is not None:
            progress(f"{', '.join(sorted(set(seeds)))} start: {text}")

    try:
        seed = calibrate_stage1(dataset, seed_options, progress=told)
    except (CalibrationError, ConvergenceError, ValueError):
        return None
    obs = seed.observations
    cameras = []
    for c, cam in enumerate(seed.cameras):
        model, terms = models[c], options.terms_for(names[c])
        target = lens_model(model)
        if target.seed_model is None:          # not seeded: its seed calibration, in its own terms
            coeffs = {p: cam.distortion.get(p, 0.0) for p in target.params_of_terms(terms)}
            cameras.append(CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, cam.skew, terms,
                                       coeffs, cam.name, model=model))
            continue
        sel = np.flatnonzero((obs.camera == c) & seed.inlier & np.isfinite(seed.residuals).all(axis=1))
        T = [seed.T_cam_cam0[c] @ seed.T_cam0_object[int(s)] for s in obs.station[sel]]
        P = np.einsum("nij,nj->ni", np.asarray(T)[:, :3, :3], obs.object_points[sel]) + np.asarray(T)[:, :3, 3]
        xd, yd, _, _ = cam.lens.project(P[:, 0], P[:, 1], P[:, 2], cam.distortion, (), False)
        covers = getattr(target, "covers", None)
        if covers is not None:                 # the seed's rays of the observed points must be on the knots
            with np.errstate(divide="ignore", invalid="ignore"):
                sx, sy = (2.0 * P[:, :2] / (np.linalg.norm(P, axis=1) + P[:, 2])[:, None]).T
            outside = int(np.sum(~covers(np.nan_to_num(sx, nan=np.inf), np.nan_to_num(sy, nan=np.inf))))
            if outside:
                raise _beyond_the_knots(cam.name, target, outside, len(P), sx, sy)
        coeffs = target.coefficients_fitted_to(P[:, 0], P[:, 1], P[:, 2], xd, yd,
                                               params=target.params_of_terms(terms))
        coeffs = {p: coeffs.get(p, 0.0) for p in target.params_of_terms(terms)}
        cameras.append(CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, 0.0, terms,
                                   coeffs, cam.name, model=model))
    T_cam_object = [[None if T is None else Tc @ T for T in seed.T_cam0_object] for Tc in seed.T_cam_cam0]
    w = seed.settings.get("board_warp")           # a warp estimated with the seed: the start of this one
    return InitialGuess(cameras, [np.array(T) for T in seed.T_cam_cam0], list(seed.T_cam0_object), T_cam_object,
                        None if w is None else np.asarray(w["coefficients"], dtype=float),
                        None if w is None else tuple(np.asarray(e, dtype=float) for e in w["extent"]))


def _beyond_the_knots(name: str, lens, outside: int, total: int, sx: Array, sy: Array) -> InputError:
    """The error for observed points that a splined camera's knots do not reach (stereographic ``sx, sy``)."""
    return InputError(f"camera {name}: {outside} of {total} observed points lie beyond the knots of the splined "
                      f"model {lens.spec()} (it covers |s_x| <= {lens.span[0]:.5g}, |s_y| <= "
                      f"{lens.span[1]:.5g} in stereographic coordinates, here up to {np.nanmax(np.abs(sx)):.5g}, "
                      f"{np.nanmax(np.abs(sy)):.5g}): widen its field or add rows of knots", option="model")


def _with_lens_gauge(iopt: IntrinsicsOptions, cameras: list[CameraModel], obs: Observations) -> IntrinsicsOptions:
    """``iopt`` with the parameters a lens model's gauge holds (the splined model: fx, fy, cx, cy, and the
    control points no observed pixel reaches at the initial values) and the observations' stereographic
    points, the metric of its rotation constraint."""
    extra, points = {}, {}
    for c, cam in enumerate(cameras):
        gauge = getattr(cam.lens, "gauge_params", None)
        if gauge is None:
            continue
        uv = obs.image_points[obs.camera == c]
        # the stereographic coordinates of the pixels' rays under the start (NaN beyond the knots)
        rays = cam.unproject(uv, normalize=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = 2.0 * rays[:, :2] / (1.0 + rays[:, 2:3])
        found = np.isfinite(xy).all(axis=1)
        # beyond the knots the spline has no inverse: there the pinhole's value (exact for a zero spline)
        xy = np.where(found[:, None], xy, cam.normalised_from_pixels(uv))
        outside = int(np.sum(~found)) + int(np.sum(~cam.lens.covers(xy[found, 0], xy[found, 1])))
        if outside:
            raise _beyond_the_knots(cam.name, cam.lens, outside, len(uv), xy[:, 0], xy[:, 1])
        reached = cam.lens.reached_params(xy[found, 0], xy[found, 1])
        extra[cam.name] = tuple(gauge) + tuple(p for p in cam.distortion if p not in reached)
        points[cam.name] = (xy[found, 0], xy[found, 1])
    if not extra:
        return iopt
    return dataclasses.replace(iopt, camera_fixed={**iopt.camera_fixed, **extra},
                               lens_points={**iopt.lens_points, **points})


def _warp_settings(warp: BoardWarpSpec, c: Array, prob: RigProblem, cov) -> dict:
    """The estimated board warp for the result's settings: kind, coefficients with their std, the
    board's extent (the coefficients' units: the target's)."""
    names = prob.global_names()
    idx = [names.index(f"board.warp{i + 1}") for i in range(warp.n)]
    std = np.sqrt(np.clip(np.diag(cov.global_cov)[idx], 0.0, None))
    return {"kind": warp.kind, "coefficients": [float(x) for x in c], "std": [float(x) for x in std],
            "extent": [[float(x) for x in warp.lo], [float(x) for x in warp.hi]]}


def calibrate_stage1(dataset: Dataset, options: Stage1Options | None = None,
                     initial: InitialGuess | None = None,
                     progress: Callable[[str], None] | None = None) -> Calibration:
    """Calibrate the intrinsics of every camera and the rig from a :class:`Dataset` (CalLab Stage 1).

    ``progress(text)``, when given, is told what the solver is doing after each step, e.g.
    ``"rejection round 2: iteration 3, cost 4.41e+03, step 2.1e-05"`` (a progress line).  With
    ``options.terms == "auto"`` the distortion terms of every camera are chosen from the data
    (:func:`rigcal.calib.term_choice.choose_terms`; ``settings["terms_chosen_by"]`` says ``"auto"``).

    Returns a :class:`rigcal.result.Calibration` with parameters, covariances, residuals, dropped
    points and the solver's report.  Raises :class:`CalibrationError` (or InitialisationError, a
    ValueError) when the data cannot determine the parameters.
    """
    check_dataset(dataset, "calibrate")
    check_options(options, Stage1Options, "calibrate", "e.g. rigcal.Stage1Options(terms=('radial3', 'radial5'))")
    options = options or Stage1Options()
    if options.auto_terms:
        return choose_terms(dataset, options, _calibrate_with_terms, initial, progress)
    return _calibrate_with_terms(dataset, options, initial, progress)


def _calibrate_with_terms(dataset: Dataset, options: Stage1Options, initial: InitialGuess | None = None,
                          progress: Callable[[str], None] | None = None) -> Calibration:
    """:func:`calibrate_stage1` with every camera's terms given (``options.terms_for``)."""
    t0 = time.perf_counter()
    terms = options.terms
    check_distinct_stations(dataset)
    names = list(dataset.camera_names)
    options.check_cameras(names)
    models = [options.model_for(n) for n in names]
    dataset, refused = drop_impossible_points(dataset)
    iopt = options.intrinsics or IntrinsicsOptions()
    if initial is None and any(lens_model(m).seed_model is not None for m in models):
        initial = _seeded_guess(dataset, options, progress)
    init = initial or initialise(dataset, [options.terms_for(n) for n in names], estimate_skew=iopt.estimate_skew,
                                 model=models)
    located = [s for s, T in enumerate(init.T_cam0_object) if T is not None]
    if not located:
        raise CalibrationError("no station could be located")
    # the held values as OpenCV's flags mean them (the image centre, fx / fy = 1), never the start's
    cameras = [iopt.with_held_values(c) for c in init.cameras]
    obs = dataset.observations()
    iopt = _with_lens_gauge(iopt, cameras, obs)
    warp = None
    if options.board_warp != "none":
        lo, hi = board_extent(obs.object_points) if init.warp_extent is None else init.warp_extent
        warp = BoardWarpSpec(options.board_warp, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    warp_c = np.zeros(0 if warp is None else warp.n)
    if warp is not None and init.warp is not None and np.size(init.warp) == warp.n:
        warp_c = np.asarray(init.warp, dtype=float).copy()      # e.g. a re-solve started at a calibration
    # the current estimate of every located station's pose, kept across solves over station subsets
    poses = {s: init.T_cam0_object[s] for s in located}
    theta = [c.params for c in cameras]
    T_rig = list(init.T_cam_cam0)
    in_solve = np.isin(obs.station, located)

    phase = ["least squares"]

    def on_step(iteration: int, cost: float, step: float) -> None:
        if progress is not None:
            progress(f"{phase[0]}: iteration {iteration}, cost {cost:.4g}, step {step:.2g}")

    def solve(keep: NDArray[np.bool_], weight_fn=None, max_iterations: int = options.max_iterations,
              cost_tol: float = 1e-12, warm=None):
        """One LM solve over the kept points; stations left with < 4 points drop out of it.  ``warm =
        (station ids, normal equations, all residuals)`` at the current state, for these ids: the solve
        starts from them (no linearisation)."""
        nonlocal theta, T_rig, warp_c
        counts = np.bincount(obs.station[keep], minlength=dataset.n_stations)
        ids = [s for s in located if counts[s] >= MIN_STATION_POINTS]
        prob, idx = build_problem(obs, dataset.n_stations, cameras, ids, iopt, keep, warp)
        if len(prob.block) * 2 <= prob.n_global + 6 * prob.n_blocks:
            raise CalibrationError(f"{len(prob.block)} points cannot determine "
                                   f"{prob.n_global + 6 * prob.n_blocks} parameters")
        start = state_from([c.with_params(t) for c, t in zip(cameras, theta)], T_rig, [poses[s] for s in ids],
                           warp_c)
        given = None
        if warm is not None and warm[0] == ids:
            given = (warm[1], warm[2][idx])
        st, rep, ne = levenberg_marquardt(prob, start, max_iterations=max_iterations, weight_fn=weight_fn,
                                          on_step=on_step, cost_tol=cost_tol, start=given)
        theta, T_rig, warp_c = st.theta, list(st.T_cam_cam0()), st.warp
        for b, T in zip(ids, st.T_cam0_object()):
            poses[b] = T
        last_solve[0] = (idx, ne.residuals)      # unweighted residuals at the solution, in the problem's order
        return st, rep, ne, prob, ids

    last_solve: list = [None]                 # (observation indices, residuals) of the last solve

    keep = in_solve.copy()
    # a warm start from a calibration of these observations: its inliers are the first solve's points
    # (the rejection rounds test every point again), so no robust pre-solve is needed
    warm_inliers = init.inlier is not None and len(init.inlier) == len(obs)
    if warm_inliers:
        keep &= np.asarray(init.inlier, bool)
    # with rejection, the first solve only has to be good enough for the test (PRE_TEST_COST_TOL)
    state, report, ne, prob, station_ids = solve(keep, cost_tol=PRE_TEST_COST_TOL if options.reject else 1e-12)
    converged_fully = not options.reject
    rounds = 0
    if options.reject:
        r_all = all_residuals(obs, dataset.n_stations, cameras, state, station_ids, last_solve[0], warp)
        norms = np.linalg.norm(r_all, axis=1)
        rms = robust_rms_norm(norms[np.isfinite(norms) & keep])
        rounds = 1                               # this test of the LS solution is the first round
        largest = np.nanmax(norms, initial=0.0)
        # a warm start's points were another model's inliers: the test runs at least once
        gross = largest > options.reject_k * rms or warm_inliers
        if largest > max(GROSS_FACTOR, options.reject_k) * rms and not warm_inliers:
            # gross errors present: a few Cauchy-weighted iterations take the fit off them before
            # the hard test (the pre-solve only needs to be close; the final solve is plain LS)
            phase[0] = "robust pre-solve"
            state, _, ne, _, station_ids = solve(keep, cauchy_weights(max(rms, 1e-6)), ROBUST_ITERATIONS)
            converged_fully = False
            rounds = 0
        while gross and rounds < options.max_reject_rounds:
            rounds += 1
            r_all = all_residuals(obs, dataset.n_stations, cameras, state, station_ids, last_solve[0], warp)
            norms = np.linalg.norm(r_all, axis=1)
            solved = np.isfinite(norms)
            thr = options.reject_k * robust_rms_norm(norms[solved & keep])
            # every point is tested again, the dropped ones too; unsolved stations keep their points
            new_keep = in_solve & (~solved | (norms <= thr))
            if (rounds > 1 or warm_inliers) and np.array_equal(new_keep, keep):
                break
            warm = _updated_normal_equations(obs, dataset.n_stations, cameras, iopt, state, station_ids, ne,
                                             keep, new_keep, r_all, warp)
            keep = new_keep
            phase[0] = f"rejection round {rounds}"
            state, report, ne, prob, station_ids = solve(keep, warm=warm)
            converged_fully = True
    if not converged_fully:                      # nothing was rejected: finish the first solve
        phase[0] = "least squares"
        state, report, ne, prob, station_ids = solve(keep)
    elapsed_solve = time.perf_counter() - t0

    try:
        # sigma^2 = 2 cost / (2 M - n_global - 6 n_stations), then sigma^2 (J^T J)^-1 by the Schur complement
        cov = covariance_after_solve(ne)
    except np.linalg.LinAlgError as e:
        raise CalibrationError("the parameters are not all observable from these data (singular normal "
                               "matrix): fix some distortion terms or add stations") from e

    final_cams = [c.with_params(th) for c, th in zip(cameras, state.theta)]
    r_all = all_residuals(obs, dataset.n_stations, final_cams, state, station_ids, last_solve[0], warp)
    T_cam0_object: list[Array | None] = [None] * dataset.n_stations
    station_std: list[Array | None] = [None] * dataset.n_stations
    station_cov: list[Array | None] = [None] * dataset.n_stations
    station_cross: list[Array | None] = [None] * dataset.n_stations
    T_solved = state.T_cam0_object()
    block_std = cov.block_std
    for b, s in enumerate(station_ids):
        T_cam0_object[s] = T_solved[b]
        station_std[s] = block_std[b]
        station_cov[s] = cov.block_cov[b]
        station_cross[s] = cov.global_block_cov[b]
    keep &= np.isin(obs.station, station_ids)
    dropped = [DroppedPoint(int(obs.station[i]), int(obs.camera[i]), int(obs.point_id[i]),
                            float(np.linalg.norm(r_all[i])))
               for i in np.flatnonzero(in_solve & ~keep & np.isfinite(r_all[:, 0]))]
    return Calibration(
        cameras=final_cams,
        camera_names=list(dataset.camera_names),
        T_cam_cam0=list(state.T_cam_cam0()),
        T_cam0_object=T_cam0_object,
        station_names=[s.name for s in dataset.stations],
        T_world_tcp=[s.T_world_tcp for s in dataset.stations],
        covariance=ParameterCovariance(prob.global_names(), cov.global_cov, station_std, cov.sigma2, station_cov,
                                       station_cross),
        free_maps=prob.free_maps,
        residuals=r_all,
        observations=obs,
        inlier=keep,
        dropped=dropped,
        solver=report,
        settings={"model": options.model, **({"camera_models": dict(options.camera_models)}
                                              if options.camera_models else {}),
                  "terms": list(terms),
                  "camera_terms": {n: list(c.terms) for n, c in zip(dataset.camera_names, final_cams)},
                  "terms_chosen_by": "user", "estimate_skew": iopt.estimate_skew,
                  "fix_principal_point": iopt.fix_principal_point, "fix_aspect_ratio": iopt.fix_aspect_ratio,
                  **({"principal_point": {n: list(iopt.held_principal_point(c)) for n, c in
                                          zip(dataset.camera_names, final_cams)}} if iopt.fix_principal_point else {}),
                  **({"aspect_ratio": {n: iopt.held_aspect_ratio(c) for n, c in
                                       zip(dataset.camera_names, final_cams)}} if iopt.fix_aspect_ratio else {}),
                  "fixed": list(iopt.fixed), "reject": options.reject, "reject_k": options.reject_k,
                  "reject_rounds": rounds, "refused_points": refused,
                  **({} if warp is None else {"board_warp": _warp_settings(warp, state.warp, prob, cov)})},
        timing={"stage1_seconds": elapsed_solve},
    )
