// Parameter studies: owns the study form (one or two varied fields with their
// values; the base experiment is the run form's, so no default is repeated
// here), the list of studies, and the open study: its status, its points
// (each linking to its run) and one figure per quantity against the first
// varied field, with error bars, log axes where the study says so
// (log_axes) and the fitted power laws with their exponents.  The varied
// fields offered are the numeric fields of /api/schema.

import { api, ApiError } from "./api.js";
import { askForToken, clearErrors, readForm, showError, token } from "./form.js";
import { plotText } from "./escape.js";
import { PLOT_CONFIG } from "./plots.js";
import { bracket, field, fmt, parameterUnit } from "./units.js";

const state = { studyId: null, pollTimer: null, openRun: null, fields: [], drawn: null };
const $ = (sel) => document.querySelector(sel);
const SERIES_COLORS = ["#1f5fa8", "#d1495b", "#2a9d8f", "#e9a03b", "#6a4c93", "#8a8f96"];
const STATE_LABEL = { packing_fraction: "packing fraction", coordination: "coordination z",
  coordination_nonrattler: "non-rattler coordination z", rattler_fraction: "rattler fraction",
  B_initial: "B_initial (tangent, initial window) [N/m]", G_initial: "G_initial (tangent, initial window) [N/m]" };

function fieldOptions(select, allowNone) {
  select.replaceChildren();
  if (allowNone) select.append(new Option("— (one field only)", ""));
  for (const path of state.fields) {
    const unit = bracket(field(path).unit);
    select.append(new Option(`${path}${unit}`, path));
  }
}

function studySlot(name) {
  return document.querySelector(`#study-form [data-error-for="${CSS.escape(name)}"]`);
}

function studyError(name, message) {
  const slot = studySlot(name) || studySlot("study");
  slot.textContent = slot.textContent ? `${slot.textContent}; ${message}` : message;
}

function clearStudyErrors() {
  for (const el of document.querySelectorAll("#study-form .error")) el.textContent = "";
}

function readVary() {
  const vary = [];
  for (const k of [0, 1]) {
    const path = $(`#study-field-${k}`).value;
    const raw = $(`#study-values-${k}`).value.trim();
    if (!path) continue;
    if (!raw) throw Object.assign(new Error("list the values, e.g. 10, 30, 100"), { slot: `vary.${k}` });
    const values = raw.split(/[\s,;]+/).filter(Boolean).map(Number);
    if (values.some((v) => !Number.isFinite(v))) {
      throw Object.assign(new Error(`not a list of numbers: ${raw}`), { slot: `vary.${k}` });
    }
    vary.push({ field: path, values, k });
  }
  return vary;
}

async function submitStudy(event) {
  event.preventDefault();
  clearStudyErrors();
  clearErrors();
  let body, vary;
  try {
    vary = readVary();
    body = readForm();
  } catch (err) {
    if (err.slot) studyError(err.slot, err.message);
    else showError(err.field || "", err.message);
    return;
  }
  const name = $("#study-name").value.trim();
  const request = { name, config: { base: body.config, vary: vary.map(({ field: f, values }) => ({ field: f, values })) } };
  try {
    const study = await api.submitStudy(request, token());
    openStudy(study.id, study);
    refreshStudies();
  } catch (err) {
    if (!(err instanceof ApiError)) {
      studyError("study", `could not submit: ${err.message}`);
    } else if (err.status === 422 && Array.isArray(err.detail)) {
      for (const e of err.detail) {
        const loc = (e.loc || []).slice(2).map(String); // drop "body", "config"
        if (loc[0] === "base") showError(["config", ...loc.slice(1)].join("."), e.msg);
        else if (loc[0] === "vary" && loc.length > 1) studyError(`vary.${vary[+loc[1]] ? vary[+loc[1]].k : 0}`, e.msg);
        else studyError("study", `${loc.join(".")}: ${e.msg}`);
      }
    } else if (err.status === 401) {
      askForToken(err.text || "a write token is needed");
    } else {
      studyError("study", `HTTP ${err.status}: ${err.text}`);
    }
  }
}

function describeVary(vary) {
  return vary.map((a) => `${a.field} = ${a.values.join(", ")}`).join(" × ");
}

export async function refreshStudies() {
  let page;
  try {
    page = await api.studies(50);
  } catch (err) {
    return;
  }
  const list = $("#studies");
  list.replaceChildren();
  for (const study of page.items) {
    const li = document.createElement("li");
    li.dataset.id = study.id;
    li.classList.toggle("current", study.id === state.studyId);
    const badge = document.createElement("span");
    badge.className = `state ${study.status}`;
    badge.textContent = study.status === "running" ? `running ${Math.round(100 * study.progress)}%` : study.status;
    const title = document.createElement("div");
    title.append(`${study.name || `study ${study.id.slice(0, 8)}`} `, badge);
    const meta = document.createElement("div");
    meta.className = "meta";
    meta.textContent = `${describeVary(study.vary)} · ${study.n_points} points`;
    li.append(title, meta);
    li.addEventListener("click", () => openStudy(study.id, study));
    list.append(li);
  }
}

