// Plots of a finished run, drawn with plotly (the global Plotly of
// /static/plotly.min.js): owns sigma_v and sigma_dev against strain per test
// (one realization, mean, +/- one standard deviation band, model), A/(2B) with
// its eq. 21 fit, the table of identified parameters with the prediction
// errors, and the marker of the shown snapshot's strain on the stress figures.
// Units come from /api/schema (units.js).

import { bracket, curveUnit, fmt, parameterUnit } from "./units.js";

const STRAIN_LABEL = { eps_v: "volumetric strain eps_v", gamma: "shear strain gamma" };
export const TEST_LABEL = { isotropic: "Isotropic compression", pure_shear: "Pure shear" };
export const COLORS = { single: "#8a8f96", mean: "#1f5fa8", band: "rgba(31, 95, 168, 0.18)", model: "#d1495b" };
export const PLOT_CONFIG = { responsive: true, displaylogo: false };
const FIGURES = ["fig-isotropic", "fig-pure_shear", "fig-anisotropy"];
const $ = (sel) => document.querySelector(sel);

/** An axis title for a strain curve, with its unit when it has one. */
export function strainLabel(name) {
  return `${STRAIN_LABEL[name] || name}${bracket(curveUnit(name))}`;
}

function band(x, mean, std, name, xaxis, yaxis, showlegend) {
  const upper = mean.map((m, i) => (m == null || std[i] == null ? null : m + std[i]));
  const lower = mean.map((m, i) => (m == null || std[i] == null ? null : m - std[i]));
  const common = { x, mode: "lines", line: { width: 0 }, hoverinfo: "skip", xaxis, yaxis, legendgroup: "band" };
  return [
    { ...common, y: lower, name: `${name} lower`, showlegend: false, meta: "band" },
    { ...common, y: upper, name: "mean ± 1 std", fill: "tonexty", fillcolor: COLORS.band, showlegend, meta: "band" },
  ];
}

function stressTraces(ens, modelTest, quantity, xaxis, yaxis, showlegend) {
  const sx = ens.strain_name;
  const x = ens.mean[sx];
  const traces = band(x, ens.mean[quantity], ens.std[quantity], quantity, xaxis, yaxis, showlegend);
  traces.push({ x: ens.single[sx], y: ens.single[quantity], mode: "lines", name: `realization ${ens.single_index}`,
    line: { color: COLORS.single, width: 1 }, xaxis, yaxis, legendgroup: "single", showlegend, meta: "single" });
  traces.push({ x, y: ens.mean[quantity], mode: "lines", name: `mean of ${ens.n_ok}`,
    line: { color: COLORS.mean, width: 2 }, xaxis, yaxis, legendgroup: "mean", showlegend, meta: "mean" });
  if (modelTest && modelTest[quantity]) {
    traces.push({ x: modelTest[sx], y: modelTest[quantity], mode: "lines", name: "model",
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

function drawAnisotropy(ens, modelShear) {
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
  const layout = {
    title: { text: "Anisotropy A/(2B) in pure shear (stiffness tensor, eq. 24)" },
    xaxis: { title: { text: strainLabel("gamma") } }, yaxis: { title: { text: `A/(2B)${bracket(curveUnit("A_over_2B"))}` } },
    legend: { orientation: "h", y: -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
}

function drawFit(fitOut) {
  const panel = $("#fit-panel");
  const body = $("#fit-table tbody");
  body.replaceChildren();
  const note = $("#fit-note");
  note.classList.remove("bad");
  if (!fitOut || (!fitOut.fit && !fitOut.fit_error)) {
    panel.hidden = true;
    return;
  }
  panel.hidden = false;
  if (!fitOut.fit) {
    note.classList.add("bad");
    note.textContent = `identification failed: ${fitOut.fit_error.error_type}: ${fitOut.fit_error.message}`;
    return;
  }
  for (const [name, p] of Object.entries(fitOut.fit.parameters)) {
    const tr = document.createElement("tr");
    const quality = p.quality == null ? "–" : `${p.quality_measure} ${fmt(p.quality)}`;
    for (const text of [name, fmt(p.value), fmt(p.stderr), parameterUnit(name) || "", quality]) {
      const td = document.createElement("td");
      td.textContent = text;
      tr.append(td);
    }
    body.append(tr);
  }
  const d = fitOut.fit.diagnostics || {};
  const parts = [`uncertainty: ${d.uncertainty} (${d.n_realizations_isotropic} isotropic, ${d.n_realizations_shear} shear realizations)`];
  const pe = fitOut.prediction_error || {};
  for (const [test, e] of Object.entries(pe)) {
    if (e && e.sigma_v != null) {
      parts.push(`${test}: model vs mean RMS error sigma_v ${fmt(100 * e.sigma_v)}%, sigma_dev ${fmt(100 * e.sigma_dev)}% of ${fmt(e.stress_scale)} ${curveUnit("sigma_v")}`);
    } else if (e && e.message) {
      parts.push(`${test}: ${e.error_type}: ${e.message}`);
    }
  }
  note.textContent = parts.join("\n");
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
  if (curves.pure_shear && curves.pure_shear.mean.A_over_2B) {
    pending.push(drawAnisotropy(curves.pure_shear, model ? model.pure_shear : null));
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
