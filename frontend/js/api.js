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

/** Probe /healthz; true when the server answers at all. */
export async function checkHealth() {
  try {
    const response = await fetch("/healthz", { cache: "no-store" });
    const ok = response.status < 500 || response.status === 503;
    reportReachable(ok);
    return ok;
  } catch {
    reportReachable(false);
    return false;
  }
}

/** Build a query string from an object, skipping empty values. */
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
  const text = search.toString();
  return text ? `?${text}` : "";
}
