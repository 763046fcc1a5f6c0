"""The identification and the model variants again, from saved curves.

One job: read an experiment's directory (``results.json`` for the config,
``realizations.npz`` for every realization's curves, as ``solver.outputs``
writes them) and redo the identification, the validation and the ranking of
the model variants without simulating anything, with other fit options if
asked (another selected variant, other calibration curve sets).  This is what
``biaxdem refit DIR`` calls; a modeller changes the model and reranks in
seconds instead of rerunning the DEM.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Optional

import numpy as np

from .config import TEST_NAMES, ExperimentConfig, FitOptions, validate
from .ensemble import EnsembleCurves
from .errors import ConfigError
from .experiment import ExperimentResult, identify_experiment, validate_experiment, variants_experiment
from .realization import Failure

__all__ = ["load_curves", "identify_from_results"]


def load_curves(directory, config: ExperimentConfig) -> dict[str, EnsembleCurves]:
    """Every test's and path's ensemble from ``realizations.npz`` in ``directory``."""
    path = Path(directory) / "realizations.npz"
    if not path.is_file():
        raise ConfigError(f"{path}: no realizations.npz (written by biaxdem reproduce); cannot refit without "
                          "every realization's curves")
    curves = {}
    with np.load(path) as npz:
        keys = list(npz.keys())
        for name in config.tests:
            prefix = f"{name}/"
            names = [key[len(prefix):] for key in keys if key.startswith(prefix)]
            if not names:
                continue
            data = {curve: np.asarray(npz[prefix + curve], dtype=np.float64) for curve in names
                    if curve not in ("indices", "seeds")}
            curves[name] = EnsembleCurves(test=name, strain_name=config.strain_name(name), realizations=data,
                                          indices=[int(i) for i in npz[prefix + "indices"]],
                                          seeds=[int(s) for s in npz[prefix + "seeds"]])
    return curves


def identify_from_results(directory, fit: Optional[FitOptions] = None) -> ExperimentResult:
    """The experiment saved in ``directory`` identified and ranked again.

    Parameters
    ----------
    directory : path
        an experiment's output directory (``results.json``, ``realizations.npz``).
    fit : FitOptions, optional
        the identification's options (default: those saved with the experiment).

    Returns
    -------
    ExperimentResult
        the saved curves and failures with a new fit, model, validation and
        ``models``; ``provenance`` is the saved one plus ``refit`` (source
        directory and wall time).  Snapshots are not reloaded.
    """
    directory = Path(directory)
    saved = json.loads((directory / "results.json").read_text())
    config_fields = dict(saved["config"])
    if fit is not None:
        config_fields["fit"] = fit.model_dump()
    config = validate(ExperimentConfig, **config_fields)
    if config.kind != "identification":
        raise ConfigError(f"{directory}: kind {config.kind!r} has no identification to redo")
    wall = time.perf_counter()
    ensembles = load_curves(directory, config)
    missing = [name for name in TEST_NAMES if name not in ensembles]
    if missing:
        raise ConfigError(f"{directory}: realizations.npz has no curves of {missing}")
    failures = [Failure(**f) for f in saved.get("failures") or []]
    result = ExperimentResult(config=config, curves={name: ensembles[name] for name in TEST_NAMES},
                              failures=failures,
                              validation_errors={name: entry for name, entry in (saved.get("validation") or {}).items()
                                                 if name not in ensembles})
    resamples = identify_experiment(result)
    if result.fit is not None:
        validate_experiment(result, {name: ens for name, ens in ensembles.items() if name not in TEST_NAMES})
        variants_experiment(result, resamples)
    result.provenance = {**(saved.get("provenance") or {}),
                         "refit": {"from": str(directory), "wall_seconds": time.perf_counter() - wall}}
    return result
