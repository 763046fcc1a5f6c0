"""The self-contained HTML report of an identification experiment.

One job: turn the plain results dictionary (``results.json`` as written by
``solver.experiment``, or ``ExperimentResult.to_json()``) into one HTML page
with the equivalents of the paper's figures and the parameter table.
plotly.js is inlined from the installed plotly package
(``plotly.offline.get_plotlyjs()``): the page loads nothing from the network.

Figures (compression positive, docs/physics.md section 5):

1. isotropic compression: sigma_v and sigma_dev against eps_v;
2. pure shear: sigma_v and sigma_dev against gamma;
3. small-strain zoom with the initial slopes: sigma_v0 + 2B eps_v
   (isotropic) and sigma_dev0 + 2G gamma (pure shear);
4. A/(2B) against gamma with the eq. 21 fit;
5. the identified model integrated along the simulated strain paths, over the
   simulated stresses (the paper's final figure);
6. the diagnosis of the pure-shear sigma_v prediction, and one figure per
   validation path with the error table of all curve sets
   (``solver.report_validation``).

Each simulated curve is drawn as one realization, the mean and the band
mean +/- one standard deviation.
"""
from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Optional

import numpy as np

from .config import Material
from .jsonio import write_text_atomic
from .report_models import ranking_section
from .report_validation import diagnosis_figure, diagnosis_text, error_table, validation_figures

__all__ = ["render_report", "write_report"]

_COLORS = {"sigma_v": "#1f77b4", "sigma_dev": "#d62728", "A_over_2B": "#2ca02c", "model": "#000000"}
_BANDS = {"sigma_v": "rgba(31,119,180,0.18)", "sigma_dev": "rgba(214,39,40,0.18)",
          "A_over_2B": "rgba(44,160,44,0.18)"}
_LABELS = {"sigma_v": "σ_v", "sigma_dev": "σ_dev", "A_over_2B": "A/(2B)", "eps_v": "ε_v", "gamma": "γ"}
_MEANING = {
    "B": "bulk modulus: d σ_v = 2B d ε_v (isotropic compression)",
    "G": "shear modulus: initial d σ_dev = 2G d γ (pure shear)",
    "s_max": "largest stress ratio σ_dev/σ_v (critical state)",
    "A_max": "saturated anisotropy (eq. 21)",
    "beta_a": "anisotropy growth rate per unit |γ| (eq. 21)",
    "A0": "anisotropy of the prepared state",
}


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _band_traces(go, x, mean, std, single, curve: str, show_legend: bool = True, prefix: str = ""):
    """Band mean +/- std, mean line and single realization of one curve."""
    label = prefix + _LABELS.get(curve, curve)
    upper, lower = mean + std, mean - std
    return [
        go.Scatter(x=np.concatenate([x, x[::-1]]), y=np.concatenate([upper, lower[::-1]]), fill="toself",
                   fillcolor=_BANDS.get(curve, "rgba(0,0,0,0.15)"), line={"width": 0}, hoverinfo="skip",
                   name=f"{label} mean ± std", legendgroup=label, showlegend=show_legend),
        go.Scatter(x=x, y=mean, mode="lines", line={"color": _COLORS.get(curve), "width": 2},
                   name=f"{label} mean", legendgroup=label, showlegend=show_legend),
        go.Scatter(x=x, y=single, mode="lines", line={"color": _COLORS.get(curve), "width": 1, "dash": "dot"},
                   name=f"{label} one realization", legendgroup=label, showlegend=show_legend),
    ]


def _curve(test_curves: dict, curve: str):
    return (_arr(test_curves["mean"][curve]), _arr(test_curves["std"][curve]), _arr(test_curves["single"][curve]))


def _stress_figure(go, make_subplots, test_curves: dict, title: str):
    strain_name = test_curves["strain_name"]
    x = _arr(test_curves["strain"])
    fig = make_subplots(rows=1, cols=2, subplot_titles=("σ_v", "σ_dev"), horizontal_spacing=0.1)
    for col, curve in ((1, "sigma_v"), (2, "sigma_dev")):
        for trace in _band_traces(go, x, *_curve(test_curves, curve), curve):
            fig.add_trace(trace, row=1, col=col)
        fig.update_xaxes(title_text=_LABELS[strain_name], row=1, col=col)
        fig.update_yaxes(title_text="stress [N/m]", row=1, col=col)
    fig.update_layout(title=f"{title} ({test_curves['n_ok']} realizations)", height=430)
    return fig


