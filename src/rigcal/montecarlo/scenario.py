"""Monte Carlo scenarios: a TOML file saying which pipelines run, which inputs are perturbed and how.

::

    trials = 5000                 # default number of trials per pipeline (>= 2)
    seed = 1
    pipelines = ["dlc-dlc", "tsai-dlc", "zhang-dlc"]
    pixel_sigma = 0.2             # px: Gaussian noise on every camera observation

    [perturb]                     # relative errors, Gaussian, given at 2 sigma (0.05 = +-5 %); each
    dx = 0.05                     # applies to the selected pipelines that take the input
    dy = 0.05
    Cu = 0.05
    Cv = 0.05

    # instead of the list, one table per pipeline (each selects it), with its own perturbations:
    # [pipelines.zhang-dlc]
    # perturb = { k1 = 0.05 }     # only inputs this pipeline takes

    [scene]                       # optional: the simulated scanner (rigcal.montecarlo.scene.SceneSpec)
    k1 = 0.0015

A user's own calibration is the ``calibration`` pipeline (:mod:`rigcal.montecarlo.own_calibration`:
its reported uncertainty against repeated calibrations of its own simulated data)::

    [pipelines.calibration]
    file = "result.json"          # a rigcal calibration result, relative to this file
    pixel_sigma = 0.25            # optional: px per axis (default: the calibration's own estimate)

The inputs each pipeline takes are :data:`rigcal.montecarlo.pipelines.PIPELINES`; anything else —
an unknown pipeline, a perturbation of an input no selected pipeline takes (globally) or this
pipeline does not take (per pipeline), fewer than 2 trials — is refused with the reason.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from rigcal.errors import FormatError, InputError
from rigcal.montecarlo.pipelines import PIPELINES

#: the pipeline of a user's own calibration (rigcal.montecarlo.own_calibration)
CALIBRATION = "calibration"
#: every pipeline name, in the order that numbers the trials' random streams
ALL_PIPELINES = (*PIPELINES, CALIBRATION)
from rigcal.montecarlo.scene import SceneSpec
from rigcal.textread import read_toml

TOP_KEYS = {"trials", "seed", "pipelines", "pixel_sigma", "perturb", "scene"}



@dataclass
class Scenario:
    pipelines: list[str]
    trials: int = 5000
    seed: int = 1
    pixel_sigma: float = 0.2
    perturb: dict[str, dict[str, float]] = field(default_factory=dict)   # pipeline -> input -> 2-sigma error
    scene: SceneSpec = field(default_factory=SceneSpec)
    #: the ``calibration`` pipeline's result file (absolute) and its pixel noise (None: the file's own)
    calibration: str | None = None
    calibration_sigma: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"pipelines": list(self.pipelines), "trials": self.trials, "seed": self.seed,
                "pixel_sigma": self.pixel_sigma, "perturb": self.perturb, "scene": dataclasses.asdict(self.scene),
                "calibration": self.calibration, "calibration_sigma": self.calibration_sigma}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Scenario":
        scene = dict(d.get("scene", {}))
        for k in ("planes", "pattern", "test_grid"):
            if k in scene:
                scene[k] = tuple(scene[k])
        return cls(list(d["pipelines"]), int(d["trials"]), int(d["seed"]), float(d["pixel_sigma"]),
                   {p: dict(v) for p, v in d.get("perturb", {}).items()}, SceneSpec(**scene),
                   d.get("calibration"), d.get("calibration_sigma"))


def _fraction(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or v >= 1:
        raise InputError(f"{where} must be a relative error in [0, 1) (0.05 = +-5 %), got {v!r}")
    return float(v)


def parse_scenario(doc: Mapping[str, Any], base: Path | None = None) -> Scenario:
    """The scenario of a parsed TOML document (module docstring); InputError for anything wrong.
    ``base``: the folder a calibration's ``file`` is relative to (default: the working folder)."""
    unknown = sorted(set(doc) - TOP_KEYS)
    if unknown:
        raise InputError(f"unknown key {unknown[0]!r} (the keys are {', '.join(sorted(TOP_KEYS))})")
    per_pipeline: dict[str, dict] = {}
    pipes = doc.get("pipelines", list(PIPELINES))
    if isinstance(pipes, Mapping):                    # [pipelines.NAME] tables: the names are the keys
        per_pipeline = {str(k): dict(v) for k, v in pipes.items()}
        names = list(per_pipeline)
    elif isinstance(pipes, list) and all(isinstance(p, str) for p in pipes):
        names = list(pipes)
    else:
        raise InputError(f"pipelines must be a list of names, got {pipes!r}")
    if not names:
        raise InputError("no pipeline selected")
    for p in names:
        if p not in ALL_PIPELINES:
            raise InputError(f"unknown pipeline {p!r}; the pipelines are {', '.join(ALL_PIPELINES)}")
    if len(set(names)) != len(names):
        raise InputError("a pipeline is named twice")
    trials = doc.get("trials", 5000)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 2:
        raise InputError(f"trials must be a whole number >= 2, got {trials!r}")
    seed = doc.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be a whole number >= 0, got {seed!r}")
    sigma = doc.get("pixel_sigma", 0.2)
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not math.isfinite(sigma) or sigma < 0:
        raise InputError(f"pixel_sigma must be a number >= 0 (px), got {sigma!r}")
    glob = doc.get("perturb", {})
    if not isinstance(glob, Mapping):
        raise InputError("[perturb] must be a table of input = relative error")
    perturb: dict[str, dict[str, float]] = {p: {} for p in names}
    for key, v in glob.items():
        takers = [p for p in names if key in PIPELINES.get(p, ())]
        if not takers:
            inputs = "; ".join(f"{p} takes {', '.join(PIPELINES.get(p, ())) or 'only the pixel noise'}"
                               for p in names)
            raise InputError(f"[perturb] {key}: no selected pipeline has this input ({inputs})")
        e = _fraction(v, f"[perturb] {key}")
        for p in takers:
            perturb[p][key] = e
    calibration, calibration_sigma = _calibration_table(names, per_pipeline.get(CALIBRATION), base)
    for p, table in per_pipeline.items():
        if p == CALIBRATION:
            continue
        extra = sorted(set(table) - {"perturb"})
        if extra:
            raise InputError(f"[pipelines.{p}]: unknown key {extra[0]!r} (only perturb)")
        own = table.get("perturb", {})
        if not isinstance(own, Mapping):
            raise InputError(f"[pipelines.{p}] perturb must be a table of input = relative error")
        for key, v in own.items():
            if key not in PIPELINES[p]:
                raise InputError(f"[pipelines.{p}] perturb {key}: {p} has no input {key!r} "
                                 f"(its inputs: {', '.join(PIPELINES[p]) or 'only the pixel noise'})")
            perturb[p][key] = _fraction(v, f"[pipelines.{p}] perturb {key}")
    scene = doc.get("scene", {})
    if not isinstance(scene, Mapping):
        raise InputError("[scene] must be a table")
    known = {f.name for f in dataclasses.fields(SceneSpec)}
    bad = sorted(set(scene) - known)
    if bad:
        raise InputError(f"[scene] unknown key {bad[0]!r} (the keys are {', '.join(sorted(known))})")
    spec_args = {k: (tuple(v) if isinstance(v, list) else v) for k, v in scene.items()}
    try:
        spec = SceneSpec(**spec_args)
    except TypeError as e:
        raise InputError(f"[scene]: {e}") from None
    return Scenario(names, trials, seed, float(sigma), perturb, spec, calibration, calibration_sigma)


