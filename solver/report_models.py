"""The report's model-variant section: which variant predicts, and where all miss.

One job: from the ``models`` part of results.json (``solver.fit_variants``),
the HTML of

* the ranking table: variants x curve sets, RMS error of sigma_v and
  sigma_dev relative to the stress scale and the fraction inside the band,
  calibrated curve sets marked and summarised apart from the predicted ones,
  and the eps_v of every stress-controlled path relative to its simulated
  change, with the sign of the model's against the simulation's;
* each variant's parameters (its own with bootstrap standard errors) and its
  equations in plain text;
* the remaining misses, named with numbers computed from the curves: where
  the best variant leaves the band, the pressure change right after the
  first reversal of a shear path, and the pressure's drift over a cyclic
  path.

``variant_traces`` gives the other variants' curves for the validation
figures (``solver.report_validation``).
"""
from __future__ import annotations

import html
import math

import numpy as np

__all__ = ["ranking_section", "ranking_text", "variant_traces", "best_variant", "misses"]

_LABELS = {"sigma_v": "σ_v", "sigma_dev": "σ_dev", "eps_v": "ε_v", "gamma": "γ", "eps_yy": "ε_yy",
           "eps_xx": "ε_xx", "path_strain": "path strain", "sigma_yy": "σ_yy", "sigma_xx": "σ_xx"}
#: line style per variant in the validation figures (the selected one is black)
VARIANT_STYLES = {"paper": ("#d62728", "dot"), "elastic_coupling": ("#9467bd", "dash"),
                  "reversal_memory": ("#8c564b", "dashdot"), "dilatancy": ("#e377c2", "longdash")}


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}g}"


def _pct(x, digits: int = 2) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{100 * x:.{digits}g}%"


def _arr(values) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def best_variant(models: dict):
    """The variant with the smallest mean of the sigma_v and sigma_dev RMS
    errors over the predicted curve sets (None without any)."""
    scores = {}
    for name, entry in (models.get("variants") or {}).items():
        summary = (entry.get("summary") or {}).get("predicted") or {}
        if summary.get("sigma_v") is not None:
            scores[name] = 0.5 * (summary["sigma_v"] + summary["sigma_dev"])
    return min(scores, key=scores.get) if scores else None


def _cell(err: dict) -> str:
    if not err:
        return "<td>–</td>"
    if "sigma_v" not in err:
        title, kind = html.escape(str(err.get("message"))), html.escape(str(err.get("error_type")))
        return f"<td class='bad' title='{title}'>{kind}</td>"
    sv, sd = err["sigma_v"], err["sigma_dev"]
    text = (f"{_pct(sv['rms'])} / {_pct(sd['rms'])}<br><small>in band {_pct(sv['within_band'], 2)} / "
            f"{_pct(sd['within_band'], 2)}</small>")
    return f"<td{' class=cal' if err.get('calibrated') else ''}>{text}</td>"


def _eps_cell(err: dict) -> str:
    """eps_v of a stress-controlled path: RMS relative to the simulated change,
    the end values and whether their signs agree."""
    ev = (err or {}).get("eps_v")
    if not ev:
        return "<td>–</td>"
    mark = "✓ same sign" if ev["sign_agrees"] else "<b>✗ wrong sign</b>"
    return (f"<td{' class=cal' if err.get('calibrated') else ''}>{_pct(ev['rms'])} of its change<br><small>end "
            f"{_fmt(ev['end_model'])} vs {_fmt(ev['end_sim'])} {mark}</small></td>")


def _parameters(entry: dict) -> str:
    parts = []
    bound = set((entry.get("calibration") or {}).get("at_bound") or [])
    for name, p in (entry.get("parameters") or {}).items():
        if p.get("source") == "calibrated":
            parts.append(f"{name} = {_fmt(p['value'], 4)} ± {_fmt(p['stderr'], 2)} (calibrated"
                         + (", at its bound: the curves do not determine it" if name in bound else "") + ")")
    return "; ".join(parts) or "shared parameters only"


