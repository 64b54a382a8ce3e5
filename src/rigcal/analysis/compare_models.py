"""Several lens models fitted to the same data, side by side, and the simplest adequate one recommended.

Per model (each with its default distortion terms, the Stage 1 options otherwise the same): the number
of free intrinsics, the residual RMS and pixel sigma, the fit check (:mod:`rigcal.analysis.fit_check`),
the projection uncertainty (RMS per axis at the nine test points, points at infinity), and the
cross-validation difference (:mod:`rigcal.analysis.crossvalidate`: the even and the odd stations fitted
apart, differenced after the implied rotation) with the std that difference should have.

A model *fits* when its pixel sigma is within ``SIGMA_MARGIN`` of the smallest of all (a model that
cannot represent the lens leaves structured residuals, which raise its sigma) and its fit check finds no
fold or non-invertible pixel where the observations are.  The recommendation is the fitting model with
the fewest free intrinsics; cross-validation is reported beside it (a ratio of the difference to its
predicted std well above 1 says the data do not pin the model down).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from rigcal.analysis.crossvalidate import crossvalidate
from rigcal.analysis.fit_check import check_invertible
from rigcal.analysis.uncertainty import projection_std
from rigcal.calib.stage1 import Stage1Options, calibrate_stage1
from rigcal.camera import lens_model, split_model_spec
from rigcal.dataset import Dataset
from rigcal.errors import InputError, RigcalError

#: a model's pixel sigma may exceed the smallest by this fraction and still fit
SIGMA_MARGIN = 0.05
DEFAULT_MODELS = ("callab", "rational", "kb4", "omni")


@dataclass
class ModelFit:
    """One model's figures (module docstring); ``error`` says why it could not be fitted."""

    model: str
    terms: list[str] = field(default_factory=list)
    n_intrinsics: int = 0
    rms_px: float = float("nan")
    sigma_px: float = float("nan")
    converged: bool = False
    fit_ok: bool = False
    projection_std_px: float = float("nan")
    crossvalidation_rms_px: float = float("nan")
    crossvalidation_predicted_px: float = float("nan")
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
                "sigma_margin": SIGMA_MARGIN}


def _fit_one(dataset: Dataset, model: str, base: Stage1Options, camera: int, crossvalidation: bool) -> ModelFit:
    options = dataclasses.replace(base, model=model, terms=None)
    fit = ModelFit(model=model)
    try:
        cal = calibrate_stage1(dataset, options)
    except (RigcalError, ValueError, np.linalg.LinAlgError) as e:
        fit.error = str(e)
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
        # at the nine test points the model can unproject (a wide model's corners may be beyond it)
        fit.projection_std_px = float(np.sqrt(np.nanmean(projection_std(cal, camera=camera) ** 2)))
    except (RigcalError, ValueError, np.linalg.LinAlgError):
        pass
    if crossvalidation:
        try:
            _, _, d = crossvalidate(dataset, options, camera)
            fit.crossvalidation_rms_px = float(d.rms)
            if d.sigma_predicted is not None:
                fit.crossvalidation_predicted_px = float(np.sqrt(np.mean(np.asarray(d.sigma_predicted) ** 2)))
        except (RigcalError, ValueError, np.linalg.LinAlgError) as e:
            fit.error = f"cross-validation: {e}"
    return fit


def compare_models(dataset: Dataset, models: Sequence[str] = DEFAULT_MODELS, options: Stage1Options | None = None,
                   camera: int = 0, crossvalidation: bool = True,
                   progress: Callable[[str], None] | None = None) -> ModelComparison:
    """Fit every model of ``models`` (names or specs such as ``splined:12x11:200``) to ``dataset`` with
    ``options`` (their terms replaced by each model's default) and compare them (module docstring)."""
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
        fits.append(_fit_one(dataset, m, base, camera, crossvalidation))
    usable = [f for f in fits if np.isfinite(f.sigma_px) and f.converged]
    if not usable:
        return ModelComparison(fits, None, "no model could be fitted")
    best = min(f.sigma_px for f in usable)
    adequate = [f for f in usable if f.sigma_px <= (1 + SIGMA_MARGIN) * best and f.fit_ok]
    if not adequate:
        return ModelComparison(fits, None, "every model with the smallest residuals folds or cannot be inverted "
                                           "where the observations are")
    pick = min(adequate, key=lambda f: (f.n_intrinsics, f.sigma_px))
    reason = (f"the fewest free intrinsics ({pick.n_intrinsics}) among the models whose pixel sigma is within "
              f"{100 * SIGMA_MARGIN:g} % of the smallest ({best:.4g} px) and that are one-to-one over the "
              f"observed image")
    return ModelComparison(fits, pick.model, reason)