def _zoom_figure(go, make_subplots, curves: dict, fit: Optional[dict], fit_options: dict):
    panels = []
    if curves.get("isotropic"):
        panels.append(("isotropic", "sigma_v", "B", "isotropic: σ_v vs ε_v, slope 2B"))
    if curves.get("pure_shear"):
        panels.append(("pure_shear", "sigma_dev", "G", "pure shear: σ_dev vs γ, slope 2G"))
    fig = make_subplots(rows=1, cols=max(1, len(panels)), subplot_titles=[p[3] for p in panels],
                        horizontal_spacing=0.1)
    for col, (test, curve, modulus, _) in enumerate(panels, start=1):
        c = curves[test]
        x = _arr(c["strain"])
        x0 = x[0]
        span = x[-1] - x0
        window = span * 0.2
        if test == "pure_shear":
            used = ((fit or {}).get("diagnostics") or {}).get("G_window") or fit_options.get("shear_initial_window", 0.005)
            window = min(span, max(5.0 * float(used), 0.02 * span))
        keep = (x - x0) <= window
        mean, std, single = (v[keep] for v in _curve(c, curve))
        for trace in _band_traces(go, x[keep], mean, std, single, curve, show_legend=True):
            fig.add_trace(trace, row=1, col=col)
        if fit is not None and fit["parameters"][modulus]["value"] is not None:
            slope = 2.0 * fit["parameters"][modulus]["value"]
            xs = np.array([x0, x0 + window])
            fig.add_trace(go.Scatter(x=xs, y=mean[0] + slope * (xs - x0), mode="lines",
                                     line={"color": _COLORS["model"], "dash": "dash"},
                                     name=f"initial slope 2{modulus} = {slope:.4g} N/m"), row=1, col=col)
            if modulus == "G":
                # the secants of the chosen window and of 2x and 4x it: the curvature in plain sight
                for k, (w, two_G) in enumerate(fit.get("diagnostics", {}).get("G_windows") or []):
                    if w is None or two_G is None:
                        continue
                    xs = np.array([x0, x0 + w])
                    fig.add_trace(go.Scatter(x=xs, y=mean[0] + two_G * (xs - x0), mode="lines+markers",
                                             line={"color": "#777", "width": 1, "dash": ("solid", "dot", "dash")[k % 3]},
                                             name=f"2G over γ ≤ {w:.3g}: {two_G:.4g} N/m"), row=1, col=col)
        fig.update_xaxes(title_text=_LABELS[c["strain_name"]], row=1, col=col)
        fig.update_yaxes(title_text="stress [N/m]", row=1, col=col)
    fig.update_layout(title="Small strains and the initial slopes", height=430)
    return fig


def _anisotropy_figure(go, shear: dict, model: Optional[dict], fit: Optional[dict]):
    x = _arr(shear["strain"])
    fig = go.Figure(_band_traces(go, x, *_curve(shear, "A_over_2B"), "A_over_2B"))
    if model is not None and model.get("pure_shear") and "A_over_2B_fit" in model["pure_shear"]:
        fig.add_trace(go.Scatter(x=x, y=_arr(model["pure_shear"]["A_over_2B_fit"]), mode="lines",
                                 line={"color": _COLORS["model"], "dash": "dash", "width": 2},
                                 name="eq. 21 fit"))
    diag = (fit or {}).get("diagnostics") or {}
    beta = ((fit or {}).get("parameters") or {}).get("beta_a", {}).get("value")
    if diag.get("a_max") is not None and beta is not None:
        a_max, a0 = diag["a_max"], diag.get("a0") or 0.0
        g = x - x[0]
        # the paper's construction: the initial slope beta_a (A_max - A0)/(2B) and the saturation level
        reach = g <= (1.0 / beta if beta > 0 else 0.0)   # where the line meets the saturation level
        fig.add_trace(go.Scatter(x=x[reach], y=a0 + beta * (a_max - a0) * g[reach], mode="lines",
                                 line={"color": "#555", "dash": "dot"},
                                 name=f"initial slope β_a A_max/(2B) = {beta * (a_max - a0):.4g}"))
        fig.add_trace(go.Scatter(x=[x[0], x[-1]], y=[a_max, a_max], mode="lines", line={"color": "#555", "dash": "dash"},
                                 name=f"saturation A_max/(2B) = {a_max:.4g}"))
    fig.update_layout(title="Anisotropy A/(2B) = (C1111 − C2222)/(C1111 + C2222 + 2 C1122) in pure shear",
                      xaxis_title="γ", yaxis_title="A/(2B) [-]", height=430)
    return fig


