// biaxdem page: the form is prefilled from /api/defaults, a run is submitted to
// /api/runs and polled, then its curves, model and fit are drawn with plotly.
// Inputs are named by the dotted path of their field in the request body
// ("config.material.k"), so a 422's loc ["body", "config", "material", "k"]
// finds its input directly.
"use strict";

// base: the experiment the form edits (the defaults, or a reopened run's config)
const state = { defaults: null, base: null, limits: null, runId: null, pollTimer: null, drawn: null };

const $ = (sel) => document.querySelector(sel);
const form = $("#run-form");

const UNITS = { B: "N/m", G: "N/m", s_max: "1", A_max: "N/m", beta_a: "1", A0: "N/m" };
const STRAIN_LABEL = { eps_v: "volumetric strain eps_v", gamma: "shear strain gamma" };
const TEST_LABEL = { isotropic: "Isotropic compression", pure_shear: "Pure shear" };
const COLORS = { single: "#8a8f96", mean: "#1f5fa8", band: "rgba(31, 95, 168, 0.18)", model: "#d1495b" };

function getPath(obj, path) {
  return path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), obj);
}

function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) {
    if (o[k] == null || typeof o[k] !== "object") o[k] = {};
    o = o[k];
  }
  o[keys[keys.length - 1]] = value;
}

function deepMerge(target, extra) {
  for (const [k, v] of Object.entries(extra)) {
    if (v && typeof v === "object" && !Array.isArray(v) && target[k] && typeof target[k] === "object") {
      deepMerge(target[k], v);
    } else {
      target[k] = v;
    }
  }
  return target;
}

function authHeaders() {
  const token = form.elements.token.value.trim();
  return token ? { Authorization: `Bearer ${token}` } : {};
}

async function getJSON(url) {
  const response = await fetch(url, { headers: { Accept: "application/json" } });
  if (!response.ok) throw Object.assign(new Error(`${url}: HTTP ${response.status}`), { status: response.status });
  return response.json();
}

// ---------------------------------------------------------------- the form

function fillForm(config, name) {
  state.base = config;
  for (const el of form.querySelectorAll("[name^='config.']")) {
    const value = getPath({ config }, el.name);
    el.value = value == null ? "" : String(value);
  }
  form.elements.name.value = name || "";
  form.elements.advanced.value = "";
  clearErrors();
}

function clearErrors() {
  for (const el of form.querySelectorAll(".error")) el.textContent = "";
  for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
}

function showError(path, message) {
  // the field itself, else its nearest enclosing field on the form, else the
  // advanced JSON (a field that only it can set), else the form
  let p = path;
  const onForm = (q) => form.querySelector(`[data-error-for="${CSS.escape(q)}"]`);
  if (path.startsWith("config.") && !onForm(path) && form.elements.advanced.value.trim()) {
    const parent = path.slice(0, path.lastIndexOf("."));
    if (!onForm(parent) || parent === "config") {
      message = `${path.slice("config.".length)}: ${message}`;
      p = "advanced";
    }
  }
  while (p) {
    const slot = form.querySelector(`[data-error-for="${CSS.escape(p)}"]`);
    if (slot) {
      slot.textContent = slot.textContent ? `${slot.textContent}; ${message}` : message;
      const input = form.elements[p];
      if (input && input.setAttribute) input.setAttribute("aria-invalid", "true");
      return;
    }
    p = p.includes(".") ? p.slice(0, p.lastIndexOf(".")) : "";
  }
  const box = $("#form-error");
  const where = path ? `${path}: ` : "";
  box.textContent = box.textContent ? `${box.textContent}\n${where}${message}` : `${where}${message}`;
}

function readForm() {
  const body = { name: form.elements.name.value, config: structuredClone(state.base) };
  for (const el of form.querySelectorAll("[name^='config.']")) {
    const raw = el.value.trim();
    if (el.tagName === "SELECT") {
      setPath(body, el.name, raw);
    } else if (raw === "") {
      setPath(body, el.name, getPath({ config: state.defaults }, el.name) ?? null); // empty: the default
    } else {
      const num = Number(raw);
      // a non-number goes to the server as typed: its 422 names the field
      setPath(body, el.name, Number.isFinite(num) ? num : raw);
    }
  }
  const advanced = form.elements.advanced.value.trim();
  if (advanced) {
    let extra;
    try {
      extra = JSON.parse(advanced);
    } catch (err) {
      throw Object.assign(new Error(`not valid JSON: ${err.message}`), { field: "advanced" });
    }
    if (!extra || typeof extra !== "object" || Array.isArray(extra)) {
      throw Object.assign(new Error("must be a JSON object of experiment fields"), { field: "advanced" });
    }
    deepMerge(body.config, extra);
  }
  return body;
}

