// REST client of the dashboard: JSON in and out, the bearer token on mutating requests,
// errors turned into ApiError (with per-field messages for 422) and connectivity reported to
// whoever listens (the "server went away" banner).

const TOKEN_STORAGE_KEY = "empc.apiToken";
const MUTATING_METHODS = new Set(["POST", "PUT", "PATCH", "DELETE"]);

export function getToken() {
  try {
    return localStorage.getItem(TOKEN_STORAGE_KEY) || "";
  } catch {
    return ""; // storage disabled (private mode): behave as if no token were set
  }
}

export function setToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_STORAGE_KEY, token);
    else localStorage.removeItem(TOKEN_STORAGE_KEY);
  } catch {
    /* storage disabled: the token lives only until reload */
  }
}

export class ApiError extends Error {
  constructor(status, message, fieldErrors = {}, body = null) {
    super(message);
    this.name = "ApiError";
    this.status = status;
    this.fieldErrors = fieldErrors; // "rho_c" / "scenario.dt_s" / "hyperparameters.gamma" -> message
    this.body = body;
  }
}

/** Raised when the server cannot be reached at all (connection refused, reset, DNS). */
export class ServerUnreachable extends Error {
  constructor(cause) {
    super("Cannot reach the server");
    this.name = "ServerUnreachable";
    this.cause = cause;
  }
}

const connectivityListeners = new Set();
let lastReachable = true;

export function onConnectivityChange(listener) {
  connectivityListeners.add(listener);
  return () => connectivityListeners.delete(listener);
}

function reportReachable(reachable) {
  if (reachable === lastReachable) return;
  lastReachable = reachable;
  for (const listener of connectivityListeners) listener(reachable);
}

export function isServerReachable() {
  return lastReachable;
}

/**
 * Turn the server's field errors (422, and 409 for values a stored run cannot take) into
 * {field path: message}. Each error carries pydantic's location (`loc`, after its source: body,
 * query, path) and the same path dotted (`field`); messages are used as sent.
 */
export function parseFieldErrors(body) {
  const sources = new Set(["body", "query", "path", "header"]);
  const fields = {};
  const detail = body?.detail;
  if (!Array.isArray(detail)) return fields;
  for (const item of detail) {
    if (!item || typeof item !== "object") continue;
    const loc = Array.isArray(item.loc) ? item.loc.slice(sources.has(item.loc[0]) ? 1 : 0) : [];
    const key = (typeof item.field === "string" && item.field) || loc.join(".") || "_";
    if (!(key in fields)) fields[key] = String(item.msg || "invalid value");
  }
  return fields;
}

function describeError(status, body) {
  if (body && typeof body.detail === "string") return body.detail;
  if (body && Array.isArray(body.detail) && body.detail.length) {
    const first = body.detail[0];
    const where =
      first.field
      || (Array.isArray(first.loc) ? first.loc.filter((p) => p !== "body").join(".") : "");
    return `${where ? `${where}: ` : ""}${String(first.msg || "invalid")}`;
  }
  if (body && typeof body.error === "string") return body.error;
  if (status === 401 || status === 403) return "Not authorised: set the API token in Settings.";
  if (status === 503) return "The server is busy (database locked or unreachable); try again.";
  return `Request failed with HTTP ${status}`;
}

/**
 * fetch() a JSON endpoint. `body` is JSON-encoded. Resolves with the parsed JSON (or null for
 * 204), rejects with ApiError for HTTP errors and ServerUnreachable for network failures.
 */
export async function request(path, { method = "GET", body, signal } = {}) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const token = getToken();
  if (token && MUTATING_METHODS.has(method)) headers.Authorization = `Bearer ${token}`;
  let response;
  try {
    response = await fetch(path, {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
      signal,
    });
  } catch (error) {
    if (error && error.name === "AbortError") throw error;
    reportReachable(false);
    throw new ServerUnreachable(error);
  }
  // A proxy answering 502/504 for a dead backend is the same as the backend being gone.
  reportReachable(!(response.status === 502 || response.status === 504));
  if (response.status === 204) return null;
  const text = await response.text();
  let parsed = null;
  if (text) {
    try {
      parsed = JSON.parse(text);
    } catch {
      parsed = { detail: text.slice(0, 500) };
    }
  }
  if (!response.ok) {
    throw new ApiError(
      response.status,
      describeError(response.status, parsed),
      parseFieldErrors(parsed),
      parsed,
    );
  }
  return parsed;
}

export const api = {
  get: (path, options) => request(path, { ...options, method: "GET" }),
  post: (path, body, options) => request(path, { ...options, method: "POST", body }),
  patch: (path, body, options) => request(path, { ...options, method: "PATCH", body }),
  delete: (path, options) => request(path, { ...options, method: "DELETE" }),
};

const HEALTH_PATH = "/healthz";

