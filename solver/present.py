"""One formatting of every figure a reader sees: the page and the report show
the strings made here, so the two never disagree.

One job: turn a result document (``ExperimentResult.to_json``) into the
tables and sentences shown about it, with one rule for numbers:

* ``number(x)``: 4 significant digits; fixed notation for 1e-3 <= |x| < 1e5
  (``0.007850``, ``12.35``, ``12346``), else ``1.235e5`` / ``7.850e-4``; "–"
  for a missing or non-finite value.  ``static/units.js`` ``fmt`` is the
  same rule for the few numbers the page writes itself (plot legends), and a
  browser test checks that the two agree;
* ``percent(x)``: a fraction as a percentage with 3 significant digits,
  ``0.785 %``;
* every table column names its unit ("RMS σ_v [% of stress scale]").

``presentation(doc)`` gathers them (stored in the result's fit part and
served with ``GET /api/runs/{id}/fit``): the parameter table, the notes of
the fit (uncertainty, bootstrap resamples that could not be fitted, the 2G
windows, A0 two ways), the identification failure and what to change, the
error table of every curve set, a note per validation path, and the
pure-shear sigma_v diagnosis, every sentence of which is computed from the
run's numbers (friction, sign and size of the pressure change).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

__all__ = ["number", "percent", "duration", "parameter_table", "fit_notes", "error_table", "path_note", "diagnosis",
           "identification", "presentation"]

_SIGNIFICANT = 4
#: a pressure change below this fraction of the initial sigma_v is "almost none"
SMALL_CHANGE = 0.02
#: the diagnosis averages over the last part of the path (where A has grown)
TAIL = 0.3


def _finite(x) -> bool:
    return x is not None and not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)


def number(x, digits: int = _SIGNIFICANT) -> str:
    """``x`` with ``digits`` significant digits (module docstring)."""
    if not _finite(x):
        return "–"
    x = float(x)
    if x == 0.0:
        return "0"
    a = abs(x)
    if 1e-3 <= a < 1e5:
        decimals = max(0, digits - 1 - math.floor(math.log10(a)))
        return f"{x:.{decimals}f}"
    mantissa, exponent = f"{x:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def percent(x, digits: int = 3) -> str:
    """A fraction as a percentage: 0.00785 -> "0.785 %"."""
    return "–" if not _finite(x) else f"{number(100.0 * float(x), digits)} %"


def duration(seconds) -> str:
    """A wall time in words: "25 s", "3 min 10 s", "1 h 05 min"."""
    if not _finite(seconds) or seconds < 0:
        return "–"
    s = int(round(float(seconds)))
    if s < 90:
        return f"{s} s"
    if s < 90 * 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


def _with_unit(x, unit: str) -> str:
    text = number(x)
    return text if text == "–" or not unit or unit in ("1", "-") else f"{text} {unit}"


def parameter_table(doc: dict, units: Optional[dict] = None) -> Optional[dict]:
    """Columns and rows (strings) of the identified parameters; None without a fit."""
    fit = doc.get("fit")
    if not fit:
        return None
    if units is None:
        from .config import PARAMETER_UNITS
        units = PARAMETER_UNITS
    rows = []
    for name, est in fit["parameters"].items():
        quality = est.get("quality")
        unit = units.get(name, "")
        rows.append([name, number(est.get("value")), number(est.get("stderr")), "-" if unit == "1" else unit,
                     "–" if quality is None else f"{est.get('quality_measure', '')} {number(quality)}".strip()])
    return {"columns": ["parameter", "value", "std. error", "unit", "fit quality"], "rows": rows}


def fit_notes(doc: dict) -> list[str]:
    """Sentences about the fit: uncertainty and resamples, 2G windows, A0 two ways."""
    fit = doc.get("fit")
    if not fit:
        return []
    d = fit.get("diagnostics") or {}
    failures = d.get("bootstrap_failures") or 0
    notes = [f"Standard errors: {d.get('uncertainty')} ({d.get('n_realizations_isotropic')} isotropic, "
             f"{d.get('n_realizations_shear')} pure-shear realizations); {failures} bootstrap resample"
             f"{'' if failures == 1 else 's'} could not be fitted."]
    if d.get("G_windows"):
        windows = ", ".join(f"{number(two_g)} N/m (γ ≤ {number(w)})" for w, two_g in d["G_windows"])
        converged = {True: "halving it changes 2G by less than the tolerance",
                     False: "no window met the halving tolerance: the least-changing one is used"}.get(
            d.get("G_window_converged"), "fixed window")
        notes.append(f"2G, the initial slope of σ_dev against γ, over the window used and 2x, 4x it: {windows} "
                     f"({converged}).")
    if d.get("A0_slope") is not None:
        notes.append(f"A0 two ways: the prepared state's tensor value {number(fit['parameters']['A0']['value'])} "
                     f"N/m (used), and the initial slope of σ_v against γ in pure shear {number(d['A0_slope'])} ± "
                     f"{number(d.get('A0_slope_stderr'))} N/m (the paper's reading).")
    return notes


def identification(doc: dict) -> Optional[dict]:
    """The failed identification in words: headline, the error, what to change; None when it succeeded."""
    error = doc.get("fit_error")
    if not error:
        return None
    advice = error.get("advice") or error.get("message", "")
    kept = [name for name, path in (doc.get("validation") or {}).items() if path.get("curves")]
    kept_text = (f"; the simulated curves are kept (the tests and {len(kept)} validation path"
                 f"{'' if len(kept) == 1 else 's'}: {', '.join(kept)}), without model curves" if kept
                 else "; the simulated curves are kept, without model curves")
    return {"headline": "Identification failed: no model parameters" + kept_text + ".",
            "error": f"{error.get('error_type')}: {error.get('message')}",
            "advice": f"What to change: {advice}."}


_ERROR_COLUMNS = ["curve set", "RMS σ_v [% of stress scale]", "RMS σ_dev [% of stress scale]",
                  "RMS ε_v [% of strain scale]", "σ_v in band [%]", "σ_dev in band [%]", "ε_v in band [%]",
                  "stress scale [N/m]"]
_ERROR_NOTE = ("RMS of model − simulated mean over each curve set, relative to the stress scale (the set's mean "
               "simulated σ_v); ε_v relative to the path's largest prescribed strain (biaxial: the model solves "
               "ε_xx to hold σ_xx, as the box does). In band: share of the recorded points where the model lies "
               "within mean ± one standard deviation of the ensemble. The identification tests are fits, the "
               "validation paths predictions.")


def error_table(doc: dict) -> Optional[dict]:
    """Every curve set's error figures as strings (the identification tests,
    then each validation path); a set without figures carries ``problem``."""
    entries = []
    for name, err in (doc.get("prediction_error") or {}).items():
        problem = f"{err.get('error_type')}: {err.get('message')}" if "message" in err else None
        entries.append((name, "fit", None if problem else err, err.get("within_band") or {}, problem))
    for name, path in (doc.get("validation") or {}).items():
        err = path.get("error")
        problem = None
        if err is None:
            why = path.get("model_error") or path
            problem = f"{why.get('error_type')}: {why.get('message')}"
        entries.append((name, "validation", err, path.get("within_band") or {}, problem))
    if not entries:
        return None
    rows = []
    for name, kind, err, band, problem in entries:
        label = name if kind == "fit" else f"{name} (validation)"
        if err is None:
            rows.append({"set": name, "kind": kind, "cells": [label], "problem": problem})
            continue
        cells = [label, percent(err.get("sigma_v")), percent(err.get("sigma_dev")), percent(err.get("eps_v")),
                 percent(band.get("sigma_v")), percent(band.get("sigma_dev")), percent(band.get("eps_v")),
                 number(err.get("stress_scale"))]
        rows.append({"set": name, "kind": kind, "cells": cells, "problem": None})
    return {"columns": list(_ERROR_COLUMNS), "rows": rows, "note": _ERROR_NOTE}


def path_note(path: dict) -> str:
    """The sentence under a validation path's figure."""
    if path.get("model_error"):
        why = path["model_error"]
        return f"No model curves: {why.get('error_type')}: {why.get('message')}"
    err, band = path.get("error") or {}, path.get("within_band") or {}
    text = (f"RMS error σ_v {percent(err.get('sigma_v'))}, σ_dev {percent(err.get('sigma_dev'))} of the stress "
            f"scale {_with_unit(err.get('stress_scale'), 'N/m')}")
    if err.get("eps_v") is not None:
        text += f", ε_v {percent(err['eps_v'])} of the strain scale {number(err.get('strain_scale'))}"
    text += f"; inside the band {percent(band.get('sigma_v'))} (σ_v), {percent(band.get('sigma_dev'))} (σ_dev)"
    if band.get("eps_v") is not None:
        text += f", {percent(band['eps_v'])} (ε_v)"
    return text + "."


