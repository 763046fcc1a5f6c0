// The run form: owns its values (filled only from /api/defaults or a reopened
// run's config), the units, descriptions and ranges shown on its fields (from
// /api/schema and /api/limits), reading it into a RunRequest, submitting it,
// the write token, and showing errors beside the field they name.
// Inputs are named by the dotted path of their field in the request body
// ("config.material.k"), so a 422's loc ["body", "config", "material", "k"]
// finds its input directly.  The validation paths are checkboxes built from
// the solver's catalogue (/api/schema validation_paths); an error at
// config.validation.<i>.<field> shows beside them.

import { api, ApiError } from "./api.js";
import { bracket, field, fmt } from "./units.js";

const form = document.getElementById("run-form");
const TOKEN_KEY = "biaxdem-token";
// defaults: /api/defaults; base: the experiment the form edits (the defaults,
// or a reopened run's config), so that fields the form lacks keep their value
// paths: the built-in validation paths of /api/schema, by name
const state = { defaults: null, base: null, paths: {} };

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

const configInputs = () => form.querySelectorAll("[name^='config.']");

function describeFields(limits) {
  // the service's caps are tighter than the model's bounds
  const caps = { n_particles: limits.max_particles, iso_realizations: limits.max_realizations,
    shear_realizations: limits.max_realizations, validation_realizations: limits.max_realizations };
  for (const el of configInputs()) {
    const path = el.name.slice("config.".length);
    const f = field(path);
    const label = el.closest("label");
    const caption = label && label.querySelector(".caption");
    if (caption) caption.append(bracket(f.unit));
    if (label && f.description) label.title = f.description;
    if (el.type !== "number") continue;
    el.step = f.type === "integer" ? "1" : "any";
    const min = f.minimum ?? f.exclusive_minimum;
    const max = Math.min(f.maximum ?? f.exclusive_maximum ?? Infinity, caps[path] ?? Infinity);
    if (min != null) el.min = String(min);
    if (Number.isFinite(max)) el.max = String(max);
    if (f.nullable) el.placeholder = f.null_means != null ? `default ${f.null_means}` : "default";
  }
}

const pathBoxes = () => [...form.querySelectorAll("input[name='validation-path']")];

function describePaths(paths) {
  const box = document.getElementById("validation-paths");
  box.replaceChildren();
  for (const [name, p] of Object.entries(paths)) {
    const label = document.createElement("label");
    label.className = "check";
    const amplitudes = `a = ${p.amplitude}${p.secondary_amplitude != null ? `, b = ${p.secondary_amplitude}` : ""}`;
    label.title = `${p.description} (${amplitudes}; ${p.duration} s at time scale 1; plotted against ${p.abscissa})`;
    const input = document.createElement("input");
    Object.assign(input, { type: "checkbox", name: "validation-path", value: name });
    const caption = document.createElement("span");
    caption.className = "caption";
    caption.textContent = name;
    const what = document.createElement("span");
    what.className = "hint";
    what.textContent = p.description;
    label.append(input, caption, what);
    box.append(label);
  }
}

function fillPaths(config) {
  const chosen = new Set((config.validation || []).map((p) => p.name));
  for (const el of pathBoxes()) el.checked = chosen.has(el.value);
  const custom = (config.validation || []).filter((p) => !(p.name in state.paths)).map((p) => p.name);
  const note = document.getElementById("validation-custom");
  note.hidden = custom.length === 0;
  note.textContent = custom.length ? `and custom path${custom.length > 1 ? "s" : ""} ${custom.join(", ")} (kept)` : "";
}

function readPaths(base) {
  // the checked built-ins, keeping the amplitudes and durations a reopened
  // run gave them, then the custom paths of the experiment being edited
  const before = new Map((base.validation || []).map((p) => [p.name, p]));
  const checked = pathBoxes().filter((el) => el.checked).map((el) => before.get(el.value) || { name: el.value });
  return [...checked, ...(base.validation || []).filter((p) => !(p.name in state.paths))];
}

export function fillForm(config, name) {
  state.base = config;
  for (const el of configInputs()) {
    const value = getPath({ config }, el.name);
    el.value = value == null ? "" : String(value);
  }
  fillPaths(config);
  form.elements.name.value = name || "";
  form.elements.advanced.value = "";
  clearErrors();
}

export function clearErrors() {
  for (const el of form.querySelectorAll(".error")) el.textContent = "";
  for (const el of form.querySelectorAll("[aria-invalid]")) el.removeAttribute("aria-invalid");
  document.getElementById("form-error").textContent = "";
}

