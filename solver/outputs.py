"""The outputs of an experiment on disk, and the paper's whole experiment in
one call (docs/physics.md section 9).

One job: write an ``ExperimentResult`` (``solver.experiment``) to a directory,
and ``reproduce``, which runs the paper's experiment and writes it:

* ``results.json``: top-level ``parameters`` ({name: {"value", "stderr"}} for
  B, G, s_max, A_max, beta_a, A0 in SI units, see ``parameter_units``), the
  fit with its options and diagnostics, curves (single, mean, std per test),
  model, prediction errors, failures, config and provenance, and
  ``validation``: per validation path its legs, curves, model (under the
  path's own control), ``error`` and ``within_band`` (``solver.validation``);
* ``curves_isotropic.csv``, ``curves_pure_shear.csv``: the strain grid, mean,
  std and single realization of each main curve, and the model beside them;
* ``validation_<path>.csv``: the same for each validation path;
* ``realizations.npz``: every realization's curves (for refitting);
* ``report.html``: the self-contained report (``solver.report``).

``reproduce`` is what ``biaxdem reproduce`` calls.
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import numpy as np

from .config import (PARAMETER_NAMES, PARAMETER_UNITS, STRAIN_NAMES, TEST_NAMES, ExperimentConfig,
                     experiment_config)
from .errors import ConfigError
from .experiment import ExperimentResult, run_experiment
from .export import write_vtk
from .fit import FitError
from .jsonio import dumps, write_bytes_atomic, write_text_atomic
from .progress import ProgressBar
from .report import write_report

__all__ = [
    "reproduce",
    "write_outputs",
    "MAIN_CURVES",
]

#: Curves written to the CSV files (mean, std and single realization of each).
MAIN_CURVES = (
    "sigma_v", "sigma_dev", "sigma_xx", "sigma_yy", "A_over_2B", "B_c", "G_c", "A_c",
    "F_xx", "F_yy", "coordination", "coordination_nonrattler", "packing_fraction", "kinetic_energy",
    "sliding_fraction", "mobilized_friction",
)

#: Curves of the validation-path CSV files (``validation_<name>.csv``).
VALIDATION_CURVES = ("eps_xx", "eps_yy", "eps_v", "gamma", "sigma_xx", "sigma_yy", "sigma_v", "sigma_dev",
                     "A_over_2B", "A_c", "coordination", "packing_fraction")


def reproduce(out_dir, config: Optional[ExperimentConfig] = None, *, quick: bool = False,
              validate: Sequence[str] = (), workers: Optional[int] = None, dask_address: Optional[str] = None,
              progress: Union[bool, Callable[[float], None], None] = True, **fields) -> dict:
    """Run the paper's experiment and write its outputs to ``out_dir``.

    Parameters
    ----------
    out_dir : path
        created if missing; existing output files are overwritten.
    config : ExperimentConfig, optional
        the whole experiment; its ``kind`` must be "identification".  Without
        it, ``experiment_config(quick, validate, **fields)``: the paper's
        experiment (``quick``: ``solver.config.QUICK``), the built-in
        validation paths named in ``validate``, and any ``ExperimentConfig``
        field in ``fields`` (``n_particles``, ``iso_realizations``,
        ``shear_realizations``, ``material``, ``prepare_mu`` ...).
    workers : int, optional
        local worker processes (default ``os.cpu_count()``; 0: in this process).
    dask_address : str, optional
        scheduler address of an existing Dask distributed cluster.
    progress : bool or callable(fraction)
        True: a tqdm bar on stderr; a callable receives the overall fraction.

    Returns
    -------
    dict
        what was written to ``results.json`` (plus ``files``: the paths written).

    Raises
    ------
    ConfigError
        a field out of range or unknown (``config`` given with ``quick``,
        ``validate`` or fields too, which it would silently override).
    FitError
        the identification failed; everything else (curves, CSV, report
        without the model) is written first and the message says where.
    SimulationError
        every realization of a test failed.
    """
    if config is None:
        config = experiment_config(quick, validate, **fields)
    elif quick or validate or any(value is not None for value in fields.values()):
        raise ConfigError("reproduce: give either config or quick/validate/fields, not both")
    elif config.kind != "identification":
        raise ValueError(f"reproduce needs an identification experiment, got kind={config.kind!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    bar = None
    if progress is True:
        bar = callback = ProgressBar("biaxdem reproduce")
    else:
        callback = progress if callable(progress) else None
    try:
        result = run_experiment(config, workers=workers, dask_address=dask_address, progress=callback)
    finally:
        if bar is not None:
            bar.close()
    results = write_outputs(result, out)
    if result.fit is None:
        raise FitError(f"the identification failed ({result.fit_error['message']}); the curves and the report "
                       f"without the model are in {out}")
    return results


def write_outputs(result: ExperimentResult, out_dir) -> dict:
    """Write results.json, the CSV files, realizations.npz and report.html.

    Returns
    -------
    dict
        the content of results.json plus ``files`` (name -> path).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = result.to_json()
    data["parameters"] = _parameters(data["fit"])
    data["parameter_units"] = dict(PARAMETER_UNITS)
    files = {}
    for name in TEST_NAMES:
        if name in result.curves:
            path = out / f"curves_{name}.csv"
            _write_csv(path, result.curves[name], (result.model or {}).get(name), MAIN_CURVES)
            files[f"curves_{name}"] = str(path)
    for name, path_result in result.validation.items():
        path = out / f"validation_{name}.csv"
        _write_csv(path, path_result.curves, path_result.model, VALIDATION_CURVES)
        files[f"validation_{name}"] = str(path)
    path = out / "realizations.npz"
    _write_realizations(path, result)
    files["realizations"] = str(path)
    # snapshots (realization 0 only, ~0.3 MB each for 1000 disks) go to their
    # own compact file and to ParaView files, not into results.json
    snapshots = data.pop("snapshots", None) or {}
    if any(snapshots.values()):
        path = out / "snapshots.json"
        write_text_atomic(path, dumps(snapshots))
        files["snapshots"] = str(path)
        for name, snaps in snapshots.items():
            if snaps:
                written = write_vtk(snaps, out / "vtk", prefix=name, time_key=STRAIN_NAMES[name])
                files[f"vtk_{name}"] = written["pvd"][0]
    ordered = {"parameters": data.pop("parameters"), "parameter_units": data.pop("parameter_units"), **data}
    path = out / "results.json"
    write_text_atomic(path, dumps(ordered, indent=1))
    files["results"] = str(path)
    path = out / "report.html"
    write_report(ordered, path)
    files["report"] = str(path)
    ordered["files"] = files
    return ordered


