"""Gaussian-process model of the barrier residual with the ADP compound kernel (Def. 3.1)."""

from robot_safety.gp.kernels import ADPKernel, SquaredExponential
from robot_safety.gp.model import ADPGaussianProcess, GPPrediction, theorem_beta

__all__ = ["ADPKernel", "SquaredExponential", "ADPGaussianProcess", "GPPrediction", "theorem_beta"]
