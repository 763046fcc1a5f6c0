"""The model variants of one experiment: their parameters, their predictions
on every curve set, and the ranking (``solver.model``).

One job: given the shared identification (``solver.fit.identify``: B, G,
s_max, A_max, beta_a, A0 with their bootstrap) and the simulated curve sets
(the two identification tests and the validation paths), build every
variant's parameters, calibrate each variant's calibrated parameters by
least squares of its integrated prediction on the curve sets of
``FitOptions.calibrate_on`` (``scipy.optimize.least_squares``; standard
errors from the same bootstrap over realizations as the shared parameters),
integrate every variant under each curve set's own control, and tabulate the
error figures (``solver.validation.curve_set_errors``), "calibrated" and
"predicted" apart.

Calibrated parameters: each variant's own (``dilatancy``: D, gamma_cs) and the shared
ones named in ``FitOptions.calibrate_parameters`` (default none).  The
residuals are ``FitOptions.calibrate_curves`` (default sigma_v) of each
calibrated curve set, relative to that set's stress scale (eps_v to its
simulated change); nothing else enters, so a curve set outside
``calibrate_on`` never moves a parameter.

Start of each curve set: every variant but ``paper`` starts from A = the
ensemble mean of the tensor value A_c at that curve set's own first record
(the prepared states scatter by hundreds of N/m between realizations, so one
identification-wide A0 is noise); ``paper`` keeps the identification's A0, as
it always had (it is the unchanged reference).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from scipy.optimize import least_squares

from .config import MODEL_VARIANTS, OWN_PARAMETERS, PARAMETER_NAMES, TEST_NAMES, VARIANT_PARAMETERS, FitOptions
from .errors import BiaxdemError, Cancelled, FitError
from .fit import prediction_error
from .model import EQUATIONS, integrate
from .validation import curve_set_errors, error_figures, predict_path, within_band

__all__ = ["CurveSet", "curve_sets", "mean_curves", "predict_set", "calibrate", "identify_variants",
           "select_variant"]

_SUBSTEPS = 4
#: bounds of the calibrated parameters (the parameter models' ranges)
_BOUNDS = {"B": (1e-12, np.inf), "G": (1e-12, np.inf), "s_max": (1e-12, np.inf), "A_max": (-np.inf, np.inf),
           "beta_a": (0.0, np.inf), "D": (-1e9, 1e9), "gamma_cs": (1e-3, 10.0)}
#: starting values of the variants' own parameters (no plastic pressure rate)
_OWN_START = {"D": 0.0, "gamma_cs": 1.0}
#: fixed-Jacobian Gauss-Newton steps tried per bootstrap resample (``calibrate``)
_CHORD_STEPS = 10
_PREDICTION_KEYS = ("eps_xx", "eps_yy", "eps_v", "gamma", "sigma_xx", "sigma_yy", "sigma_v", "sigma_dev", "A", "S")


@dataclass(frozen=True)
class CurveSet:
    """One simulated curve set: its ensemble and, for a validation path,
    its legs (the control) and the time step that schedules them."""

    name: str
    ens: object  # solver.ensemble.EnsembleCurves
    legs: Optional[list] = None
    dt: float = 0.0

    @property
    def stress_controlled(self) -> bool:
        """A leg holds a stress on one axis (eps_v is then a prediction)."""
        return any(leg.sigma_xx is not None or leg.sigma_yy is not None for leg in self.legs or ())


def curve_sets(result) -> dict[str, CurveSet]:
    """The curve sets of an ``ExperimentResult``: the identification tests,
    then each validation path with simulated curves, in that order."""
    dt = result.config.numerics.time_step(result.config.material)
    sets = {name: CurveSet(name, result.curves[name]) for name in TEST_NAMES if name in result.curves}
    for name, path in result.validation.items():
        sets[name] = CurveSet(name, path.curves, list(path.legs), dt)
    return sets


def mean_curves(cs: CurveSet, rows=None) -> dict[str, np.ndarray]:
    """Mean curves of the ensemble (``rows``: of those realization rows, a
    bootstrap resample)."""
    if rows is None:
        return cs.ens.mean
    return {name: values[rows].mean(axis=0) for name, values in cs.ens.realizations.items()}


def predict_set(params, cs: CurveSet, mean: dict) -> dict[str, np.ndarray]:
    """The variant of ``params`` on curve set ``cs`` from its mean stresses
    at the first record: the identification tests along their prescribed
    strain (``solver.model.integrate``), a validation path under its own
    control (``solver.validation.predict_path``)."""
    if cs.legs is not None:
        return predict_path(params, cs.ens, cs.legs, cs.dt, substeps=_SUBSTEPS, mean=mean)
    strain = cs.ens.strain
    zeros = np.zeros_like(strain)
    eps_v, gamma = (strain, zeros) if cs.name == "isotropic" else (zeros, strain)
    out = integrate(params, eps_v, gamma, float(mean["sigma_v"][0]), float(mean["sigma_dev"][0]),
                    substeps=_SUBSTEPS)
    out.update(eps_v=eps_v, gamma=gamma)
    out[cs.ens.strain_name] = strain
    return out


def _params(variant: str, values: dict, mean: dict):
    """The parameter model of ``variant`` for one curve set (module docstring: the start)."""
    fields = {name: values[name] for name in PARAMETER_NAMES}
    fields.update({name: values[name] for name in OWN_PARAMETERS[variant]})
    if variant != "paper":
        fields["A0"] = float(mean["A_c"][0])
    return VARIANT_PARAMETERS[variant](**fields)


def _residuals(variant: str, values: dict, sets: list, means: dict, options: FitOptions) -> np.ndarray:
    parts = []
    for cs in sets:
        mean = means[cs.name]
        pred = predict_set(_params(variant, values, mean), cs, mean)
        scale = float(np.mean(mean["sigma_v"]))
        for curve in options.calibrate_curves:
            if curve == "eps_v":
                if not cs.stress_controlled:
                    continue
                change = float(np.max(np.abs(mean["eps_v"] - mean["eps_v"][0]))) or 1.0
                parts.append((pred["eps_v"] - mean["eps_v"]) / change)
            else:
                parts.append((pred[curve] - mean[curve]) / scale)
    return np.concatenate(parts) if parts else np.zeros(0)


def calibrate(variant: str, shared: dict, sets: list, means: dict, options: FitOptions,
              start: Optional[dict] = None,
              jacobian: Optional[np.ndarray] = None) -> tuple[dict, Optional[np.ndarray], float]:
    """Least squares of the variant's integrated prediction on ``sets``.

    Parameters
    ----------
    variant : str
    shared : dict
        name -> value of the shared parameters (PARAMETER_NAMES).
    sets : list of CurveSet
        the calibrated curve sets.
    means : dict
        curve set name -> its mean curves (``mean_curves``).
    options : FitOptions
    start : dict, optional
        starting values of the calibrated parameters (default: the shared
        values, 0 for a variant's own).
    jacobian : ndarray, optional
        the Jacobian at a nearby solution (a bootstrap resample's point
        estimate): Gauss-Newton steps with it held fixed (the chord method,
        two to four integrations instead of tens) until a step moves no
        parameter by more than 1e-7 of its size; the full least squares if
        they do not converge in ``_CHORD_STEPS``.

    Returns
    -------
    (values, jacobian, cost)
        every parameter's value (shared updated by the calibration, own
        added), the Jacobian at the solution (None when nothing is
        calibrated) and the residual RMS.

    Raises
    ------
    FitError
        the variant cannot be integrated at the starting values.
    """
    names = _calibrated_names(variant, options)
    values = dict(shared)
    for name in OWN_PARAMETERS[variant]:
        values.setdefault(name, _OWN_START[name])
    if start:
        values.update({name: start[name] for name in names if name in start})
    if not names:
        return values, None, math.nan
    x0 = np.array([values[name] for name in names], dtype=float)

    def evaluate(x):
        return _residuals(variant, {**values, **dict(zip(names, (float(v) for v in x)))}, sets, means, options)

    try:
        r0 = evaluate(x0)
    except (BiaxdemError, ValueError) as exc:
        raise FitError(f"{variant}: cannot integrate the calibrated curve sets at the starting parameters "
                       f"({exc})") from None
    if r0.size == 0:
        raise FitError(f"{variant}: no residuals: calibrate_curves {list(options.calibrate_curves)} select no "
                       f"curve of the calibrated sets {[cs.name for cs in sets]}")

    def guarded(x):
        try:
            return evaluate(x)
        except (BiaxdemError, ValueError):
            return np.full(r0.size, 1e3)  # the model is undefined here: far from any fit

    lower = [max(_BOUNDS[n][0], -np.inf) for n in names]
    upper = [_BOUNDS[n][1] for n in names]
    x0 = np.clip(x0, lower, upper)
    if jacobian is not None:
        # parameters the point estimate left on a bound stay there (a
        # direction the data do not determine, e.g. gamma_cs of a curve that
        # never reaches the critical state): steps move the free ones only
        span = np.maximum(np.abs(x0), 1e-12)
        free = np.flatnonzero((x0 - np.asarray(lower) > 1e-9 * span) & (np.asarray(upper) - x0 > 1e-9 * span))
        x, r = x0, r0
        for _ in range(_CHORD_STEPS if free.size else 0):
            step = np.zeros_like(x)
            step[free] = np.linalg.lstsq(jacobian[:, free], -r, rcond=None)[0]
            x_new = np.clip(x + step, lower, upper)
            r_new = guarded(x_new)
            if not float(r_new @ r_new) <= float(r @ r) * (1.0 + 1e-12):
                break   # not contracting: fall back to the full least squares
            x, r = x_new, r_new
            # 1e-6 of a parameter: far below any bootstrap spread it feeds
            if np.all(np.abs(step) <= 1e-6 * (np.abs(x) + 1e-12)):
                values.update(dict(zip(names, (float(v) for v in x))))
                return values, jacobian, float(np.sqrt(np.mean(r ** 2)))
    # a resample (jacobian given) needs the optimum only to far below its spread
    tol = 1e-10 if jacobian is None else 1e-7
    fit = least_squares(guarded, x0, bounds=(lower, upper), method="trf", x_scale="jac",
                        diff_step=1e-6, xtol=tol, ftol=tol, gtol=1e-12, max_nfev=200 if jacobian is None else 40)
    values.update(dict(zip(names, (float(v) for v in fit.x))))
    return values, fit.jac, float(np.sqrt(np.mean(fit.fun ** 2)))


def _calibrated_names(variant: str, options: FitOptions) -> list[str]:
    """The variant's own parameters, then the shared ones asked for (a
    variant's own parameter named for another variant is skipped)."""
    own = list(OWN_PARAMETERS[variant])
    return own + [p for p in options.calibrate_parameters if p in PARAMETER_NAMES and p not in own]


