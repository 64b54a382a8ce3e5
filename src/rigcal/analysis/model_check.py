"""Is the lens model adequate for these data?  The check every Stage 1 gets (docs/model-check.md).

A calibration's standard deviations are true when its model is the lens's and the pixel noise is
independent and Gaussian.  Three tests per camera ask whether the data say otherwise:

1. **Omitted terms** (:mod:`rigcal.calib.score_test`): for every term of the camera's lens family the
   fit leaves out, the score test at the solution, ``chi2`` with the term's ``k`` coefficients as dof,
   its p-value and the shift of fx, fy, cx, cy one Gauss-Newton step with the term would make, in
   pixels and in the fit's own sigma.  A term is *missing* by the rule of the automatic choice
   (:func:`rigcal.calib.term_choice.is_missing`): ``p < alpha / m`` and ``chi2 > k ln n``.
2. **Residual structure**: the inlier residuals binned over the image (a grid of about
   :data:`POINTS_PER_BIN` points per bin) and over the target (per point id when each id is seen often
   enough, else a grid over the target).  Under the model a bin's summed residual ``s_b`` over ``n_b``
   points has covariance ``n_b sigma^2 I`` (a little less: the fit absorbs part of it, which makes the
   test conservative), so ``T = sum_b |s_b|^2 / (n_b sigma^2)`` is chi-square with ``2 B`` dof.  The
   two binnings give one p-value, ``min(1, 2 min(p_image, p_target))`` (Bonferroni), and ``statistic`` is
   the ``T / dof`` of the more significant.  Each image bin's mean residual is kept for the report's
   residual-vector map.
3. **Cross-validation** (when the data allow: :data:`rigcal.calib.halves.MIN_CV_STATIONS` stations):
   the even and the odd stations solved apart (:mod:`rigcal.calib.halves`: one Gauss-Newton step each
   from the solution) and differenced as ``rigcal
   diff`` does (:func:`rigcal.analysis.diff.difference_at`: rays of A, the implied rotation fitted) at
   the centres of the image cells the observations cover; ``chi2 = d^T C^+ d`` with the difference's
   predicted covariance ``C`` (both halves' covariances through the rotation fit), dof its rank.

The camera's model is *adequate* when no test rejects at ``alpha / m`` (``alpha`` = :data:`LEVEL`, 5 %;
``m`` = the number of omitted terms tested + 2: Bonferroni over the camera's tests, so data simulated
with the fitted model warn in at most ``alpha`` of the cases).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rigcal.solve.chi2 import chi2_sf

from rigcal.analysis.diff import difference_at
from rigcal.calib.halves import MIN_CV_STATIONS, half_fits, linearised_halves, solve_halves
from rigcal.calib.score_test import (
    TermScore,
    augmented_cameras,
    omitted_terms,
    reduced_system_of,
    score_omitted_terms,
)
from rigcal.calib.term_choice import ALIAS_SIGMA_RATIO, LEVEL, camera_residual_count, is_missing
from rigcal.errors import RigcalError
from rigcal.result import Calibration

Array = NDArray[np.float64]

__all__ = ["LEVEL", "CameraCheck", "ModelCheck", "check_model", "residual_structure", "format_p"]

#: the residual-structure grid over the image aims at this many points per bin
POINTS_PER_BIN = 25
#: bins with fewer points are left out of the residual-structure test
MIN_BIN_POINTS = 5
#: the cross-validation difference is evaluated at the centres of the cells of this grid that hold
#: observations
CV_GRID = (8, 6)
#: eigenvalues of the difference's covariance below this fraction of the largest are left out of its test
CV_EIGEN_FLOOR = 1e-4


def format_p(p: float) -> str:
    """``"p < 1e-9"`` or ``"p = 0.0031"``: a p-value as the console prints it."""
    return "p < 1e-9" if p < 1e-9 else f"p = {p:.2g}"


@dataclass
class CameraCheck:
    """The model check of one camera (module docstring)."""

    camera: str
    adequate: bool
    level: float
    n_tests: int
    omitted_terms: list[TermScore]
    missing: list[str]
    residual_structure: dict[str, Any]
    cross_validation: dict[str, Any]
    terms_chosen_by: str = "user"
    #: the terms an automatic choice refused (cross-validation did not confirm them, or aliased)
    refused: list[str] = field(default_factory=list)
    #: term -> its tier in the lens family (``Lens.term_tiers``)
    tiers: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"adequate": bool(self.adequate), "level": self.level, "n_tests": self.n_tests,
                "omitted_terms": [dict(s.to_dict(), missing=s.term in self.missing) for s in self.omitted_terms],
                "missing": list(self.missing), "residual_structure": self.residual_structure,
                "cross_validation": self.cross_validation, "terms_chosen_by": self.terms_chosen_by,
                "refused": list(self.refused)}

    def warning(self) -> str | None:
        """One console line naming what is wrong and what it changes, or None when adequate."""
        if self.adequate:
            return None
        reasons = []
        if self.missing:
            s = next(x for x in self.omitted_terms if x.term == self.missing[0])
            name, shift, sig = s.largest_shift
            what = (f"{s.term} (chi2 {s.chi2:.0f}, {format_p(s.p)}): {name} would move by {abs(shift):.2g} px "
                    f"({abs(sig):.0f} σ)")
            par, widen = s.largest_sigma_ratio
            tier = self.tiers.get(s.term, 0)
            if widen > ALIAS_SIGMA_RATIO and tier > 0:
                reasons.append(f"the data ask for {what}, a term nearly aliased with {par} (its σ would grow "
                               f"{widen:.2g} times): {par} is pinned down only by the model's choice")
            elif s.term in self.refused:
                reasons.append(f"the data ask for {what}, but cross-validation does not confirm it")
            else:
                others = [t for t in self.missing[1:3]]
                reasons.append(f"the model misses {what}" + (f" (also {', '.join(others)})" if others else "")
                               + "; calibrate with --distortion auto or add the term")
        rs = self.residual_structure
        if rs.get("p") is not None and rs["p"] < self.level / self.n_tests:
            where = rs.get("worst", "image")
            reasons.append(f"the residuals are structured over the {where} (the bins' mean residuals "
                           f"{math.sqrt(rs['statistic']):.2g} times what the noise allows, {format_p(rs['p'])})")
        cv = self.cross_validation
        if cv.get("p") is not None and cv["p"] < self.level / self.n_tests:
            reasons.append(f"the halves of the data give models {cv['rms_px']:.2g} px apart against "
                           f"{cv['predicted_px']:.2g} px predicted ({format_p(cv['p'])})")
        first = next((x for x in self.omitted_terms if self.missing and x.term == self.missing[0]), None)
        plain = first is not None and first.term not in self.refused and (
            first.largest_sigma_ratio[1] <= ALIAS_SIGMA_RATIO or self.tiers.get(first.term, 0) == 0)
        tail = "" if plain else \
            "; the σ are not to be trusted (a target that is not flat, detection errors or a lens the family " \
            "cannot describe)"
        return f"{self.camera}: " + "; ".join(reasons) + tail


@dataclass
class ModelCheck:
    """The model check of every camera of a calibration."""

    cameras: list[CameraCheck]

    @property
    def adequate(self) -> bool:
        return all(c.adequate for c in self.cameras)

    def warnings(self) -> list[str]:
        return [w for w in (c.warning() for c in self.cameras) if w]

    def to_dict(self) -> dict[str, Any]:
        """The result JSON's ``model_check``: per camera name (docs/result-json.md)."""
        return {c.camera: c.to_dict() for c in self.cameras}


