"""The distortion terms chosen from the data (``Stage1Options(terms="auto")``, ``--distortion auto``).

A stepwise selection over the terms of each camera's lens family (docs/model-check.md has the maths):

* **Start**: every camera with its model's first terms (``Lens.auto_start_terms``; CalLab: radial3,
  radial5), solved with the user's other options and an outlier rejection of gross errors only
  (:data:`GROSS_K` robust RMS): the points a model that lacks a term fits badly are the evidence for it.
* **Forward**: at the solution, the score test (:mod:`rigcal.calib.score_test`) of every term the camera
  can add (a term that extends another, radial7 of radial5, only once that one is in).  A term is
  *missing* when both

  - ``p < alpha / K``: significant at the level ``alpha`` (:data:`LEVEL`, 5 %) after Bonferroni's
    correction over the family's ``K`` terms, and
  - ``chi2 > k ln n``: its likelihood gain beats the Bayesian information criterion's penalty for its
    ``k`` coefficients (``n`` the camera's residual count; Schwarz, "Estimating the dimension of a
    model", Ann. Stat. 6, 1978).

  Of a camera's missing terms, those of the earliest tier of the family (:attr:`Lens.term_tiers`) come
  first, and among them the one with the largest gain ``chi2 - k ln n`` is added; Stage 1 is solved
  again from the solution (the new coefficients at zero, the old inliers as the first solve's points,
  every point tested again by the rejection).
* **Confirmation of the finer terms**: a term of a later tier (CalLab's decentering4, thinprism2,
  thinprism4; the rational model's thin prism) is refused when it would widen the std of fx, fy, cx or cy
  more than :data:`ALIAS_SIGMA_RATIO` times (nearly aliased with the pinhole; the score test's covariance
  says so without a refit), and is kept only when cross-validation confirms it: the
  calibration with it, solved again on the even and on the odd stations of its inliers, gives intrinsics
  that agree within their noise (``chi2`` of the difference of the two halves' free intrinsics with the
  sum of their covariances, ``p >= alpha / K``).  These terms correct small effects and are nearly aliased
  with the principal point (decentering2 with thinprism2 holds a sensor tilt); on data whose halves
  disagree beyond the noise they fit the data's own systematic errors (a target that is not flat,
  detection bias), not the lens.  A term refused so stays refused for the rest of the choice.
* **Backward**: when no term is missing, each term that no other extends is tested by the Wald statistic
  of its coefficients at the solution; the least significant one that would not count as missing by the
  rule above is dropped and Stage 1 solved again.

A set of terms already tried ends the choice; so does :data:`MAX_STEPS` solves.  The result's settings
record ``terms_chosen_by = "auto"`` and every step (``term_choice``).

This module is handed the fixed-terms Stage 1 solve (:func:`rigcal.calib.stage1.calibrate_stage1` runs it
with ``terms="auto"``), so that it does not import the module that imports it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray
from rigcal.solve.chi2 import chi2_sf

from rigcal.calib.halves import intrinsics_difference, solve_halves
from rigcal.calib.init import InitialGuess
from rigcal.calib.problem import warp_of
from rigcal.calib.score_test import TermScore, score_omitted_terms
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset
from rigcal.errors import RigcalError
from rigcal.result import Calibration

Array = NDArray[np.float64]

__all__ = ["LEVEL", "MAX_STEPS", "choose_terms", "is_missing", "family_size", "eligible_terms",
           "halves_agree", "warm_guess", "camera_residual_count"]

#: the level of the tests (before Bonferroni's correction)
LEVEL = 0.05
#: at most this many Stage 1 solves after the first
MAX_STEPS = 12
#: while the terms are chosen, outlier rejection drops only points beyond this many robust RMS, in at most
#: GROSS_ROUNDS rounds (gross errors); the chosen terms are then solved with the user's rejection
GROSS_K = 6.0
GROSS_ROUNDS = 3
#: a finer term that would widen the std of fx, fy, cx or cy more than this many times is refused: the data
#: tell it from the pinhole only through small higher-order effects (decentering2 with thinprism2 holds a
#: sensor tilt, which the principal point absorbs to second order)
ALIAS_SIGMA_RATIO = 2.0

Solve = Callable[..., Calibration]


def family_size(camera: CameraModel) -> int:
    """``K``, the number of terms of the camera's lens family that a choice can switch (the required ones
    apart): the Bonferroni divisor of the selection's tests."""
    lens = camera.lens
    return max(1, sum(t not in lens.required_terms for t in lens.terms_table))