def ranking_section(results: dict) -> str:
    """The ranking table, the variants' parameters and equations, and the misses."""
    models = results.get("models")
    if not models or not models.get("variants"):
        return ""
    sets = models.get("curve_sets") or []
    calibrated = set(models.get("calibrate_on") or [])
    # stress-controlled sets get a second column: eps_v, which they predict
    volumetric = [name for name in sets if any("eps_v" in (entry.get("errors") or {}).get(name, {})
                                               for entry in models["variants"].values())]
    head = "".join(f"<th>{html.escape(name)}{' (calibrated)' if name in calibrated else ''}</th>"
                   + (f"<th>{html.escape(name)} ε_v</th>" if name in volumetric else "") for name in sets)
    rows = []
    best = best_variant(models)
    for name, entry in models["variants"].items():
        label = html.escape(name) + (" (selected)" if name == models.get("selected") else "") + (
            " (best)" if name == best else "")
        if "error" in entry:
            rows.append(f"<tr><td>{label}</td><td colspan='{len(sets) + len(volumetric) + 2}' class='bad'>"
                        f"{html.escape(entry['error']['message'])}</td></tr>")
            continue
        cells = "".join(_cell(entry["errors"].get(s)) + (_eps_cell(entry["errors"].get(s)) if s in volumetric else "")
                        for s in sets)
        summary = entry.get("summary") or {}
        pred, cal = summary.get("predicted") or {}, summary.get("calibrated") or {}
        rows.append(f"<tr><td>{label}</td>{cells}<td>{_pct(pred.get('sigma_v'))} / {_pct(pred.get('sigma_dev'))}"
                    f" ({pred.get('n_curve_sets', 0)})</td><td>{_pct(cal.get('sigma_v'))} / "
                    f"{_pct(cal.get('sigma_dev'))} ({cal.get('n_curve_sets', 0)})</td></tr>")
    table = ("<table class='ranking'><thead><tr><th>variant</th>" + head
             + "<th>mean over predicted sets</th><th>mean over calibrated sets</th></tr></thead><tbody>"
             + "".join(rows) + "</tbody></table>")
    laws = "".join(f"<li><b>{html.escape(name)}</b>: <code>{html.escape(entry['equations'])}</code>; "
                   f"{html.escape(_parameters(entry))}</li>" for name, entry in models["variants"].items())
    missed = misses(results)
    return ("<h2>Model variants: ranking on every curve set</h2>"
            "<p>Each variant shares B, G, s_max, A_max and beta_a of the identification; its own parameters "
            "are calibrated by least squares of its integrated prediction on the calibrated curve sets "
            f"({html.escape(', '.join(models.get('calibrate_on') or []))}; curves "
            f"{html.escape(', '.join(models.get('calibrate_curves') or []))}), with standard errors from the "
            "same bootstrap over realizations. Every variant but paper starts each curve set from the mean "
            "tensor A_c of that set's first record. Cells: RMS of model − simulated mean of σ_v / σ_dev "
            "relative to the stress scale, and below the fraction of records inside mean ± std; ε_v of a "
            "stress-controlled path relative to its simulated change, with the end values (model vs "
            "simulation) and whether their signs agree. Calibrated sets (shaded) are fits and are averaged "
            "apart from the predicted ones; the two never mix in one number. Identifying and integrating all "
            f"variants took {_fmt(models.get('seconds'), 3)} s.</p>"
            + table + f"<h3>The variants</h3><ul>{laws}</ul>"
            + ("<h3>What the variants still miss</h3><ul>" + "".join(f"<li>{html.escape(m)}</li>" for m in missed)
               + "</ul>" if missed else ""))


def variant_traces(go, results: dict, path_name: str, curve: str, x, legend: bool) -> list:
    """The non-selected variants' ``curve`` on validation path ``path_name``."""
    models = results.get("models") or {}
    traces = []
    for name, entry in (models.get("variants") or {}).items():
        if name == models.get("selected"):
            continue
        pred = (entry.get("predictions") or {}).get(path_name)
        if not pred or pred.get(curve) is None:
            continue
        color, dash = VARIANT_STYLES.get(name, ("#7f7f7f", "dot"))
        traces.append(go.Scatter(x=x, y=_arr(pred[curve]), mode="lines", line={"color": color, "width": 1.5,
                                                                                 "dash": dash},
                                 name=f"variant {name}", legendgroup=name, showlegend=legend))
    return traces


def _leg_reversals(legs: list) -> int:
    """Reversals of the prescribed shear: consecutive strain-controlled legs
    whose d eps_xx - d eps_yy have opposite signs (isotropic and
    stress-controlled legs do not count)."""
    count, last = 0, 0.0
    for leg in legs or []:
        dxx, dyy = leg.get("d_eps_xx"), leg.get("d_eps_yy")
        if dxx is None or dyy is None or dxx == dyy:
            continue
        sign = math.copysign(1.0, dxx - dyy)
        if last and sign != last:
            count += 1
        last = sign
    return count


def _reversals(gamma: np.ndarray) -> list[int]:
    """Indices where the recorded shear strain turns: the sign of d gamma
    changes, ignoring increments below 1e-3 of the path's gamma range."""
    d = np.diff(gamma)
    scale = 1e-3 * float(np.ptp(gamma)) if gamma.size else 0.0
    turns, last, start = [], 0.0, 0
    for k, step in enumerate(d):
        if abs(step) > scale:
            s = math.copysign(1.0, step)
            if last != 0.0 and s != last:
                # the turning point: the extreme of the run that just ended
                run = gamma[start:k + 1]
                start += int(np.argmax(run) if last > 0 else np.argmin(run))
                turns.append(start)
            last = s
    return turns


