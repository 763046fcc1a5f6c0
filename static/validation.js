// Does the identified model predict?  Drawn with plotly: owns one figure per
// validation path (simulation band, mean, one realization and the model under
// the same control; a path with a stress-held axis, such as biaxial, also the
// stress of the strained axis and eps_v against its strain), the table of the
// error figures of every curve set (the identification tests, then each path)
// and the diagnosis of the pure-shear sigma_v prediction: the measured
// d sigma_v/d gamma beside the tensor A_c and the model's A, and the numbers in
// words (the wording of diagnosis_text in solver/report_validation.py); and the
// model variants (/api/runs/{id}/models): the ranking table (variants x curve
// sets, calibrated sets marked, eps_v with its sign) and a variant selector that
// puts the chosen variant's curve over the band on every model-vs-simulation
// figure.

import { plotText } from "./escape.js";
import { COLORS, PLOT_CONFIG, stressTraces, strainLabel } from "./plots.js";
import { bracket, builtinPath, curveUnit, fmt } from "./units.js";

const $ = (sel) => document.querySelector(sel);
// the curve sets the model was fitted to (the keys of the fit's prediction_error)
const IDENTIFICATION = ["isotropic", "pure_shear"];
const LABEL = { sigma_v: "sigma_v", sigma_dev: "sigma_dev", sigma_xx: "sigma_xx", sigma_yy: "sigma_yy", eps_v: "eps_v" };

const finite = (values) => (values || []).filter((v) => v != null && Number.isFinite(v));
const mean = (values) => {
  const v = finite(values);
  return v.length ? v.reduce((a, b) => a + b, 0) / v.length : null;
};
const percent = (x) => (x == null ? "–" : `${(100 * x).toPrecision(3)}%`);
const g3 = (x) => (x == null ? "–" : String(Number(x.toPrecision(3))));

/** The curves shown for a path: sigma_v, sigma_dev and, with a stress-held
 * axis (eps_v in its error figures), the strained axis' stress and eps_v. */
function panelsOf(path) {
  const panels = ["sigma_v", "sigma_dev"];
  if (path.error && path.error.eps_v != null) {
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
  const err = path.error || {};
  const band = path.within_band || {};
  const ranked = shown && shown.variant && shown.models ? shown.models.variants[shown.variant].errors[name] : null;
  if (ranked && shown.variant !== shown.models.selected) {
    note.textContent = ranked.sigma_v ? `${shown.variant}: ${rankingText(ranked)}`
      : `${shown.variant} could not be integrated: ${ranked.error_type}: ${ranked.message}`;
    return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
  }
  note.textContent = path.model_error
    ? `The model could not be integrated: ${path.model_error.error_type}: ${path.model_error.message}`
    : `RMS error sigma_v ${percent(err.sigma_v)}, sigma_dev ${percent(err.sigma_dev)} of the stress scale `
      + `${fmt(err.stress_scale)} ${curveUnit("sigma_v") || ""}`
      + (err.eps_v != null ? `, eps_v ${percent(err.eps_v)} of the strain scale ${fmt(err.strain_scale)}` : "")
      + `; inside the band ${percent(band.sigma_v)} (sigma_v), ${percent(band.sigma_dev)} (sigma_dev)`
      + (band.eps_v != null ? `, ${percent(band.eps_v)} (eps_v)` : "") + ".";
  return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
}

function cell(tr, text, attrs = {}) {
  const td = document.createElement("td");
  td.textContent = text;
  Object.assign(td, attrs);
  tr.append(td);
}

function drawErrorTable(predictionError, validation) {
  const entries = IDENTIFICATION.filter((t) => predictionError && predictionError[t])
    .map((t) => [t, predictionError[t]]);
  for (const [name, path] of Object.entries(validation || {})) entries.push([name, path]);
  const body = $("#error-table tbody");
  body.replaceChildren();
  $("#error-panel").hidden = entries.length === 0;
  const unit = curveUnit("sigma_v") || "";
  for (const [name, entry] of entries) {
    const tr = document.createElement("tr");
    tr.dataset.set = name;
    const validationPath = !IDENTIFICATION.includes(name);
    cell(tr, validationPath ? `${name} (validation)` : name);
    // an identification test's entry is the error itself; a path's holds it
    const err = validationPath ? entry.error : entry;
    const band = entry.within_band || {};
    const problem = validationPath ? (entry.model_error || (entry.error_type ? entry : null)) : (entry.message ? entry : null);
    if (!err || err.sigma_v === undefined) {
      tr.classList.add("bad");
      cell(tr, problem ? `${problem.error_type}: ${problem.message}` : "no error figures", { colSpan: 7 });
    } else {
      for (const x of [err.sigma_v, err.sigma_dev, err.eps_v]) cell(tr, percent(x));
      for (const x of [band.sigma_v, band.sigma_dev, band.eps_v]) cell(tr, percent(x));
      cell(tr, `${fmt(err.stress_scale)} ${unit}`);
    }
    body.append(tr);
  }
  $("#error-note").textContent = "RMS of model − simulated mean over each path, relative to the stress scale (the "
    + "path's mean simulated sigma_v); eps_v relative to the path's largest prescribed strain (biaxial: the model "
    + "solves eps_xx to hold sigma_xx, as the box does). In band: fraction of the recorded points where the model "
    + "lies within mean ± one standard deviation of the ensemble. The identification tests are fits, the "
    + "validation paths predictions.";
}

/** The diagnosis of the pure-shear sigma_v miss in words (diagnosis_text's wording). */
export function diagnosisText(shear, model) {
  const tail = (values) => values.slice(Math.floor(0.7 * values.length));
  const unit = curveUnit("sigma_v") || "";
  const change = (values) => (values.length ? values[values.length - 1] - values[0] : null);
  return `In pure shear (ε_v = 0) the model's first row reads d σ_v = A d γ: with A growing to `
    + `${g3(mean(tail(model.A)))} ${unit} on the last 30 % of the path, the model raises σ_v by `
    + `${g3(change(model.sigma_v))} ${unit}. The simulation's σ_v changes by ${g3(change(shear.mean.sigma_v))} ${unit}: `
    + `its measured d σ_v/d γ averages ${g3(mean(tail(model.dsigma_v_dgamma_sim)))} ${unit} there, while the tensor `
    + `A_c it measures is ${g3(mean(tail(model.A_c_sim)))} ${unit}. So the miss is not a fitting error: the model's `
    + "coupling term uses the tensor A, which is the response to a small affine increment of the current packing, "
    + "while along the finite path the frictionless packing shows almost no pressure change. A likely reason is "
    + "non-affine relaxation (contacts opening and rearranging) at constant volume, which frictional packings, "
    + "which want to dilate, resist.";
}

function drawDiagnosis(shear, model) {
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
    title: { text: "Why the pure-shear σ_v prediction misses: d σ_v = A d γ at constant volume" },
    xaxis: { title: { text: strainLabel("gamma") } }, yaxis: { title: { text: `d σ_v / d γ, A${bracket(unit)}` } },
    legend: { orientation: "h", y: -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  $("#diagnosis-note").textContent = diagnosisText(shear, model);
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
  shown = { validation, models, variant: models ? models.selected : null };
  const pending = [drawDiagnosis(curves.pure_shear, model ? model.pure_shear : null)];
  drawErrorTable(fitOut ? fitOut.prediction_error : null, validation);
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
