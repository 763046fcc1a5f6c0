"""The report's prediction sections: does the identified model predict?

One job: the parts of the HTML report (``solver.report``) that compare the
identified model with the simulation beyond the identification itself:

* the error table of every curve set: the two identification tests and each
  validation path (RMS error relative to the stress scale, fraction of the
  path inside mean +/- std);
* one figure per validation path (simulation band, mean, single realization
  and the selected model variant under the same control, with every other
  variant's curve beside it), for ``biaxial`` also sigma_yy and eps_v
  against eps_yy;
* the diagnosis of the pure-shear sigma_v prediction: the measured
  d sigma_v/d gamma along the shear beside the tensor A the model uses.
"""
from __future__ import annotations

import html
import math

import numpy as np

from .report_models import variant_traces

__all__ = ["error_table", "validation_figures", "diagnosis_figure", "diagnosis_text"]

_LABELS = {"sigma_v": "σ_v", "sigma_dev": "σ_dev", "sigma_xx": "σ_xx", "sigma_yy": "σ_yy", "eps_v": "ε_v",
           "gamma": "γ", "eps_yy": "ε_yy", "eps_xx": "ε_xx", "path_strain": "path strain ∫|dε|"}


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}g}"


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.0f}%"


def error_table(results: dict) -> str:
    """All curve sets: RMS(model - mean)/stress scale of sigma_v, sigma_dev
    (and eps_v/strain scale where an axis is stress-controlled) and the
    within-band fractions."""
    rows = []
    entries = [(name, err, err.get("within_band") or {}) for name, err in (results.get("prediction_error")
                                                                          or {}).items()]
    for name, path in (results.get("validation") or {}).items():
        if path.get("error") is not None:
            entries.append((name, path["error"], path.get("within_band") or {}))
        else:
            problem = path.get("model_error") or path
            entries.append((name, {"message": f"{problem.get('error_type')}: {problem.get('message')}"}, {}))
    for name, err, band in entries:
        label = html.escape(name) + ("" if name in ("isotropic", "pure_shear") else " (validation)")
        if "message" in err:
            rows.append(f"<tr><td>{label}</td><td colspan='6'>{html.escape(str(err['message']))}</td></tr>")
            continue
        rows.append(
            f"<tr><td>{label}</td><td>{_fmt(err.get('sigma_v'))}</td><td>{_fmt(err.get('sigma_dev'))}</td>"
            f"<td>{_fmt(err.get('eps_v'))}</td><td>{_pct(band.get('sigma_v'))}</td>"
            f"<td>{_pct(band.get('sigma_dev'))}</td><td>{_fmt(err.get('stress_scale'), 4)}</td></tr>")
    if not rows:
        return ""
    return ("<h2>Model prediction error</h2><p>RMS of model − simulated mean over each path, relative to the "
            "stress scale (the path's mean simulated σ_v); ε_v relative to the path's largest prescribed "
            "strain (biaxial: the model solves ε_xx to hold σ_xx, as the box does). <i>Inside band</i>: "
            "fraction of the recorded points where the model lies within mean ± one standard deviation of "
            "the ensemble. The identification tests are fits, the validation paths predictions.</p>"
            "<table><thead><tr><th>curve set</th><th>σ_v</th><th>σ_dev</th><th>ε_v</th><th>σ_v inside band</th>"
            "<th>σ_dev inside band</th><th>stress scale [N/m]</th></tr></thead><tbody>" + "".join(rows)
            + "</tbody></table>")


def _panel(go, fig, x, curves: dict, model, curve: str, row: int, col: int, band_traces, legend: bool,
           others=()):
    mean, std, single = (_arr(curves[key][curve]) for key in ("mean", "std", "single"))
    for trace in band_traces(go, x, mean, std, single, curve, show_legend=legend):
        fig.add_trace(trace, row=row, col=col)
    for trace in others:
        fig.add_trace(trace, row=row, col=col)
    if model is not None and model.get(curve) is not None:
        fig.add_trace(go.Scatter(x=x, y=_arr(model[curve]), mode="lines", line={"color": "#000", "width": 2},
                                 name="model", legendgroup="model", showlegend=legend), row=row, col=col)