def is_missing(chi2: float, dof: int, n_tests: int, n_residuals: int, level: float = LEVEL) -> bool:
    """The selection's rule for a term (module docstring): ``p < level / n_tests`` and
    ``chi2 > dof ln n_residuals``."""
    p = chi2_sf(chi2, dof)
    return p < level / max(n_tests, 1) and chi2 > dof * math.log(max(n_residuals, 2))


def penalised_gain(chi2: float, dof: int, n_residuals: int) -> float:
    """``chi2 - dof ln n``: the term's likelihood gain less the BIC penalty of its coefficients."""
    return float(chi2) - dof * math.log(max(n_residuals, 2))


def camera_residual_count(cal: Calibration, c: int) -> int:
    """The residual components (2 per inlier point) of camera ``c`` in the calibration's solve."""
    obs = cal.observations
    ok = cal.inlier & (obs.camera == c) & np.all(np.isfinite(cal.residuals), axis=1)
    return 2 * int(np.sum(ok))


def eligible_terms(camera: CameraModel, refused: set[str] = frozenset()) -> list[str]:
    """The terms the camera can add in a step: not in, not refused, the term it extends already in."""
    lens = camera.lens
    out = []
    for t in lens.terms_table:
        if t in camera.terms or t in refused or t in lens.required_terms:
            continue
        pre = lens.term_prerequisites.get(t)
        if pre is not None and pre not in camera.terms:
            continue
        try:
            lens.check_terms(tuple(camera.terms) + (t,))
        except RigcalError:
            continue
        out.append(t)
    return out


def _removable(camera: CameraModel) -> list[str]:
    """The camera's terms that no other of its terms extends (and that the model does not require)."""
    lens = camera.lens
    extended = {lens.term_prerequisites.get(t) for t in camera.terms}
    out = []
    for t in camera.terms:
        if t in lens.required_terms or t in extended:
            continue
        try:
            lens.check_terms(tuple(x for x in camera.terms if x != t))
        except RigcalError:
            continue
        out.append(t)
    return out


def _with_terms(camera: CameraModel, terms: tuple[str, ...]) -> CameraModel:
    """``camera`` with ``terms``: kept coefficients keep their values, new ones start at zero."""
    terms = camera.lens.check_terms(terms)
    coeffs = {p: camera.distortion.get(p, 0.0) for p in camera.lens.params_of_terms(terms)}
    return dataclasses.replace(camera, terms=terms, distortion=coeffs, inverse=None)


def warm_guess(cal: Calibration, cameras: list[CameraModel] | None = None, stations: list[int] | None = None,
               inlier: NDArray[np.bool_] | None = None) -> InitialGuess:
    """A Stage 1 start at a calibration's solution: its cameras (or ``cameras``, e.g. with other terms), rig
    and station poses (of ``stations`` only, in that order, for a data set of those stations), board warp,
    and ``inlier`` as the first solve's points."""
    idx = list(range(len(cal.T_cam0_object))) if stations is None else list(stations)
    T0 = [cal.T_cam0_object[s] for s in idx]
    T_cam_object = [[None if T is None else Tc @ T for T in T0] for Tc in cal.T_cam_cam0]
    spec, coeffs = warp_of(cal)
    return InitialGuess(list(cal.cameras if cameras is None else cameras), [np.array(T) for T in cal.T_cam_cam0],
                        T0, T_cam_object, coeffs, None if spec is None else (spec.lo, spec.hi), inlier)


def _wald(cal: Calibration, c: int, term: str) -> tuple[float, int]:
    """The Wald statistic ``c^T C^-1 c`` of a term's coefficients at the solution and its dof."""
    cam = cal.cameras[c]
    names = cam.param_names
    idx = [names.index(p) for p in cam.lens.terms_table[term] if p in names]
    if not idx:
        return 0.0, 0
    C = cal.camera_covariance(c)[np.ix_(idx, idx)]
    x = cam.params[idx]
    stat = float(x @ np.linalg.pinv(C) @ x)
    return stat, len(idx)