def misses(results: dict) -> list[str]:
    """The remaining misses of the best variant, in words with numbers
    computed from the curves (module docstring)."""
    models = results.get("models") or {}
    best = best_variant(models)
    if best is None:
        return []
    entry = models["variants"][best]
    out = []
    for name, err in entry["errors"].items():
        if err.get("calibrated") or "sigma_v" not in err:
            continue
        curves = ((results.get("validation") or {}).get(name, {}).get("curves")
                  or (results.get("curves") or {}).get(name))
        xname = _LABELS.get((curves or {}).get("strain_name"), "strain")
        for curve in ("sigma_v", "sigma_dev"):
            e = err[curve]
            if e["within_band"] < 0.5:
                out.append(f"{name}: {best}'s {_LABELS[curve]} is inside the ensemble band on {_pct(e['within_band'])} "
                           f"of the path (RMS {_pct(e['rms'])}); its largest error is {_pct(e['max'])} of the stress "
                           f"scale at {xname} = {_fmt(e['max_at'])}.")
        if "eps_v" in err and not err["eps_v"]["sign_agrees"]:
            ev = err["eps_v"]
            out.append(f"{name}: {best}'s ε_v ends at {_fmt(ev['end_model'])} where the simulation's ends at "
                       f"{_fmt(ev['end_sim'])}: the wrong sign.")
    for name, path in (results.get("validation") or {}).items():
        curves, pred = path.get("curves"), (entry.get("predictions") or {}).get(name)
        if not curves or not pred or "gamma" not in curves["mean"]:
            continue
        if not _leg_reversals(path.get("legs")):
            continue
        gamma, sv = _arr(curves["mean"]["gamma"]), _arr(curves["mean"]["sigma_v"])
        model_sv = _arr(pred["sigma_v"])
        turns = _reversals(gamma)
        if not turns:
            continue
        k0 = turns[0]
        k1 = turns[1] if len(turns) > 1 else gamma.size - 1
        k_min = k0 + int(np.argmin(sv[k0:k1 + 1]))
        out.append(f"{name}: after the first reversal (γ = {_fmt(gamma[k0])}) the simulated σ_v falls by "
                   f"{_fmt(sv[k0] - sv[k_min])} N/m over Δγ = {_fmt(abs(gamma[k_min] - gamma[k0]))} (effective "
                   f"slope {_fmt((sv[k_min] - sv[k0]) / (gamma[k_min] - gamma[k0]) if k_min != k0 else math.nan)} "
                   f"N/m); {best} changes it by {_fmt(model_sv[k_min] - model_sv[k0])} N/m there.")
        if len(turns) >= 3:
            out.append(f"{name}: over {len(turns)} reversals the simulated σ_v drifts from {_fmt(sv[0])} to "
                       f"{_fmt(sv[-1])} N/m; {best} ends at {_fmt(model_sv[-1])} N/m.")
    return out


def ranking_text(models: dict) -> str:
    """The ranking table in plain text (Markdown): one row per variant, per
    curve set RMS sigma_v / sigma_dev (c: calibrated on it), eps_v of each
    stress-controlled set with its end values and sign, and the means over
    the predicted and the calibrated sets."""
    if not models or not models.get("variants"):
        return ""
    sets = models.get("curve_sets") or []
    volumetric = [name for name in sets if any("eps_v" in (e.get("errors") or {}).get(name, {})
                                               for e in models["variants"].values())]
    head = (["variant"] + [name + (" (c)" if name in (models.get("calibrate_on") or []) else "") for name in sets]
            + [f"{name} eps_v end: model vs DEM" for name in volumetric] + ["mean predicted", "mean calibrated"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, entry in models["variants"].items():
        if "error" in entry:
            lines.append(f"| {name} | {entry['error']['message']} |")
            continue
        cells = [name]
        for s in sets:
            err = entry["errors"].get(s) or {}
            cells.append(f"{_pct(err['sigma_v']['rms'])} / {_pct(err['sigma_dev']['rms'])}" if "sigma_v" in err
                         else str(err.get("error_type", "–")))
        for s in volumetric:
            ev = (entry["errors"].get(s) or {}).get("eps_v")
            cells.append(f"{_fmt(ev['end_model'])} vs {_fmt(ev['end_sim'])} "
                         f"({'same sign' if ev['sign_agrees'] else 'WRONG SIGN'}; RMS {_pct(ev['rms'])} of the change)"
                         if ev else "–")
        for kind in ("predicted", "calibrated"):
            summary = (entry.get("summary") or {}).get(kind) or {}
            cells.append(f"{_pct(summary.get('sigma_v'))} / {_pct(summary.get('sigma_dev'))}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
