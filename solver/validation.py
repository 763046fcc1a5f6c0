"""Validation of the identified model on strain paths it was not fitted to.

One job: given the identified parameters and a simulated ensemble of a path
(``solver.config.paths``), integrate the model under the same control as the DEM
on the same record grid, and measure how far it is from the simulation:

* the control: per increment, an axis whose leg prescribes a strain follows
  the simulated (prescribed) strain; an axis whose leg holds a stress is
  solved for (``solver.model.integrate_mixed``), so the model holds the
  same target the box dynamics hold;
* ``error``: RMS of (model - ensemble mean) of sigma_v and sigma_dev relative
  to the stress scale (the path's mean simulated sigma_v), and for a path
  with a stress-controlled axis also of eps_v, relative to the path's
  largest prescribed strain;
* ``within_band``: the fraction of the recorded points where the model lies
  inside mean +/- std of the ensemble (per quantity; with one realization
  the band has zero width).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .config import StrainLeg, leg_steps
from .ensemble import EnsembleCurves
from .errors import BiaxdemError
from .jsonio import clean
from .model import ModelParameters, integrate_mixed

__all__ = ["PathValidation", "control_arrays", "predict_path", "error_figures", "within_band", "validate_path",
           "curve_set_errors"]


@dataclass
class PathValidation:
    """One validation path: the simulated ensemble, the model on its grid,
    and the error figures (module docstring)."""

    name: str
    legs: list[StrainLeg]
    curves: EnsembleCurves
    model: Optional[dict] = None
    error: Optional[dict] = None
    within_band: Optional[dict] = None
    model_error: Optional[dict] = None  # why the model could not be integrated

    def to_json(self, include_realizations: bool = False) -> dict:
        return {
            "legs": [leg.model_dump(mode="json") for leg in self.legs],
            "curves": self.curves.to_json(include_realizations),
            "model": clean(self.model),
            "error": clean(self.error),
            "within_band": clean(self.within_band),
            "model_error": self.model_error,
        }


def control_arrays(legs: list[StrainLeg], time: np.ndarray, dt: float, eps_xx: np.ndarray,
                   eps_yy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per recorded point, the control of the increment arriving at it.

    Returns (eps_xx, eps_yy, sigma_xx, sigma_yy): the simulated strains
    where the leg prescribes (or holds) the strain, NaN where it holds a
    stress, and that stress as the target there (NaN elsewhere).  A point at
    a leg's end belongs to that leg; the schedule is the simulation's
    (``leg_steps``).
    """
    ends = np.cumsum(leg_steps(legs, dt)) * dt
    # index of the leg of each increment's end point, by its time from the start
    t = np.asarray(time, dtype=float) - float(time[0])
    leg_of = np.minimum(np.searchsorted(ends, t - 1e-9 * dt, side="left"), len(legs) - 1)
    exx, eyy = np.array(eps_xx, dtype=float), np.array(eps_yy, dtype=float)
    txx, tyy = np.full(t.size, np.nan), np.full(t.size, np.nan)
    for k in range(1, t.size):
        leg = legs[leg_of[k]]
        if leg.sigma_xx is not None:
            exx[k], txx[k] = np.nan, leg.sigma_xx
        if leg.sigma_yy is not None:
            eyy[k], tyy[k] = np.nan, leg.sigma_yy
    return exx, eyy, txx, tyy


def predict_path(params: ModelParameters, curves: EnsembleCurves, legs: list[StrainLeg], dt: float,
                 substeps: int = 4, mean: Optional[dict] = None) -> dict[str, np.ndarray]:
    """The model along the simulated mean path under the simulation's
    control, from the simulated mean stresses at the first point
    (``mean``: other mean curves to follow, e.g. of a bootstrap resample;
    default the ensemble's)."""
    mean = curves.mean if mean is None else mean
    exx, eyy, txx, tyy = control_arrays(legs, mean["time"], dt, mean["eps_xx"], mean["eps_yy"])
    out = integrate_mixed(params, exx, eyy, txx, tyy, float(mean["sigma_v"][0]), float(mean["sigma_dev"][0]),
                          substeps=substeps)
    out[curves.strain_name] = curves.strain
    return out


def within_band(model: np.ndarray, mean: np.ndarray, std: np.ndarray) -> float:
    """Fraction of the points with |model - mean| <= std."""
    return float(np.mean(np.abs(np.asarray(model) - mean) <= std))


