"""Parameter studies: how the model's parameters depend on the state.

One job: run a ``StudyConfig`` (``solver.config.study``, re-exported here: a
base ``ExperimentConfig`` and one or two varied fields, any numeric field by
its dotted path: ``p0``, ``n_particles``, ``material.r_max``, ``material.mu``
...; each with a list of values, they make a grid of points); each point is
an identification experiment.  All realizations of all points go
into **one pool of work** (one executor, ``solver.executors``), so a study
keeps every worker busy instead of running point after point.  A point whose
exact config was computed before (same config, same seeds, same biaxdem
version: the key is a hash of all three) is read back from the study's
point cache instead of recomputed.

Per point: the identified parameters with standard errors, the prepared
state (packing fraction, coordination, non-rattler coordination, rattler
fraction; means over the realizations' prepared packings), the model's error
figures and the wall time (the realizations' own times summed, plus the
identification).  Per quantity: its dependence on the first varied field, and
for pressure-like fields (``POWER_LAW_FIELDS``: p0 and the contact stiffness,
where the jamming literature predicts power laws in p/k) a power-law fit
y = c x^a by weighted least squares in log-log, with the exponent's standard
error, and only with at least ``MIN_POWER_LAW_POINTS`` (3) points: through
two points the line is exact by construction and its exponent has no error.
The non-rattler coordination is fitted as its excess over the isostatic value,
z - 4 for frictionless disks, z - 3 with friction (z - z_iso ~ (p/k)^(1/2)).

Amplitudes in pressure studies: along a pressure-like field the isotropic
test's strain (when the base leaves ``isotropic.strain`` null, the solver's
choice) is proportional to p0/k, eps_v = ``ISO_STRAIN_PER_P_OVER_K`` p0/k,
which is the default 0.01 at the default p0/k = 1e-2, and its duration
scales with it (the base's strain rate is kept): every point then raises its
pressure by about the same fraction of p0, instead of a fixed eps_v = 0.01
that takes p0 = 10 N/m to about 105 N/m.  Set ``isotropic.strain`` in the
base to fix it instead.  The pure-shear strain is not scaled (saturation
needs gamma ~ 0.1 at every pressure); its 2G window adapts by halving.
Beside the fitted B and G each point reports the tangent moduli of the
initial window, ``B_initial`` (half the slope of the mean sigma_v against
eps_v over the first ``INITIAL_WINDOW`` of the isotropic loading) and
``G_initial`` (likewise for sigma_dev against gamma over the fit's chosen
2G window), which compare with the jamming literature (B ~ const,
G ~ p^(1/2) for harmonic contacts).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from . import __version__
from .config import PARAMETER_NAMES, ExperimentConfig, StudyAxis, StudyConfig
from .config.study import ISO_STRAIN_PER_P_OVER_K, POWER_LAW_FIELDS
from .ensemble import make_tasks, run_ensemble
from .executors import make_executor
from .experiment import assemble_experiment
from .jsonio import clean, write_json_atomic, write_text_atomic
from .report_study import render_study
from .point_cache import PointCache

__all__ = ["StudyAxis", "StudyConfig", "StudyResult", "run_study", "power_law_fit", "POWER_LAW_FIELDS",
           "ISO_STRAIN_PER_P_OVER_K",
           "STATE_NAMES", "TANGENT_NAMES", "MIN_POWER_LAW_POINTS", "tangent_moduli", "write_study"]

#: Prepared-state variables recorded per point.
STATE_NAMES = ("packing_fraction", "coordination", "coordination_nonrattler", "rattler_fraction")
#: The isostatic coordination of frictionless disks (2 d) and of frictional ones (d + 1).
Z_ISOSTATIC = 4.0
Z_ISOSTATIC_FRICTIONAL = 3.0
#: Fewest points of a power-law fit (two points fix a line exactly).
MIN_POWER_LAW_POINTS = 3
#: Fraction of the isotropic loading range over which B_initial is taken.
INITIAL_WINDOW = 0.1
#: Tangent moduli of the initial window, reported beside the fitted parameters.
TANGENT_NAMES = ("B_initial", "G_initial")


def point_key(config: ExperimentConfig) -> str:
    """Identity of a computed point: the config (seeds included) and version."""
    text = json.dumps({"config": config.model_dump(mode="json"), "version": __version__}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def power_law_fit(x, y, yerr=None) -> Optional[dict]:
    """y = c x^a by least squares of log y on log x, weighted by the relative
    errors yerr/y when given; None unless every x, y > 0 and there are at
    least ``MIN_POWER_LAW_POINTS`` (3) points with distinct x (through two
    the line is exact and the exponent has no error).  Returns the exponent,
    its standard error (from the weighted fit's covariance scaled by the
    residual variance) and the prefactor c."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if (np.unique(x).size < MIN_POWER_LAW_POINTS or np.any(x <= 0) or np.any(y <= 0)
            or np.ptp(np.log(x)) == 0):
        return None
    lx, ly = np.log(x), np.log(y)
    if yerr is not None:
        rel = np.asarray(yerr, dtype=float)[ok] / y
        w = np.where(np.isfinite(rel) & (rel > 0), 1.0 / np.maximum(rel, 1e-12) ** 2, 1.0)
    else:
        w = np.ones_like(lx)
    W = w.sum()
    mx, my = (w @ lx) / W, (w @ ly) / W
    sxx = w @ (lx - mx) ** 2
    a = (w @ ((lx - mx) * (ly - my))) / sxx
    c = my - a * mx
    resid = ly - (c + a * lx)
    chi2 = (w @ resid ** 2) / (x.size - 2)
    a_err = math.sqrt(chi2 / sxx)
    return {"exponent": float(a), "exponent_stderr": float(a_err), "prefactor": float(math.exp(c)),
            "n_points": int(x.size)}


