// biaxdem page: the form is prefilled from /api/defaults, a run is submitted to
// /api/runs and polled, then its curves, model and fit are drawn with plotly,
// and the packing snapshots of realization 0 (/api/runs/{id}/snapshots) are
// shown one at a time: disks, force chains, contact-normal rose.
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
  for (const id of ["fig-isotropic", "fig-pure_shear", "fig-anisotropy", "fig-packing", "fig-rose"]) {
    const el = document.getElementById(id);
    if (el.data) Plotly.purge(el);
    if (!el.closest("#packing-panel")) el.hidden = true;
  }
  $("#fit-panel").hidden = true;
  $("#packing-panel").hidden = true;
  delete document.body.dataset.packing;
  state.drawn = null;
  packing.runId = null;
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
      await draw(curves.curves, model.model, fit);
    } catch (err) {
      $("#run-message").textContent = `could not load the results: ${err.message}`;
      return;
    }
    try {
      await openPacking(id);
    } catch (err) {
      if (id === state.runId) $("#packing-note").textContent = `could not load the snapshots: ${err.message}`;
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


// ---------------------------------------------------------------- packing view
//
// One snapshot at a time.  Disks are polygons of one scatter trace each for
// the backbone and the rattlers (outlines separated by null, filled "toself"),
// with the periodic images of disks that cross the box edge.  A contact's
// segment runs from x_i to x_i - branch (the image of x_j in contact); shifted
// by every box translation and clipped by the box, it also gives the piece from
// x_j to x_j + branch on the other side when it crosses the boundary (and the
// third piece of one that crosses near a corner).  Force classes are traces of
// increasing width.

const packing = { runId: null, list: [], tests: [], cache: new Map(), shown: null, token: 0, timer: null };
const DISK_SIDES = 20;
// edges of f/<f>: classes [0, 0.5), [0.5, 1), [1, 1.5), [1.5, 2.5), >= 2.5
const FORCE_EDGES = [0.5, 1.0, 1.5, 2.5];
const FORCE_WIDTHS = [0.6, 1.3, 2.2, 3.4, 5.0];
const FORCE_COLORS = ["#c9a9a6", "#b5736b", "#9e3d33", "#7f1d14", "#4d0a05"];
const ROSE_BINS = 36;
const SNAPSHOT_CACHE = 24;

function clipSegment(x0, y0, x1, y1, Lx, Ly) {
  // Liang-Barsky: the part of the segment inside [0, Lx] x [0, Ly], or null
  let t0 = 0, t1 = 1;
  const dx = x1 - x0, dy = y1 - y0;
  for (const [p, q] of [[-dx, x0], [dx, Lx - x0], [-dy, y0], [dy, Ly - y0]]) {
    if (p === 0) {
      if (q < 0) return null;
    } else {
      const t = q / p;
      if (p < 0) { if (t > t0) t0 = t; } else if (t < t1) t1 = t;
    }
  }
  if (!(t0 < t1)) return null;
  return [x0 + t0 * dx, y0 + t0 * dy, x0 + t1 * dx, y0 + t1 * dy];
}

function contactPieces(snap) {
  // per force class: x, y arrays of clipped pieces separated by null
  const { pos, branch, force, contact_i: ci, Lx, Ly } = snap;
  const m = force.length;
  const mean = m ? force.reduce((a, b) => a + b, 0) / m : 1;
  const classes = FORCE_WIDTHS.map(() => ({ x: [], y: [], n: 0 }));
  let pieces = 0, crossing = 0;
  for (let c = 0; c < m; c++) {
    const [xi, yi] = pos[ci[c]];
    const [lx, ly] = branch[c];
    const ratio = force[c] / mean;
    let k = 0;
    while (k < FORCE_EDGES.length && ratio >= FORCE_EDGES[k]) k++;
    const cls = classes[k];
    let here = 0;
    for (const sx of [0, -Lx, Lx]) {
      for (const sy of [0, -Ly, Ly]) {
        const piece = clipSegment(xi + sx, yi + sy, xi - lx + sx, yi - ly + sy, Lx, Ly);
        if (!piece) continue;
        cls.x.push(piece[0], piece[2], null);
        cls.y.push(piece[1], piece[3], null);
        here++;
      }
    }
    cls.n++;
    pieces += here;
    if (here > 1) crossing++;
  }
  return { classes, pieces, crossing, mean };
}

function diskOutlines(snap) {
  const { pos, radius, rattler, Lx, Ly } = snap;
  const backbone = { x: [], y: [] }, rattlers = { x: [], y: [] };
  const cos = [], sin = [];
  for (let s = 0; s <= DISK_SIDES; s++) {
    cos.push(Math.cos((2 * Math.PI * s) / DISK_SIDES));
    sin.push(Math.sin((2 * Math.PI * s) / DISK_SIDES));
  }
  let images = 0;
  for (let p = 0; p < radius.length; p++) {
    const [x, y] = pos[p];
    const r = radius[p];
    const target = rattler[p] ? rattlers : backbone;
    const xs = [0], ys = [0];
    if (x - r < 0) xs.push(Lx); else if (x + r > Lx) xs.push(-Lx);
    if (y - r < 0) ys.push(Ly); else if (y + r > Ly) ys.push(-Ly);
    for (const sx of xs) {
      for (const sy of ys) {
        if (sx || sy) images++;
        for (let s = 0; s <= DISK_SIDES; s++) {
          target.x.push(x + sx + r * cos[s]);
          target.y.push(y + sy + r * sin[s]);
        }
        target.x.push(null);
        target.y.push(null);
      }
    }
  }
  return { backbone, rattlers, images };
}

function fabricOf(snap) {
  // F = (1/m) sum_c n n over the contacts (unweighted, trace 1), n = branch/|branch|
  let fxx = 0, fyy = 0, fxy = 0;
  const angles = [];
  for (const [lx, ly] of snap.branch) {
    const len = Math.hypot(lx, ly);
    const nx = lx / len, ny = ly / len;
    fxx += nx * nx; fyy += ny * ny; fxy += nx * ny;
    const deg = (Math.atan2(ny, nx) * 180) / Math.PI;
    angles.push((deg + 360) % 360, (deg + 540) % 360);
  }
  const m = snap.branch.length || 1;
  fxx /= m; fyy /= m; fxy /= m;
  return {
    fxx, fyy, fxy, angles,
    ratio: (fxx - fyy) / (fxx + fyy),
    // P(theta) = (1/2pi)(1 + a cos 2(theta - theta_a)) has this second moment
    a: 2 * Math.hypot(fxx - fyy, 2 * fxy),
    thetaA: ((0.5 * Math.atan2(2 * fxy, fxx - fyy) * 180) / Math.PI + 180) % 180,
  };
}

function strainText(info) {
  const name = info.strain_name === "gamma" ? "γ" : "ε_v";
  return `${name} = ${info.strain == null ? "–" : info.strain.toFixed(5)}`;
}

function drawPackingFigure(snap, info) {
  const el = $("#fig-packing");
  const disks = diskOutlines(snap);
  const contacts = contactPieces(snap);
  const labels = ["f/⟨f⟩ < 0.5", "f/⟨f⟩ 0.5–1", "f/⟨f⟩ 1–1.5", "f/⟨f⟩ 1.5–2.5", "f/⟨f⟩ ≥ 2.5"];
  const traces = [
    { x: disks.backbone.x, y: disks.backbone.y, mode: "lines", fill: "toself", name: "disks",
      fillcolor: "rgba(31, 95, 168, 0.10)", line: { color: "#8c99a6", width: 0.6 }, hoverinfo: "skip",
      meta: "disks" },
    { x: disks.rattlers.x, y: disks.rattlers.y, mode: "lines", fill: "toself", name: "rattlers",
      fillcolor: "rgba(242, 166, 35, 0.55)", line: { color: "#b87400", width: 0.8 }, hoverinfo: "skip",
      meta: "rattlers" },
  ];
  contacts.classes.forEach((cls, k) => {
    if (!cls.n) return;
    traces.push({ x: cls.x, y: cls.y, mode: "lines", name: labels[k], hoverinfo: "skip", meta: `force-${k}`,
      line: { color: FORCE_COLORS[k], width: FORCE_WIDTHS[k] } });
  });
  const layout = {
    title: { text: `${TEST_LABEL[info.test]} at ${strainText(info)} (record ${info.record}, t = ${fmt(info.time)} s)`,
      font: { size: 14 } },
    xaxis: { range: [0, snap.Lx], title: { text: "x [m]" }, showgrid: false, zeroline: false, constrain: "domain" },
    yaxis: { range: [0, snap.Ly], title: { text: "y [m]" }, showgrid: false, zeroline: false,
      scaleanchor: "x", scaleratio: 1, constrain: "domain" },
    shapes: [{ type: "rect", xref: "x", yref: "y", x0: 0, y0: 0, x1: snap.Lx, y1: snap.Ly,
      line: { color: "#1d232a", width: 1 } }],
    legend: { font: { size: 11 } },
    margin: { t: 40, r: 10, b: 50, l: 60 },
    plot_bgcolor: "white",
  };
  const nRattlers = snap.rattler.filter(Boolean).length;
  Object.assign(el.dataset, {
    disks: String(snap.radius.length), diskImages: String(disks.images), rattlers: String(nRattlers),
    contacts: String(snap.force.length), segments: String(contacts.pieces), crossing: String(contacts.crossing),
  });
  return Plotly.react(el, traces, layout, PLOT_CONFIG).then(() => ({ contacts, nRattlers }));
}

function drawRose(snap, info) {
  const el = $("#fig-rose");
  const fabric = fabricOf(snap);
  const width = 360 / ROSE_BINS;
  const counts = new Array(ROSE_BINS).fill(0);
  for (const deg of fabric.angles) counts[Math.min(ROSE_BINS - 1, Math.floor(deg / width))]++;
  const centers = counts.map((_, k) => (k + 0.5) * width);
  const mean = fabric.angles.length / ROSE_BINS;
  const curve = [];
  for (let deg = 0; deg <= 360; deg += 2) {
    curve.push(mean * (1 + fabric.a * Math.cos((2 * (deg - fabric.thetaA) * Math.PI) / 180)));
  }
  const traces = [
    { type: "barpolar", theta: centers, r: counts, width: counts.map(() => width), name: "contact normals",
      marker: { color: "rgba(31, 95, 168, 0.55)", line: { color: "#1f5fa8", width: 0.5 } }, meta: "rose",
      hovertemplate: "%{theta:.0f}°: %{r} normals<extra></extra>" },
    { type: "scatterpolar", mode: "lines", theta: curve.map((_, k) => 2 * k), r: curve,
      name: "(2m/36)(1 + a cos 2(θ − θ_a))", line: { color: COLORS.model, width: 2 }, meta: "fabric",
      hoverinfo: "skip" },
  ];
  const layout = {
    title: { text: `Contact normals n and −n per ${width}° bin: (F_xx − F_yy)/(F_xx + F_yy) = `
      + `${fabric.ratio.toFixed(4)}`, font: { size: 14 } },
    polar: { angularaxis: { direction: "counterclockwise", rotation: 0, dtick: 45 },
      radialaxis: { angle: 90, tickangle: 90 } },
    legend: { orientation: "h", y: -0.1, font: { size: 11 } },
    margin: { t: 50, r: 30, b: 60, l: 30 },
    showlegend: true,
  };
  Object.assign(el.dataset, { normals: String(fabric.angles.length), anisotropy: String(fabric.ratio),
    deviatoric: String(fabric.a), direction: String(fabric.thetaA) });
  return Plotly.react(el, traces, layout, PLOT_CONFIG).then(() => fabric);
}

function markStrain(info) {
  // a dashed line at the snapshot's strain on both panels of its test's figure
  for (const test of ["isotropic", "pure_shear"]) {
    const el = document.getElementById(`fig-${test}`);
    if (!el.data || el.hidden) continue;
    const shapes = test !== info.test || info.strain == null ? [] : ["x", "x2"].map((xref) => ({
      type: "line", xref, yref: "paper", x0: info.strain, x1: info.strain, y0: 0, y1: 1,
      line: { color: "#b87400", width: 1.5, dash: "dot" } }));
    Plotly.relayout(el, { shapes });
  }
}

async function fetchSnapshot(runId, k) {
  const key = `${runId}/${k}`;
  if (packing.cache.has(key)) return packing.cache.get(key);
  const snap = await getJSON(`/api/runs/${runId}/snapshots/${k}`);
  packing.cache.set(key, snap);
  while (packing.cache.size > SNAPSHOT_CACHE) packing.cache.delete(packing.cache.keys().next().value);
  return snap;
}

function currentSnapshots() {
  const test = $("#snap-test").value;
  return packing.list.filter((s) => s.test === test);
}

function sliderLabel() {
  const info = currentSnapshots()[Number($("#snap-slider").value)];
  if (info) $("#snap-label").textContent = `${strainText(info)} · ${Number($("#snap-slider").value) + 1} of `
    + `${currentSnapshots().length}`;
  return info;
}

async function showSnapshot() {
  const runId = packing.runId;
  const info = sliderLabel();
  if (!info || !runId) return;
  const token = ++packing.token;
  const snap = await fetchSnapshot(runId, info.index);
  if (token !== packing.token || runId !== state.runId) return;
  const [drawn, fabric] = await Promise.all([drawPackingFigure(snap, info), drawRose(snap, info)]);
  if (token !== packing.token) return;
  markStrain(info);
  $("#snap-realization").textContent = String(info.realization);
  const n = snap.radius.length;
  $("#packing-note").textContent = [
    `${n} disks (${drawn.nRattlers} rattlers, in orange: fewer than 3 contacts, removed iteratively), `
      + `${snap.force.length} contacts, ${drawn.contacts.crossing} of them across the periodic boundary `
      + "(drawn at both sides of the box); line width by f/⟨f⟩, "
      + `⟨f⟩ = ${fmt(drawn.contacts.mean)} N. Stress sigma_v = ${fmt(info.sigma_v)} N/m, `
      + `sigma_dev = ${fmt(info.sigma_dev)} N/m.`,
    `Fabric of the contact normals, F = (1/m) Σ_c n⊗n (unweighted, trace 1; the curves' F is weighted by `
      + `particle area): (F_xx − F_yy)/(F_xx + F_yy) = ${fabric.ratio.toFixed(4)}; deviatoric `
      + `a = 2 √((F_xx − F_yy)² + 4 F_xy²) = ${fabric.a.toFixed(4)} along θ_a = ${fabric.thetaA.toFixed(1)}°.`,
  ].join("\n");
  packing.shown = info.index;
  document.body.dataset.packing = String(info.index);
}

function selectTest() {
  const slider = $("#snap-slider");
  const list = currentSnapshots();
  slider.max = String(Math.max(0, list.length - 1));
  slider.value = String(Math.max(0, list.length - 1));
  slider.disabled = list.length < 2;
  return showSnapshot();
}

async function openPacking(runId) {
  const listing = await getJSON(`/api/runs/${runId}/snapshots`);
  if (runId !== state.runId) return;
  packing.runId = runId;
  packing.list = listing.snapshots;
  packing.tests = [...new Set(packing.list.map((s) => s.test))];
  const panel = $("#packing-panel");
  if (!packing.list.length) {
    panel.hidden = true;
    return;
  }
  const select = $("#snap-test");
  select.replaceChildren(...packing.tests.map((test) => {
    const option = document.createElement("option");
    option.value = test;
    option.textContent = TEST_LABEL[test];
    return option;
  }));
  select.value = packing.tests.includes("pure_shear") ? "pure_shear" : packing.tests[0];
  panel.hidden = false;
  await selectTest();
}

function onSlider() {
  sliderLabel();
  if (packing.timer) clearTimeout(packing.timer);
  packing.timer = setTimeout(() => showSnapshot().catch((err) => {
    $("#packing-note").textContent = `could not load the snapshot: ${err.message}`;
  }), 60);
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
  $("#snap-slider").addEventListener("input", onSlider);
  $("#snap-test").addEventListener("change", () => selectTest().catch((err) => {
    $("#packing-note").textContent = `could not load the snapshot: ${err.message}`;
  }));
  await refreshRuns();
  const wanted = new URLSearchParams(location.search).get("run");
  if (wanted) openRun(wanted, null, false);
  document.body.dataset.ready = "1";
}

document.addEventListener("DOMContentLoaded", start);
