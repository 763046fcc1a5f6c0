// Does the identified model predict?  Drawn with plotly: owns one figure per
// validation path (simulation band, mean, one realization and the model under
// the same control; a path with a stress-held axis, such as biaxial, also the
// stress of the strained axis and eps_v against its strain), the table of the
// error figures of every curve set (the identification tests, then each path)
// and the diagnosis of the pure-shear sigma_v prediction: the measured
// d sigma_v/d gamma beside the tensor A_c and the model's A.  The error
// table, the path notes and the diagnosis are solver/present.py's strings
// (served in /fit's presentation), so the page and the report print the same
// figures.  And the model variants (/api/runs/{id}/models): the ranking table
// (variants x curve sets, calibrated sets marked, eps_v with its sign) and a
// variant selector that puts the chosen variant's curve over the band on every
// model-vs-simulation figure.

import { plotText } from "./escape.js";
import { COLORS, PLOT_CONFIG, stressTraces, strainLabel } from "./plots.js";
import { bracket, builtinPath, curveUnit, fmt } from "./units.js";

const $ = (sel) => document.querySelector(sel);
// the curve sets the model was fitted to
const IDENTIFICATION = ["isotropic", "pure_shear"];
// a fraction as the ranking shows it (solver/present.py's percent: 3 significant digits)
const percent = (x) => (x == null ? "–" : `${fmt(100 * x, 3)} %`);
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

// what drawValidation drew, for the variant selector to redraw
let shown = null;

/** The chosen variant's curves on curve set ``name`` (null: the run's own model). */
function variantCurves(name) {
  if (!shown || !shown.models || !shown.variant) return null;
  const entry = shown.models.variants[shown.variant];
  return entry && entry.predictions ? entry.predictions[name] || null : null;
}

function drawPath(name, path, box) {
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
  const chosen = variantCurves(name);
  const modelCurves = chosen || path.model;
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
    traces.push(...stressTraces(ens, modelCurves, curve, `x${suffix}`, `y${suffix}`, k === 0));
    layout[`xaxis${suffix}`] = { title: { text: xlabel } };
    layout[`yaxis${suffix}`] = { title: { text: `${LABEL[curve] || curve}${bracket(curveUnit(curve))}` } };
  });
  const about = builtinPath(name);
  layout.title = { text: `Validation: ${plotText(name)}${about ? ` (${about.description})` : ""}, ${ens.n_ok} `
    + `realization${ens.n_ok === 1 ? "" : "s"}${shown && shown.variant ? `; model: ${plotText(shown.variant)}` : ""}` };
  const ranked = shown && shown.variant && shown.models ? shown.models.variants[shown.variant].errors[name] : null;
  if (ranked && shown.variant !== shown.models.selected) {
    note.textContent = ranked.sigma_v ? `${shown.variant}: ${rankingText(ranked)}`
      : `${shown.variant} could not be integrated: ${ranked.error_type}: ${ranked.message}`;
    return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
  }
  // the run's own model: the sentence of solver/present.py's path_note (the report's too)
  note.textContent = ((shown && shown.notes) || {})[name] || "";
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

/** One ranking cell's figures in words: RMS and in-band fractions, eps_v with its sign. */
function rankingText(err) {
  let text = `sigma_v ${percent(err.sigma_v.rms)}, sigma_dev ${percent(err.sigma_dev.rms)} `
    + `(in band ${percent(err.sigma_v.within_band)}, ${percent(err.sigma_dev.within_band)}); largest sigma_v error `
    + `${percent(err.sigma_v.max)} at ${fmt(err.sigma_v.max_at)}`;
  if (err.eps_v) {
    text += `; eps_v ${percent(err.eps_v.rms)} of its simulated change, ends at ${fmt(err.eps_v.end_model)} vs `
      + `${fmt(err.eps_v.end_sim)} (${err.eps_v.sign_agrees ? "same sign" : "WRONG SIGN"})`;
  }
  return `${text}${err.calibrated ? " [calibrated on this set]" : ""}.`;
}