@dataclass
class StudyResult:
    """The points of a study and the fits along its first varied field;
    ``documents``: each point's result document (``ExperimentResult.to_json``
    without snapshots) by point key, computed or reused (not part of
    ``to_json``: the points' own results)."""

    config: StudyConfig
    points: list[dict]
    fits: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    documents: dict = field(default_factory=dict, repr=False)

    def to_json(self) -> dict:
        return clean({"config": self.config.model_dump(mode="json"), "points": self.points, "fits": self.fits,
                      "provenance": self.provenance})


def _point_summary(values: dict, key: str, result_json: dict, wall: float, reused: bool) -> dict:
    fit = result_json.get("fit") or {}
    params = {name: {"value": est["value"], "stderr": est["stderr"]}
              for name, est in (fit.get("parameters") or {}).items()}
    packings = [r.get("packing") or {} for r in (result_json.get("provenance") or {}).get("realizations", [])]
    state = {}
    for name in STATE_NAMES:
        # None: a value the packing does not have (an empty backbone's coordination)
        vals = [p[name] for p in packings if p.get(name) is not None and math.isfinite(p[name])]
        state[name] = float(np.mean(vals)) if vals else None
        state[name + "_std"] = float(np.std(vals, ddof=1)) if len(vals) > 1 else None
    errors = {name: dict(err) for name, err in (result_json.get("prediction_error") or {}).items()
              if "message" not in err}
    for name, path in (result_json.get("validation") or {}).items():
        if path.get("error") is not None:
            errors[name] = dict(path["error"], within_band=path.get("within_band"))
    return {"values": values, "key": key, "parameters": params, "state": state, "errors": errors,
            "tangent": tangent_moduli(result_json), "fit_error": result_json.get("fit_error"),
            "wall_seconds": wall, "reused": reused,
            "failures": len(result_json.get("failures") or [])}


def _initial_slope(strain, stress, upto: float) -> Optional[float]:
    """Least-squares slope of ``stress`` against ``strain`` over
    strain - strain[0] <= upto (at least 3 points), or None."""
    x, y = np.asarray(strain, dtype=float), np.asarray(stress, dtype=float)
    if x.size < 3 or not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return None
    idx = np.flatnonzero(x - x[0] <= upto * (1.0 + 1e-12))
    if idx.size < 3:
        idx = np.arange(3)
    dx = x[idx] - x[idx].mean()
    sxx = float(dx @ dx)
    return float(dx @ (y[idx] - y[idx].mean())) / sxx if sxx > 0 else None


