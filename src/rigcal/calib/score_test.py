"""What a distortion term the fit left out would change: the score (Lagrange-multiplier) test at a solution.

Stage 1 minimises ``f(z) = 0.5 |r(z)|^2`` over the free parameters ``z`` of its model.  Add the
coefficients ``c`` of a term the model lacks, at ``c = 0``: the residuals are unchanged, the gradient
with respect to the old parameters is zero (the solution), and with respect to ``c`` it is
``g_c = J_c^T r``.  With the Gauss-Newton matrix ``A = J^T J`` of the enlarged model and the stations'
poses eliminated (the Schur complement ``S`` over the global parameters, as the solver does), one
Gauss-Newton step from the solution is

    d = -S^-1 e,          e = (0, ..., 0, g_c)      (the reduced gradient)

and the cost it removes, to second order, is ``0.5 e^T S^-1 e``.  The score statistic is that gain in
units of the noise,

    chi2 = e^T S^-1 e / sigma^2 = g_c^T (S^-1)_cc g_c / sigma^2,

chi-square with ``k`` (the term's coefficient count) degrees of freedom when the term's true
coefficients are zero (Rao 1948; Engle, "Wald, likelihood ratio, and Lagrange multiplier tests in
econometrics", Handbook of Econometrics II, 1984, section 3); ``sigma^2`` is the fit's residual
variance.  The step ``d`` also says how far the other parameters would move: the shift of fx, fy,
cx, cy, reported in pixels and in the fit's own standard deviations, and the covariance of the
enlarged model how much wider their standard deviations would be (``sigma_ratio``, at the same noise: a
term nearly aliased with the pinhole widens them a lot).  No refit is needed: one
linearisation of the enlarged model at the solution gives every candidate term's test, as the
Schur complement restricted to the old parameters and one term is that term's own (the other
candidates held at zero).

The test uses the fit's inliers; a station pose is one 6-parameter block, as in the solve.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rigcal.solve.chi2 import chi2_sf

from rigcal.calib.problem import inlier_problem
from rigcal.camera import CameraModel
from rigcal.result import Calibration
from rigcal.solve.lm import BlockLayout, NormalEquations
from rigcal.solve.lm import _data_normal_equations as lm_data_normal_equations

Array = NDArray[np.float64]

__all__ = ["PINHOLE_SHIFTS", "ReducedSystem", "TermScore", "augmented_cameras", "omitted_terms", "reduced_system",
           "reduced_system_of", "score_omitted_terms"]

#: the intrinsics whose shift a score test reports
PINHOLE_SHIFTS = ("fx", "fy", "cx", "cy")


@dataclass
class TermScore:
    """The score test of one omitted term of one camera (module docstring).

    ``shift`` is the Gauss-Newton step's change of fx, fy, cx, cy (pixels), ``shift_sigma`` the same
    in the fit's standard deviations; ``coefficients`` the step's values of the term's coefficients."""

    camera: str
    term: str
    params: tuple[str, ...]
    chi2: float
    dof: int
    p: float
    shift: dict[str, float] = field(default_factory=dict)
    shift_sigma: dict[str, float] = field(default_factory=dict)
    coefficients: dict[str, float] = field(default_factory=dict)
    #: how much the term would widen the std of fx, fy, cx, cy: ``sqrt((S_with^-1)_pp / (S_without^-1)_pp)``
    #: at the same noise (a term nearly aliased with the pinhole: large)
    sigma_ratio: dict[str, float] = field(default_factory=dict)

    @property
    def largest_sigma_ratio(self) -> tuple[str, float]:
        """``(parameter, ratio)`` of the intrinsic whose std the term widens most."""
        if not self.sigma_ratio:
            return "fx", 1.0
        name = max(self.sigma_ratio, key=lambda k: self.sigma_ratio[k])
        return name, self.sigma_ratio[name]

    @property
    def largest_shift(self) -> tuple[str, float, float]:
        """``(parameter, shift px, shift sigma)`` of the intrinsic the term moves most in sigma."""
        name = max(self.shift_sigma, key=lambda k: abs(self.shift_sigma[k])) if self.shift_sigma else "fx"
        return name, self.shift.get(name, 0.0), self.shift_sigma.get(name, 0.0)

    def to_dict(self) -> dict:
        return {"camera": self.camera, "term": self.term, "params": list(self.params), "chi2": float(self.chi2),
                "dof": int(self.dof), "p": float(self.p), "shift": dict(self.shift),
                "shift_sigma": dict(self.shift_sigma), "coefficients": dict(self.coefficients),
                "sigma_ratio": dict(self.sigma_ratio)}