export function showError(path, message) {
  // the field itself, else its nearest enclosing field on the form (with the
  // rest of the path said), else the advanced JSON (a field that only it can
  // set), else the form
  let p = path;
  const onForm = (q) => form.querySelector(`[data-error-for="${CSS.escape(q)}"]`);
  const up = (q) => (q.includes(".") ? q.slice(0, q.lastIndexOf(".")) : "");
  let enclosing = up(path);
  while (enclosing && enclosing !== "config" && !onForm(enclosing)) enclosing = up(enclosing);
  if (path.startsWith("config.") && !onForm(path) && form.elements.advanced.value.trim()
      && (!enclosing || enclosing === "config")) {
    message = `${path.slice("config.".length)}: ${message}`;
    p = "advanced";
  } else if (path.startsWith("config.") && !onForm(path) && enclosing && enclosing !== "config") {
    message = `${path.slice("config.".length)}: ${message}`;
  }
  while (p) {
    const slot = onForm(p);
    if (slot) {
      slot.textContent = slot.textContent ? `${slot.textContent}; ${message}` : message;
      const input = form.elements[p];
      if (input && input.setAttribute) input.setAttribute("aria-invalid", "true");
      return;
    }
    p = up(p);
  }
  const box = document.getElementById("form-error");
  const where = path ? `${path}: ` : "";
  box.textContent = box.textContent ? `${box.textContent}\n${where}${message}` : `${where}${message}`;
}

/** The write token typed into the form ("" if none). */
export function token() {
  return form.elements.token.value.trim();
}

/** Show the token field with why it is needed (after a 401). */
export function askForToken(message) {
  document.getElementById("token-row").hidden = false;
  showError("token", message);
}

/** The run form as a RunRequest ({name, config}); throws an Error with
 * ``field`` for input the page can refuse itself (the advanced JSON). */
export function readForm() {
  const body = { name: form.elements.name.value, config: structuredClone(state.base) };
  body.config.validation = readPaths(state.base);
  for (const el of configInputs()) {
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

async function submitRun(event, onSubmitted) {
  event.preventDefault();
  clearErrors();
  let body;
  try {
    body = readForm();
  } catch (err) {
    showError(err.field || "", err.message);
    return;
  }
  const button = document.getElementById("submit");
  button.disabled = true;
  try {
    const run = await api.submit(body, token());
    onSubmitted(run);
  } catch (err) {
    if (!(err instanceof ApiError)) {
      showError("", `could not submit: ${err.message}`);
    } else if (err.status === 422 && Array.isArray(err.detail)) {
      for (const e of err.detail) {
        const loc = (e.loc || []).slice(1).map(String); // drop "body"
        showError(loc.join("."), e.msg);
      }
    } else if (err.status === 401) {
      askForToken(err.text || "a write token is needed");
    } else {
      showError("", `HTTP ${err.status}: ${err.text}`);
    }
  } finally {
    button.disabled = false;
  }
}

/** The preset buttons (GET /api/presets): each fills the form with its
 * experiment; its estimated cost on this server is shown before running. */
export function showPresets(answer) {
  const box = document.getElementById("preset-buttons");
  const cost = document.getElementById("preset-cost");
  box.replaceChildren();
  for (const [name, preset] of Object.entries(answer.presets)) {
    const button = Object.assign(document.createElement("button"), { type: "button", textContent: name,
      title: preset.description, disabled: !preset.fits });
    button.dataset.preset = name;
    button.addEventListener("click", () => {
      fillForm(preset.config, "");
      for (const b of box.querySelectorAll("button")) b.classList.toggle("chosen", b === button);
      cost.textContent = `${preset.description}: ${preset.estimate.text} at this server's measured `
        + `${fmt(answer.rate.particle_steps_per_second, 2)} particle-steps/s per core (${answer.rate.cpu}).`;
    });
    box.append(button);
  }
  const lines = Object.entries(answer.presets).map(([name, p]) => `${name}: ${p.fits ? p.estimate.text
    : `above this service's caps (${p.cap_errors.join("; ")})`}`);
  cost.textContent = `Expected cost here: ${lines.join(" · ")}.`;
}

/** Fill the form from the defaults, label its fields (paths: the built-in
 * validation paths of /api/schema), and submit runs to onSubmitted(run). */
export function initForm({ defaults, limits, paths, onSubmitted }) {
  state.defaults = defaults;
  state.paths = paths || {};
  describePaths(state.paths);
  describeFields(limits);
  fillForm(defaults, "");
  document.getElementById("token-row").hidden = !limits.writes_need_token;
  form.elements.token.value = sessionStorage.getItem(TOKEN_KEY) || "";
  form.elements.token.addEventListener("change", () => sessionStorage.setItem(TOKEN_KEY, form.elements.token.value));
  form.addEventListener("submit", (event) => submitRun(event, onSubmitted));
  document.getElementById("reset").addEventListener("click", () => fillForm(state.defaults, ""));
}