def tangent_moduli(result_json: dict) -> dict:
    """B_initial and G_initial of a point (module docstring): half the
    initial slopes of the mean sigma_v against eps_v (first
    ``INITIAL_WINDOW`` of the isotropic range) and of sigma_dev against
    gamma (the fit's chosen 2G window); None where a curve is missing."""
    curves = result_json.get("curves") or {}
    out = {name: None for name in TANGENT_NAMES}
    iso, shear = curves.get("isotropic"), curves.get("pure_shear")
    if iso:
        eps = iso["mean"]["eps_v"]
        span = (max(eps) - eps[0]) if eps else 0.0
        slope = _initial_slope(eps, iso["mean"]["sigma_v"], INITIAL_WINDOW * span)
        out["B_initial"] = None if slope is None else 0.5 * slope
    if shear:
        diagnostics = (result_json.get("fit") or {}).get("diagnostics") or {}
        window = diagnostics.get("G_window") or (result_json.get("config") or {}).get("fit", {}).get(
            "shear_initial_window", 0.005)
        slope = _initial_slope(shear["mean"]["gamma"], shear["mean"]["sigma_dev"], window)
        out["G_initial"] = None if slope is None else 0.5 * slope
    return out


def _fits(config: StudyConfig, points: list[dict]) -> dict:
    """Per quantity, along the first varied field (per value of the second):
    the points, and a power law where meaningful."""
    first = config.vary[0].field
    groups = {}
    for point in points:
        rest = tuple((k, v) for k, v in point["values"].items() if k != first)
        groups.setdefault(rest, []).append(point)
    power = first in POWER_LAW_FIELDS
    out = {}
    quantities = [(name, "parameters", name) for name in PARAMETER_NAMES]
    quantities += [(name, "tangent", name) for name in TANGENT_NAMES]
    quantities += [(name, "state", name) for name in STATE_NAMES]
    # the state is the prepared packing's, so its isostatic value is the preparation's
    z_iso = Z_ISOSTATIC_FRICTIONAL if config.base.prepare_material.frictional else Z_ISOSTATIC
    for name, where, key in quantities:
        series = []
        for rest, members in groups.items():
            x = [p["values"][first] for p in members]
            if where == "parameters":
                y = [(p["parameters"].get(key) or {}).get("value") for p in members]
                e = [(p["parameters"].get(key) or {}).get("stderr") for p in members]
            elif where == "tangent":
                y = [(p.get("tangent") or {}).get(key) for p in members]
                e = [None for _ in members]
            else:
                y = [p["state"].get(key) for p in members]
                e = [p["state"].get(key + "_std") for p in members]
            y = [math.nan if v is None else v for v in y]
            e = [math.nan if v is None else v for v in e]
            entry = {"fixed": dict(rest), "x": x, "y": y, "yerr": e, "power_law": None}
            if power:
                if name == "coordination_nonrattler":
                    entry["power_law"] = power_law_fit(x, np.asarray(y) - z_iso)
                    if entry["power_law"]:
                        entry["power_law"]["of"] = f"coordination_nonrattler - {z_iso:g} (excess over isostatic)"
                        entry["power_law"]["offset"] = z_iso
                else:
                    entry["power_law"] = power_law_fit(x, y, e)
                if entry["power_law"] is None:
                    have = int(np.sum(np.isfinite(np.asarray(y, dtype=float))))
                    entry["power_law_note"] = (
                        f"no exponent: {have} point{'s' if have != 1 else ''} with a positive value, a power law "
                        f"needs at least {MIN_POWER_LAW_POINTS}" if have < MIN_POWER_LAW_POINTS
                        else "no exponent: a power law needs positive values at distinct x")
            series.append(entry)
        out[name] = {"against": first, "log_axes": power, "series": series}
    return out


def point_cache(out_dir) -> PointCache:
    """The cache of computed points of the studies run with ``out_dir``."""
    return PointCache(Path(out_dir) / "points")