def identify_variants(fit, sets: dict[str, CurveSet], options: FitOptions, resamples: list,
                      cancel: Optional[Callable[[], bool]] = None) -> dict:
    """Every variant: parameters with standard errors, predictions on every
    curve set and the error table (the ``models`` part of results.json).

    Parameters
    ----------
    fit : solver.fit.FitResult
        the shared identification.
    sets : dict of CurveSet
        every simulated curve set (``curve_sets``).
    options : FitOptions
    resamples : list of (iso_rows, shear_rows, {name: value})
        the shared identification's bootstrap resamples (``identify``'s
        ``on_resample``); empty: covariance errors from the least squares.
    cancel : callable() -> bool, optional
        polled between bootstrap resamples.

    Returns
    -------
    dict
        ``selected``, ``calibrate_on``, ``calibrate_parameters``,
        ``calibrate_curves``, ``curve_sets``, ``variants`` (per variant:
        ``equations``, ``parameters`` {name: value, stderr, source},
        ``A0`` {curve set: A at its start}, ``calibration`` (or None),
        ``predictions`` {curve set: curves}, ``errors`` {curve set: figures
        with ``calibrated``, or error_type/message}, ``summary``), ``seconds``
        and ``cpu_seconds`` (wall and CPU time of this step).
    """
    wall, cpu = time.perf_counter(), time.process_time()
    shared = {name: getattr(fit, name).value for name in PARAMETER_NAMES}
    shared_err = {name: getattr(fit, name).stderr for name in PARAMETER_NAMES}
    calibrated_sets = [sets[name] for name in options.calibrate_on if name in sets]
    missing = [name for name in options.calibrate_on if name not in sets]
    means = {name: mean_curves(cs) for name, cs in sets.items()}
    rng = np.random.default_rng([options.seed, 1])
    # each resample's realization rows of every calibrated curve set: the
    # identification tests reuse the shared bootstrap's, the paths draw their own
    resample_rows = []
    for iso_rows, shear_rows, values in resamples:
        rows = {}
        for cs in calibrated_sets:
            if cs.name == "isotropic":
                rows[cs.name] = iso_rows
            elif cs.name == "pure_shear":
                rows[cs.name] = shear_rows
            else:
                rows[cs.name] = rng.integers(0, cs.ens.n_ok, cs.ens.n_ok)
        resample_rows.append((rows, values))

    variants = {}
    for variant in MODEL_VARIANTS:
        entry = {"equations": EQUATIONS[variant], "calibrated_on": [cs.name for cs in calibrated_sets]}
        names = _calibrated_names(variant, options)
        values, calibration = dict(shared), None
        errors_of = dict(shared_err)
        if names:
            try:
                values, jac, cost = calibrate(variant, shared, calibrated_sets, means, options)
            except FitError as exc:
                entry["error"] = {"error_type": type(exc).__name__, "message": str(exc)}
                variants[variant] = entry
                continue
            samples, failures = [], 0
            for rows, shared_b in resample_rows:
                if cancel is not None and cancel():
                    raise Cancelled("cancelled in the bootstrap of the model variants")
                means_b = {cs.name: mean_curves(cs, rows[cs.name]) for cs in calibrated_sets}
                try:
                    values_b, _, _ = calibrate(variant, shared_b, calibrated_sets, means_b, options, start=values,
                                               jacobian=jac)
                except FitError:
                    failures += 1
                    continue
                samples.append([values_b[n] for n in names])
            if len(samples) >= 2:
                spread = np.std(np.asarray(samples), axis=0, ddof=1)
                uncertainty = "bootstrap"
            else:
                spread = _covariance_errors(jac, cost, len(names))
                uncertainty = "covariance"
            errors_of.update(dict(zip(names, (float(x) for x in spread))))
            at_bound = [n for n in names if min((abs(values[n] - b) for b in _BOUNDS[n] if math.isfinite(b)),
                                                default=math.inf) <= 1e-9 * max(abs(values[n]), 1e-12)]
            calibration = {"parameters": names, "residual_rms": cost, "uncertainty": uncertainty,
                           "at_bound": at_bound,
                           "n_resamples": len(samples), "failures": failures, "curves": list(options.calibrate_curves),
                           "missing_curve_sets": missing}
        entry["parameters"] = {
            name: {"value": values[name], "stderr": errors_of.get(name, math.nan),
                   "source": "calibrated" if name in names else "identification"}
            for name in list(PARAMETER_NAMES) + list(OWN_PARAMETERS[variant])}
        entry["calibration"] = calibration
        entry["A0"], entry["predictions"], entry["errors"] = {}, {}, {}
        for name, cs in sets.items():
            params = _params(variant, values, means[name])
            entry["A0"][name] = params.A0
            try:
                pred = predict_set(params, cs, means[name])
            except (BiaxdemError, ValueError) as exc:
                entry["errors"][name] = {"error_type": type(exc).__name__, "message": str(exc),
                                         "calibrated": name in options.calibrate_on}
                continue
            entry["predictions"][name] = {key: pred[key] for key in (cs.ens.strain_name, *_PREDICTION_KEYS)
                                          if key in pred}
            figures = curve_set_errors(pred, means[name], cs.ens.std, cs.ens.strain, cs.stress_controlled)
            figures["calibrated"] = name in options.calibrate_on
            entry["errors"][name] = figures
        entry["summary"] = _summary(entry["errors"])
        variants[variant] = entry
    return {"selected": options.model, "calibrate_on": list(options.calibrate_on),
            "calibrate_parameters": list(options.calibrate_parameters),
            "calibrate_curves": list(options.calibrate_curves), "curve_sets": list(sets),
            "variants": variants, "seconds": time.perf_counter() - wall,
            "cpu_seconds": time.process_time() - cpu}