def omitted_terms(camera: CameraModel) -> list[str]:
    """The terms of the camera's lens family it does not use and could add on its own (a term that
    extends another, CalLab's decentering4 of decentering2, only once that one is in)."""
    lens = camera.lens
    out = []
    for t in lens.terms_table:
        if t in camera.terms:
            continue
        try:
            lens.check_terms(tuple(camera.terms) + (t,))
        except Exception:                      # noqa: BLE001 - a term that needs another first
            continue
        out.append(t)
    return out


def reduced_system(ne: NormalEquations) -> tuple[Array, Array]:
    """``(S, e)``: the Schur complement of the stations in the normal matrix and the reduced gradient
    ``e = e_g - W V^-1 e_b``, so that a Gauss-Newton step over the global parameters solves ``S d = -e``."""
    Vinv = np.linalg.inv(ne.V)
    WVinv = ne.W @ Vinv
    S = ne.U - np.tensordot(WVinv, ne.W, axes=([0, 2], [0, 2]))
    e = ne.e_g - np.einsum("bij,bj->i", WVinv, ne.e_b)
    return 0.5 * (S + S.T), e


def _inverse_or_none(A: Array) -> Array | None:
    """``A^-1`` of a symmetric positive definite matrix in the Jacobi scaling, or None when singular."""
    d = np.sqrt(np.maximum(np.diag(A), 1e-300))
    try:
        return np.linalg.inv(A / np.outer(d, d)) / np.outer(d, d)
    except np.linalg.LinAlgError:
        return None


def _augmented(camera: CameraModel, terms: list[str]) -> CameraModel:
    """``camera`` with ``terms`` added, their coefficients zero."""
    all_terms = camera.lens.check_terms(tuple(camera.terms) + tuple(terms))
    coeffs = {p: camera.distortion.get(p, 0.0) for p in camera.lens.params_of_terms(all_terms)}
    return dataclasses.replace(camera, terms=all_terms, distortion=coeffs, inverse=None)


@dataclass
class ReducedSystem:
    """The normal equations of a calibration's inliers linearised at its solution, the station poses
    eliminated: ``S`` (Pg, Pg), the reduced gradient ``e`` (Pg,), the problem (its global names, free maps
    and offsets) and the cameras it was built with (the calibration's, or with terms added at zero)."""

    S: Array
    e: Array
    problem: Any
    cameras: list[CameraModel]

    def __add__(self, other: "ReducedSystem") -> "ReducedSystem":
        """The system of the union of two disjoint sets of stations (the same cameras and layout)."""
        return ReducedSystem(self.S + other.S, self.e + other.e, self.problem, self.cameras)


def augmented_cameras(cal: Calibration, candidates: dict[int, list[str]]) -> list[CameraModel]:
    """The calibration's cameras with the ``candidates`` terms (camera index -> terms) added at zero."""
    return [(_augmented(cam, candidates[c]) if candidates.get(c) else cam) for c, cam in enumerate(cal.cameras)]


def reduced_system_of(cal: Calibration, cameras: list[CameraModel] | None = None,
                      keep: NDArray[np.bool_] | None = None, inliers: NDArray[np.bool_] | None = None
                      ) -> ReducedSystem:
    """One linearisation of the calibration's inliers (or of ``keep``, a subset of them) at its solution,
    with ``cameras`` (default its own), reduced to the global parameters (:func:`reduced_system`)."""
    prob, state, _, _ = inlier_problem(cal, cameras, keep=keep, inliers=inliers)
    ne, _, _ = lm_data_normal_equations(prob, state, BlockLayout.of(prob.block, prob.n_blocks), None)
    S, e = reduced_system(ne)
    return ReducedSystem(S, e, prob, list(prob.cameras))


