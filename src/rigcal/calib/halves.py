"""Cross-validation halves of a calibration: its inliers on the even and on the odd stations, each solved
again from the calibration's solution.

Two halves of independent observations give two independent estimates of every camera's intrinsics;
with a model rich enough for the lens and data without systematic errors they differ by what their
covariances predict.  The halves start at the whole calibration's solution (its cameras, or the same with
a term added at zero, :mod:`rigcal.calib.term_choice`), keep its inliers and free parameters and run a few
Levenberg-Marquardt iterations (:data:`HALF_ITERATIONS`): from there each half's optimum is near, and a
calibration from scratch, with its own initialisation and outlier rejection, would answer another
question.  The stations alternate (the calibration's order), so that both halves span the session.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from rigcal.solve.chi2 import chi2_sf

from rigcal.calib.problem import inlier_problem, solved_inliers
from rigcal.camera import CameraModel
from rigcal.errors import DegenerateDataError
from rigcal.result import Calibration
from rigcal.solve import covariance_after_solve, levenberg_marquardt

Array = NDArray[np.float64]

__all__ = ["HALF_ITERATIONS", "MIN_CV_STATIONS", "HalfFit", "solve_halves", "intrinsics_difference"]

#: a half is solved from the whole calibration's solution in at most this many iterations
HALF_ITERATIONS = 8
#: cross-validation needs at least this many solved stations (half of them per half)
MIN_CV_STATIONS = 6


@dataclass
class HalfFit:
    """One half's solution: every camera (its intrinsics), the covariance (P, P) of each camera's
    parameter vector, the calibration's stations it holds and how its solve ended."""

    cameras: list[CameraModel]
    covariances: list[Array]
    stations: list[int]
    converged: bool
    iterations: int
    sigma2: float


def solve_halves(cal: Calibration, cameras: list[CameraModel] | None = None,
                 iterations: int = HALF_ITERATIONS) -> tuple[HalfFit, HalfFit]:
    """The even and the odd stations of ``cal``'s inliers, each solved from its solution (module
    docstring), with ``cameras`` (the same count and names as the calibration's; e.g. a term added at
    zero) in place of its own when given.  Raises :class:`DegenerateDataError` with the reason when there
    are too few stations or a half does not determine its parameters."""
    keep, ids = solved_inliers(cal)
    if len(ids) < MIN_CV_STATIONS:
        raise DegenerateDataError(f"{len(ids)} solved stations: cross-validation needs at least {MIN_CV_STATIONS}")
    obs = cal.observations
    out = []
    for part in (ids[0::2], ids[1::2]):
        mask = keep & np.isin(obs.station, part)
        prob, state, _, _ = inlier_problem(cal, cameras, keep=mask)
        if len(prob.block) * 2 <= prob.n_global + 6 * prob.n_blocks:
            raise DegenerateDataError(f"a half of {len(part)} stations has fewer residuals than parameters")
        try:
            st, rep, ne = levenberg_marquardt(prob, state, max_iterations=iterations, cost_tol=1e-10)
            cov = covariance_after_solve(ne)
        except np.linalg.LinAlgError as e:
            raise DegenerateDataError(f"a half of {len(part)} stations does not determine every parameter "
                                      f"({e})") from e
        cams = [c.with_params(th) for c, th in zip(prob.cameras, st.theta)]
        covs = []
        for c, (Mf, o) in enumerate(zip(prob.free_maps, prob.intrinsic_offsets)):
            F = Mf.shape[1]
            covs.append(Mf @ cov.global_cov[o:o + F, o:o + F] @ Mf.T)
        out.append(HalfFit(cams, covs, list(part), bool(rep.converged), int(rep.iterations), float(cov.sigma2)))
    return out[0], out[1]


def intrinsics_difference(a: HalfFit, b: HalfFit, c: int) -> tuple[float, int, float]:
    """``(chi2, dof, p)`` of the difference of camera ``c``'s free intrinsics in two independent halves,
    ``d^T (C_a + C_b)^+ d`` over the non-null part of the summed covariance."""
    Ca, Cb = a.covariances[c], b.covariances[c]
    free = np.flatnonzero((np.diag(Ca) > 0) & (np.diag(Cb) > 0))
    d = (a.cameras[c].params - b.cameras[c].params)[free]
    C = (Ca + Cb)[np.ix_(free, free)]
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    ok = w > 1e-12 * max(float(w.max(initial=0.0)), 1e-300)
    z = (V[:, ok].T @ d) / np.sqrt(w[ok])
    stat, dof = float(z @ z), int(ok.sum())
    return stat, dof, chi2_sf(stat, dof) if dof else 1.0