def halves_agree(cal: Calibration, c: int, cameras: list[CameraModel] | None = None,
                 n_tests: int = 1) -> dict[str, Any]:
    """Cross-validation of camera ``c``'s model (:func:`rigcal.calib.halves.solve_halves`, with
    ``cameras``' terms when given): ``{"confirmed": p >= LEVEL / n_tests, "chi2", "dof", "p", "halves"}`` of
    the halves' intrinsics difference (refused only when the halves disagree at the selection's Bonferroni
    level, so that a true term is refused as rarely as a false one is added), or ``{"confirmed": False,
    "reason"}`` when the data cannot be split."""
    try:
        a, b = solve_halves(cal, cameras)
    except RigcalError as e:
        return {"confirmed": False, "reason": str(e)}
    stat, dof, p = intrinsics_difference(a, b, c)
    return {"confirmed": p >= LEVEL / max(n_tests, 1), "chi2": stat, "dof": dof, "p": p,
            "halves": [len(a.stations), len(b.stations)]}


def _key(terms: dict[str, tuple[str, ...]]) -> tuple:
    return tuple(sorted((n, tuple(t)) for n, t in terms.items()))


def choose_terms(dataset: Dataset, options: Any, solve: Solve, initial: InitialGuess | None = None,
                 progress: Callable[[str], None] | None = None) -> Calibration:
    """Stage 1 with every camera's distortion terms chosen from the data (module docstring).

    ``options`` are the :class:`rigcal.calib.stage1.Stage1Options` (``terms="auto"``; ``camera_terms``
    gives a camera's start), ``solve(dataset, options, initial, progress)`` the fixed-terms Stage 1.
    The steps solve on the first calibration's inliers (gross errors out, no further rejection); the chosen
    terms are then solved with the user's rejection, and when that moves more than 1 % of the inliers the
    choice runs once more from there.
    Returns the final calibration with ``settings["terms_chosen_by"] = "auto"`` and
    ``settings["term_choice"]`` (the level, the family sizes, every step)."""
    names = list(dataset.camera_names)
    terms = {n: tuple(options.terms_for(n)) for n in names}

    def told(text: str) -> None:
        if progress is not None:
            progress(f"choosing terms: {text}")

    def opts(t: dict[str, tuple[str, ...]], reject: bool):
        return dataclasses.replace(options, terms=None, camera_terms=dict(t), reject=reject and options.reject)

    # the choice works on the points without gross errors only: a model that lacks a term leaves
    # structured residuals at its image borders, which the user's rejection would drop as outliers
    gross = dataclasses.replace(options, terms=None, camera_terms=dict(terms), reject_k=max(options.reject_k, GROSS_K),
                                max_reject_rounds=min(options.max_reject_rounds, GROSS_ROUNDS))
    cal = solve(dataset, gross if options.reject else opts(terms, False), initial, told)
    steps: list[dict[str, Any]] = []
    refused: dict[str, set[str]] = {n: set() for n in names}
    tried = {_key(terms)}
    for _ in range(2):                                   # a second pass when the final rejection moved
        cal, terms = _stepwise(dataset, cal, terms, opts, solve, steps, refused, tried, told)
        if not options.reject:
            break
        told("final solve with outlier rejection")
        final = solve(dataset, opts(terms, True), warm_guess(cal, inlier=cal.inlier), told)
        moved = int(np.sum(final.inlier != cal.inlier))
        cal = final
        if moved <= 0.01 * max(int(np.sum(cal.inlier)), 1):
            break
    cal.settings["terms"] = list(cal.cameras[0].terms)
    cal.settings["terms_chosen_by"] = "auto"
    cal.settings["term_choice"] = {"level": LEVEL, "family_terms": {n: family_size(cam) for n, cam in
                                                                    zip(names, cal.cameras)},
                                   "steps": steps}
    return cal