/** Hide the study view (another view opens in the results pane). */
export function closeStudy() {
  if (state.pollTimer) clearTimeout(state.pollTimer);
  state.studyId = null;
  state.drawn = null;
  $("#study-panel").hidden = true;
  $("#study-figures").replaceChildren();
  for (const li of document.querySelectorAll("#studies li")) li.classList.remove("current");
}

export function openStudy(id, study) {
  closeStudy();
  document.dispatchEvent(new CustomEvent("biaxdem:open", { detail: "study" }));
  state.studyId = id;
  if (new URLSearchParams(location.search).get("study") !== id) history.replaceState(null, "", `?study=${encodeURIComponent(id)}`);
  for (const li of document.querySelectorAll("#studies li")) li.classList.toggle("current", li.dataset.id === id);
  $("#study-panel").hidden = false;
  if (study) showStudy(study);
  pollStudy();
}

function showStudy(study) {
  $("#study-title").textContent = study.name || `study ${study.id.slice(0, 8)}`;
  const badge = $("#study-state");
  badge.className = `state ${study.status}`;
  badge.textContent = study.status + (study.attempts > 1 ? ` (attempt ${study.attempts})` : "");
  $("#study-progress").value = study.status === "succeeded" ? 1 : study.progress;
  $("#study-cancel").hidden = !(study.status === "queued" || study.status === "running") || study.cancel_requested;
  const msg = $("#study-message");
  msg.classList.toggle("bad", study.status === "failed");
  msg.textContent = study.error ? `${study.error.type}: ${study.error.message}`
    : `${describeVary(study.vary)} · ${study.n_points} points${study.cancel_requested ? " · cancelling" : ""}`;
  if (study.points) drawPointTable(study);
}

function drawPointTable(study) {
  const fields = study.vary.map((a) => a.field);
  const head = $("#study-points thead tr");
  head.replaceChildren(...[...fields, "run", "B [N/m]", "B_initial [N/m]", "G [N/m]", "G_initial [N/m]",
    "z (non-rattler)", "reused", "wall [s]"].map((t) => {
    const th = document.createElement("th");
    th.textContent = t;
    return th;
  }));
  const body = $("#study-points tbody");
  body.replaceChildren();
  for (const point of study.points) {
    const tr = document.createElement("tr");
    tr.dataset.run = point.run_id || "";
    const cells = fields.map((f) => fmt(point.values[f]));
    for (const text of cells) tr.append(Object.assign(document.createElement("td"), { textContent: text }));
    const link = document.createElement("td");
    if (point.run_id) {
      const a = document.createElement("a");
      a.href = `/?run=${encodeURIComponent(point.run_id)}`;
      a.className = "point-run";
      a.textContent = `${point.run_id.slice(0, 8)} (${(point.run_outcome || point.run_status || "").replace("_", " ")})`;
      a.addEventListener("click", (event) => {
        event.preventDefault();
        if (state.openRun) state.openRun(point.run_id);
      });
      link.append(a);
    } else {
      link.textContent = "deleted";
    }
    tr.append(link);
    const p = point.parameters || {};
    const s = point.state || {};
    const t = point.tangent || {};
    const tail = [s.coordination_nonrattler, point.reused == null ? "–" : point.reused ? "yes" : "no", point.wall_seconds];
    if (point.fit_error) {
      // a failed point says why, in the error's words, instead of a bare "–"
      tr.classList.add("failed-point");
      const why = Object.assign(document.createElement("td"), { className: "bad", colSpan: 4,
        textContent: `identification failed: ${point.fit_error.error_type}: ${point.fit_error.message}` });
      tr.append(why);
    } else {
      for (const x of [p.B && p.B.value, t.B_initial, p.G && p.G.value, t.G_initial]) {
        tr.append(Object.assign(document.createElement("td"), { textContent: fmt(x) }));
      }
    }
    for (const x of tail) {
      tr.append(Object.assign(document.createElement("td"), { textContent: typeof x === "string" ? x : fmt(x) }));
    }
    body.append(tr);
  }
  $("#study-points").hidden = false;
}

async function pollStudy() {
  const id = state.studyId;
  let study;
  try {
    study = await api.study(id);
  } catch (err) {
    if (id === state.studyId) {
      if (err.status === 404) $("#study-message").textContent = `no study ${id}`;
      else state.pollTimer = setTimeout(pollStudy, 2000);
    }
    return;
  }
  if (id !== state.studyId) return;
  showStudy(study);
  if (study.status === "queued" || study.status === "running") {
    state.pollTimer = setTimeout(pollStudy, 500);
    return;
  }
  refreshStudies();
  document.dispatchEvent(new CustomEvent("biaxdem:runs-changed"));
  if (study.status === "succeeded" && study.fits && state.drawn !== id) {
    state.drawn = id;
    drawFits(study);
    document.body.dataset.study = id;
  }
}

