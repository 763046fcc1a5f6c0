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

import numpy as np

from .report_models import variant_traces

__all__ = ["error_table", "validation_figures", "diagnosis_figure", "diagnosis_text"]

_LABELS = {"sigma_v": "σ_v", "sigma_dev": "σ_dev", "sigma_xx": "σ_xx", "sigma_yy": "σ_yy", "eps_v": "ε_v",
           "gamma": "γ", "eps_yy": "ε_yy", "eps_xx": "ε_xx", "path_strain": "path strain ∫|dε|"}


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def error_table(results: dict) -> str:
    """All curve sets: RMS(model - mean)/stress scale of sigma_v, sigma_dev
    (and eps_v/strain scale where an axis is stress-controlled) and the
    within-band fractions, as ``solver.present.error_table`` formats them
    for the page too."""
    from .present import error_table as table_of

    table = table_of(results)
    if table is None:
        return ""
    head = "".join(f"<th>{html.escape(c)}</th>" for c in table["columns"])
    rows = []
    for row in table["rows"]:
        if row["problem"]:
            rows.append(f"<tr><td>{html.escape(row['cells'][0])}</td><td colspan='{len(table['columns']) - 1}' "
                        f"class='error'>{html.escape(row['problem'])}</td></tr>")
        else:
            rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row["cells"]) + "</tr>")
    return (f"<h2>Model prediction error</h2><p>{html.escape(table['note'])}</p>"
            f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>")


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
    """(heading, figure, note) per validation path (the note as the page shows it)."""
    from .present import path_note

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
        note = html.escape(path_note(path))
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
    fig.update_layout(title="The pure-shear σ_v prediction, d σ_v = A d γ at constant volume, against the "
                            "simulation", xaxis_title="γ", yaxis_title="[N/m]", height=430)
    return fig


def diagnosis_text(results: dict) -> str:
    """The numbers behind ``diagnosis_figure``, in the words of
    ``solver.present.diagnosis`` (the page shows the same sentences)."""
    from .present import diagnosis

    found = diagnosis(results)
    if found is None:
        return ""
    return "<p>" + " ".join(html.escape(sentence) for sentence in found["sentences"]) + "</p>"
