"""The self-contained HTML page of a parameter study (``solver.study``).

One job: ``study.json`` (``StudyResult.to_json()``) as one HTML page: for
each identified parameter and prepared-state variable, its value against the
first varied field with error bars (log axes for the pressure-like fields),
one series per value of the second field, with the power-law fit and its
exponent where one was made; then the table of the points.  plotly.js is
inlined, so the page opens without a network.
"""
from __future__ import annotations

import html
import math

import numpy as np

__all__ = ["render_study"]

_UNITS = {"B": "N/m", "G": "N/m", "s_max": "-", "A_max": "N/m", "beta_a": "-", "A0": "N/m",
          "packing_fraction": "-", "coordination": "-", "coordination_nonrattler": "-", "rattler_fraction": "-"}
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


def _num(v) -> float:
    return math.nan if v is None else float(v)


def _fmt(v, digits: int = 4) -> str:
    return "–" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}g}"


def _figure(data: dict):
    # deferred: plotly (about 0.5 s) only when a study page is drawn
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fits = data["fits"]
    names = list(fits)
    cols = 4
    rows = math.ceil(len(names) / cols)
    fig = make_subplots(rows=rows, cols=cols, subplot_titles=[f"{n} [{_UNITS.get(n, '')}]" for n in names],
                        horizontal_spacing=0.06, vertical_spacing=0.12)
    for k, name in enumerate(names):
        row, col = k // cols + 1, k % cols + 1
        entry = fits[name]
        for s, series in enumerate(entry["series"]):
            color = _COLORS[s % len(_COLORS)]
            label = ", ".join(f"{f}={v:g}" for f, v in series["fixed"].items()) or "points"
            x = np.array(series["x"], dtype=float)
            y = np.array([_num(v) for v in series["y"]])
            e = np.array([_num(v) for v in series["yerr"]])
            fig.add_trace(go.Scatter(x=x, y=y, mode="markers+lines", line={"color": color, "width": 1},
                                     error_y={"type": "data", "array": np.nan_to_num(e), "visible": True},
                                     name=label, legendgroup=label, showlegend=k == 0), row=row, col=col)
            law = series.get("power_law")
            if law:
                xs = np.geomspace(x.min(), x.max(), 50)
                ys = law["prefactor"] * xs ** law["exponent"]
                if name == "coordination_nonrattler":
                    ys = ys + 4.0
                fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", line={"color": color, "dash": "dash"},
                                         name=f"{name}: exponent {law['exponent']:.3g} ± "
                                              f"{_fmt(law['exponent_stderr'], 2)}",
                                         showlegend=True), row=row, col=col)
        axis_type = "log" if entry["log_axes"] else "linear"
        fig.update_xaxes(type=axis_type, title_text=entry["against"], row=row, col=col)
        if entry["log_axes"] and name not in ("A0",):
            fig.update_yaxes(type="log", row=row, col=col)
    fig.update_layout(height=330 * rows, template="plotly_white", title="Parameters and state against the varied "
                      "field (error bars: standard errors of the parameters, realization spread of the state)")
    return fig


def _table(data: dict) -> str:
    vary = [axis["field"] for axis in data["config"]["vary"]]
    head = "".join(f"<th>{html.escape(v)}</th>" for v in vary)
    head += "".join(f"<th>{n}</th>" for n in ("B", "G", "s_max", "A_max", "beta_a", "A0", "z_nr", "phi",
                                                  "rattlers", "pure-shear error σ_v / σ_dev", "wall [s]", "reused"))
    rows = []
    for p in data["points"]:
        cells = "".join(f"<td>{_fmt(p['values'][v])}</td>" for v in vary)
        for name in ("B", "G", "s_max", "A_max", "beta_a", "A0"):
            est = p["parameters"].get(name) or {}
            cells += f"<td>{_fmt(est.get('value'))} ± {_fmt(est.get('stderr'), 2)}</td>"
        st = p["state"]
        shear = p["errors"].get("pure_shear") or {}
        cells += (f"<td>{_fmt(st.get('coordination_nonrattler'))}</td><td>{_fmt(st.get('packing_fraction'))}</td>"
                  f"<td>{_fmt(st.get('rattler_fraction'), 3)}</td>"
                  f"<td>{_fmt(shear.get('sigma_v'), 3)} / {_fmt(shear.get('sigma_dev'), 3)}</td>"
                  f"<td>{_fmt(p['wall_seconds'], 3)}</td><td>{'yes' if p['reused'] else 'no'}</td>")
        if p.get("fit_error"):
            cells += f"<td class='error'>{html.escape(str(p['fit_error'].get('message')))}</td>"
        rows.append(f"<tr>{cells}</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def _fit_table(data: dict) -> str:
    rows = []
    for name, entry in data["fits"].items():
        for series in entry["series"]:
            law = series.get("power_law")
            if law:
                fixed = ", ".join(f"{f}={v:g}" for f, v in series["fixed"].items())
                rows.append(f"<tr><td>{html.escape(law.get('of', name))}</td><td>{html.escape(fixed)}</td>"
                            f"<td>{law['exponent']:.4g}</td><td>{_fmt(law['exponent_stderr'], 3)}</td>"
                            f"<td>{law['n_points']}</td></tr>")
    if not rows:
        return ("<p>No power-law fits: the first varied field is not pressure-like (power laws are fitted "
                "against p0 and material.k only).</p>")
    return ("<table><thead><tr><th>quantity</th><th>fixed</th><th>exponent a (y = c x^a)</th><th>std. error</th>"
            "<th>points</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>")


def render_study(data: dict) -> str:
    """The study page for ``StudyResult.to_json()`` (one HTML string)."""
    from plotly.offline import get_plotlyjs  # deferred: plotly, as in _figure

    fig = _figure(data)
    div = fig.to_html(full_html=False, include_plotlyjs=False, div_id="study-figure",
                      config={"displaylogo": False, "responsive": True})
    prov = data.get("provenance") or {}
    title = "biaxdem parameter study"
    return "\n".join([
        "<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>", f"<title>{title}</title>",
        "<style>body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1300px;color:#222}"
        "table{border-collapse:collapse;margin:.5em 0 1em}th,td{border:1px solid #ccc;padding:.2em .5em;"
        "font-size:.9em}th{background:#f2f2f2}.error{color:#a00}</style>",
        f"<script type='text/javascript'>{get_plotlyjs()}</script>", "</head><body>",
        f"<h1>{title}</h1>",
        f"<p>{prov.get('points')} points ({prov.get('reused_points')} reused from earlier runs), "
        f"{prov.get('realizations_run')} realizations run in one pool "
        f"({html.escape(str(prov.get('executor')))}), {_fmt(prov.get('wall_seconds'), 4)} s wall.</p>",
        "<h2>Power laws</h2>", _fit_table(data), div, "<h2>Points</h2>", _table(data),
        "</body></html>"])
