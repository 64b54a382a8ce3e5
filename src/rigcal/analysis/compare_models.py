"""Several lens models fitted to the same data, side by side, and the simplest adequate one recommended.

Per model (each with its terms chosen from the data, ``terms="auto"``: :mod:`rigcal.calib.term_choice`;
the Stage 1 options otherwise the same): the number of free intrinsics, the residual RMS and pixel
sigma, the fit check (:mod:`rigcal.analysis.fit_check`: no fold or non-invertible pixel where the
observations are) and the model check (:mod:`rigcal.analysis.model_check`: omitted terms, residual
structure, the cross-validation difference against what the noise predicts).  Every figure is evaluated
where the data and the model are valid: the projection uncertainty (RMS per axis, points at infinity)
and the cross-validation difference at the centres of the image cells the observations cover (inside a
fisheye's image circle, inside the region the board reached), never at fixed image corners.

The recommendation is the model with the fewest free intrinsics among those that converged, are
one-to-one over the observed image and pass their model check (ties, which the data cannot decide:
the order of the list, conventional models first).  Each
row says which test decided (``decided``); when no model passes, none is recommended and the reason
names what failed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from rigcal.analysis.fit_check import check_invertible
from rigcal.analysis.model_check import LEVEL, check_model, format_p, observed_cells
from rigcal.analysis.uncertainty import projection_std
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import lens_model, split_model_spec
from rigcal.dataset import Dataset
from rigcal.errors import InputError, RigcalError

DEFAULT_MODELS = ("callab", "rational", "kb4", "omni")


@dataclass
class ModelFit:
    """One model's figures (module docstring); ``error`` says why it could not be fitted, ``decided``
    which test decided its place (``"adequate"`` or what failed)."""

    model: str
    terms: list[str] = field(default_factory=list)
    n_intrinsics: int = 0
    rms_px: float = float("nan")
    sigma_px: float = float("nan")
    converged: bool = False
    fit_ok: bool = False
    adequate: bool = False
    projection_std_px: float = float("nan")
    crossvalidation_rms_px: float = float("nan")
    crossvalidation_predicted_px: float = float("nan")
    crossvalidation_p: float = float("nan")
    residual_structure_p: float = float("nan")
    missing_terms: list[str] = field(default_factory=list)
    decided: str = ""
    error: str = ""

    @property
    def crossvalidation_ratio(self) -> float:
        return self.crossvalidation_rms_px / self.crossvalidation_predicted_px

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["crossvalidation_ratio"] = self.crossvalidation_ratio if np.isfinite(self.crossvalidation_predicted_px) \
            else float("nan")
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}


@dataclass
class ModelComparison:
    fits: list[ModelFit]
    recommended: str | None
    reason: str

    def to_dict(self) -> dict:
        return {"models": [f.to_dict() for f in self.fits], "recommended": self.recommended, "reason": self.reason,
                "level": LEVEL}


def _decided(fit: ModelFit, check) -> str:
    """What decides a fitted model's place: ``"adequate"`` or the first test it failed."""
    if not fit.converged:
        return "did not converge"
    if not fit.fit_ok:
        return "folds or cannot be inverted where the observations are"
    if check.adequate:
        return "adequate"
    bits = []
    if check.missing:
        bits.append(f"misses {', '.join(check.missing[:2])}")
    rs, cv, lim = check.residual_structure, check.cross_validation, check.level / check.n_tests
    if rs.get("p") is not None and rs["p"] < lim:
        bits.append(f"residuals structured ({format_p(rs['p'])})")
    if cv.get("p") is not None and cv["p"] < lim:
        bits.append(f"cross-validation {cv['rms_px']:.2g} px vs {cv['predicted_px']:.2g} ({format_p(cv['p'])})")
    return "; ".join(bits) or "model check failed"


def _terms_for(model: str, terms: str | Sequence[str]) -> str | tuple[str, ...]:
    """``terms`` when the model's family has every one of them, else ``"auto"`` (chosen from the data)."""
    if isinstance(terms, str):
        return "auto"
    name, config = split_model_spec(model)
    try:
        return tuple(lens_model(name, config or None).check_terms(tuple(terms)))
    except InputError:
        return "auto"