def run_study(config: StudyConfig, out_dir=None, workers: Optional[int] = None,
              dask_address: Optional[str] = None, progress: Optional[Callable[[float], None]] = None,
              cancel: Optional[Callable[[], bool]] = None, realization_store=None) -> StudyResult:
    """Run every point of ``config`` (all realizations in one pool of work).

    Parameters
    ----------
    config : StudyConfig
    out_dir : path, optional
        the study's directory: computed points are cached in
        ``out_dir/points/`` (``point_cache``, checksummed: a damaged entry is
        computed again) and reused by a later study (or a restart) asking for
        the same point.
    workers, dask_address, progress, cancel
        as ``solver.experiment.run_experiment``.
    realization_store : solver.resume.RealizationStore, directory path or None
        where the finished realizations of the points still to compute are
        kept, so that a study interrupted and run again with the same store
        computes only the realizations it had not finished (each point's
        result the same as uninterrupted).
    """
    wall = time.perf_counter()
    cache = point_cache(out_dir) if out_dir is not None else None
    grid = config.points()
    keys = [point_key(point) for _, point in grid]
    done = {}
    for key in keys:
        doc = cache.load(key) if cache is not None else None
        if doc is not None:
            done[key] = doc
    todo = [(k, values, point) for k, ((values, point), key) in enumerate(zip(grid, keys)) if key not in done]
    point_tasks = [(k, make_tasks(point)) for k, _, point in todo]
    all_tasks = [task for _, tasks in point_tasks for task in tasks]
    n_workers = workers
    if n_workers is None and not dask_address:
        n_workers = min(os.cpu_count() or 1, max(1, len(all_tasks)))
    computed = {}
    if all_tasks:
        share = 0.95

        def ensemble_progress(fraction: float) -> None:
            if progress is not None:
                progress(share * fraction)

        with make_executor(n_workers, dask_address) as executor:
            described = executor.describe()
            results = run_ensemble(all_tasks, executor, progress=ensemble_progress, cancel=cancel,
                                   store=realization_store)
        start = 0
        for (k, tasks), (_, values, point) in zip(point_tasks, todo):
            own = results[start:start + len(tasks)]
            start += len(tasks)
            t0 = time.perf_counter()
            result = assemble_experiment(point, tasks, own, described, wall_start=None, cancel=cancel)
            doc = result.to_json()
            doc["provenance"]["wall_seconds"] = (sum(r.wall_seconds for r in own)
                                                 + time.perf_counter() - t0)
            doc.pop("snapshots", None)
            computed[keys[k]] = doc
            if cache is not None:
                cache.save(keys[k], doc)
    else:
        described = {"kind": "none: every point reused"}
    points = []
    for (values, _), key in zip(grid, keys):
        doc = done.get(key) or computed[key]
        points.append(_point_summary(values, key, doc, float(doc["provenance"].get("wall_seconds") or 0.0),
                                     reused=key in done))
    resumed = sum(r.resumed for r in results) if all_tasks else 0
    result = StudyResult(config=config, points=points, fits=_fits(config, points), provenance={
        "biaxdem_version": __version__, "executor": described, "wall_seconds": time.perf_counter() - wall,
        "points": len(points), "reused_points": len(done), "realizations_run": len(all_tasks) - resumed,
        "resumed_realizations": resumed}, documents={**done, **computed})
    if progress is not None:
        progress(1.0)
    return result


def write_study(result: StudyResult, out_dir) -> dict:
    """``study.json``, ``study.csv`` (one row per point) and the
    self-contained ``study.html`` in ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = result.to_json()
    files = {"json": str(write_json_atomic(out / "study.json", data, indent=1))}
    header = [axis.field for axis in result.config.vary]
    header += [f"{name}{suffix}" for name in PARAMETER_NAMES for suffix in ("", "_stderr")]
    header += list(STATE_NAMES) + ["error_pure_shear_sigma_v", "error_pure_shear_sigma_dev", "wall_seconds",
                                   "reused"]
    lines = [",".join(header)]
    for p in data["points"]:
        row = [p["values"][axis.field] for axis in result.config.vary]
        for name in PARAMETER_NAMES:
            est = p["parameters"].get(name) or {}
            row += [est.get("value"), est.get("stderr")]
        row += [p["state"].get(name) for name in STATE_NAMES]
        shear = p["errors"].get("pure_shear") or {}
        row += [shear.get("sigma_v"), shear.get("sigma_dev"), p["wall_seconds"], p["reused"]]
        lines.append(",".join("" if v is None else repr(v) if isinstance(v, float) else str(v) for v in row))
    files["csv"] = str(write_text_atomic(out / "study.csv", "\n".join(lines) + "\n"))
    files["html"] = str(write_text_atomic(out / "study.html", render_study(data)))
    return files