def _grid_bins(xy: Array, lo: Array, hi: Array, n_bins: int) -> tuple[NDArray[np.int64], tuple[int, int]]:
    """Bin index of every point of ``xy`` on a grid of about ``n_bins`` cells over ``[lo, hi]`` (cells
    square-ish), and the grid's shape ``(nx, ny)``."""
    span = np.maximum(hi - lo, 1e-12)
    aspect = span[0] / span[1]
    ny = max(1, int(round(math.sqrt(n_bins / aspect))))
    nx = max(1, int(round(n_bins / ny)))
    ix = np.clip(((xy[:, 0] - lo[0]) / span[0] * nx).astype(np.int64), 0, nx - 1)
    iy = np.clip(((xy[:, 1] - lo[1]) / span[1] * ny).astype(np.int64), 0, ny - 1)
    return iy * nx + ix, (nx, ny)


def _binned_statistic(r: Array, bins: NDArray[np.int64], sigma2: float) -> tuple[float, int, Array, Array]:
    """``(T, dof, counts, sums)``: ``T = sum_b |s_b|^2 / (n_b sigma2)`` over the bins with at least
    :data:`MIN_BIN_POINTS` points, ``dof = 2 B``; ``counts`` and ``sums`` (per bin index)."""
    n = int(bins.max(initial=-1)) + 1
    counts = np.bincount(bins, minlength=n).astype(float)
    sums = np.stack([np.bincount(bins, weights=r[:, k], minlength=n) for k in range(2)], axis=1)
    used = counts >= MIN_BIN_POINTS
    T = float(np.sum(np.sum(sums[used] ** 2, axis=1) / counts[used]) / sigma2) if sigma2 > 0 else 0.0
    return T, 2 * int(used.sum()), counts, sums


