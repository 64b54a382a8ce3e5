"""Cross-validation halves of a calibration: its inliers on the even and on the odd stations, each solved
from the calibration's solution by one Gauss-Newton step.

Two halves of independent observations give two independent estimates of every camera's intrinsics;
with a model rich enough for the lens and data without systematic errors they differ by what their
covariances predict.  Each half starts at the whole calibration's solution ``z0`` (its cameras, or the same
with terms added at zero), keeps its inliers and free parameters, and takes one Gauss-Newton step on its own
normal equations, stations eliminated (``S_h``, ``e_h``: :mod:`rigcal.calib.score_test`)::

    z_h = z0 - S_h^-1 e_h,        Cov(z_h) = sigma^2 S_h^-1

the first-order solution of the half, exact for a model linear in its parameters and, for a camera, the
same to well below its standard deviation whenever the two halves agree (the calibration's own
covariance is first order too).  ``S_even + S_odd`` and ``e_even + e_odd`` are the whole calibration's
(``e`` = 0 at its solution), so one linearisation of all the inliers, split by station, serves the score
tests and the cross-validation together.  A calibration from scratch, with its own initialisation and
outlier rejection, would answer another question.  The stations alternate (the calibration's order), so
that both halves span the session.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigcal.calib.problem import solved_inliers
from rigcal.calib.score_test import ReducedSystem, reduced_system_of
from rigcal.camera import CameraModel
from rigcal.errors import DegenerateDataError
from rigcal.result import Calibration
from rigcal.solve.chi2 import chi2_sf
from rigcal.solve.covariance import SingularNormalMatrix, scaled_inverse

Array = NDArray[np.float64]

__all__ = ["MIN_CV_STATIONS", "HalfFit", "half_fits", "intrinsics_difference", "linearised_halves", "solve_halves"]

#: cross-validation needs at least this many solved stations (half of them per half)
MIN_CV_STATIONS = 6


@dataclass
class HalfFit:
    """One half's solution: every camera (its intrinsics), the covariance (P, P) of each camera's
    parameter vector and the calibration's stations it holds."""

    cameras: list[CameraModel]
    covariances: list[Array]
    stations: list[int]


def linearised_halves(cal: Calibration, cameras: list[CameraModel] | None = None
                      ) -> tuple[ReducedSystem, ReducedSystem, list[int], list[int]]:
    """The reduced normal equations of the even and of the odd solved stations' inliers at the solution
    (with ``cameras`` when given, e.g. terms added at zero), and the two station lists.  Raises
    :class:`DegenerateDataError` with the reason when there are too few stations."""
    keep, ids = solved_inliers(cal)
    if len(ids) < MIN_CV_STATIONS:
        raise DegenerateDataError(f"{len(ids)} solved stations: cross-validation needs at least {MIN_CV_STATIONS}")
    st = cal.observations.station
    parts = (ids[0::2], ids[1::2])
    systems = [reduced_system_of(cal, cameras, keep & np.isin(st, part), keep) for part in parts]
    return systems[0], systems[1], list(parts[0]), list(parts[1])


def half_fits(cal: Calibration, a: ReducedSystem, b: ReducedSystem, stations: tuple[list[int], list[int]],
              held: dict[int, set[str]] | None = None) -> tuple[HalfFit, HalfFit]:
    """The two halves' Gauss-Newton solutions (module docstring) from their reduced systems; ``held``
    (camera index -> parameter names) are held at their values (terms added at zero that the model under
    test does not have).  The cameras come back in the calibration's own terms when the held parameters
    are exactly the added ones.  Raises :class:`DegenerateDataError` when a half does not determine its
    parameters."""
    prob = a.problem
    names = prob.global_names()
    held = held or {}
    out_cols = set()
    for c, params in held.items():
        cam = a.cameras[c]
        out_cols |= {i for i, n in enumerate(names) if n.startswith(f"{cam.name}.") and n.split(".", 1)[1] in params}
    cols = np.array([i for i in range(len(names)) if i not in out_cols], dtype=np.int64)
    sigma2 = float(cal.covariance.sigma2)
    fits = []
    for system, part in ((a, stations[0]), (b, stations[1])):
        S = system.S[np.ix_(cols, cols)]
        try:
            Sinv = scaled_inverse(S)
        except SingularNormalMatrix as e:
            raise DegenerateDataError(f"a half of {len(part)} stations does not determine every parameter") from e
        z = np.zeros(len(names))
        z[cols] = -Sinv @ system.e[cols]
        C = np.zeros((len(names), len(names)))
        C[np.ix_(cols, cols)] = sigma2 * Sinv
        cams, covs = [], []
        for c, (cam, Mf, o) in enumerate(zip(system.cameras, prob.free_maps, prob.intrinsic_offsets)):
            F = Mf.shape[1]
            theta = cam.params + Mf @ z[o:o + F]
            cov = Mf @ C[o:o + F, o:o + F] @ Mf.T
            moved = cam.with_params(theta)
            own = cal.cameras[c]
            if c in held and len(own.param_names) < len(cam.param_names):
                # back to the calibration's own terms: the held coefficients stayed at zero
                idx = [cam.param_names.index(n) for n in own.param_names]
                moved = own.with_params(theta[idx])
                cov = cov[np.ix_(idx, idx)]
            cams.append(moved)
            covs.append(0.5 * (cov + cov.T))
        fits.append(HalfFit(cams, covs, list(part)))
    return fits[0], fits[1]


def solve_halves(cal: Calibration, cameras: list[CameraModel] | None = None) -> tuple[HalfFit, HalfFit]:
    """The even and the odd stations of ``cal``'s inliers, each solved from its solution (module docstring),
    with ``cameras`` (the same count and names as the calibration's; e.g. a term added at zero) in place of
    its own when given.  Raises :class:`DegenerateDataError` with the reason when there are too few
    stations or a half does not determine its parameters."""
    a, b, sa, sb = linearised_halves(cal, cameras)
    return half_fits(cal, a, b, (sa, sb))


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
