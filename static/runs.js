// Runs: owns the list of runs (with the overlay's selection checkboxes), the
// open run (its status panel, polling it while it is queued or running,
// cancelling it) and, once it has succeeded, loading its results into the
// plots, the validation view and the packing view.  Opening a run closes the
// study and overlay views ("biaxdem:open" events), and the reverse.

import { api } from "./api.js";
import { askForToken, fillForm, token } from "./form.js";
import { isPicked, pick } from "./overlay.js";
import { clearPacking, openPacking } from "./packing.js";
import { clearPlots, drawResults } from "./plots.js";
import { clearValidation, drawValidation } from "./validation.js";

// runId: the open run; drawn: the run whose results are drawn
const state = { runId: null, pollTimer: null, drawn: null };
const $ = (sel) => document.querySelector(sel);

function describe(run) {
  // the list of runs carries no config (a run's own record does)
  if (!run.config) return run.kind;
  const c = run.config;
  const real = c.kind === "isotropic" ? c.iso_realizations
    : c.kind === "pure_shear" ? c.shear_realizations : `${c.iso_realizations}+${c.shear_realizations}`;
  const paths = (c.validation || []).length;
  const validated = paths ? `, ${paths} validation path${paths === 1 ? "" : "s"} x ${c.validation_realizations}` : "";
  return `${c.kind}, N=${c.n_particles}, R=${real}${validated}, seed ${c.seed}`;
}

export async function refreshRuns() {
  let page;
  try {
    page = await api.runs(50);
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
    const badge = document.createElement("span");
    badge.className = `state ${outcomeOf(run)}`;
    badge.textContent = run.status === "running" ? `running ${Math.round(100 * run.progress)}%` : outcomeText(run);
    if (run.identification_error) badge.title = `${run.identification_error.type}: ${run.identification_error.message}`;
    const box = document.createElement("input");
    Object.assign(box, { type: "checkbox", className: "overlay-pick", title: "select for the overlay",
      checked: isPicked(run.id) });
    box.addEventListener("click", (event) => event.stopPropagation());
    box.addEventListener("change", () => pick(run.id, run.name || run.id.slice(0, 8), box.checked));
    title.append(box, `${run.name || run.id.slice(0, 8)} `, badge);
    const meta = document.createElement("div");
    meta.className = "meta";
    const inStudy = run.study_id ? ` · point ${run.study_point} of study ${run.study_id.slice(0, 8)}` : "";
    meta.textContent = `${describe(run)}${inStudy} · ${new Date(run.created_at).toLocaleString()}`;
    li.append(title, meta);
    li.addEventListener("click", () => openRun(run.id, run, true));
    list.append(li);
  }
}

// what a run found (its outcome, service/states.py): a succeeded run whose
// identification failed is never shown as a plain success
const outcomeOf = (run) => run.outcome || run.status;
const outcomeText = (run) => outcomeOf(run).replace("_", " ");

/** Progress beside the Run button, where the user looks after clicking it. */
function showNearProgress(run) {
  const near = $("#submit-progress");
  const active = run.status === "queued" || run.status === "running";
  near.hidden = !active && near.dataset.run !== run.id;
  near.dataset.run = run.id;
  $("#submit-progress-bar").value = run.status === "succeeded" ? 1 : run.progress;
  $("#submit-progress-text").textContent = active
    ? `${run.name || `run ${run.id.slice(0, 8)}`}: ${run.progress_text || `${Math.round(100 * run.progress)} %`}`
    : `${run.name || `run ${run.id.slice(0, 8)}`}: ${outcomeText(run)}`;
  $("#submit-progress").classList.toggle("bad", run.status === "failed" || outcomeOf(run) === "identification_failed");
}

function showStatus(run) {
  $("#run-status").hidden = false;
  $("#placeholder").hidden = true;
  $("#run-title").textContent = run.name || `run ${run.id.slice(0, 8)}`;
  const badge = $("#run-state");
  badge.className = `state ${outcomeOf(run)}`;
  badge.textContent = outcomeText(run) + (run.attempts > 1 ? ` (attempt ${run.attempts})` : "");
  $("#run-progress").value = run.status === "succeeded" ? 1 : run.progress;
  $("#cancel").hidden = !(run.status === "queued" || run.status === "running") || run.cancel_requested;
  showNearProgress(run);
  const msg = $("#run-message");
  msg.classList.toggle("bad", run.status === "failed" || outcomeOf(run) === "identification_failed");
  if (run.error) {
    msg.textContent = `${run.error.type}: ${run.error.message}`;
  } else if (run.identification_error) {
    msg.textContent = `The simulations finished, the identification failed: ${run.identification_error.type}: `
      + `${run.identification_error.message}`;
  } else if (run.status === "running" || run.status === "queued") {
    msg.textContent = `${run.progress_text ? `${run.progress_text}\n` : ""}${describe(run)}`
      + `${run.cancel_requested ? " · cancelling" : ""}`;
  } else {
    msg.textContent = describe(run);
  }
}