def validation_figures(go, make_subplots, results: dict, band_traces) -> list:
    """(heading, figure, note) per validation path."""
    out = []
    for name, path in (results.get("validation") or {}).items():
        curves = path.get("curves")
        if not curves:
            continue
        model = path.get("model")
        x = _arr(curves["strain"])
        xlabel = _LABELS.get(curves["strain_name"], curves["strain_name"])
        panels = ["sigma_v", "sigma_dev"] + (["sigma_yy", "eps_v"] if name == "biaxial" else [])
        fig = make_subplots(rows=1, cols=len(panels), subplot_titles=[_LABELS[p] for p in panels],
                            horizontal_spacing=0.07)
        for col, curve in enumerate(panels, start=1):
            # every other model variant's curve beside the selected one (black)
            others = variant_traces(go, results, name, curve, x, legend=col == 1)
            _panel(go, fig, x, curves, model, curve, 1, col, band_traces, legend=col == 1, others=others)
            fig.update_xaxes(title_text=xlabel, row=1, col=col)
            fig.update_yaxes(title_text="[-]" if curve == "eps_v" else "stress [N/m]", row=1, col=col)
        fig.update_layout(title=f"Validation path {name} ({curves['n_ok']} realizations)", height=430)
        err, band = path.get("error") or {}, path.get("within_band") or {}
        note = (f"RMS error σ_v {_fmt(err.get('sigma_v'))}, σ_dev {_fmt(err.get('sigma_dev'))} of the stress "
                f"scale; inside the band {_pct(band.get('sigma_v'))} (σ_v), {_pct(band.get('sigma_dev'))} "
                "(σ_dev).")
        if path.get("model_error"):
            note = f"The model could not be integrated: {html.escape(path['model_error']['message'])}"
        out.append((f"Validation: {name}", fig, note))
    return out


def diagnosis_figure(go, results: dict):
    """Measured d sigma_v/d gamma along the pure shear beside the model's A
    and the tensor A_c; None without a pure-shear model."""
    model = (results.get("model") or {}).get("pure_shear")
    shear = (results.get("curves") or {}).get("pure_shear")
    if not model or not shear or "dsigma_v_dgamma_sim" not in model:
        return None
    x = _arr(shear["strain"])
    fig = go.Figure([
        go.Scatter(x=x, y=_arr(model["dsigma_v_dgamma_sim"]), mode="lines", line={"color": "#1f77b4", "width": 2},
                   name="simulation: d σ_v / d γ (mean curve)"),
        go.Scatter(x=x, y=_arr(model["A_c_sim"]), mode="lines", line={"color": "#2ca02c", "width": 2},
                   name="simulation: tensor A_c = (C1111 − C2222)/2"),
        go.Scatter(x=x, y=_arr(model["A"]), mode="lines", line={"color": "#000", "width": 2, "dash": "dash"},
                   name="model: A (eq. 21), = d σ_v / d γ of the model"),
    ])
    fig.update_layout(title="Why the pure-shear σ_v prediction misses: d σ_v = A d γ at constant volume",
                      xaxis_title="γ", yaxis_title="[N/m]", height=430)
    return fig


def diagnosis_text(results: dict) -> str:
    """The numbers behind ``diagnosis_figure``, in words."""
    model = (results.get("model") or {}).get("pure_shear")
    shear = (results.get("curves") or {}).get("pure_shear")
    if not model or not shear or "dsigma_v_dgamma_sim" not in model:
        return ""
    slope = _arr(model["dsigma_v_dgamma_sim"])
    A_model, A_c = _arr(model["A"]), _arr(model["A_c_sim"])
    last = slice(int(0.7 * slope.size), None)
    sv = _arr(shear["mean"]["sigma_v"])
    return (f"<p>In pure shear (ε_v = 0) the model's first row reads d σ_v = A d γ: with A growing to "
            f"{_fmt(float(np.nanmean(A_model[last])), 3)} N/m on the last 30 % of the path, the model raises σ_v "
            f"by {_fmt(float(_arr(model['sigma_v'])[-1] - _arr(model['sigma_v'])[0]), 3)} N/m. The simulation's "
            f"σ_v changes by {_fmt(float(sv[-1] - sv[0]), 3)} N/m: its measured d σ_v/d γ averages "
            f"{_fmt(float(np.nanmean(slope[last])), 3)} N/m there, while the tensor A_c it measures is "
            f"{_fmt(float(np.nanmean(A_c[last])), 3)} N/m. So the miss is not a fitting error: the model's "
            "coupling term uses the tensor A, which is the response to a small affine increment of the current "
            "packing, while along the finite path the frictionless packing shows almost no pressure change. A "
            "likely reason is non-affine relaxation (contacts opening and rearranging) at constant volume, which "
            "frictional packings, which want to dilate, resist.</p>")
