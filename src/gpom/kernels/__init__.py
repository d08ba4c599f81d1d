"""Covariance functions and their expectations over Gaussian inputs (paper steps 2, 4, 5)."""

from gpom.kernels.base import Hyperparameter, Kernel
from gpom.kernels.neural_network import NeuralNetworkKernel
from gpom.kernels.quadrature import GaussHermite
from gpom.kernels.squared_exponential import SquaredExponentialKernel

__all__ = [
    "GaussHermite",
    "Hyperparameter",
    "Kernel",
    "NeuralNetworkKernel",
    "SquaredExponentialKernel",
]