def _model_figure(go, make_subplots, curves: dict, model: dict):
    """Model against simulation, sigma_v and sigma_dev on panels of their
    own (as the page draws them): on one axis the smaller sigma_dev would be
    flattened by the scale of sigma_v."""
    tests = [t for t in ("pure_shear", "isotropic") if curves.get(t) and model.get(t)]
    titles = {"pure_shear": "pure shear", "isotropic": "isotropic compression"}
    fig = make_subplots(rows=max(1, len(tests)), cols=2, horizontal_spacing=0.1, vertical_spacing=0.18,
                        subplot_titles=[f"{titles[t]}: {_LABELS[c]}" for t in tests for c in ("sigma_v", "sigma_dev")])
    for row, test in enumerate(tests, start=1):
        c = curves[test]
        x = _arr(c["strain"])
        for col, curve in enumerate(("sigma_v", "sigma_dev"), start=1):
            first = row == 1 and col == 1
            for trace in _band_traces(go, x, *_curve(c, curve), curve, show_legend=row == 1):
                fig.add_trace(trace, row=row, col=col)
            fig.add_trace(go.Scatter(x=x, y=_arr(model[test][curve]), mode="lines",
                                     line={"color": _COLORS["model"], "width": 2, "dash": "dash"},
                                     name="model", legendgroup="model", showlegend=first), row=row, col=col)
            fig.update_xaxes(title_text=_LABELS[c["strain_name"]], row=row, col=col)
            fig.update_yaxes(title_text=f"{_LABELS[curve]} [N/m]", row=row, col=col)
    fig.update_layout(title="Model with the identified parameters vs simulation", height=380 * max(1, len(tests)))
    return fig


def _parameter_table(results: dict) -> str:
    # the strings of solver.present, which the page shows too
    from .present import fit_notes, identification, parameter_table

    failed = identification(results)
    if failed is not None:
        return (f"<div class='failed'><p><strong>{html.escape(failed['headline'])}</strong></p>"
                f"<p>{html.escape(failed['error'])}</p><p><strong>{html.escape(failed['advice'])}</strong></p></div>")
    table = parameter_table(results, results.get("parameter_units"))
    if table is None:
        return "<p>No identification in this experiment.</p>"
    head = "".join(f"<th>{html.escape(c)}</th>" for c in table["columns"] + ["meaning"])
    rows = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row)
                   + f"<td>{html.escape(_MEANING.get(row[0], ''))}</td></tr>" for row in table["rows"])
    notes = " ".join(html.escape(n) for n in fit_notes(results))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table><p class='note'>{notes}</p>"


