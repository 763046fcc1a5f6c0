// Plots of a finished run, drawn with plotly (the global Plotly of
// /static/plotly.min.js): owns sigma_v and sigma_dev against strain per test
// (one realization, mean, +/- one standard deviation band, model), the
// small-strain zoom of pure shear with the 2G secants of the fit's windows,
// A/(2B) with its eq. 21 fit, initial-slope line and saturation level, the
// table of identified parameters, and the marker of the shown snapshot's
// strain on the stress figures.  Units come from /api/schema (units.js).

import { bracket, curveUnit, fmt } from "./units.js";

const STRAIN_LABEL = { eps_v: "volumetric strain eps_v", gamma: "shear strain gamma", eps_yy: "axial strain eps_yy",
  eps_xx: "axial strain eps_xx", path_strain: "path strain ∫|dε|" };
export const TEST_LABEL = { isotropic: "Isotropic compression", pure_shear: "Pure shear" };
export const COLORS = { single: "#8a8f96", mean: "#1f5fa8", band: "rgba(31, 95, 168, 0.18)", model: "#d1495b" };
export const PLOT_CONFIG = { responsive: true, displaylogo: false };
const FIGURES = ["fig-isotropic", "fig-pure_shear", "fig-shear-zoom", "fig-anisotropy"];
const $ = (sel) => document.querySelector(sel);

/** An axis title for a strain curve, with its unit when it has one. */
export function strainLabel(name) {
  return `${STRAIN_LABEL[name] || name}${bracket(curveUnit(name))}`;
}

export function band(x, mean, std, name, xaxis, yaxis, showlegend) {
  const upper = mean.map((m, i) => (m == null || std[i] == null ? null : m + std[i]));
  const lower = mean.map((m, i) => (m == null || std[i] == null ? null : m - std[i]));
  const common = { x, mode: "lines", line: { width: 0 }, hoverinfo: "skip", xaxis, yaxis, legendgroup: "band" };
  return [
    { ...common, y: lower, name: `${name} lower`, showlegend: false, meta: "band" },
    { ...common, y: upper, name: "mean ± 1 std", fill: "tonexty", fillcolor: COLORS.band, showlegend, meta: "band" },
  ];
}

/** Band, one realization, mean and model of one curve of an ensemble, against
 * its strain (the model on the same grid). */
export function stressTraces(ens, modelTest, quantity, xaxis, yaxis, showlegend) {
  const sx = ens.strain_name;
  const x = ens.mean[sx] || ens.strain;
  const traces = band(x, ens.mean[quantity], ens.std[quantity], quantity, xaxis, yaxis, showlegend);
  traces.push({ x: ens.single[sx] || x, y: ens.single[quantity], mode: "lines", name: `realization ${ens.single_index}`,
    line: { color: COLORS.single, width: 1 }, xaxis, yaxis, legendgroup: "single", showlegend, meta: "single" });
  traces.push({ x, y: ens.mean[quantity], mode: "lines", name: `mean of ${ens.n_ok}`,
    line: { color: COLORS.mean, width: 2 }, xaxis, yaxis, legendgroup: "mean", showlegend, meta: "mean" });
  if (modelTest && modelTest[quantity]) {
    traces.push({ x: modelTest[sx] || x, y: modelTest[quantity], mode: "lines", name: "model",
      line: { color: COLORS.model, width: 2, dash: "dash" }, xaxis, yaxis, legendgroup: "model", showlegend,
      meta: "model" });
  }
  return traces;
}