def error_figures(model: dict, curves: EnsembleCurves, strain_controlled: bool = True) -> tuple[dict, dict]:
    """(error, within_band) of the module docstring for one path."""
    mean, std = curves.mean, curves.std
    scale = float(np.mean(mean["sigma_v"]))
    error = {"stress_scale": scale}
    band = {}
    names = ["sigma_v", "sigma_dev"] + ([] if strain_controlled else ["eps_v"])
    for name in names:
        diff = np.asarray(model[name]) - mean[name]
        rms = float(np.sqrt(np.mean(diff ** 2)))
        if name == "eps_v":
            strain_scale = float(max(np.max(np.abs(mean["eps_xx"])), np.max(np.abs(mean["eps_yy"]))))
            error["strain_scale"] = strain_scale
            error[name] = rms / strain_scale if strain_scale > 0 else float("nan")
        else:
            error[name] = rms / scale
        band[name] = within_band(model[name], mean[name], std[name])
    return error, band


def validate_path(name: str, legs: list[StrainLeg], curves: EnsembleCurves, params: ModelParameters,
                  dt: float) -> PathValidation:
    """Model prediction and error figures of one path; a model that cannot be
    integrated (sigma_v <= 0, no strain holds the stress) is reported as
    ``model_error``, the curves kept."""
    result = PathValidation(name=name, legs=legs, curves=curves)
    try:
        model = predict_path(params, curves, legs, dt)
    except (BiaxdemError, ValueError) as exc:
        result.model_error = {"error_type": type(exc).__name__, "message": str(exc)}
        return result
    keep = ("eps_xx", "eps_yy", "eps_v", "gamma", "sigma_xx", "sigma_yy", "sigma_v", "sigma_dev", "A", "S",
            curves.strain_name)
    result.model = {key: model[key] for key in keep}
    stress_axis = any(leg.sigma_xx is not None or leg.sigma_yy is not None for leg in legs)
    result.error, result.within_band = error_figures(model, curves, strain_controlled=not stress_axis)
    return result


def curve_set_errors(model: dict, mean: dict, std: dict, strain: np.ndarray,
                     stress_controlled: bool) -> dict:
    """The ranking's error figures of one variant on one curve set, built so
    that a wrong sign cannot hide.

    For sigma_v and sigma_dev: ``rms`` of (model - mean) relative to the
    stress scale (the mean simulated sigma_v), ``within_band`` (fraction of
    points with |model - mean| <= std), ``max`` (largest |model - mean|,
    relative) and ``max_at`` (the abscissa ``strain`` where it is).  With a
    stress-controlled axis also eps_v: ``rms`` relative to the simulated
    change ``change_sim`` = max |eps_v - eps_v[0]| of the mean (not to the
    prescribed strain, which is many times larger), the same ``rms``
    relative to the largest prescribed strain (``rms_strain_scale``, the
    figure of ``error_figures``), the end changes of the simulation and the
    model (``end_sim``, ``end_model``) and whether their signs agree
    (``sign_agrees``).

    Returns
    -------
    dict
        {"stress_scale": float, "sigma_v": {...}, "sigma_dev": {...}[, "eps_v": {...}]}
    """
    scale = float(np.mean(mean["sigma_v"]))
    out = {"stress_scale": scale}
    names = ["sigma_v", "sigma_dev"] + (["eps_v"] if stress_controlled else [])
    for name in names:
        diff = np.asarray(model[name], dtype=float) - np.asarray(mean[name], dtype=float)
        rms = float(np.sqrt(np.mean(diff ** 2)))
        k = int(np.argmax(np.abs(diff)))
        entry = {"within_band": within_band(model[name], mean[name], std[name]), "max_at": float(strain[k])}
        if name == "eps_v":
            sim = np.asarray(mean["eps_v"], dtype=float) - float(mean["eps_v"][0])
            mod = np.asarray(model["eps_v"], dtype=float) - float(model["eps_v"][0])
            change = float(np.max(np.abs(sim)))
            strain_scale = float(max(np.max(np.abs(mean["eps_xx"])), np.max(np.abs(mean["eps_yy"]))))
            entry.update(rms=rms / change if change > 0 else float("nan"),
                         max=float(abs(diff[k])) / change if change > 0 else float("nan"),
                         rms_strain_scale=rms / strain_scale if strain_scale > 0 else float("nan"),
                         change_sim=change, end_sim=float(sim[-1]), end_model=float(mod[-1]),
                         sign_agrees=bool(np.sign(sim[-1]) == np.sign(mod[-1])))
        else:
            entry.update(rms=rms / scale, max=float(abs(diff[k])) / scale)
        out[name] = entry
    return out
