"""The Cramér–Rao bound of a Stage 1 calibration at known true parameters.

For independent Gaussian pixel noise of standard deviation ``sigma`` the Fisher information of the
bundle-adjustment parameters is ``J^T J / sigma^2`` with J the Jacobian at the truth, so the bound on
the covariance of any unbiased estimator is ``sigma^2 (J^T J)^-1`` (Kay, "Fundamentals of Statistical
Signal Processing: Estimation Theory", 1993, ch. 3).  The parameters are the same free parameters as
those of the solve (same terms, same fixed parameters, same perturbation coordinates).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigcal.calib.bundle import IntrinsicsOptions
from rigcal.calib.stage1 import build_problem, state_from
from rigcal.camera import CameraModel
from rigcal.dataset import Dataset
from rigcal.solve import build_normal_equations, covariance_from_normal_equations
from rigcal.solve.lm import BlockLayout, Covariance

Array = NDArray[np.float64]


def cramer_rao_covariance(dataset: Dataset, cameras: list[CameraModel], T_cam_cam0: list[Array],
                          T_cam0_object: list[Array], sigma: float,
                          options: IntrinsicsOptions | None = None,
                          keep: NDArray[np.bool_] | None = None) -> tuple[list[str], Covariance]:
    """Names of the free global parameters and the CRB covariance at the given (true) parameters.

    ``keep`` restricts the observations (e.g. to the non-outliers).  Every station is in the solve.
    """
    options = options or IntrinsicsOptions()
    obs = dataset.observations()
    prob, _ = build_problem(obs, dataset.n_stations, cameras, list(range(dataset.n_stations)), options, keep)
    state = state_from(cameras, T_cam_cam0, T_cam0_object)
    r, Jg, Jb = prob.linearize(state)
    ne = build_normal_equations(r, Jg, Jb, BlockLayout.of(prob.block, prob.n_blocks))
    return prob.global_names(), covariance_from_normal_equations(ne, sigma ** 2)
