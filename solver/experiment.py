"""One experiment: ensembles, then the identification and the model
prediction (docs/physics.md sections 7-9).

One job: run the realizations of an ``ExperimentConfig`` (``solver.ensemble``
on an executor of ``solver.executors``), fit the constitutive model to the
isotropic and pure-shear ensembles (``solver.fit``), integrate the identified
model along the simulated mean strain paths and compare (``ExperimentResult``).
Writing the result to disk is ``solver.outputs``.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np

from . import __version__
from .config import TEST_NAMES, ExperimentConfig
from .ensemble import EnsembleCurves, ensemble_curves, make_tasks, run_ensemble
from .errors import BiaxdemError, Cancelled, ConfigError, SimulationError
from .executors import make_executor
from .fit import IsotropicData, PureShearData, identify, predict, prediction_error
from .fit_variants import curve_sets, identify_variants, select_variant
from .jsonio import clean
from .model import anisotropy_closed_form
from .realization import Failure
from .validation import validate_path, within_band

__all__ = ["ExperimentResult", "run_experiment", "assemble_experiment", "identify_experiment",
           "validate_experiment", "variants_experiment", "keep_unvalidated", "identification_failure"]


@dataclass
class ExperimentResult:
    """Everything an experiment produced (``to_json`` for storage)."""

    config: ExperimentConfig
    curves: dict[str, EnsembleCurves]
    failures: list[Failure]
    fit: Any = None  # solver.fit.FitResult
    fit_error: Optional[dict] = None
    model: Optional[dict[str, dict[str, np.ndarray]]] = None
    prediction_error: Optional[dict[str, dict]] = None
    provenance: dict = field(default_factory=dict)
    #: per test, the snapshots of realization 0 (module docstring: snapshots)
    snapshots: dict[str, list[dict]] = field(default_factory=dict)
    #: per validation path (``solver.validation``): its ensemble, the model
    #: under the same control and the error figures
    validation: dict[str, Any] = field(default_factory=dict)
    #: validation paths whose every realization failed: name -> error
    validation_errors: dict[str, dict] = field(default_factory=dict)
    #: every model variant's parameters, predictions and error table
    #: (``solver.fit_variants.identify_variants``); None without identification
    models: Optional[dict] = None

    def to_json(self, include_realizations: bool = False) -> dict:
        """Plain JSON-safe dict (lists, not arrays; non-finite numbers as None).

        Keys: config, curves (per test: strain_name, strain, single, mean,
        std, n_ok, ...; tests not run are None), failures, fit
        (``FitResult.to_dict()`` or None), fit_error, model (per test: the
        strain path and sigma_v, sigma_dev, A, S of the identified model, and
        for pure shear the eq. 21 fit A_over_2B_fit; or None),
        prediction_error, provenance, snapshots (per test: the list of
        realization 0's snapshots, each the ``measure_with_snapshot`` dict as
        lists plus ``realization`` and ``record``, the index into that
        realization's curves; None for a test not run or without snapshots),
        validation (per path: legs, curves, model, error, within_band,
        model_error; or error_type/message when no realization finished;
        without an identified model the ensembles are kept, model_error
        "NoModel"), models (``solver.fit_variants.identify_variants``: every
        variant's parameters, predictions per curve set and error table; or
        None), presentation (``solver.present.presentation``: the tables and
        sentences shown by the page and the report).
        ``include_realizations`` adds every realization's curves (large:
        R x 28 x (n_records + 1) numbers).
        """
        from .present import presentation

        doc = {
            "config": self.config.model_dump(mode="json"),
            "curves": {name: (self.curves[name].to_json(include_realizations) if name in self.curves else None)
                       for name in TEST_NAMES},
            "failures": [f.to_json() for f in self.failures],
            "fit": self.fit.to_dict() if self.fit is not None else None,
            "fit_error": self.fit_error,
            "model": clean(self.model),
            "prediction_error": clean(self.prediction_error),
            "provenance": clean(self.provenance),
            "snapshots": {name: (clean(self.snapshots[name]) if self.snapshots.get(name) else None)
                          for name in TEST_NAMES},
            "validation": {**{name: path.to_json(include_realizations) for name, path in self.validation.items()},
                           **self.validation_errors},
            "models": clean(self.models),
        }
        # every figure the page and the report show, formatted once (solver.present)
        doc["presentation"] = presentation(doc)
        return doc


def run_experiment(config: ExperimentConfig, workers: Optional[int] = None, dask_address: Optional[str] = None,
                   progress: Optional[Callable[[float], None]] = None,
                   cancel: Optional[Callable[[], bool]] = None,
                   realization_store=None, stage: Optional[Callable[[str], None]] = None) -> ExperimentResult:
    """Run an ensemble experiment (and, for ``kind="identification"``, the
    identification and the model prediction of docs/physics.md sections 8-9).

    Parameters
    ----------
    config : ExperimentConfig
    workers : int, optional
        local worker processes (default ``os.cpu_count()``, capped at the
        number of realizations; 0: serial, in this process).  Ignored with
        ``dask_address``.
    dask_address : str, optional
        scheduler address of an existing Dask distributed cluster.
    progress : callable(fraction) or None
        overall fraction in [0, 1]: the ensemble up to 0.95, then the fit.
    cancel : callable() -> bool or None
        polled while running (the ensemble and the fit's bootstrap); True
        raises ``Cancelled``.
    realization_store : solver.resume.RealizationStore, directory path or None
        where finished realizations are kept: those already there are reused,
        so an interrupted experiment run again with the same store computes
        only the rest, with the same results; ``provenance["resumed_realizations"]``
        counts the reused ones.
    stage : callable(text) or None
        what is running, in words: the ensemble's ``describe_stage``, then
        the identification.

    Returns
    -------
    ExperimentResult
        ``fit`` is None and ``fit_error`` says why when the identification
        fails (the curves are kept).

    Raises
    ------
    SimulationError
        every realization of a test failed (the message quotes the first error).
    Cancelled
    """
    if not isinstance(config, ExperimentConfig):
        raise ConfigError(f"config must be an ExperimentConfig, got {type(config).__name__}")
    wall = time.perf_counter()
    tasks = make_tasks(config)
    identification = config.kind == "identification"
    share = 0.95 if identification else 1.0

    def ensemble_progress(fraction: float) -> None:
        if progress is not None:
            progress(share * fraction)

    if workers is not None and not dask_address and int(workers) > 0:
        workers = min(int(workers), len(tasks))
    elif workers is None and not dask_address:
        workers = min(os.cpu_count() or 1, len(tasks))
    with make_executor(workers, dask_address) as executor:
        described = executor.describe()
        results = run_ensemble(tasks, executor, progress=ensemble_progress, cancel=cancel,
                               store=realization_store, stage=stage)

    if stage is not None and identification:
        stage(f"identification: fit and {config.fit.n_bootstrap} bootstrap resamples, then the model on every path")
    result = assemble_experiment(config, tasks, results, described, wall, cancel=cancel)
    if progress is not None:
        progress(1.0)
    return result


def assemble_experiment(config: ExperimentConfig, tasks, results, executor_description: dict,
                        wall_start: Optional[float] = None,
                        cancel: Optional[Callable[[], bool]] = None) -> ExperimentResult:
    """The experiment of finished realizations: ensemble statistics of every
    test and path, then (identification) the fit, the model predictions and
    the validation, and the provenance.  ``run_experiment`` calls it after its
    ensemble; a study (``solver.study``) after the pool of all its points.

    Raises SimulationError when every realization of an identification test
    failed; a validation path without any is reported in the result instead.
    """
    failures = [f for r in results for f in r.failures]
    curves, validation_curves, validation_errors = {}, {}, {}
    for name in config.tests:
        ens = ensemble_curves(name, results, config.strain_name(name))
        if ens is None and name not in TEST_NAMES:
            first = next(f for f in failures if f.test == name)
            validation_errors[name] = {"error_type": first.error_type, "message": (
                f"all {config.realizations(name)} realizations failed; the first (realization {first.index}, "
                f"seed {first.seed}): {first.message}")}
            continue
        if ens is None:
            first = next(f for f in failures if f.test == name)
            raise SimulationError(
                f"all {config.realizations(name)} {name} realizations failed; the first (realization "
                f"{first.index}, seed {first.seed}, in {first.stage}): {first.error_type}: {first.message}")
        (curves if name in TEST_NAMES else validation_curves)[name] = ens

    snapshots = {name: [dict(snap, realization=r.index) for snap in r.snapshots[name]]
                 for r in results if r.index == 0 for name in r.snapshots}
    result = ExperimentResult(config=config, curves=curves, failures=failures, snapshots=snapshots,
                              validation_errors=validation_errors)
    if config.kind == "identification":
        if cancel is not None and cancel():
            raise Cancelled("cancelled before the identification")
        resamples = identify_experiment(result, cancel=cancel)
        if result.fit is not None:
            validate_experiment(result, validation_curves)
            variants_experiment(result, resamples, cancel=cancel)
        else:
            keep_unvalidated(result, validation_curves)
    result.provenance = {
        "biaxdem_version": __version__,
        "seeds": {"root": config.seed, "realizations": [task.seed for task in tasks]},
        "wall_seconds": None if wall_start is None else time.perf_counter() - wall_start,
        "executor": executor_description,
        "resumed_realizations": sum(r.resumed for r in results),
        "realizations": [{"index": r.index, "seed": r.seed, "wall_seconds": r.wall_seconds,
                          "packing": r.packing, "tests": sorted(r.curves), "resumed": r.resumed}
                         for r in results],
    }
    return result


def identify_experiment(result: ExperimentResult, cancel: Optional[Callable[[], bool]] = None) -> list:
    """Fit the model to the ensembles, then integrate it along the simulated
    mean strain paths from the simulated initial mean stresses.

    ``cancel`` is polled by the fit's bootstrap (``solver.fit.identify``);
    True raises ``Cancelled``.  Returns the bootstrap's resamples (for
    ``variants_experiment``)."""
    iso, shear = result.curves["isotropic"], result.curves["pure_shear"]
    iso_data = IsotropicData(eps_v=iso.strain, sigma_v=iso.realizations["sigma_v"],
                             sigma_dev=iso.realizations["sigma_dev"])
    shear_data = PureShearData(gamma=shear.strain, sigma_v=shear.realizations["sigma_v"],
                               sigma_dev=shear.realizations["sigma_dev"],
                               A_over_2B=shear.realizations["A_over_2B"], B_c=shear.realizations["B_c"])
    resamples = []
    try:
        fit = identify(iso_data, shear_data, result.config.fit, cancel=cancel,
                       on_resample=lambda *sample: resamples.append(sample))
    except Cancelled:
        raise
    except BiaxdemError as exc:
        result.fit_error = identification_failure(exc)
        return []
    result.fit = fit
    model, errors = {}, {}
    for name, ens in (("isotropic", iso), ("pure_shear", shear)):
        strain = ens.strain
        zeros = np.zeros_like(strain)
        eps_v, gamma = (strain, zeros) if name == "isotropic" else (zeros, strain)
        mean = ens.mean
        try:
            pred = predict(fit, gamma=gamma, eps_v=eps_v, sigma_v0=float(mean["sigma_v"][0]),
                           sigma_dev0=float(mean["sigma_dev"][0]))
        except (BiaxdemError, ValueError) as exc:
            errors[name] = {"error_type": type(exc).__name__, "message": str(exc)}
            continue
        curves = {ens.strain_name: strain, **{key: pred[key] for key in ("sigma_v", "sigma_dev", "A", "S")}}
        if name == "pure_shear":
            curves["A_over_2B_fit"] = anisotropy_closed_form(strain - strain[0], fit.a_max,
                                                             fit.beta_a.value, fit.a0)
            # the diagnosis of the sigma_v prediction: the model raises sigma_v
            # at the rate A (d sigma_v = A d gamma at eps_v = 0); beside it the
            # rate the simulation shows and the tensor A it measures
            curves["dsigma_v_dgamma_sim"] = smoothed_slope(mean["sigma_v"], strain)
            curves["A_c_sim"] = mean["A_c"]
        model[name] = curves
        errors[name] = prediction_error(pred, mean["sigma_v"], mean["sigma_dev"])
        errors[name]["within_band"] = {key: within_band(pred[key], mean[key], ens.std[key])
                                       for key in ("sigma_v", "sigma_dev")}
    result.model = model
    result.prediction_error = errors
    return resamples


def variants_experiment(result: ExperimentResult, resamples: list,
                        cancel: Optional[Callable[[], bool]] = None) -> None:
    """Every model variant on every curve set (``result.models``), then the
    selected variant's predictions in ``model``, ``prediction_error`` and the
    validation paths (``solver.fit_variants``)."""
    result.models = identify_variants(result.fit, curve_sets(result), result.config.fit, resamples, cancel=cancel)
    select_variant(result, result.models)


def identification_failure(exc: BaseException) -> dict:
    """``fit_error`` of a failed identification: the error type and message,
    and ``advice``, what the message says to change (its last clause, after
    "; ", in the fit errors' own wording; the whole message when it has none)."""
    message = str(exc)
    cut = message.rfind("; ")
    advice = message[cut + 2:] if cut >= 0 else message
    return {"error_type": type(exc).__name__, "message": message, "advice": advice}


def keep_unvalidated(result: ExperimentResult, curves: dict[str, EnsembleCurves]) -> None:
    """Without an identified model, every simulated validation path is still
    a result: its ensemble is kept with ``model_error`` saying why it has no
    model curves."""
    from .validation import PathValidation

    why = {"error_type": "NoModel", "message": "no model prediction: the identification failed ("
                                               f"{result.fit_error['error_type']}: {result.fit_error['message']})"}
    for name, ens in curves.items():
        result.validation[name] = PathValidation(name=name, legs=result.config.test_config(name).resolved_legs(),
                                                 curves=ens, model_error=dict(why))


def validate_experiment(result: ExperimentResult, curves: dict[str, EnsembleCurves]) -> None:
    """The identified model on each validation path (``solver.validation``),
    under the path's own control, on its record grid."""
    config = result.config
    params = result.fit.model_parameters()
    dt = config.numerics.time_step(config.material)
    for name, ens in curves.items():
        legs = config.test_config(name).resolved_legs()
        result.validation[name] = validate_path(name, legs, ens, params, dt)


def smoothed_slope(y: np.ndarray, x: np.ndarray, half_width: int = 4) -> np.ndarray:
    """dy/dx of a recorded curve: the slope of a least-squares line through
    the 2 half_width + 1 points around each point (fewer at the ends), so
    the noise of the ensemble mean is averaged over a few records."""
    y, x = np.asarray(y, dtype=float), np.asarray(x, dtype=float)
    out = np.empty_like(y)
    for k in range(y.size):
        lo, hi = max(0, k - half_width), min(y.size, k + half_width + 1)
        dx = x[lo:hi] - x[lo:hi].mean()
        sxx = float(dx @ dx)
        out[k] = float(dx @ (y[lo:hi] - y[lo:hi].mean())) / sxx if sxx > 0 else np.nan
    return out
