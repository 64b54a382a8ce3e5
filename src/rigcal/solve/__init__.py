"""The nonlinear least-squares engine: block-sparse and dense Levenberg–Marquardt with one set of
termination rules (:mod:`rigcal.solve.termination`), the covariance after a solve
(:mod:`rigcal.solve.covariance`) and robust losses."""

from rigcal.solve.covariance import (
                 Covariance,
                 SingularNormalMatrix,
                 covariance_after_solve,
                 covariance_from_jacobian,
                 covariance_from_normal_equations,
                 residual_variance,
                 scaled_inverse,
)
from rigcal.solve.dense import dense_levenberg_marquardt
from rigcal.solve.lm import (
                 BlockProblem,
                 NormalEquations,
                 build_normal_equations,
                 levenberg_marquardt,
)
from rigcal.solve.losses import cauchy_weights, huber_weights, robust_rms_norm
from rigcal.solve.termination import MAX_LAMBDA, TERMINATIONS, LMControl, SolverReport

__all__ = ["BlockProblem", "Covariance", "NormalEquations", "SolverReport", "build_normal_equations",
           "covariance_from_normal_equations", "levenberg_marquardt", "cauchy_weights", "huber_weights",
           "robust_rms_norm", "dense_levenberg_marquardt", "covariance_after_solve", "covariance_from_jacobian",
           "residual_variance", "scaled_inverse", "SingularNormalMatrix", "LMControl", "MAX_LAMBDA",
           "TERMINATIONS"]
