// Formatting of numbers, times and run fields, and the status badge.
import { h } from "./dom.js";

export const TERMINAL_STATUSES = new Set(["succeeded", "failed", "cancelled"]);
export const ACTIVE_STATUSES = new Set(["queued", "running"]);
export const STATUSES = ["queued", "running", "succeeded", "failed", "cancelled"];

export function isFiniteNumber(value) {
  return typeof value === "number" && Number.isFinite(value);
}

/** Short number for tables: 3 significant decimals, exponent for tiny/huge magnitudes. */
export function formatNumber(value, digits = 3) {
  if (!isFiniteNumber(value)) return "–";
  if (value === 0) return "0";
  const magnitude = Math.abs(value);
  if (magnitude >= 1e5 || magnitude < 1e-3) return value.toExponential(2);
  if (Number.isInteger(value)) return String(value);
  return value.toFixed(magnitude >= 100 ? 1 : digits);
}

/**
 * A metric (cost, return, A_f, E_mpc): the same decimals whatever the value, so that an A_f of
 * 1 stands beside 0.500 as 1.000 (formatNumber shows integers bare, as counts should be).
 */
export function formatMetric(value, digits = 3) {
  if (!isFiniteNumber(value)) return "–";
  const magnitude = Math.abs(value);
  if (value !== 0 && (magnitude >= 1e5 || magnitude < 1e-3)) return value.toExponential(2);
  return value.toFixed(magnitude >= 100 ? 1 : digits);
}

export function formatPercent(value) {
  return isFiniteNumber(value) ? `${Math.round(value * 100)}%` : "–";
}

export function formatDuration(seconds) {
  if (!isFiniteNumber(seconds)) return "–";
  if (seconds < 1) return `${Math.round(seconds * 1000)} ms`;
  if (seconds < 60) return `${seconds.toFixed(seconds < 10 ? 1 : 0)} s`;
  const minutes = Math.floor(seconds / 60);
  if (minutes < 60) return `${minutes} min ${Math.round(seconds % 60)} s`;
  return `${Math.floor(minutes / 60)} h ${minutes % 60} min`;
}

const BYTE_UNITS = ["B", "KiB", "MiB", "GiB"];

/** 123456 -> "120.6 KiB": file sizes in binary units, one decimal above a KiB. */
export function formatBytes(bytes) {
  if (!isFiniteNumber(bytes) || bytes < 0) return "–";
  let value = bytes;
  let unit = 0;
  while (value >= 1024 && unit < BYTE_UNITS.length - 1) {
    value /= 1024;
    unit += 1;
  }
  return unit === 0 ? `${value} B` : `${value.toFixed(1)} ${BYTE_UNITS[unit]}`;
}

export function parseTime(value) {
  if (!value) return null;
  // Naive ISO strings from the server are UTC.
  const text =
    typeof value === "string" && !/[zZ]|[+-]\d\d:?\d\d$/.test(value) ? `${value}Z` : value;
  const date = new Date(text);
  return Number.isNaN(date.getTime()) ? null : date;
}

export function formatRelativeTime(value) {
  const date = parseTime(value);
  if (!date) return "–";
  const seconds = (Date.now() - date.getTime()) / 1000;
  if (seconds < 45) return "just now";
  if (seconds < 3600) return `${Math.round(seconds / 60)} min ago`;
  if (seconds < 86400) return `${Math.round(seconds / 3600)} h ago`;
  if (seconds < 7 * 86400) return `${Math.round(seconds / 86400)} d ago`;
  return date.toISOString().slice(0, 10);
}

export function formatTimestamp(value) {
  const date = parseTime(value);
  return date ? date.toLocaleString() : "–";
}

export function statusBadge(status) {
  const known = STATUSES.includes(status) ? status : "queued";
  return h("span", { class: `badge badge-${known}`, "data-status": status }, status || "unknown");
}

export function progressBar(fraction, large = false) {
  const clamped = isFiniteNumber(fraction) ? Math.min(1, Math.max(0, fraction)) : 0;
  return h(
    "span",
    {
      class: large ? "progress progress-large" : "progress",
      role: "progressbar",
      "aria-valuemin": 0,
      "aria-valuemax": 100,
      "aria-valuenow": Math.round(clamped * 100),
      title: formatPercent(clamped),
    },
    h("span", { style: { width: `${clamped * 100}%` } }),
  );
}

// --- run accessors: one place that knows where fields live in a run object -----------------

export function runAlgorithm(run) {
  return run.algorithm ?? run.config?.algorithm ?? "";
}

export function runRhoC(run) {
  return run.rho_c ?? run.config?.rho_c;
}

export function runSeed(run) {
  return run.seed ?? run.config?.seed;
}

export function runSummary(run) {
  return run.summary || {};
}

export function runError(run) {
  return run.error ?? run.summary?.error ?? null;
}

export function runLabel(run) {
  return run.name
    ? `#${run.id} ${run.name}`
    : `#${run.id} ${runAlgorithm(run)} ρ=${formatNumber(runRhoC(run))} s${runSeed(run) ?? ""}`;
}

export function runSweepId(run) {
  return run.sweep_id ?? run.sweep?.id ?? null;
}
