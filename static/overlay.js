// Overlay of runs: owns the selection of runs (the checkboxes of the runs
// list) and one figure with the mean curves of every selected run that has
// succeeded, y against x of one test (e.g. sigma_dev against gamma at three
// pressures), each with its +/- one standard deviation band.  The curve names
// offered are those of /api/schema (curve_units).

import { api } from "./api.js";
import { plotText } from "./escape.js";
import { COLORS, PLOT_CONFIG } from "./plots.js";
import { bracket, curveUnit } from "./units.js";

const state = { picked: new Set(), names: new Map() };
const $ = (sel) => document.querySelector(sel);
const LINE_COLORS = ["#1f5fa8", "#d1495b", "#2a9d8f", "#e9a03b", "#6a4c93", "#3d405b", "#8a8f96"];

export const isPicked = (id) => state.picked.has(id);

/** Select or deselect run id (name: its label in the legend). */
export function pick(id, name, on) {
  if (on) {
    state.picked.add(id);
    state.names.set(id, name);
  } else {
    state.picked.delete(id);
  }
  $("#overlay-button").disabled = state.picked.size < 2;
  $("#overlay-button").textContent = `Overlay ${state.picked.size || ""} selected`.replace("  ", " ");
}

function rgba(hex, alpha) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255}, ${(n >> 8) & 255}, ${n & 255}, ${alpha})`;
}

export async function drawOverlay() {
  const ids = [...state.picked];
  const test = $("#overlay-test").value, xName = $("#overlay-x").value, yName = $("#overlay-y").value;
  document.dispatchEvent(new CustomEvent("biaxdem:open", { detail: "overlay" }));
  $("#overlay-panel").hidden = false;
  const note = $("#overlay-note");
  note.textContent = "";
  const answers = await Promise.all(ids.map((id) => api.curves(id).catch((err) => ({ error: err }))));
  const traces = [];
  const skipped = [];
  answers.forEach((answer, k) => {
    const id = ids[k];
    const name = state.names.get(id) || id.slice(0, 8);
    const ens = answer.curves && answer.curves[test];
    if (!ens || !ens.mean[xName] || !ens.mean[yName]) {
      skipped.push(`${name} (${answer.error ? answer.error.text || answer.error.message : `no ${test} curves`})`);
      return;
    }
    const color = LINE_COLORS[traces.length / 3 % LINE_COLORS.length];
    const x = ens.mean[xName], mean = ens.mean[yName], std = ens.std[yName] || [];
    const upper = mean.map((m, i) => (m == null || std[i] == null ? null : m + std[i]));
    const lower = mean.map((m, i) => (m == null || std[i] == null ? null : m - std[i]));
    const band = { x, mode: "lines", line: { width: 0 }, hoverinfo: "skip", showlegend: false, meta: "band" };
    const label = plotText(name);
    traces.push({ ...band, y: lower, name: `${label} lower` });
    traces.push({ ...band, y: upper, name: `${label} upper`, fill: "tonexty", fillcolor: rgba(color, 0.15) });
    traces.push({ x, y: mean, mode: "lines", name: `${label} (mean of ${ens.n_ok})`, meta: "mean",
      customdata: x.map(() => id), line: { color, width: 2 } });
  });
  if (skipped.length) note.textContent = `left out: ${skipped.join("; ")}`;
  const layout = {
    title: { text: `${yName} against ${xName}, ${test.replace("_", " ")}: ${traces.length / 3} runs`, font: { size: 14 } },
    margin: { l: 70, r: 20, t: 40, b: 50 },
    xaxis: { title: { text: `${xName}${bracket(curveUnit(xName))}` } },
    yaxis: { title: { text: `${yName}${bracket(curveUnit(yName))}` } },
    legend: { orientation: "h", y: -0.2 },
    colorway: [COLORS.mean],
  };
  await Plotly.newPlot("fig-overlay", traces, layout, PLOT_CONFIG);
  document.body.dataset.overlay = String(traces.length / 3);
}

/** The curve names of /api/schema (schema.curve_units) in the x and y selectors. */
export function initOverlay({ schema }) {
  const names = Object.keys(schema.curve_units || {});
  for (const [sel, chosen] of [["#overlay-x", "gamma"], ["#overlay-y", "sigma_dev"]]) {
    const select = $(sel);
    select.replaceChildren(...names.map((n) => new Option(n, n)));
    if (names.includes(chosen)) select.value = chosen;
  }
  $("#overlay-button").addEventListener("click", drawOverlay);
  for (const sel of ["#overlay-test", "#overlay-x", "#overlay-y"]) {
    $(sel).addEventListener("change", () => { if (!$("#overlay-panel").hidden) drawOverlay(); });
  }
  document.addEventListener("biaxdem:open", (event) => {
    if (event.detail !== "overlay") $("#overlay-panel").hidden = true;
  });
  pick("", "", false);
}
