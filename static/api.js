// API client: owns every request the page makes to the service (URLs, JSON
// bodies, the write token header) and turns a non-2xx answer into an ApiError
// carrying the status and the parsed body, so callers never touch fetch.

export class ApiError extends Error {
  constructor(url, status, payload, statusText) {
    const detail = payload && payload.detail;
    const text = typeof detail === "string" ? detail : detail == null ? statusText : JSON.stringify(detail);
    super(`${url}: HTTP ${status}${text ? ` ${text}` : ""}`);
    this.status = status;
    this.detail = detail;
    this.text = text || "";
  }
}

async function request(url, { method = "GET", body, token } = {}) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  if (token) headers.Authorization = `Bearer ${token}`;
  const response = await fetch(url, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const payload = await response.json().catch(() => null);
  if (!response.ok) throw new ApiError(url, response.status, payload, response.statusText);
  return payload;
}

const run = (id) => `/api/runs/${encodeURIComponent(id)}`;
const study = (id) => `/api/studies/${encodeURIComponent(id)}`;

export const api = {
  /** The default experiment: the only source of the form's values. */
  defaults: () => request("/api/defaults"),
  /** Units, descriptions and ranges of the fields; units of curves, parameters, snapshots. */
  schema: () => request("/api/schema"),
  limits: () => request("/api/limits"),
  /** Presets (quick, standard, paper) with their estimated cost on this server. */
  presets: () => request("/api/presets"),
  provenance: (id) => request(`${run(id)}/provenance`),
  runs: (limit) => request(`/api/runs?limit=${limit}`),
  run: (id) => request(run(id)),
  curves: (id) => request(`${run(id)}/curves`),
  model: (id) => request(`${run(id)}/model`),
  fit: (id) => request(`${run(id)}/fit`),
  validation: (id) => request(`${run(id)}/validation`),
  models: (id) => request(`${run(id)}/models`),
  snapshots: (id) => request(`${run(id)}/snapshots`),
  snapshot: (id, k) => request(`${run(id)}/snapshots/${k}`),
  submit: (body, token) => request("/api/runs", { method: "POST", body, token }),
  cancel: (id, token) => request(`${run(id)}/cancel`, { method: "POST", token }),
  studies: (limit) => request(`/api/studies?limit=${limit}`),
  study: (id) => request(study(id)),
  submitStudy: (body, token) => request("/api/studies", { method: "POST", body, token }),
  cancelStudy: (id, token) => request(`${study(id)}/cancel`, { method: "POST", token }),
};