/** The banner of a failed identification, in the words of solver/present.py. */
function showOutcome(fitOut) {
  const failed = fitOut && fitOut.presentation && fitOut.presentation.identification;
  $("#outcome-banner").hidden = !failed;
  if (!failed) return;
  $("#outcome-headline").textContent = failed.headline;
  $("#outcome-error").textContent = failed.error;
  $("#outcome-advice").textContent = failed.advice;
}

function hideResults() {
  $("#outcome-banner").hidden = true;
  clearPlots();
  clearValidation();
  clearPacking();
  state.drawn = null;
}

/** Open run id (run: its record if known; intoForm: load its config into the form). */
export function openRun(id, run, intoForm) {
  if (state.pollTimer) clearTimeout(state.pollTimer);
  document.dispatchEvent(new CustomEvent("biaxdem:open", { detail: "run" }));
  state.runId = id;
  // the address bar names the open run, so that it can be shared or reloaded
  if (new URLSearchParams(location.search).get("run") !== id) history.replaceState(null, "", `?run=${encodeURIComponent(id)}`);
  hideResults();
  for (const li of document.querySelectorAll("#runs li")) li.classList.toggle("current", li.dataset.id === id);
  if (intoForm && run && run.config) fillForm(run.config, run.name);
  if (run) showStatus(run);
  poll(intoForm && !(run && run.config));
}

async function poll(fillFromRecord = false) {
  const id = state.runId;
  let run;
  try {
    run = await api.run(id);
  } catch (err) {
    if (err.status === 404) {
      $("#run-message").textContent = `no run ${id}`;
    } else if (id === state.runId) {
      state.pollTimer = setTimeout(() => poll(fillFromRecord), 2000);
    }
    return;
  }
  if (id !== state.runId) return;
  if (fillFromRecord) fillForm(run.config, run.name);
  showStatus(run);
  if (run.status === "queued" || run.status === "running") {
    state.pollTimer = setTimeout(poll, 500);
    return;
  }
  refreshRuns();
  if (run.status === "succeeded" && state.drawn !== id) {
    state.drawn = id;
    try {
      const [curves, model, fit, validation, models] = await Promise.all(
        [api.curves(id), api.model(id), api.fit(id), api.validation(id), api.models(id)]);
      if (id !== state.runId) return;
      const failures = curves.failures || [];
      if (failures.length) {
        const first = failures[0];
        $("#run-message").textContent += `\n${failures.length} realization test${failures.length === 1 ? "" : "s"} `
          + `failed and left out of the statistics; first: realization ${first.index} (${first.test}, ${first.stage}): `
          + `${first.error_type}: ${first.message}`;
      }
      showOutcome(fit);
      await drawResults(curves.curves, model.model, fit);
      await drawValidation(curves.curves, model.model, fit, validation.validation, models.models);
      if (id === state.runId) document.body.dataset.drawn = id;
    } catch (err) {
      $("#run-message").textContent = `could not load the results: ${err.message}`;
      return;
    }
    try {
      if (id === state.runId) await openPacking(id);
    } catch (err) {
      if (id === state.runId) $("#packing-note").textContent = `could not load the snapshots: ${err.message}`;
    }
  }
}

export async function cancelRun() {
  const id = state.runId;
  if (!id) return;
  try {
    showStatus(await api.cancel(id, token()));
  } catch (err) {
    if (err.status === 401) askForToken("cancelling needs the write token");
  }
}

/** Close the open run (another view opens in the results pane). */
function closeRun() {
  if (state.pollTimer) clearTimeout(state.pollTimer);
  state.runId = null;
  hideResults();
  $("#run-status").hidden = true;
  $("#placeholder").hidden = true;
  for (const li of document.querySelectorAll("#runs li")) li.classList.remove("current");
}

document.addEventListener("biaxdem:open", (event) => { if (event.detail !== "run") closeRun(); });
document.addEventListener("biaxdem:runs-changed", () => refreshRuns());
