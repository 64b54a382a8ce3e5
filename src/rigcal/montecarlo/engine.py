"""The Monte Carlo engine: trials of each pipeline in chunks, fanned out on Dask, and the first-order
propagation of the same scenario.

Trial k of pipeline p draws its inputs from its own generator, ``default_rng([seed, p's index in
ALL_PIPELINES, k])``: the result of a trial does not depend on which chunk, worker or machine ran it, so a
run is reproducible for a given seed whatever the worker count.  Chunks of :data:`CHUNK_TRIALS`
trials are the Dask tasks (:func:`rigcal.pipeline.batch.run_batch`: in this process for a small run,
a local cluster of one process per CPU for a large one, ``workers=N``, or a running scheduler), so the
scheduler's cost per task stays small against the trials'.  A trial whose calibration fails counts as
failed (NaN), and is reported.

The ``calibration`` pipeline (a user's own calibration, :mod:`rigcal.montecarlo.own_calibration`)
runs through the same chunks and streams; its quantities are the calibration's parameters.

First order (:func:`first_order`): at the nominal inputs (no noise, no error), the derivative of every
quantity with respect to every perturbed input, by central differences, gives ``var q = sum_k
(d q / d e_k)^2 sigma_k^2``.  The pixel noise enters through every camera observation: the projected
points' observations by differences of the downstream part alone, the target's through the camera
calibration — for DLT and Tsai (one view) by differences of the whole pipeline, for Zhang (every view,
an LM solve each) through Stage 1's own covariance of the intrinsics and the first view's pose, ``(J^T
J)^-1``, chained with the differences of the downstream part in those parameters.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rigcal import geometry as geo
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.dataset import Dataset, Station, View
from rigcal.errors import RigcalError
from rigcal.montecarlo.own_calibration import CalibrationTrials, trials_of_file
from rigcal.montecarlo.pipelines import (
    QUANTITIES,
    ZHANG_TERMS,
    CameraEstimate,
    Draw,
    _camera,
    downstream,
    evaluate,
    nominal_zhang_guess,
)
from rigcal.montecarlo.scenario import ALL_PIPELINES, CALIBRATION, Scenario
from rigcal.montecarlo.scene import Scene, SceneSpec, build_scene
from rigcal.montecarlo.stats import anderson_darling, convergence
from rigcal.pipeline.batch import BatchInfo, TaskFailure, run_batch

Array = NDArray[np.float64]

CHUNK_TRIALS = 25
#: Dask tasks per worker (each a few of the chunks above)
CHUNKS_PER_WORKER = 30


@functools.lru_cache(maxsize=4)
def _scene(spec: SceneSpec) -> Scene:
    return build_scene(spec)


@functools.lru_cache(maxsize=4)
def _zhang_start(spec: SceneSpec):
    return nominal_zhang_guess(_scene(spec))


def _rng(scenario: Scenario, pipeline: str, trial: int) -> np.random.Generator:
    return np.random.default_rng([scenario.seed, ALL_PIPELINES.index(pipeline), trial])


def calibration_trials(scenario: Scenario) -> CalibrationTrials:
    """The ``calibration`` pipeline's trials (:mod:`rigcal.montecarlo.own_calibration`)."""
    if scenario.calibration is None:
        raise ValueError("the scenario names no calibration file")
    return trials_of_file(scenario.calibration)


def calibration_sigma(scenario: Scenario) -> float:
    """The ``calibration`` pipeline's pixel noise per axis: the scenario's, else the file's own estimate."""
    s = scenario.calibration_sigma
    return calibration_trials(scenario).sigma if s is None else float(s)


def quantity_names(scenario: Scenario, pipeline: str) -> tuple[str, ...]:
    """The quantities a pipeline reports: the seed's :data:`QUANTITIES`, or a calibration's parameters."""
    return calibration_trials(scenario).names if pipeline == CALIBRATION else QUANTITIES


def draw_inputs(scenario: Scenario, pipeline: str, trial: int, scene: Scene) -> Draw:
    """Trial ``trial``'s inputs (module docstring: its own generator)."""
    rng = _rng(scenario, pipeline, trial)
    factors = {k: float(rng.normal(0.0, e / 2.0)) for k, e in sorted(scenario.perturb.get(pipeline, {}).items())}
    s = scenario.pixel_sigma
    noise_t = rng.normal(0.0, s, (len(scene.uv_target),) + scene.uv_target[0].shape)
    noise_p = rng.normal(0.0, s, scene.uv_projected.shape)
    return Draw(factors, noise_t, noise_p)