def _covariance_errors(jac: np.ndarray, cost: float, n: int) -> np.ndarray:
    """Standard errors from the least-squares Jacobian: s^2 (J^T J)^-1."""
    dof = max(jac.shape[0] - n, 1)
    try:
        cov = np.linalg.inv(jac.T @ jac) * (cost ** 2 * jac.shape[0] / dof)
    except np.linalg.LinAlgError:
        return np.full(n, math.nan)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def _summary(errors: dict) -> dict:
    """Mean RMS over the predicted curve sets and, apart, over the
    calibrated ones (the two never mix)."""
    out = {}
    for kind, calibrated in (("predicted", False), ("calibrated", True)):
        rows = [e for e in errors.values() if "sigma_v" in e and e["calibrated"] == calibrated]
        out[kind] = {"n_curve_sets": len(rows),
                     **{curve: (float(np.mean([e[curve]["rms"] for e in rows])) if rows else None)
                        for curve in ("sigma_v", "sigma_dev")}}
    return out


def select_variant(result, models: dict) -> None:
    """Fill ``result.model``, ``result.prediction_error`` and each validation
    path's model and error figures with the selected variant's
    (``FitOptions.model``), in the shapes the paper's have; a no-op for
    ``paper``, whose are already there."""
    variant = models["selected"]
    entry = models["variants"].get(variant) or {}
    if variant == "paper" or "predictions" not in entry:
        return
    sets = curve_sets(result)
    for name in list((result.model or {})):
        pred = entry["predictions"].get(name)
        if pred is None:
            result.model.pop(name)
            result.prediction_error[name] = entry["errors"][name]
            continue
        result.model[name].update({key: pred[key] for key in ("sigma_v", "sigma_dev", "A", "S")})
        mean, std = sets[name].ens.mean, sets[name].ens.std
        errors = prediction_error(pred, mean["sigma_v"], mean["sigma_dev"])
        errors["within_band"] = {key: within_band(pred[key], mean[key], std[key]) for key in ("sigma_v", "sigma_dev")}
        result.prediction_error[name] = errors
    for name, path in result.validation.items():
        pred = entry["predictions"].get(name)
        if pred is None:
            path.model, path.error, path.within_band = None, None, None
            path.model_error = {key: entry["errors"][name][key] for key in ("error_type", "message")}
            continue
        path.model = dict(pred)
        path.model_error = None
        path.error, path.within_band = error_figures(pred, path.curves,
                                                     strain_controlled=not sets[name].stress_controlled)
