// Does the identified model predict?  Drawn with plotly: owns one figure per
// validation path (simulation band, mean, one realization and the model under
// the same control; a path with a stress-held axis, such as biaxial, also the
// stress of the strained axis and eps_v against its strain), the table of the
// error figures of every curve set (the identification tests, then each path)
// and the diagnosis of the pure-shear sigma_v prediction: the measured
// d sigma_v/d gamma beside the tensor A_c and the model's A.  Every table and
// sentence is solver/present.py's (served in /fit's presentation), so the
// page and the report print the same figures.

import { COLORS, PLOT_CONFIG, stressTraces, strainLabel } from "./plots.js";
import { bracket, builtinPath, curveUnit } from "./units.js";

const $ = (sel) => document.querySelector(sel);
const LABEL = { sigma_v: "sigma_v", sigma_dev: "sigma_dev", sigma_xx: "sigma_xx", sigma_yy: "sigma_yy", eps_v: "eps_v" };

/** The curves shown for a path: sigma_v, sigma_dev and, with a stress-held
 * axis (eps_v in its error figures), the strained axis' stress and eps_v. */
function panelsOf(path) {
  const panels = ["sigma_v", "sigma_dev"];
  const held = (path.legs || []).some((leg) => leg.sigma_xx != null || leg.sigma_yy != null);
  if (held || (path.error && path.error.eps_v != null)) {
    const axis = { eps_yy: "sigma_yy", eps_xx: "sigma_xx" }[path.curves.strain_name];
    if (axis) panels.push(axis);
    panels.push("eps_v");
  }
  return panels;
}

function drawPath(name, path, box, noteText) {
  const wrap = document.createElement("div");
  wrap.className = "validation-path";
  wrap.dataset.path = name;
  const el = document.createElement("div");
  el.id = `fig-validation-${name}`;
  const note = document.createElement("p");
  note.className = "note";
  wrap.append(el, note);
  box.append(wrap);
  const ens = path.curves;
  const panels = panelsOf(path);
  const rows = panels.length > 2 ? 2 : 1;
  el.className = "figure";
  el.style.height = `${rows === 2 ? 680 : 380}px`;
  const xlabel = strainLabel(ens.strain_name);
  const layout = {
    grid: { rows, columns: 2, pattern: "independent" },
    legend: { orientation: "h", y: rows === 2 ? -0.12 : -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  const traces = [];
  panels.forEach((curve, k) => {
    const suffix = k === 0 ? "" : String(k + 1);
    traces.push(...stressTraces(ens, path.model, curve, `x${suffix}`, `y${suffix}`, k === 0));
    layout[`xaxis${suffix}`] = { title: { text: xlabel } };
    layout[`yaxis${suffix}`] = { title: { text: `${LABEL[curve] || curve}${bracket(curveUnit(curve))}` } };
  });
  const about = builtinPath(name);
  layout.title = { text: `Validation: ${name}${about ? ` (${about.description})` : ""}, ${ens.n_ok} `
    + `realization${ens.n_ok === 1 ? "" : "s"}` };
  // the sentence of solver/present.py's path_note (the report's too)
  note.textContent = noteText || "";
  if (path.model_error) note.classList.add("bad");
  return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
}

function cell(tr, text, attrs = {}) {
  const td = document.createElement("td");
  td.textContent = text;
  Object.assign(td, attrs);
  tr.append(td);
}

function drawErrorTable(table) {
  // rows, columns (with units) and note as solver/present.py formats them
  const head = $("#error-table thead tr");
  const body = $("#error-table tbody");
  head.replaceChildren();
  body.replaceChildren();
  $("#error-panel").hidden = !table;
  if (!table) return;
  for (const text of table.columns) head.append(Object.assign(document.createElement("th"), { textContent: text }));
  for (const row of table.rows) {
    const tr = document.createElement("tr");
    tr.dataset.set = row.set;
    if (row.problem) {
      tr.classList.add("bad");
      cell(tr, row.cells[0]);
      cell(tr, row.problem, { colSpan: table.columns.length - 1 });
    } else {
      for (const text of row.cells) cell(tr, text);
    }
    body.append(tr);
  }
  $("#error-note").textContent = table.note;
}

function drawDiagnosis(shear, model, found) {
  const panel = $("#diagnosis-panel");
  if (!shear || !model || !model.dsigma_v_dgamma_sim) {
    panel.hidden = true;
    return null;
  }
  panel.hidden = false;
  const x = model.gamma;
  const unit = curveUnit("sigma_v");
  const traces = [
    { x, y: model.dsigma_v_dgamma_sim, mode: "lines", name: "simulation: d σ_v / d γ (mean curve)",
      line: { color: COLORS.mean, width: 2 }, meta: "dsigma_v_dgamma_sim" },
    { x, y: model.A_c_sim, mode: "lines", name: "simulation: tensor A_c = (C1111 − C2222)/2",
      line: { color: "#2ca02c", width: 2 }, meta: "A_c_sim" },
    { x, y: model.A, mode: "lines", name: "model: A (eq. 21), = d σ_v / d γ of the model",
      line: { color: COLORS.model, width: 2, dash: "dash" }, meta: "model" },
  ];
  const layout = {
    title: { text: "The pure-shear σ_v prediction: d σ_v = A d γ at constant volume, against the simulation" },
    xaxis: { title: { text: strainLabel("gamma") } }, yaxis: { title: { text: `d σ_v / d γ, A${bracket(unit)}` } },
    legend: { orientation: "h", y: -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  // every sentence computed from the run's numbers by solver/present.py
  $("#diagnosis-note").textContent = found ? found.sentences.join(" ") : "";
  return Plotly.newPlot($("#fig-diagnosis"), traces, layout, PLOT_CONFIG);
}

/** Draw the validation of a finished identification: the diagnosis, the error
 * table and one figure per path (resolves once plotly has drawn them).
 * validation: /api/runs/{id}/validation's object (null for a run stored before
 * it existed). */
export async function drawValidation(curves, model, fitOut, validation) {
  clearValidation();
  const shown = (fitOut && fitOut.presentation) || {};
  const pending = [drawDiagnosis(curves.pure_shear, model ? model.pure_shear : null, shown.diagnosis)];
  drawErrorTable(shown.errors || null);
  const box = $("#validation-figures");
  for (const [name, path] of Object.entries(validation || {})) {
    if (path.curves) pending.push(drawPath(name, path, box, (shown.validation_notes || {})[name]));
  }
  await Promise.all(pending.filter(Boolean));
}

/** Remove the validation figures and hide the panels. */
export function clearValidation() {
  for (const el of document.querySelectorAll("#validation-figures .figure, #fig-diagnosis")) {
    if (el.data) Plotly.purge(el);
  }
  $("#validation-figures").replaceChildren();
  $("#diagnosis-panel").hidden = true;
  $("#error-panel").hidden = true;
}