def _stepwise(dataset: Dataset, cal: Calibration, terms: dict[str, tuple[str, ...]], opts, solve: Solve,
              steps: list, refused: dict[str, set[str]], tried: set, told) -> tuple[Calibration, dict]:
    """The forward and backward steps (module docstring) from ``cal``, on its inliers; returns the last
    calibration and its terms.  ``steps``, ``refused`` and ``tried`` are updated in place."""
    names = list(cal.camera_names)
    solved = {_key(terms): cal}              # the calibrations of the sets of this pass

    def resolve(new: dict[str, tuple[str, ...]]) -> Calibration:
        if _key(new) in solved:
            return solved[_key(new)]
        cams = [_with_terms(cam, new[n]) for cam, n in zip(cal.cameras, names)]
        out = solve(dataset, opts(new, False), warm_guess(cal, cams, inlier=cal.inlier), told)
        solved[_key(new)] = out
        return out

    for _ in range(MAX_STEPS):
        K = [family_size(cam) for cam in cal.cameras]
        n_res = [camera_residual_count(cal, c) for c in range(len(names))]
        cands = {c: eligible_terms(cam, refused[names[c]]) for c, cam in enumerate(cal.cameras)}
        scores = score_omitted_terms(cal, cands) if any(cands.values()) else []
        picks: dict[int, TermScore] = {}
        for c, cam in enumerate(cal.cameras):
            missing = [s for s in scores if s.camera == cam.name and is_missing(s.chi2, s.dof, K[c], n_res[c])]
            if missing:
                tier = min(cam.lens.tier_of(s.term) for s in missing)
                picks[c] = max((s for s in missing if cam.lens.tier_of(s.term) == tier),
                               key=lambda s: penalised_gain(s.chi2, s.dof, n_res[c]))
        if picks:
            refuse = {}
            for c, s in picks.items():            # the finer terms: identifiable, then cross-validated
                if cal.cameras[c].lens.tier_of(s.term) > 0:
                    par, widen = s.largest_sigma_ratio
                    if widen > ALIAS_SIGMA_RATIO:
                        refuse[c] = {"confirmed": False, "aliased": {par: widen},
                                     "reason": f"nearly aliased with {par}: its std would grow {widen:.3g} times"}
                        continue
                    told(f"cross-validating {names[c]} {s.term}")
                    cams = list(cal.cameras)
                    cams[c] = _with_terms(cams[c], terms[names[c]] + (s.term,))
                    cv = halves_agree(cal, c, cams, K[c])
                    if not cv["confirmed"]:
                        refuse[c] = cv
            for c, s in picks.items():
                entry = {"camera": names[c], "term": s.term, "chi2": s.chi2, "dof": s.dof, "p": s.p,
                         "gain": penalised_gain(s.chi2, s.dof, n_res[c]), "shift_sigma": dict(s.shift_sigma)}
                if c in refuse:
                    refused[names[c]].add(s.term)
                    steps.append({**entry, "action": "refused", "cross_validation": refuse[c]})
                else:
                    steps.append({**entry, "action": "added"})
            new = dict(terms)
            for c, s in picks.items():
                if c not in refuse:
                    new[names[c]] = tuple(cal.cameras[c].lens.check_terms(terms[names[c]] + (s.term,)))
            if _key(new) == _key(terms):
                continue                          # every pick refused: the others are tested next
            if _key(new) in tried:
                # dropped before by its Wald test, asked for again by its score test (the two differ where
                # the model is far from linear): the larger set is kept, and the choice ends
                if _key(new) in solved:
                    cal, terms = solved[_key(new)], new
                break
            tried.add(_key(new))
            told("adding " + ", ".join(f"{names[c]} {s.term}" for c, s in picks.items() if c not in refuse))
            cal, terms = resolve(new), new
            continue
        # backward: the least significant removable term that the rule would not add
        drops: dict[int, tuple[str, float, int, float]] = {}
        for c, cam in enumerate(cal.cameras):
            for t in _removable(cam):
                stat, dof = _wald(cal, c, t)
                if dof == 0 or is_missing(stat, dof, K[c], n_res[c]):
                    continue
                gain = penalised_gain(stat, dof, n_res[c])
                if c not in drops or gain < drops[c][1]:
                    drops[c] = (t, gain, dof, stat)
        if not drops:
            break
        new = dict(terms)
        for c, (t, _, _, _) in drops.items():
            new[names[c]] = tuple(x for x in terms[names[c]] if x != t)
        if _key(new) in tried:
            break
        tried.add(_key(new))
        told("dropping " + ", ".join(f"{names[c]} {d[0]}" for c, d in drops.items()))
        for c, (t, gain, dof, stat) in drops.items():
            steps.append({"camera": names[c], "term": t, "action": "dropped", "chi2": stat, "dof": dof,
                          "p": chi2_sf(stat, dof), "gain": gain})
        cal, terms = resolve(new), new
    return cal, terms
