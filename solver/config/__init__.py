"""The parameter models: units, bounds, defaults.

One source of truth for the Python API, the CLI, the REST schema and the page
defaults.  Every model is a frozen pydantic model with ``extra="forbid"``;
units are in the field descriptions; physical cross-checks (time step against
the contact time, overdamping, radius order) live in model validators.

Defaults are the paper's Table 1 (docs/physics.md section 3).  Choices the paper
leaves open are documented on the field that makes them.

The models live in ``material`` (particles, contact law, numerics,
preparation), ``strain`` (strain legs, element tests, names), ``paths`` (the
validation paths and the built-in catalogue), ``model`` (the constitutive
model's parameters, one model per variant), ``experiment`` (identification
choices, the experiment) and ``study`` (parameter studies); this package
re-exports them all, and importing it imports neither scipy nor the compiled
kernel.
"""
from __future__ import annotations

from pydantic import ValidationError

from .experiment import (DEFAULT_SNAPSHOTS, QUICK, QUICK_WALL_SECONDS, ExperimentConfig, FitOptions,
                         experiment_config)
from .material import (FRICTION_FIELDS, Material, Numerics, PrepareConfig, contact_time, default_box_mass,
                       default_time_step, numeric_type)
from .model import (CALIBRATABLE, MODEL_VARIANTS, OWN_PARAMETERS, VARIANT_PARAMETERS,  # noqa: F401
                    DilatancyParameters, ElasticCouplingParameters, ModelParameters, ReversalMemoryParameters)
from .paths import BUILTIN_PATHS, VALIDATION_NAMES, ValidationPath, parse_validation_names
from .study import StudyAxis, StudyConfig
from .strain import (DEFAULT_DURATION, DEFAULT_STRAIN, MAX_SNAPSHOTS, PARAMETER_NAMES,  # noqa: F401
                     PARAMETER_UNITS, STRAIN_NAMES, TEST_NAMES, StrainLeg, StrainName, TestConfig, TestName,
                     leg_steps)
from ..errors import ConfigError

__all__ = [
    "Material",
    "Numerics",
    "PrepareConfig",
    "StrainLeg",
    "TestConfig",
    "FitOptions",
    "ValidationPath",
    "BUILTIN_PATHS",
    "VALIDATION_NAMES",
    "parse_validation_names",
    "ExperimentConfig",
    "experiment_config",
    "QUICK",
    "QUICK_WALL_SECONDS",
    "StudyAxis",
    "StudyConfig",
    "ModelParameters",
    "ElasticCouplingParameters",
    "ReversalMemoryParameters",
    "DilatancyParameters",
    "MODEL_VARIANTS",
    "VARIANT_PARAMETERS",
    "TEST_NAMES",
    "STRAIN_NAMES",
    "PARAMETER_NAMES",
    "PARAMETER_UNITS",
    "DEFAULT_SNAPSHOTS",
    "leg_steps",
    "contact_time",
    "default_time_step",
    "default_box_mass",
    "FRICTION_FIELDS",
    "numeric_type",
    "validate",
]


def validate(model_cls, **fields):
    """Build ``model_cls(**fields)``; pydantic errors become a ConfigError
    whose message names each field, the value and the allowed range."""
    try:
        return model_cls(**fields)
    except ValidationError as exc:
        raise ConfigError.from_validation(exc, model_cls.__name__) from None