/** GET /healthz as JSON ({status, database, auth_required, version}); rejects when unreachable. */
export async function serverInfo() {
  const response = await fetch(HEALTH_PATH, { cache: "no-store" });
  return response.json();
}

/** Probe /healthz; true when the server answers at all. */
export async function checkHealth() {
  try {
    const response = await fetch(HEALTH_PATH, { cache: "no-store" });
    const ok = response.status < 500 || response.status === 503;
    reportReachable(ok);
    return ok;
  } catch {
    reportReachable(false);
    return false;
  }
}

/** Build a query string from an object, skipping empty values; lists are joined with commas,
 * which stay readable ("ids=1,2"). */
export function query(params) {
  const search = new URLSearchParams();
  for (const [key, value] of Object.entries(params)) {
    if (value === undefined || value === null || value === "") continue;
    if (Array.isArray(value)) {
      if (value.length) search.set(key, value.join(","));
    } else {
      search.set(key, String(value));
    }
  }
  const text = search.toString().replace(/%2C/g, ",");
  return text ? `?${text}` : "";
}

// --- endpoints: one function per endpoint of docs/api.md, so that no view builds a URL --------
// Functions named *Url return the address of a download or a stream (links, EventSource).

const enc = encodeURIComponent;
const runPath = (id) => `/api/runs/${enc(id)}`;
const idList = (ids) => ids.join(",");

export const endpoints = {
  // runs
  listRuns: (params, options) => api.get(`/api/runs${query(params)}`, options),
  runsCsvUrl: (params) => `/api/runs.csv${query(params)}`,
  getRun: (id, options) => api.get(runPath(id), options),
  createRun: (body) => api.post("/api/runs", body),
  updateRun: (id, changes) => api.patch(runPath(id), changes),
  cancelRun: (id) => api.post(`${runPath(id)}/cancel`, {}),
  retryRun: (id) => api.post(`${runPath(id)}/retry`, {}),
  cloneRun: (id) => api.post(`${runPath(id)}/clone`, {}),
  deleteRun: (id) => api.delete(runPath(id)),
  // a run's rows and files
  runEpisodes: (id, { after } = {}) => api.get(`${runPath(id)}/episodes${query({ after })}`),
  runEpisodesCsvUrl: (id) => `${runPath(id)}/episodes.csv`,
  runTrace: (id, { episode = "last", maxPoints, fields } = {}) =>
    api.get(`${runPath(id)}/trace${query({ episode, max_points: maxPoints, fields })}`),
  runTraceCsvUrl: (id, episode) => `${runPath(id)}/trace.csv${query({ episode })}`,
  runEventsUrl: (id, { after } = {}) => `${runPath(id)}/events${query({ after })}`,
  runArtifacts: (id) => api.get(`${runPath(id)}/artifacts`),
  runEvaluations: (id) => api.get(`${runPath(id)}/evaluations`),
  createEvaluation: (id, body) => api.post(`${runPath(id)}/evaluations`, body),
  runEvaluationEpisodesCsvUrl: (id) => `${runPath(id)}/evaluation_episodes.csv`,
  // sweeps and grids
  listSweeps: (params) => api.get(`/api/sweeps${query(params)}`),
  getSweep: (id) => api.get(`/api/sweeps/${enc(id)}`),
  createSweep: (body) => api.post("/api/sweeps", body),
  renameSweep: (id, name) => api.patch(`/api/sweeps/${enc(id)}`, { name }),
  deleteSweep: (id, { force = false } = {}) =>
    api.delete(`/api/sweeps/${enc(id)}${query({ force: force || undefined })}`),
  listGrids: () => api.get("/api/grids"),
  reproduce: (body, { dryRun = false } = {}) =>
    api.post(`/api/reproduce${query({ dry_run: dryRun || undefined })}`, body),
  publishedResults: () => api.get("/api/published-results"),
  restorePublishedResults: () => api.post("/api/published-results"),
  // comparison
  compare: (ids) => api.get(`/api/compare${query({ ids: idList(ids) })}`),
  compareCsvUrl: (ids) => `/api/compare.csv${query({ ids: idList(ids) })}`,
  compareConfigCsvUrl: (ids) => `/api/compare/config.csv${query({ ids: idList(ids) })}`,
  // studies
  listStudies: (params) => api.get(`/api/studies${query(params)}`),
  getStudy: (id) => api.get(`/api/studies/${enc(id)}`),
  stopStudy: (id) => api.post(`/api/studies/${enc(id)}/stop`),
  studyTrialsCsvUrl: (id) => `/api/studies/${enc(id)}/trials.csv`,
  // catalogue and reference
  algorithms: () => api.get("/api/algorithms"),
  limits: () => api.get("/api/limits"),
  paperTableOne: () => api.get("/api/paper/table1"),
};
