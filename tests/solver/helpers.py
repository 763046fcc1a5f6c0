"""Shared helpers of the solver tests: model parameters of DEM-like
magnitude, strain profiles and the miniature experiment configs."""
import numpy as np

from solver.config import ExperimentConfig, FitOptions, TestConfig
from solver.model import ModelParameters

SIGMA_V0 = 100.0  # N/m, the paper's preparation pressure


def true_params(**overrides) -> ModelParameters:
    """DEM-like magnitudes at p0 = 100 N/m: 2G/(s_max sigma_v) = 100, so
    sigma_dev saturates within gamma ~ 0.05, and beta_a gamma_max = 9 on a
    0.15 test."""
    values = dict(B=5000.0, G=1500.0, s_max=0.3, A_max=400.0, beta_a=60.0, A0=0.0)
    values.update(overrides)
    return ModelParameters(**values)


def half_cosine(amplitude, m):
    """The strain profile of docs/physics.md eq. (8b) sampled at equal times (dense at both ends)."""
    return amplitude * (1.0 - np.cos(np.pi * np.linspace(0.0, 1.0, m))) / 2.0


def miniature_config(n_particles: int, iso_duration: float, shear_duration: float, iso_records: int,
                     shear_records: int, n_bootstrap: int, **overrides) -> ExperimentConfig:
    """A tiny identification experiment, 2 + 2 realizations.  So few, so small
    realizations are noisy: the fit uses the straight-line initial slope over
    a fixed window, no plateau check and a short bootstrap."""
    fields = dict(
        n_particles=n_particles, iso_realizations=2, shear_realizations=2, seed=0,
        isotropic=TestConfig(test="isotropic", duration=iso_duration, n_records=iso_records),
        pure_shear=TestConfig(test="pure_shear", duration=shear_duration, n_records=shear_records),
        fit=FitOptions(shear_method="paper", shear_initial_window=0.01, plateau_tolerance=5.0,
                       anisotropy_min_saturation=0.5, n_bootstrap=n_bootstrap),
    )
    fields.update(overrides)
    return ExperimentConfig(**fields)