function drawTest(test, ens, modelTest) {
  const el = document.getElementById(`fig-${test}`);
  el.hidden = false;
  const traces = [
    ...stressTraces(ens, modelTest, "sigma_v", "x", "y", true),
    ...stressTraces(ens, modelTest, "sigma_dev", "x2", "y2", false),
  ];
  const xlabel = strainLabel(ens.strain_name);
  const layout = {
    title: { text: `${TEST_LABEL[test]}: ${ens.n_ok} realization${ens.n_ok === 1 ? "" : "s"}` },
    grid: { rows: 1, columns: 2, pattern: "independent" },
    xaxis: { title: { text: xlabel } }, yaxis: { title: { text: `sigma_v${bracket(curveUnit("sigma_v"))}` } },
    xaxis2: { title: { text: xlabel } }, yaxis2: { title: { text: `sigma_dev${bracket(curveUnit("sigma_dev"))}` } },
    legend: { orientation: "h", y: -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
}

function drawAnisotropy(ens, modelShear, fit) {
  const el = $("#fig-anisotropy");
  el.hidden = false;
  const x = ens.mean.gamma;
  const traces = band(x, ens.mean.A_over_2B, ens.std.A_over_2B, "A_over_2B", "x", "y", true);
  traces.push({ x: ens.single.gamma, y: ens.single.A_over_2B, mode: "lines", name: `realization ${ens.single_index}`,
    line: { color: COLORS.single, width: 1 }, meta: "single" });
  traces.push({ x, y: ens.mean.A_over_2B, mode: "lines", name: `mean of ${ens.n_ok}`,
    line: { color: COLORS.mean, width: 2 }, meta: "mean" });
  if (modelShear && modelShear.A_over_2B_fit) {
    traces.push({ x: modelShear.gamma, y: modelShear.A_over_2B_fit, mode: "lines", name: "eq. 21 fit",
      line: { color: COLORS.model, width: 2, dash: "dash" }, meta: "model" });
  }
  const d = (fit && fit.diagnostics) || {};
  const beta = fit && fit.parameters.beta_a ? fit.parameters.beta_a.value : null;
  if (d.a_max != null && beta != null && x.length > 1) {
    // the paper's construction: the initial slope beta_a (a_max - a0) from a0,
    // up to where it meets the saturation level a_max (gamma = 1/beta_a)
    const a0 = d.a0 ?? 0;
    const x0 = x[0];
    const xEnd = x[x.length - 1];
    const reach = beta > 0 ? Math.min(x0 + 1 / beta, xEnd) : x0;
    const slope = beta * (d.a_max - a0);
    traces.push({ x: [x0, reach], y: [a0, a0 + slope * (reach - x0)], mode: "lines",
      name: `initial slope β_a (a_max − a0) = ${fmt(slope)}`, line: { color: "#555", width: 1.5, dash: "dot" },
      meta: "initial-slope" });
    traces.push({ x: [x0, xEnd], y: [d.a_max, d.a_max], mode: "lines", name: `saturation a_max = ${fmt(d.a_max)}`,
      line: { color: "#555", width: 1.5, dash: "dash" }, meta: "saturation" });
  }
  const layout = {
    title: { text: "Anisotropy A/(2B) in pure shear (stiffness tensor, eq. 24)" },
    xaxis: { title: { text: strainLabel("gamma") } }, yaxis: { title: { text: `A/(2B)${bracket(curveUnit("A_over_2B"))}` } },
    legend: { orientation: "h", y: -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
}

function drawShearZoom(ens, fit) {
  // sigma_dev at small gamma with the initial slope 2G and the secants over
  // the window the fit chose and 2x, 4x it (the curvature in plain sight)
  const el = $("#fig-shear-zoom");
  const d = fit.diagnostics || {};
  const x = ens.mean.gamma;
  const x0 = x[0];
  const span = x[x.length - 1] - x0;
  const used = d.G_window ?? (fit.options || {}).shear_initial_window ?? 0.2 * span;
  const windows = (d.G_windows || []).filter(([w, twoG]) => w != null && twoG != null);
  const widest = Math.max(used, ...windows.map(([w]) => w));
  const window = Math.min(span, Math.max(1.25 * widest, 0.02 * span));
  const keep = x.map((v) => v - x0 <= window);
  const cut = (values) => values.filter((_, i) => keep[i]);
  const zoomed = { ...ens, mean: { gamma: cut(x), sigma_dev: cut(ens.mean.sigma_dev) },
    std: { sigma_dev: cut(ens.std.sigma_dev) }, single: { gamma: cut(ens.single.gamma), sigma_dev: cut(ens.single.sigma_dev) } };
  const traces = stressTraces(zoomed, null, "sigma_dev", "x", "y", true);
  const start = zoomed.mean.sigma_dev[0];
  const G = fit.parameters.G ? fit.parameters.G.value : null;
  if (G != null) {
    traces.push({ x: [x0, x0 + window], y: [start, start + 2 * G * window], mode: "lines", meta: "model",
      name: `identified 2G = ${fmt(2 * G)} ${curveUnit("sigma_dev") || ""}`, line: { color: COLORS.model, width: 2, dash: "dash" } });
  }
  windows.forEach(([w, twoG], k) => {
    traces.push({ x: [x0, x0 + w], y: [start, start + twoG * w], mode: "lines+markers", meta: "G-window",
      name: `2G over γ ≤ ${fmt(w)}: ${fmt(twoG)}`, line: { color: "#555", width: 1, dash: ["solid", "dot", "dash"][k % 3] } });
  });
  const converged = { true: "halving the window changes 2G by less than the tolerance",
    false: "no window met the halving tolerance: the least-changing one is used" }[d.G_window_converged] || "fixed window";
  const layout = {
    title: { text: `Pure shear at small strain: 2G over the chosen window and 2x, 4x it (${converged})` },
    xaxis: { title: { text: strainLabel("gamma") } },
    yaxis: { title: { text: `sigma_dev${bracket(curveUnit("sigma_dev"))}` } },
    legend: { orientation: "h", y: -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  el.hidden = false;
  return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
}

function drawFit(fitOut) {
  // the table and notes as solver/present.py formats them (the report shows the same strings)
  const panel = $("#fit-panel");
  const head = $("#fit-table thead tr");
  const body = $("#fit-table tbody");
  head.replaceChildren();
  body.replaceChildren();
  const note = $("#fit-note");
  note.classList.remove("bad");
  const shown = fitOut && fitOut.presentation;
  if (!fitOut || (!fitOut.fit && !fitOut.fit_error)) {
    panel.hidden = true;
    return;
  }
  panel.hidden = false;
  if (!fitOut.fit) {
    note.classList.add("bad");
    const failed = shown && shown.identification;
    note.textContent = failed ? `${failed.error}\n${failed.advice}`
      : `identification failed: ${fitOut.fit_error.error_type}: ${fitOut.fit_error.message}`;
    return;
  }
  if (!shown || !shown.parameters) {
    note.textContent = "This run was stored before the page and the report shared one formatting: see its report.";
    return;
  }
  for (const text of shown.parameters.columns) head.append(Object.assign(document.createElement("th"), { textContent: text }));
  for (const row of shown.parameters.rows) {
    const tr = document.createElement("tr");
    for (const text of row) tr.append(Object.assign(document.createElement("td"), { textContent: text }));
    body.append(tr);
  }
  note.textContent = shown.fit_notes.join("\n");
}

/** Draw a finished run's figures and fit table (resolves once plotly has drawn them). */
export async function drawResults(curves, model, fitOut) {
  const pending = [];
  for (const test of Object.keys(TEST_LABEL)) {
    const ens = curves[test];
    const el = document.getElementById(`fig-${test}`);
    if (!ens) {
      el.hidden = true;
      continue;
    }
    pending.push(drawTest(test, ens, model ? model[test] : null));
  }
  const fit = fitOut ? fitOut.fit : null;
  if (curves.pure_shear && fit) {
    pending.push(drawShearZoom(curves.pure_shear, fit));
  } else {
    $("#fig-shear-zoom").hidden = true;
  }
  if (curves.pure_shear && curves.pure_shear.mean.A_over_2B) {
    pending.push(drawAnisotropy(curves.pure_shear, model ? model.pure_shear : null, fit));
  } else {
    $("#fig-anisotropy").hidden = true;
  }
  drawFit(fitOut);
  await Promise.all(pending);
}

/** Remove the figures and hide them with the fit table. */
export function clearPlots() {
  for (const id of FIGURES) {
    const el = document.getElementById(id);
    if (el.data) Plotly.purge(el);
    el.hidden = true;
  }
  $("#fit-panel").hidden = true;
}

/** A dashed line at the snapshot's strain on both panels of its test's figure. */
export function markStrain(info) {
  for (const test of Object.keys(TEST_LABEL)) {
    const el = document.getElementById(`fig-${test}`);
    if (!el.data || el.hidden) continue;
    const shapes = test !== info.test || info.strain == null ? [] : ["x", "x2"].map((xref) => ({
      type: "line", xref, yref: "paper", x0: info.strain, x1: info.strain, y0: 0, y1: 1,
      line: { color: "#b87400", width: 1.5, dash: "dot" } }));
    Plotly.relayout(el, { shapes });
  }
}