def _parameters(fit: Optional[dict]) -> Optional[dict]:
    if fit is None:
        return None
    return {name: {"value": fit["parameters"][name]["value"], "stderr": fit["parameters"][name]["stderr"]}
            for name in PARAMETER_NAMES}


def _write_csv(path: Path, ens, model: Optional[dict], curve_names: Sequence[str]) -> None:
    """One header row, then one row per recorded point: strain, time, then
    ``<curve>_mean``, ``<curve>_std``, ``<curve>_single`` of each curve,
    then ``model_<name>`` when there is a model (SI units, compression positive;
    the single realization is ``single_index`` of the ensemble in results.json)."""
    mean, std, single = ens.mean, ens.std, ens.single
    columns = {ens.strain_name: ens.strain, "time": mean["time"]}
    for name in curve_names:
        if name == ens.strain_name:
            continue
        columns[f"{name}_mean"] = mean[name]
        columns[f"{name}_std"] = std[name]
        columns[f"{name}_single"] = single[name]
    if model is not None:
        for key, values in model.items():
            if key != ens.strain_name:
                columns[f"model_{key}"] = values
    handle = io.StringIO(newline="")
    writer = csv.writer(handle)
    writer.writerow(list(columns))
    for k in range(ens.strain.size):
        writer.writerow([_fmt(values[k]) for values in columns.values()])
    write_text_atomic(path, handle.getvalue())


def _fmt(x) -> str:
    x = float(x)
    return repr(x) if math.isfinite(x) else ""


def _write_realizations(path: Path, result: ExperimentResult) -> None:
    arrays = {}
    ensembles = {**result.curves, **{name: path.curves for name, path in result.validation.items()}}
    for name, ens in ensembles.items():
        arrays[f"{name}/indices"] = np.asarray(ens.indices, dtype=np.int64)
        arrays[f"{name}/seeds"] = np.asarray(ens.seeds, dtype=np.uint64)
        for curve, values in ens.realizations.items():
            arrays[f"{name}/{curve}"] = values
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    write_bytes_atomic(path, buffer.getvalue())