def _fit_one(dataset: Dataset, model: str, base: Stage1Options, camera: int, crossvalidation: bool,
             terms: str | Sequence[str] = "auto") -> ModelFit:
    options = dataclasses.replace(base, model=model, terms=_terms_for(model, terms), camera_terms={})
    fit = ModelFit(model=model)
    try:
        cal = calibrate_stage1(dataset, options)
    except (RigcalError, ValueError, np.linalg.LinAlgError) as e:
        fit.error = str(e)
        fit.decided = "could not be fitted"
        return fit
    cam = cal.cameras[camera]
    fit.terms = list(cam.terms)
    names = cal.covariance.names
    fit.n_intrinsics = sum(n.startswith(f"{cam.name}.") and ".rig." not in n for n in names)
    fit.rms_px = float(cal.rms)
    fit.sigma_px = float(np.sqrt(cal.covariance.sigma2))
    fit.converged = bool(cal.solver.converged)
    obs = cal.observations
    fit.fit_ok = check_invertible(cam, obs.image_points[(obs.camera == camera) & cal.inlier]).ok
    try:
        check = check_model(cal, crossvalidation=crossvalidation).cameras[camera]
    except (RigcalError, ValueError, np.linalg.LinAlgError) as e:
        fit.error = f"model check: {e}"
        fit.decided = "model check failed to run"
        return fit
    fit.adequate = bool(check.adequate)
    fit.missing_terms = list(check.missing)
    fit.residual_structure_p = float(check.residual_structure.get("p") or np.nan)
    cv = check.cross_validation
    if cv.get("p") is not None:
        fit.crossvalidation_rms_px = float(cv["rms_px"])
        fit.crossvalidation_predicted_px = float(cv["predicted_px"])
        fit.crossvalidation_p = float(cv["p"])
    try:
        # where the observations are (the model may not reach the image's corners: a fisheye's circle)
        q = observed_cells(cal, camera)
        std = projection_std(cal, q, camera=camera)
        fit.projection_std_px = float(np.sqrt(np.nanmean(std ** 2)))
    except (RigcalError, ValueError, np.linalg.LinAlgError):
        pass
    fit.decided = _decided(fit, check)
    return fit


def compare_models(dataset: Dataset, models: Sequence[str] = DEFAULT_MODELS, options: Stage1Options | None = None,
                   camera: int = 0, crossvalidation: bool = True,
                   progress: Callable[[str], None] | None = None,
                   terms: str | Sequence[str] = "auto") -> ModelComparison:
    """Fit every model of ``models`` (names or specs such as ``splined:12x11:200``) to ``dataset`` with
    ``options`` (its intrinsics options, rejection, board warp, iterations; its model and terms are replaced)
    and compare them (module docstring).  ``terms``: ``"auto"`` (each model's chosen from the data), or a list
    of terms used by every model whose family has them all (the others choose theirs from the data)."""
    if not models:
        raise InputError("name at least one model to compare", option="models")
    for m in models:
        name, config = split_model_spec(m)
        lens_model(name, config or None)
    base = options or Stage1Options()
    fits = []
    for m in models:
        if progress is not None:
            progress(f"fitting {m}")
        fits.append(_fit_one(dataset, m, base, camera, crossvalidation, terms))
    usable = [f for f in fits if np.isfinite(f.sigma_px)]
    if not usable:
        return ModelComparison(fits, None, "no model could be fitted")
    adequate = [f for f in usable if f.converged and f.fit_ok and f.adequate]
    if not adequate:
        why = "; ".join(f"{f.model}: {f.decided}" for f in usable)
        return ModelComparison(fits, None, f"no model passes its model check ({why}): the data do not pin any of "
                                           "them down (see docs/model-check.md)")
    # equal counts: the data cannot tell the models apart; the list's order decides (the conventional first)
    pick = min(adequate, key=lambda f: (f.n_intrinsics, fits.index(f)))
    reason = (f"the fewest free intrinsics ({pick.n_intrinsics}) among the models that pass their model check "
              f"(no missing term, no residual structure, cross-validation within the noise) and are one-to-one "
              f"over the observed image")
    return ModelComparison(fits, pick.model, reason)