def run_chunk(item: tuple[dict, str, int, int]) -> Array:
    """One Dask task: trials ``start..stop`` of a pipeline, (stop - start, Q) (NaN rows: failed trials)."""
    scenario_d, pipeline, start, stop = item
    scenario = Scenario.from_dict(scenario_d)
    if pipeline == CALIBRATION:
        return _calibration_chunk(scenario, start, stop)
    scene = _scene(scenario.scene)
    start_guess = _zhang_start(scenario.scene) if pipeline == "zhang-dlc" else None
    out = np.full((stop - start, len(QUANTITIES)), np.nan)
    for k in range(start, stop):
        try:
            out[k - start] = evaluate(scene, pipeline, draw_inputs(scenario, pipeline, k, scene), start_guess)
        except (RigcalError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            pass                              # a failed calibration: NaN, counted in the summary
    return out


def _calibration_chunk(scenario: Scenario, start: int, stop: int) -> Array:
    """Trials ``start..stop`` of the ``calibration`` pipeline, (stop - start, Q)."""
    ct = calibration_trials(scenario)
    sigma = calibration_sigma(scenario)
    out = np.full((stop - start, len(ct.names)), np.nan)
    for k in range(start, stop):
        try:
            out[k - start] = ct.trial(_rng(scenario, CALIBRATION, k).normal(0.0, sigma, ct.predicted.shape))
        except (RigcalError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            pass
    return out


@dataclass
class MonteCarloResult:
    scenario: Scenario
    trials: int
    seed: int
    samples: dict[str, Array]                 # pipeline -> (trials, Q)
    first_order: dict[str, Array] = field(default_factory=dict)   # pipeline -> (Q,) std
    nominal: dict[str, Array] = field(default_factory=dict)
    seconds: float = 0.0
    batch: BatchInfo | None = None
    #: pipeline -> its quantities' names (default :data:`QUANTITIES`)
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def quantities(self, pipeline: str) -> tuple[str, ...]:
        return self.names.get(pipeline, QUANTITIES)

    def failed(self, pipeline: str) -> int:
        return int(np.sum(~np.all(np.isfinite(self.samples[pipeline]), axis=1)))

    def to_json(self) -> dict[str, Any]:
        """mc.json (issue 16's contract; docs/montecarlo.md)."""
        pipes = {}
        for p, x in self.samples.items():
            quantities = {}
            for k, q in enumerate(self.quantities(p)):
                v = x[:, k][np.isfinite(x[:, k])]
                a, pv = anderson_darling(v)
                quantities[q] = {"mean": float(v.mean()) if v.size else None,
                                 "std": float(v.std(ddof=1)) if v.size > 1 else None,
                                 "ad_statistic": a, "ad_p": pv,
                                 "first_order_std": float(self.first_order[p][k]) if p in self.first_order else None,
                                 "nominal": float(self.nominal[p][k]) if p in self.nominal else None,
                                 "convergence": convergence(x[:, k])}
            pipes[p] = {"quantities": quantities, "failed_trials": self.failed(p),
                        "perturb": self.scenario.perturb.get(p, {})}
            if p == CALIBRATION:
                pipes[p].update(file=self.scenario.calibration, pixel_sigma=calibration_sigma(self.scenario),
                                units={"T": "target units", "R": "degrees", "intrinsics": "the model's own"})
        return {"format": "rigcal-montecarlo", "version": 1, "trials": self.trials, "seed": self.seed,
                "pixel_sigma": self.scenario.pixel_sigma, "units": {"T": "mm", "R": "degrees", "X": "mm"},
                "pipelines": pipes, "seconds": self.seconds,
                "batch": None if self.batch is None else {"mode": self.batch.mode, "workers": self.batch.workers}}


def run_montecarlo(scenario: Scenario, trials: int | None = None, seed: int | None = None,
                   workers: int | None = None, scheduler: str | None = None, progress: bool = True,
                   with_first_order: bool = True) -> MonteCarloResult:
    """Every pipeline of ``scenario``, ``trials`` times (default the scenario's), module docstring."""
    sc = dataclasses.replace(scenario, trials=int(trials or scenario.trials),
                             seed=int(scenario.seed if seed is None else seed))
    t0 = time.perf_counter()
    if CALIBRATION in sc.pipelines:
        calibration_trials(sc)                 # a bad calibration file refused before any trial runs
    d = sc.to_dict()
    items = [(d, p, a, min(a + CHUNK_TRIALS, sc.trials)) for p in sc.pipelines
             for a in range(0, sc.trials, CHUNK_TRIALS)]
    # chunks of ~0.5 s: fine enough that the last ones leave no worker idle for long
    # this process works beside the cluster's workers: it has built the scene already, and on a
    # 2-core machine a second worker process would pay its imports and the scene again
    result = run_batch(run_chunk, items, scheduler=scheduler, workers=workers, progress=progress,
                       description="Monte Carlo trials", chunks_per_worker=CHUNKS_PER_WORKER,
                       this_process_works=True)
    names = {p: quantity_names(sc, p) for p in sc.pipelines}
    samples: dict[str, list[Array]] = {p: [] for p in sc.pipelines}
    for (_, p, a, b), r in zip(items, result.results):
        samples[p].append(np.full((b - a, len(names[p])), np.nan) if isinstance(r, TaskFailure) else r)
    out = MonteCarloResult(sc, sc.trials, sc.seed, {p: np.concatenate(v) for p, v in samples.items()},
                           batch=result.info, names=names)
    if with_first_order:
        for p in sc.pipelines:
            out.nominal[p], out.first_order[p] = first_order(sc, p)
    out.seconds = time.perf_counter() - t0
    return out


# ------------------------------------------------------------------------------------------------
# first-order propagation
# ------------------------------------------------------------------------------------------------

def _central(f, x0: float, h: float) -> Array:
    return (f(x0 + h) - f(x0 - h)) / (2 * h)


def first_order(scenario: Scenario, pipeline: str) -> tuple[Array, Array]:
    """``(nominal quantities, first-order std)`` (Q,) of one pipeline (module docstring); for the
    ``calibration`` pipeline the calibration's own covariance at the trials' noise."""
    if pipeline == CALIBRATION:
        ct = calibration_trials(scenario)
        return ct.trial(None), ct.first_order_std(calibration_sigma(scenario))
    scene = _scene(scenario.scene)
    sigma = scenario.pixel_sigma
    nominal = evaluate(scene, pipeline, Draw())
    var = np.zeros(len(QUANTITIES))
    # the scalar inputs: relative errors at 2 sigma
    for k, e in scenario.perturb.get(pipeline, {}).items():
        h = 1e-4
        g = _central(lambda v: evaluate(scene, pipeline, Draw({k: v})), 0.0, h)
        var += g ** 2 * (e / 2.0) ** 2
    if sigma > 0:
        cam = _camera(scene, pipeline, Draw())
        # the camera's observations of the projected points: the downstream part alone
        base = np.zeros_like(scene.uv_projected)
        h = 1e-3
        for i in range(base.size):
            def f(v, i=i):
                n = base.copy()
                n.flat[i] = v
                return downstream(scene, cam, Draw(noise_projected=n))
            var += _central(f, 0.0, h) ** 2 * sigma ** 2
        # the target's pixels, through the camera calibration
        if pipeline == "zhang-dlc":
            var += _zhang_target_variance(scene, sigma)
        else:
            shape = (len(scene.uv_target),) + scene.uv_target[0].shape
            for i in range(int(np.prod(shape[1:]))):          # view 0: the one DLT and Tsai use
                def f(v, i=i):
                    n = np.zeros(shape)
                    n[0].flat[i] = v
                    return evaluate(scene, pipeline, Draw(noise_target=n))
                var += _central(f, 0.0, h) ** 2 * sigma ** 2
    return nominal, np.sqrt(var)


def _zhang_target_variance(scene: Scene, sigma: float) -> Array:
    """Variance of every quantity from the target pixels' noise, through Stage 1's covariance of the
    intrinsics and the first view's pose (module docstring)."""
    spec = scene.spec
    # Stage 1 at the nominal data with a tiny noise (its covariance is sigma^2 (J^T J)^-1: the unit part
    # is the same at any small sigma; exactly zero residuals would leave sigma^2 = 0)
    rng = np.random.default_rng(12345)
    tiny = 1e-4
    data = Dataset([Station([View(scene.X_target, u + rng.normal(0, tiny, u.shape), (spec.width, spec.height))],
                            name=f"v{i}") for i, u in enumerate(scene.uv_target)], ["cam0"])
    cal = calibrate_stage1(data, Stage1Options(terms=ZHANG_TERMS, reject=False))
    cov = cal.covariance
    Sg = np.asarray(cov.matrix, dtype=float)
    C = np.asarray(cov.station_cross[0], dtype=float)
    Ss = np.asarray(cov.station_cov[0], dtype=float)
    joint = np.block([[Sg, C], [C.T, Ss]]) / float(cov.sigma2) * sigma ** 2
    cam0 = cal.cameras[0]
    M = cal.free_maps[0]
    T0 = np.asarray(cal.T_cam0_object[0], dtype=float)
    n_g = Sg.shape[0]

    def quantities(dz: Array) -> Array:
        c = cam0.with_params(cam0.params + M @ dz[:n_g])
        R = geo.matrix_from_rotvec(dz[n_g:n_g + 3]) @ T0[:3, :3]
        T = geo.transform_from_Rt(R, T0[:3, 3] + dz[n_g + 3:])
        return downstream(scene, CameraEstimate(T, lambda p: c.unproject(p)[:, :2]), Draw())

    G = np.zeros((len(QUANTITIES), joint.shape[0]))
    std = np.sqrt(np.diag(joint))
    for j in range(joint.shape[0]):
        h = 1e-3 * std[j] if std[j] > 0 else 1e-9
        e = np.zeros(joint.shape[0])
        e[j] = h
        G[:, j] = (quantities(e) - quantities(-e)) / (2 * h)
    return np.einsum("qi,ij,qj->q", G, joint, G)