def score_omitted_terms(cal: Calibration, candidates: dict[int, list[str]] | None = None,
                        system: ReducedSystem | None = None) -> list[TermScore]:
    """The score test (module docstring) of every omitted term of every camera, or of ``candidates``
    (camera index -> terms), at the calibration's solution.  One linearisation of the model with all
    candidate terms added (``system``, when the caller has it: :func:`reduced_system_of` with
    :func:`augmented_cameras`); each term is tested on its own (the other candidates held at zero)."""
    if candidates is None:
        candidates = {c: omitted_terms(cam) for c, cam in enumerate(cal.cameras)}
    candidates = {c: list(t) for c, t in candidates.items() if t}
    if not candidates:
        return []
    if system is None:
        system = reduced_system_of(cal, augmented_cameras(cal, candidates))
    S, e, prob, cams = system.S, system.e, system.problem, system.cameras
    names = prob.global_names()
    sigma2 = float(cal.covariance.sigma2)
    # the columns of every camera's added coefficients: a term is tested with all of them held at zero
    added = set()
    for c, terms in candidates.items():
        cam = cams[c]
        new_params = {p for t in terms for p in cam.lens.terms_table[t]}
        added |= {i for i, n in enumerate(names) if n.startswith(f"{cam.name}.") and n.split(".", 1)[1] in new_params}
    out: list[TermScore] = []
    for c, terms in candidates.items():
        cam, Mf, off = cams[c], prob.free_maps[c], int(prob.intrinsic_offsets[c])
        pn = cam.param_names
        col_of_param = {}
        for j in range(Mf.shape[1]):
            nz = np.flatnonzero(Mf[:, j])
            if len(nz):
                col_of_param.setdefault(pn[int(nz[0])], off + j)
        old = [i for i in range(len(names)) if i not in added]
        old_std = dict(zip(cal.cameras[c].param_names, np.sqrt(np.clip(np.diag(cal.camera_covariance(c)), 0, None))))
        C_old = _inverse_or_none(S[np.ix_(old, old)])
        old_pos = {col: k for k, col in enumerate(old)}
        for t in terms:
            tp = [p for p in cam.lens.terms_table[t] if p in col_of_param]
            if not tp:
                continue
            tcols = [col_of_param[p] for p in tp]
            idx = old + tcols
            Ss, es = S[np.ix_(idx, idx)], e[idx]
            try:
                d = -np.linalg.solve(Ss, es)
            except np.linalg.LinAlgError:
                continue
            stat = float(-es @ d) / sigma2 if sigma2 > 0 else float("inf")
            stat = max(stat, 0.0)
            shift, shift_sigma, ratio = {}, {}, {}
            pos = {col: k for k, col in enumerate(idx)}
            C_new = _inverse_or_none(Ss)
            for p in PINHOLE_SHIFTS:
                # the parameter's change: its row of the free map times the step of its free columns
                row = pn.index(p)
                cols = [j for j in (off + k for k in np.flatnonzero(Mf[row])) if j in pos]
                w = np.array([Mf[row, j - off] for j in cols])
                k_new = [pos[j] for j in cols]
                dv = float(w @ d[k_new]) if cols else 0.0
                shift[p] = dv
                sd = old_std.get(p, 0.0)
                shift_sigma[p] = dv / sd if sd > 0 else 0.0
                if cols and C_old is not None and C_new is not None:
                    k_old = [old_pos[j] for j in cols]
                    v_old = float(w @ C_old[np.ix_(k_old, k_old)] @ w)
                    v_new = float(w @ C_new[np.ix_(k_new, k_new)] @ w)
                    ratio[p] = math.sqrt(v_new / v_old) if v_old > 0 and v_new >= 0 else 1.0
            out.append(TermScore(cam.name, t, tuple(tp), stat, len(tp), chi2_sf(stat, len(tp)),
                                 shift, shift_sigma, {p: float(d[pos[col_of_param[p]]]) for p in tp}, ratio))
    return out