def _calibration_table(names: list[str], table: Mapping[str, Any] | None, base: Path | None
                       ) -> tuple[str | None, float | None]:
    """The ``calibration`` pipeline's file (absolute, existing) and pixel noise, or (None, None)."""
    if CALIBRATION not in names:
        return None, None
    if table is None or "file" not in table:
        raise InputError('the calibration pipeline needs its result file: [pipelines.calibration] file = "result.json"')
    extra = sorted(set(table) - {"file", "pixel_sigma"})
    if extra:
        raise InputError(f"[pipelines.calibration]: unknown key {extra[0]!r} (the keys are file, pixel_sigma; "
                         "it takes no perturbation but the pixel noise)")
    f = table["file"]
    if not isinstance(f, str) or not f:
        raise InputError(f"[pipelines.calibration] file must be a path, got {f!r}")
    path = Path(f).expanduser()
    if not path.is_absolute():
        path = (base or Path.cwd()) / path
    if not path.is_file():
        raise InputError(f"[pipelines.calibration] file {str(path)!r} does not exist")
    sigma = table.get("pixel_sigma")
    if sigma is not None and (isinstance(sigma, bool) or not isinstance(sigma, (int, float))
                              or not math.isfinite(sigma) or sigma <= 0):
        raise InputError(f"[pipelines.calibration] pixel_sigma must be a number > 0 (px), got {sigma!r}")
    return str(path.resolve()), None if sigma is None else float(sigma)


def read_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    doc = read_toml(path)
    try:
        return parse_scenario(doc, path.resolve().parent)
    except InputError as e:
        raise FormatError(path, None, str(e)) from None


def seed_scenario_text() -> str:
    """Seed 001's set-up, ready to run (written by ``rigcal simulate OUT --projector``)."""
    return """# rigcal Monte Carlo scenario: seed 001's camera-projector set-up (docs/montecarlo.md)
trials = 5000
seed = 1
pipelines = ["dlc-dlc", "tsai-dlc", "zhang-dlc"]
pixel_sigma = 0.2           # px, every camera observation

[perturb]                   # +-5 % Gaussian (2 sigma) on the sensor data; Tsai is the pipeline that takes them
dx = 0.05
dy = 0.05
Cu = 0.05
Cv = 0.05

[scene]                     # the simulated scanner: 1280 x 1024 camera, 0.0067 mm pixels, k1 = 0.0015
k1 = 0.0015
"""