async function submitRun(event) {
  event.preventDefault();
  clearErrors();
  $("#form-error").textContent = "";
  let body;
  try {
    body = readForm();
  } catch (err) {
    showError(err.field || "", err.message);
    return;
  }
  const button = $("#submit");
  button.disabled = true;
  try {
    const response = await fetch("/api/runs", {
      method: "POST",
      headers: { "Content-Type": "application/json", Accept: "application/json", ...authHeaders() },
      body: JSON.stringify(body),
    });
    const payload = await response.json().catch(() => ({}));
    if (response.status === 202) {
      openRun(payload.id, payload);
      refreshRuns();
    } else if (response.status === 422 && Array.isArray(payload.detail)) {
      for (const err of payload.detail) {
        const loc = (err.loc || []).slice(1).map(String); // drop "body"
        showError(loc.join("."), err.msg);
      }
    } else if (response.status === 401) {
      $("#token-row").hidden = false;
      showError("token", payload.detail || "a write token is needed");
    } else {
      const detail = typeof payload.detail === "string" ? payload.detail : JSON.stringify(payload.detail);
      showError("", `HTTP ${response.status}: ${detail || response.statusText}`);
    }
  } catch (err) {
    showError("", `could not submit: ${err.message}`);
  } finally {
    button.disabled = false;
  }
}

// ---------------------------------------------------------------- runs

function describe(run) {
  const c = run.config || {};
  const real = c.kind === "isotropic" ? c.iso_realizations
    : c.kind === "pure_shear" ? c.shear_realizations : `${c.iso_realizations}+${c.shear_realizations}`;
  return `${c.kind}, N=${c.n_particles}, R=${real}, seed ${c.seed}`;
}

async function refreshRuns() {
  let page;
  try {
    page = await getJSON("/api/runs?limit=50");
  } catch (err) {
    return;
  }
  const list = $("#runs");
  list.replaceChildren();
  for (const run of page.items) {
    const li = document.createElement("li");
    li.dataset.id = run.id;
    if (run.id === state.runId) li.classList.add("current");
    const title = document.createElement("div");
    const state_ = document.createElement("span");
    state_.className = `state ${run.status}`;
    state_.textContent = run.status === "running" ? `running ${Math.round(100 * run.progress)}%` : run.status;
    title.append(`${run.name || run.id.slice(0, 8)} `, state_);
    const meta = document.createElement("div");
    meta.className = "meta";
    meta.textContent = `${describe(run)} · ${new Date(run.created_at).toLocaleString()}`;
    li.append(title, meta);
    li.addEventListener("click", () => openRun(run.id, run, true));
    list.append(li);
  }
}

function showStatus(run) {
  $("#run-status").hidden = false;
  $("#placeholder").hidden = true;
  $("#run-title").textContent = run.name || `run ${run.id.slice(0, 8)}`;
  const badge = $("#run-state");
  badge.className = `state ${run.status}`;
  badge.textContent = run.status + (run.attempts > 1 ? ` (attempt ${run.attempts})` : "");
  $("#run-progress").value = run.status === "succeeded" ? 1 : run.progress;
  $("#cancel").hidden = !(run.status === "queued" || run.status === "running") || run.cancel_requested;
  const msg = $("#run-message");
  msg.classList.toggle("bad", run.status === "failed");
  if (run.error) {
    msg.textContent = `${run.error.type}: ${run.error.message}`;
  } else if (run.status === "running" || run.status === "queued") {
    msg.textContent = `${describe(run)}${run.cancel_requested ? " · cancelling" : ""}`;
  } else {
    msg.textContent = describe(run);
  }
}

function hideResults() {
  for (const id of ["fig-isotropic", "fig-pure_shear", "fig-anisotropy"]) {
    const el = document.getElementById(id);
    if (el.data) Plotly.purge(el);
    el.hidden = true;
  }
  $("#fit-panel").hidden = true;
  state.drawn = null;
}

function openRun(id, run, intoForm) {
  if (state.pollTimer) clearTimeout(state.pollTimer);
  state.runId = id;
  hideResults();
  for (const li of document.querySelectorAll("#runs li")) li.classList.toggle("current", li.dataset.id === id);
  if (intoForm && run && run.config) fillForm(run.config, run.name);
  if (run) showStatus(run);
  poll();
}