def _values(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in (values or [])], dtype=float)


def _tail_mean(values: np.ndarray) -> Optional[float]:
    tail = values[int((1.0 - TAIL) * values.size):]
    tail = tail[np.isfinite(tail)]
    return float(tail.mean()) if tail.size else None


def _change(values: np.ndarray) -> Optional[float]:
    ok = values[np.isfinite(values)]
    return float(ok[-1] - ok[0]) if ok.size >= 2 else None


def diagnosis(doc: dict) -> Optional[dict]:
    """The pure-shear sigma_v diagnosis: its numbers and its sentences, each
    computed from them (friction, sign and size of the simulated and the
    modelled change); None without a pure-shear model."""
    model = (doc.get("model") or {}).get("pure_shear")
    shear = (doc.get("curves") or {}).get("pure_shear")
    if not model or not shear or "dsigma_v_dgamma_sim" not in model:
        return None
    material = (doc.get("config") or {}).get("material") or {}
    mu = float(material.get("mu") or 0.0)
    sv = _values(shear["mean"]["sigma_v"])
    sv0 = float(sv[np.isfinite(sv)][0]) if np.isfinite(sv).any() else None
    numbers = {
        "mu": mu, "sigma_v0": sv0,
        "A_model_tail": _tail_mean(_values(model["A"])),
        "model_change": _change(_values(model["sigma_v"])),
        "sim_change": _change(sv),
        "sim_slope_tail": _tail_mean(_values(model["dsigma_v_dgamma_sim"])),
        "A_c_tail": _tail_mean(_values(model["A_c_sim"])),
    }
    sim, mod = numbers["sim_change"], numbers["model_change"]
    rel = (lambda x: None if x is None or not sv0 else x / sv0)
    numbers["sim_change_relative"], numbers["model_change_relative"] = rel(sim), rel(mod)
    packing = f"frictional packing (μ = {mu:g})" if mu > 0 else "frictionless packing"

    def moves(change, modelled: bool) -> str:
        # "the model raises σ_v by ..." / "σ_v falls by ...": the sign in words
        if change is None:
            return "does not change measurably"
        up, down = ("raises σ_v", "lowers σ_v") if modelled else ("rises", "falls")
        size = f"by {number(abs(change))} N/m"
        if sv0:
            size += f" ({percent(abs(change / sv0))} of the initial {number(sv0)} N/m)"
        return f"{up if change >= 0 else down} {size}"

    sentences = [
        f"In pure shear (ε_v = 0) the model's first row reads d σ_v = A d γ: with A at "
        f"{number(numbers['A_model_tail'])} N/m on the last {int(100 * TAIL)} % of the path, the model "
        f"{moves(mod, True)}.",
        f"In the simulation σ_v {moves(sim, False)}: its measured d σ_v/d γ averages "
        f"{number(numbers['sim_slope_tail'])} N/m on the last {int(100 * TAIL)} %, while the tensor A_c it "
        f"measures there is {number(numbers['A_c_tail'])} N/m.",
    ]
    small = sim is not None and sv0 and abs(sim) < SMALL_CHANGE * abs(sv0)
    agree = (sim is not None and mod is not None and sim * mod > 0 and 0.5 <= abs(sim / mod) <= 2.0)
    if agree:
        sentences.append(f"The model's change has the simulation's sign and is within a factor 2 of it "
                         f"(ratio {number(sim / mod)}): the coupling term A describes this {packing}.")
    else:
        if small:
            behaviour = (f"shows almost no pressure change (less than {percent(SMALL_CHANGE)} of the initial "
                         "σ_v): non-affine rearrangements at constant volume cancel the affine coupling")
        elif sim is not None and sim < 0:
            behaviour = ("loses pressure at constant volume, the response of a packing that would contract if "
                         "it could (contractancy: contacts open and rearrange into a denser, softer network)")
        else:
            behaviour = ("gains pressure at constant volume, the response of a packing that would dilate if "
                         "it could (dilatancy)")
        sign = ("the opposite sign" if sim is not None and mod is not None and sim * mod < 0
                else f"a ratio of {number(sim / mod)}" if sim is not None and mod else "no comparable change")
        sentences.append(f"So the miss ({sign} between simulation and model) is not a fitting error: the model's "
                         "coupling term uses the tensor A, the response of the current packing to a small affine "
                         f"increment, while along the finite path the {packing} {behaviour}.")
    return {"numbers": numbers, "sentences": sentences}


def presentation(doc: dict) -> dict:
    """Everything shown about a result, formatted once (module docstring)."""
    return {
        "identification": identification(doc),
        "parameters": parameter_table(doc),
        "fit_notes": fit_notes(doc),
        "errors": error_table(doc),
        "validation_notes": {name: path_note(path) for name, path in (doc.get("validation") or {}).items()
                             if path.get("curves")},
        "diagnosis": diagnosis(doc),
    }
