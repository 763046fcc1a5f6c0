// Entry module of the biaxdem page: loads the defaults, the field schema and
// the service's limits, wires the modules together and reopens ?run=<id>.
// Modules: api.js (requests), units.js (units from /api/schema, formatting),
// form.js (the run form), runs.js (runs list, the open run), plots.js (curves,
// fit), validation.js (validation paths, error table, the sigma_v diagnosis),
// packing.js (snapshots: disks, force chains, rose), studies.js (the study
// form, list and view), overlay.js (curves of selected runs on one plot).
// No build step.

import { api } from "./api.js";
import { initForm, showPresets } from "./form.js";
import { initOverlay } from "./overlay.js";
import { initPacking } from "./packing.js";
import { cancelRun, openRun, refreshRuns } from "./runs.js";
import { initStudies, openStudy, refreshStudies } from "./studies.js";
import { setSchema } from "./units.js";

async function start() {
  let defaults, schema, limits;
  try {
    [defaults, schema, limits] = await Promise.all([api.defaults(), api.schema(), api.limits()]);
  } catch (err) {
    document.getElementById("form-error").textContent = `could not load the defaults: ${err.message}`;
    return;
  }
  setSchema(schema);
  initForm({ defaults, limits, paths: schema.validation_paths, onSubmitted: (run) => { openRun(run.id, run, false); refreshRuns(); } });
  initPacking();
  initOverlay({ schema });
  initStudies({ schema, openRun: (id) => openRun(id, null, true) });
  document.getElementById("cancel").addEventListener("click", cancelRun);
  document.getElementById("refresh-runs").addEventListener("click", refreshRuns);
  // the presets' cost needs a short benchmark on the server's first request: not awaited
  api.presets().then(showPresets).catch((err) => {
    document.getElementById("preset-cost").textContent = `presets unavailable: ${err.message}`;
  });
  await Promise.all([refreshRuns(), refreshStudies()]);
  const query = new URLSearchParams(location.search);
  if (query.get("run")) openRun(query.get("run"), null, true);  // a shared link shows the run with its own config
  else if (query.get("study")) openStudy(query.get("study"), null);
  document.body.dataset.ready = "1";
}

// a module script runs once the document is parsed (after the deferred plotly.js)
start();