/** The ranking table: variants x curve sets, then the means over predicted and calibrated sets. */
function drawRanking(models) {
  const panel = $("#ranking-panel");
  if (!models || !models.variants) {
    panel.hidden = true;
    return;
  }
  panel.hidden = false;
  const sets = models.curve_sets || [];
  const calibrated = new Set(models.calibrate_on || []);
  const head = document.createElement("tr");
  for (const text of ["variant", ...sets.map((s) => (calibrated.has(s) ? `${s} (calibrated)` : s)),
    "mean, predicted sets", "mean, calibrated sets"]) {
    const th = document.createElement("th");
    th.textContent = text;
    head.append(th);
  }
  $("#ranking-table thead").replaceChildren(head);
  const body = $("#ranking-table tbody");
  body.replaceChildren();
  for (const [name, entry] of Object.entries(models.variants)) {
    const tr = document.createElement("tr");
    tr.dataset.variant = name;
    cell(tr, name === models.selected ? `${name} (selected)` : name);
    if (entry.error) {
      tr.classList.add("bad");
      cell(tr, `${entry.error.error_type}: ${entry.error.message}`, { colSpan: sets.length + 2 });
      body.append(tr);
      continue;
    }
    for (const set of sets) {
      const err = entry.errors[set];
      const td = document.createElement("td");
      td.dataset.set = set;
      if (!err || !err.sigma_v) {
        td.className = "bad";
        td.textContent = err ? err.error_type : "–";
        if (err) td.title = err.message;
      } else {
        if (err.calibrated) td.className = "cal";
        td.textContent = `${percent(err.sigma_v.rms)} / ${percent(err.sigma_dev.rms)}`;
        td.title = rankingText(err);
        if (err.eps_v) {
          const small = document.createElement("small");
          small.className = err.eps_v.sign_agrees ? "" : "wrong";
          small.textContent = ` eps_v ${percent(err.eps_v.rms)} of its change, end ${fmt(err.eps_v.end_model)} vs `
            + `${fmt(err.eps_v.end_sim)}${err.eps_v.sign_agrees ? "" : " wrong sign"}`;
          td.append(document.createElement("br"), small);
        }
      }
      tr.append(td);
    }
    for (const kind of ["predicted", "calibrated"]) {
      const s = (entry.summary || {})[kind] || {};
      cell(tr, s.sigma_v == null ? "–" : `${percent(s.sigma_v)} / ${percent(s.sigma_dev)} (${s.n_curve_sets})`);
    }
    body.append(tr);
  }
  const select = $("#variant-select");
  select.replaceChildren(...Object.keys(models.variants).map((name) => new Option(name, name)));
  select.value = shown.variant;
  $("#ranking-note").textContent = "Cells: RMS of model − simulated mean of sigma_v / sigma_dev relative to the "
    + "stress scale; eps_v of a stress-controlled path relative to its simulated change, with the end values and "
    + "their signs. Calibrated sets are fits and are averaged apart from the predicted ones. Every variant shares B, "
    + "G, s_max, A_max and beta_a; its own parameters are calibrated on "
    + `${(models.calibrate_on || []).join(", ")}. All variants took ${fmt(models.seconds)} s.`;
}

/** Put the chosen variant's curves in place of the model on the identification tests' figures. */
function restyleTests() {
  for (const test of IDENTIFICATION) {
    const el = document.getElementById(`fig-${test}`);
    const curves = variantCurves(test);
    if (!el || !el.data || !curves) continue;
    el.data.forEach((trace, k) => {
      if (trace.meta !== "model") return;
      const quantity = trace.yaxis === "y2" ? "sigma_dev" : "sigma_v";
      Plotly.restyle(el, { y: [curves[quantity]], name: `model (${shown.variant})` }, [k]);
    });
  }
}

async function drawPaths() {
  const box = $("#validation-figures");
  for (const el of box.querySelectorAll(".figure")) if (el.data) Plotly.purge(el);
  box.replaceChildren();
  const pending = [];
  for (const [name, path] of Object.entries(shown.validation || {})) {
    if (path.curves) pending.push(drawPath(name, path, box));
  }
  await Promise.all(pending);
}

/** Show variant ``name`` on every model-vs-simulation figure. */
export async function showVariant(name) {
  if (!shown || !shown.models || !shown.models.variants[name]) return;
  shown.variant = name;
  restyleTests();
  await drawPaths();
}

/** Draw the validation of a finished identification: the diagnosis, the error
 * table, the ranking of the model variants and one figure per path (resolves
 * once plotly has drawn them).  validation: /api/runs/{id}/validation's object
 * (null for a run stored before it existed); models: /api/runs/{id}/models'
 * object (null for a run stored before the variants existed). */
export async function drawValidation(curves, model, fitOut, validation, models = null) {
  clearValidation();
  const presented = (fitOut && fitOut.presentation) || {};
  shown = { validation, models, variant: models ? models.selected : null, notes: presented.validation_notes || {} };
  const pending = [drawDiagnosis(curves.pure_shear, model ? model.pure_shear : null, presented.diagnosis)];
  drawErrorTable(presented.errors || null);
  drawRanking(models);
  pending.push(drawPaths());
  await Promise.all(pending.filter(Boolean));
}

document.addEventListener("change", (event) => {
  if (event.target && event.target.id === "variant-select") showVariant(event.target.value);
});

/** Remove the validation figures and hide the panels. */
export function clearValidation() {
  for (const el of document.querySelectorAll("#validation-figures .figure, #fig-diagnosis")) {
    if (el.data) Plotly.purge(el);
  }
  $("#validation-figures").replaceChildren();
  $("#diagnosis-panel").hidden = true;
  $("#error-panel").hidden = true;
  $("#ranking-panel").hidden = true;
}