def residual_structure(cal: Calibration, c: int) -> dict[str, Any]:
    """The residual-structure test of camera ``c`` (module docstring, test 2)."""
    obs = cal.observations
    sel = cal.inlier & (obs.camera == c) & np.all(np.isfinite(cal.residuals), axis=1)
    r, uv = cal.residuals[sel], obs.image_points[sel]
    n = len(r)
    if n < 4 * MIN_BIN_POINTS:
        return {"statistic": None, "p": None, "reason": f"{n} points: too few to bin"}
    # the camera's own noise: its share of the residual variance (sigma^2 scaled by its mean square)
    ms_all = float(np.nanmean(cal.residuals[cal.inlier] ** 2))
    sigma2 = float(cal.covariance.sigma2) * (float(np.mean(r ** 2)) / ms_all if ms_all > 0 else 1.0)
    cam = cal.cameras[c]
    out: dict[str, Any] = {}
    img_bins, shape = _grid_bins(uv, np.array([-0.5, -0.5]), np.array([cam.width - 0.5, cam.height - 0.5]),
                                 max(4, min(64, n // POINTS_PER_BIN)))
    T, dof, counts, sums = _binned_statistic(r, img_bins, sigma2)
    nx, ny = shape
    used = np.flatnonzero(counts >= MIN_BIN_POINTS)
    centres = [(float((b % nx + 0.5) * cam.width / nx - 0.5), float((b // nx + 0.5) * cam.height / ny - 0.5))
               for b in used]
    out["image"] = {"statistic": T, "dof": dof, "p": chi2_sf(T, dof) if dof else 1.0,
                    "grid": [nx, ny],
                    "bins": [{"u": u, "v": v, "n": int(counts[b]), "mean_u": float(sums[b, 0] / counts[b]),
                              "mean_v": float(sums[b, 1] / counts[b])} for (u, v), b in zip(centres, used)]}
    ids = obs.point_id[sel]
    if ids.size and ids.min() >= 0 and ids.max() < 16 * n:            # small ids: counted, not sorted
        per_id = np.bincount(ids)
        uniq = np.flatnonzero(per_id)
        inverse = np.searchsorted(uniq, ids)
    else:
        uniq, inverse = np.unique(ids, return_inverse=True)
    if len(uniq) <= n / MIN_BIN_POINTS and np.median(np.bincount(inverse)) >= MIN_BIN_POINTS:
        tgt_bins, kind = inverse.astype(np.int64), "point id"
    else:
        xy = obs.object_points[sel][:, :2]
        tgt_bins, _ = _grid_bins(xy, xy.min(axis=0), xy.max(axis=0), max(4, min(64, n // POINTS_PER_BIN)))
        kind = "grid"
    T2, dof2, _, _ = _binned_statistic(r, tgt_bins, sigma2)
    out["target"] = {"statistic": T2, "dof": dof2, "p": chi2_sf(T2, dof2) if dof2 else 1.0,
                     "bins_by": kind}
    worst = "image" if out["image"]["p"] <= out["target"]["p"] else "target"
    w = out[worst]
    out.update(statistic=w["statistic"] / max(w["dof"], 1), dof=w["dof"], worst=worst,
               p=min(1.0, 2.0 * min(out["image"]["p"], out["target"]["p"])))
    return out


def observed_cells(cal: Calibration, c: int) -> Array:
    """The mean observed pixel of every :data:`CV_GRID` cell of camera ``c``'s image that holds at least
    3 inliers: where the cross-validation difference is evaluated."""
    obs = cal.observations
    sel = cal.inlier & (obs.camera == c)
    uv = obs.image_points[sel]
    cam = cal.cameras[c]
    bins, shape = _grid_bins(uv, np.array([-0.5, -0.5]), np.array([cam.width - 0.5, cam.height - 0.5]),
                             CV_GRID[0] * CV_GRID[1])
    n = np.bincount(bins, minlength=shape[0] * shape[1])
    sums = np.stack([np.bincount(bins, weights=uv[:, k], minlength=len(n)) for k in range(2)], axis=1)
    keep = n >= 3
    return sums[keep] / n[keep, None]


def cross_validation(cal: Calibration, halves=None) -> list[dict[str, Any]]:
    """Test 3 of the module docstring for every camera: ``{"rms_px", "predicted_px", "ratio", "chi2",
    "dof", "p", "points", "halves"}``, or ``{"p": None, "reason"}`` where the data cannot be split.
    ``halves``: the two :class:`rigcal.calib.halves.HalfFit` when the caller has them."""
    try:
        a, b = solve_halves(cal) if halves is None else halves
    except RigcalError as e:
        return [{"p": None, "reason": str(e)} for _ in cal.cameras]
    out = []
    for c in range(len(cal.cameras)):
        q = observed_cells(cal, c)
        try:
            if len(q) < 3:
                raise RigcalError(f"{len(q)} observed image cells: too few to difference")
            vec, R, G = difference_at(a.cameras[c], b.cameras[c], q, a.covariances[c], b.covariances[c],
                                      factor=True)
        except (RigcalError, np.linalg.LinAlgError) as e:
            out.append({"p": None, "reason": str(e)})
            continue
        ok = np.all(np.isfinite(vec), axis=1)
        d = vec[ok].ravel()
        Gs = G[np.repeat(ok, 2)]
        # C = G G^T = U s^2 U^T (thin SVD of G): the test over C's range
        U, sv, _ = np.linalg.svd(Gs, full_matrices=False)
        w = sv * sv
        # directions whose predicted std is below 1 % of the largest carry no information the test can
        # trust (the first-order covariance's round-off and nonlinearity dominate there)
        keep = w > CV_EIGEN_FLOOR * max(float(w.max(initial=0.0)), 1e-300)
        z = (U[:, keep].T @ d) / sv[keep]
        stat, dof = float(z @ z), int(keep.sum())
        rms = float(np.sqrt(np.mean(np.sum(vec[ok] ** 2, axis=1) / 2.0)))
        pred = float(np.sqrt(np.sum(w) / len(d)))
        out.append({"rms_px": rms, "predicted_px": pred, "ratio": rms / pred if pred > 0 else None,
                    "chi2": stat, "dof": dof, "p": chi2_sf(stat, dof) if dof else 1.0,
                    "points": int(ok.sum()), "halves": [len(a.stations), len(b.stations)],
                    "rotation_deg": float(np.rad2deg(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))})
    return out


def check_model(cal: Calibration, level: float = LEVEL, crossvalidation: bool = True) -> ModelCheck:
    """The model check of every camera of ``cal`` (module docstring); ``crossvalidation=False`` leaves
    test 3 out.  One linearisation of the inliers, with every omitted term added at zero and split into the
    two halves of the stations, serves the score tests and the cross-validation
    (:mod:`rigcal.calib.halves`)."""
    # a camera whose intrinsics are all held (--fix-intrinsics) has no term to test: nothing would move
    candidates = {c: (omitted_terms(cam) if cal.free_maps[c].shape[1] else []) for c, cam in enumerate(cal.cameras)}
    cams = augmented_cameras(cal, candidates)
    held = {c: {p for t in terms for p in cam.lens.terms_table[t]} for c, (cam, terms) in
            enumerate(zip(cal.cameras, candidates.values())) if terms}
    system, halves, why = None, None, "not asked for"
    if crossvalidation:
        try:
            a, b, sa, sb = linearised_halves(cal, cams)
            system = a + b
            halves = half_fits(cal, a, b, (sa, sb), held)
        except RigcalError as e:
            why = str(e)
    if system is None:
        system = reduced_system_of(cal, cams)
    scores = score_omitted_terms(cal, candidates, system) if any(candidates.values()) else []
    cv = cross_validation(cal, halves) if halves is not None else [{"p": None, "reason": why} for _ in cal.cameras]
    chosen_by = str(cal.settings.get("terms_chosen_by", "user"))
    refused = {}
    for st in (cal.settings.get("term_choice") or {}).get("steps", []):
        if st.get("action") == "refused":
            refused.setdefault(st["camera"], []).append(st["term"])
    out = []
    for c, cam in enumerate(cal.cameras):
        mine = [s for s in scores if s.camera == cam.name]
        m = len(mine) + 2
        n_res = camera_residual_count(cal, c)
        missing = [s for s in mine if is_missing(s.chi2, s.dof, m, n_res, level)]
        missing.sort(key=lambda s: (cam.lens.tier_of(s.term), -(s.chi2 - s.dof * math.log(max(n_res, 2)))))
        rs = residual_structure(cal, c)
        bad_rs = rs.get("p") is not None and rs["p"] < level / m
        bad_cv = cv[c].get("p") is not None and cv[c]["p"] < level / m
        out.append(CameraCheck(cam.name, not (missing or bad_rs or bad_cv), level, m, mine,
                               [s.term for s in missing], rs, cv[c], chosen_by, refused.get(cam.name, []),
                               {t: cam.lens.tier_of(t) for t in cam.lens.terms_table}))
    return ModelCheck(out)


__all__ += ["cross_validation", "MIN_CV_STATIONS", "observed_cells"]
