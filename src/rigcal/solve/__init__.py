"""The nonlinear least-squares engine: block-sparse Levenberg–Marquardt and robust losses."""

from rigcal.solve.lm import (
                 BlockProblem,
                 Covariance,
                 NormalEquations,
                 SolverReport,
                 build_normal_equations,
                 covariance_from_normal_equations,
                 levenberg_marquardt,
)
from rigcal.solve.losses import cauchy_weights, huber_weights, robust_rms_norm

__all__ = ["BlockProblem", "Covariance", "NormalEquations", "SolverReport", "build_normal_equations",
           "covariance_from_normal_equations", "levenberg_marquardt", "cauchy_weights", "huber_weights",
           "robust_rms_norm"]