function quantityLabel(name) {
  return name in STATE_LABEL ? STATE_LABEL[name] : `${name}${bracket(parameterUnit(name))}`;
}

function drawFits(study) {
  const box = $("#study-figures");
  box.replaceChildren();
  const against = study.vary[0].field;
  for (const [name, fit] of Object.entries(study.fits)) {
    const div = document.createElement("div");
    div.id = `fig-study-${name}`;
    div.className = "figure study";
    div.dataset.quantity = name;
    div.dataset.exponents = String(fit.series.filter((series) => series.power_law).length);
    const cell = document.createElement("div");
    cell.append(div);
    box.append(cell);
    const traces = [];
    const notes = [];
    fit.series.forEach((series, k) => {
      const color = SERIES_COLORS[k % SERIES_COLORS.length];
      const fixed = plotText(Object.entries(series.fixed).map(([f, v]) => `${f} = ${fmt(v)}`).join(", "));
      const runIds = series.x.map((x) => {
        const point = study.points.find((p) => p.values[against] === x
          && Object.entries(series.fixed).every(([f, v]) => p.values[f] === v));
        return point ? point.run_id : null;
      });
      traces.push({
        x: series.x, y: series.y, mode: "markers", type: "scatter", name: fixed || "points", meta: "points",
        marker: { color, size: 8 }, customdata: runIds,
        error_y: { type: "data", array: series.yerr.map((e) => (e == null ? 0 : e)), visible: true, color },
        hovertemplate: "%{x:.4g}: %{y:.4g}<br>run %{customdata}<extra></extra>",
      });
      const law = series.power_law;
      if (law) {
        const xs = series.x.filter((x) => x > 0);
        const lo = Math.min(...xs), hi = Math.max(...xs);
        const grid = Array.from({ length: 30 }, (_, i) => lo * (hi / lo) ** (i / 29));
        const excess = law.offset || 0; // z is fitted as its excess over the isostatic value
        // fitted through at least 3 points (solver/study.py), so the exponent has a standard error
        traces.push({
          x: grid, y: grid.map((x) => excess + law.prefactor * x ** law.exponent), mode: "lines", meta: "power-law",
          name: `${fixed ? `${fixed}: ` : ""}${excess ? `z − ${excess}` : "y"} ∝ ${against}^${fmt(law.exponent, 3)}`
            + ` ± ${fmt(law.exponent_stderr, 2)} (${law.n_points} points)`,
          line: { color, dash: "dash", width: 1.5 },
        });
      } else if (series.power_law_note) {
        notes.push(`${fixed ? `${fixed}: ` : ""}${series.power_law_note}`);
      }
    });
    const type = fit.log_axes ? "log" : "linear";
    // a log y axis only where every value is positive (A0 may be negative; z is fitted as z - 4)
    const positive = fit.series.every((series) => series.y.every((y) => y == null || y > 0));
    const yType = fit.log_axes && positive && name !== "coordination_nonrattler" ? "log" : "linear";
    if (notes.length) {
      // why a series has no exponent, under its figure
      cell.append(Object.assign(document.createElement("p"), { className: "note", textContent: notes.join("; ") }));
      div.dataset.note = notes.join("; ");
    }
    const layout = {
      title: { text: `${quantityLabel(name)} against ${against}`, font: { size: 14 } },
      margin: { l: 70, r: 20, t: 40, b: 50 },
      xaxis: { title: { text: `${against}${bracket(field(against).unit)}` }, type },
      yaxis: { title: { text: quantityLabel(name) }, type: yType },
      legend: { orientation: "h", y: -0.25 },
    };
    Plotly.newPlot(div, traces, layout, PLOT_CONFIG);
    div.on("plotly_click", (event) => {
      const runId = event.points && event.points[0] && event.points[0].customdata;
      if (runId && state.openRun) state.openRun(runId);
    });
  }
}

async function cancelStudy() {
  const id = state.studyId;
  if (!id) return;
  try {
    showStudy(await api.cancelStudy(id, token()));
  } catch (err) {
    if (err.status === 401) askForToken("cancelling needs the write token");
  }
}

/** Offer the numeric fields of /api/schema (schema.fields) for variation;
 * openRun(id) opens a point's run. */
export function initStudies({ schema, openRun }) {
  state.openRun = openRun;
  state.fields = Object.entries(schema.fields)
    .filter(([, f]) => f.type === "integer" || f.type === "number")
    .map(([path]) => path);
  fieldOptions($("#study-field-0"), false);
  fieldOptions($("#study-field-1"), true);
  $("#study-field-0").value = state.fields.includes("p0") ? "p0" : state.fields[0];
  $("#study-form").addEventListener("submit", submitStudy);
  $("#study-cancel").addEventListener("click", cancelStudy);
  $("#refresh-studies").addEventListener("click", refreshStudies);
  document.addEventListener("biaxdem:open", (event) => { if (event.detail !== "study") closeStudy(); });
}
