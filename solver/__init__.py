"""biaxdem solver: 2D periodic biaxial-box DEM, measurements, and the
Magnanimo-Luding constitutive model.

Public API only.  Names are imported lazily (PEP 562) so that the pure-numpy
parts (``solver.model``, ``solver.fit``) import without the compiled kernel.
"""
from importlib import import_module

__version__ = "0.1.0"  # the one declaration (pyproject.toml reads it: dynamic version)

_EXPORTS = {
    # parameter models (one source of truth for API, CLI, REST, page)
    "Material": "config",
    "Numerics": "config",
    "PrepareConfig": "config",
    "StrainLeg": "config",
    "TestConfig": "config",
    "ExperimentConfig": "config",
    "FitOptions": "config",
    "ValidationPath": "config",
    "default_time_step": "config",
    "contact_time": "config",
    # errors
    "BiaxdemError": "errors",
    "ConfigError": "errors",
    "SimulationError": "errors",
    "PackingFileError": "errors",
    # state and protocols
    "Packing": "state",
    "load_packing": "state",
    "prepare": "protocols",
    "run_test": "protocols",
    "tile": "protocols",
    "CURVE_NAMES": "measure",
    "measure": "measure",
    "Simulation": "simulation",
    # model and fitting
    "ModelParameters": "model",
    "integrate": "model",
    "anisotropy_closed_form": "model",
    "identify": "fit",
    "FitError": "fit",
    "FitResult": "fit",
    "IsotropicData": "fit",
    "PureShearData": "fit",
    "predict": "fit",
    "prediction_error": "fit",
    # ensembles and the experiment
    "ExperimentResult": "experiment",
    "run_experiment": "experiment",
    "reproduce": "outputs",
    "write_vtk": "export",
    # parameter studies
    "StudyConfig": "config",
    "run_study": "study",
    "write_study": "study",
}


def __getattr__(name):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'solver' has no attribute {name!r}") from None
    return getattr(import_module(f"solver.{module}"), name)


def __dir__():
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = sorted(_EXPORTS) + ["__version__"]