async function poll() {
  const id = state.runId;
  let run;
  try {
    run = await getJSON(`/api/runs/${id}`);
  } catch (err) {
    if (err.status === 404) {
      $("#run-message").textContent = `no run ${id}`;
    } else if (id === state.runId) {
      state.pollTimer = setTimeout(poll, 2000);
    }
    return;
  }
  if (id !== state.runId) return;
  showStatus(run);
  if (run.status === "queued" || run.status === "running") {
    state.pollTimer = setTimeout(poll, 500);
    return;
  }
  refreshRuns();
  if (run.status === "succeeded" && state.drawn !== id) {
    state.drawn = id;
    try {
      const [curves, model, fit] = await Promise.all([
        getJSON(`/api/runs/${id}/curves`), getJSON(`/api/runs/${id}/model`), getJSON(`/api/runs/${id}/fit`),
      ]);
      if (id !== state.runId) return;
      const failures = curves.failures || [];
      if (failures.length) {
        const first = failures[0];
        $("#run-message").textContent += `\n${failures.length} realization test${failures.length === 1 ? "" : "s"} `
          + `failed and left out of the statistics; first: realization ${first.index} (${first.test}, ${first.stage}): `
          + `${first.error_type}: ${first.message}`;
      }
      draw(curves.curves, model.model, fit);
    } catch (err) {
      $("#run-message").textContent = `could not load the results: ${err.message}`;
    }
  }
}

async function cancelRun() {
  const id = state.runId;
  if (!id) return;
  const response = await fetch(`/api/runs/${id}/cancel`, { method: "POST", headers: authHeaders() });
  if (response.status === 401) {
    $("#token-row").hidden = false;
    showError("token", "cancelling needs the write token");
    return;
  }
  if (response.ok) showStatus(await response.json());
}

// ---------------------------------------------------------------- figures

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

const PLOT_CONFIG = { responsive: true, displaylogo: false };

function drawTest(test, ens, modelTest) {
  const el = document.getElementById(`fig-${test}`);
  el.hidden = false;
  const traces = [
    ...stressTraces(ens, modelTest, "sigma_v", "x", "y", true),
    ...stressTraces(ens, modelTest, "sigma_dev", "x2", "y2", false),
  ];
  const xlabel = STRAIN_LABEL[ens.strain_name] || ens.strain_name;
  const layout = {
    title: { text: `${TEST_LABEL[test]}: ${ens.n_ok} realization${ens.n_ok === 1 ? "" : "s"}` },
    grid: { rows: 1, columns: 2, pattern: "independent" },
    xaxis: { title: { text: xlabel } }, yaxis: { title: { text: "sigma_v [N/m]" } },
    xaxis2: { title: { text: xlabel } }, yaxis2: { title: { text: "sigma_dev [N/m]" } },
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
    xaxis: { title: { text: STRAIN_LABEL.gamma } }, yaxis: { title: { text: "A/(2B) [-]" } },
    legend: { orientation: "h", y: -0.25 }, margin: { t: 50, r: 20, b: 90, l: 70 },
  };
  return Plotly.newPlot(el, traces, layout, PLOT_CONFIG);
}

function fmt(x) {
  if (x == null) return "–";
  const a = Math.abs(x);
  return a !== 0 && (a < 1e-3 || a >= 1e5) ? x.toExponential(3) : x.toPrecision(4);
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
    for (const text of [name, fmt(p.value), fmt(p.stderr), UNITS[name] || "", quality]) {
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
      parts.push(`${test}: model vs mean RMS error sigma_v ${fmt(100 * e.sigma_v)}%, sigma_dev ${fmt(100 * e.sigma_dev)}% of ${fmt(e.stress_scale)} N/m`);
    } else if (e && e.message) {
      parts.push(`${test}: ${e.error_type}: ${e.message}`);
    }
  }
  note.textContent = parts.join("\n");
}

async function draw(curves, model, fitOut) {
  const pending = [];
  for (const test of ["isotropic", "pure_shear"]) {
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
  document.body.dataset.drawn = state.runId;
}

// ---------------------------------------------------------------- start

async function start() {
  try {
    [state.defaults, state.limits] = await Promise.all([getJSON("/api/defaults"), getJSON("/api/limits")]);
  } catch (err) {
    $("#form-error").textContent = `could not load the defaults: ${err.message}`;
    return;
  }
  fillForm(state.defaults, "");
  const lim = state.limits;
  form.elements["config.n_particles"].max = lim.max_particles;
  form.elements["config.iso_realizations"].max = lim.max_realizations;
  form.elements["config.shear_realizations"].max = lim.max_realizations;
  $("#token-row").hidden = !lim.writes_need_token;
  form.elements.token.value = sessionStorage.getItem("biaxdem-token") || "";
  form.elements.token.addEventListener("change", () => sessionStorage.setItem("biaxdem-token", form.elements.token.value));
  form.addEventListener("submit", submitRun);
  $("#reset").addEventListener("click", () => fillForm(state.defaults, ""));
  $("#cancel").addEventListener("click", cancelRun);
  $("#refresh-runs").addEventListener("click", refreshRuns);
  await refreshRuns();
  const wanted = new URLSearchParams(location.search).get("run");
  if (wanted) openRun(wanted, null, false);
  document.body.dataset.ready = "1";
}

document.addEventListener("DOMContentLoaded", start);