def _failure_table(results: dict) -> str:
    failures = results.get("failures") or []
    if not failures:
        return "<p>All realizations finished.</p>"
    rows = "".join(
        f"<tr><td>{f['index']}</td><td>{f['seed']}</td><td>{html.escape(f['test'])}</td>"
        f"<td>{html.escape(f['stage'])}</td><td>{html.escape(f['error_type'])}</td>"
        f"<td>{html.escape(f['message'])}</td></tr>" for f in failures)
    return ("<p class='error'>Failed realizations (statistics use the others):</p><table><thead><tr>"
            "<th>realization</th><th>seed</th><th>test</th><th>stage</th><th>error</th><th>message</th></tr>"
            "</thead><tbody>" + rows + "</tbody></table>")


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; font-size: 0.92em; }
th { background: #f2f2f2; }
.error { color: #a00; } .note { color: #555; font-size: 0.9em; }
.failed { border: 2px solid #a00; background: #fff3f3; padding: 0.4em 1em; color: #700; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
td.cal { background: #eef3fb; } td.bad { color: #a00; }
"""


def render_report(results: dict) -> str:
    """The report page for a results dictionary (see the module docstring).

    Parameters
    ----------
    results : dict
        ``ExperimentResult.to_json()`` or the content of results.json.

    Returns
    -------
    str
        one self-contained HTML document (plotly.js inline, no external
        scripts, styles or fonts).
    """
    # deferred: plotly (about 0.5 s) only when a report is drawn
    import plotly.graph_objects as go
    from plotly.offline import get_plotlyjs
    from plotly.subplots import make_subplots

    curves = results.get("curves") or {}
    fit = results.get("fit")
    model = results.get("model")
    fit_options = (fit or {}).get("options") or (results.get("config") or {}).get("fit") or {}
    figures = []
    if curves.get("isotropic"):
        figures.append(("Isotropic compression", _stress_figure(go, make_subplots, curves["isotropic"],
                                                                "Isotropic compression")))
    if curves.get("pure_shear"):
        figures.append(("Pure shear", _stress_figure(go, make_subplots, curves["pure_shear"], "Pure shear")))
    if curves.get("isotropic") or curves.get("pure_shear"):
        figures.append(("Initial slopes", _zoom_figure(go, make_subplots, curves, fit, fit_options)))
    if curves.get("pure_shear"):
        figures.append(("Anisotropy", _anisotropy_figure(go, curves["pure_shear"], model, fit)))
    if model:
        figures.append(("Model vs simulation", _model_figure(go, make_subplots, curves, model)))
        diagnosis = diagnosis_figure(go, results)
        if diagnosis is not None:
            figures.append(("Diagnosis: σ_v in pure shear", diagnosis, diagnosis_text(results)))
    figures.extend(validation_figures(go, make_subplots, results, _band_traces))

    blocks = []
    for k, (heading, fig, *note) in enumerate(figures):
        fig.update_layout(template="plotly_white", margin={"t": 70, "l": 60, "r": 20, "b": 50})
        div = fig.to_html(full_html=False, include_plotlyjs=False, div_id=f"figure-{k}",
                          config={"displaylogo": False, "responsive": True})
        blocks.append(f"<h2>{html.escape(heading)}</h2>{div}" + (f"<div class='note'>{note[0]}</div>" if note else ""))

    config = results.get("config") or {}
    provenance = results.get("provenance") or {}
    summary = {
        "n_particles": config.get("n_particles"), "seed": config.get("seed"), "p0 [N/m]": config.get("p0"),
        "isotropic": config.get("isotropic"), "pure_shear": config.get("pure_shear"),
        "biaxdem_version": provenance.get("biaxdem_version"), "executor": provenance.get("executor"),
        "wall_seconds": provenance.get("wall_seconds"),
    }
    summary["friction"] = _friction(config)
    title = "biaxdem: parameters of the Magnanimo-Luding model from DEM ensembles"
    return "\n".join([
        "<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>",
        f"<script type='text/javascript'>{get_plotlyjs()}</script>", "</head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>2D periodic biaxial box, {html.escape(_friction_sentence(config))}; compression positive; "
        "stresses and moduli in N/m. "
        "Curves: one realization (dotted), the ensemble mean (solid) and mean ± one standard deviation "
        "(band).</p>",
        "<h2>Identified parameters</h2>", _parameter_table(results), error_table(results),
        ranking_section(results),
        *blocks,
        "<h2>Realizations</h2>", _failure_table(results),
        "<h2>Run</h2>", f"<pre>{html.escape(json.dumps(summary, indent=1))}</pre>",
        "</body></html>",
    ])


def _friction(config: dict) -> dict:
    """The friction of the experiment's tests and preparation (resolved defaults)."""
    material = Material(**(config.get("material") or {}))
    prepare_mu = config.get("prepare_mu")
    out = {"mu": material.mu, "prepare_mu": material.mu if prepare_mu is None else prepare_mu}
    if material.frictional or out["prepare_mu"] > 0:
        out.update({"k_t [N/m]": material.k_tangential, "gamma_t [N s/m]": material.gamma_tangential,
                    "gamma_r [N s/m]": material.gamma_rotational})
    return out


def _friction_sentence(config: dict) -> str:
    f = _friction(config)
    if f["mu"] == 0 and f["prepare_mu"] == 0:
        return "frictionless disks (mu = 0)"
    text = (f"frictional disks: Coulomb mu = {f['mu']:g}, tangential spring k_t = {f['k_t [N/m]']:.4g} N/m, "
            f"tangential damping gamma_t = {f['gamma_t [N s/m]']:.4g} N s/m, rotational damping "
            f"gamma_r = {f['gamma_r [N s/m]']:.4g} N s/m")
    if f["prepare_mu"] != f["mu"]:
        text += f"; packings prepared with mu = {f['prepare_mu']:g}"
    return text


def write_report(results: dict, path) -> Path:
    """Write ``render_report(results)`` to ``path`` (UTF-8) and return the path."""
    return write_text_atomic(path, render_report(results))
