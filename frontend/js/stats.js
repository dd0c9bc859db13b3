// Small numeric helpers for the plots: smoothing, mean/std across seeds, the Pareto front.

/** Exponential moving average with weight `alpha` on the past (0 = raw, 0.99 = very smooth). */
export function smooth(values, alpha) {
  if (!(alpha > 0)) return values.slice();
  const out = new Array(values.length);
  let state = null;
  let weight = 0;
  for (let i = 0; i < values.length; i += 1) {
    const value = values[i];
    if (value === null || !Number.isFinite(value)) {
      out[i] = null;
      continue;
    }
    // Debiased EMA (as TensorBoard does) so the first points are not pulled towards zero.
    state = state === null ? (1 - alpha) * value : alpha * state + (1 - alpha) * value;
    weight = alpha * weight + (1 - alpha);
    out[i] = state / weight;
  }
  return out;
}

/**
 * Mean and standard deviation per index across several series of possibly different length.
 * Indices covered by fewer than `minCount` series are dropped (the band would be misleading).
 */
export function meanStd(seriesList, minCount = 1) {
  const length = Math.max(0, ...seriesList.map((s) => s.length));
  const index = [];
  const mean = [];
  const std = [];
  for (let i = 0; i < length; i += 1) {
    const values = seriesList
      .map((s) => s[i])
      .filter((v) => v !== null && v !== undefined && Number.isFinite(v));
    if (values.length < minCount || values.length === 0) continue;
    const m = values.reduce((a, b) => a + b, 0) / values.length;
    const variance =
      values.length > 1 ? values.reduce((a, b) => a + (b - m) ** 2, 0) / (values.length - 1) : 0;
    index.push(i);
    mean.push(m);
    std.push(Math.sqrt(variance));
  }
  return { index, mean, std };
}

/**
 * Points not dominated when minimising both coordinates, sorted by x.
 * A point dominates another when it is <= in both and < in at least one.
 */
export function paretoFront(points) {
  const valid = points.filter((p) => Number.isFinite(p.x) && Number.isFinite(p.y));
  const sorted = valid.slice().sort((a, b) => a.x - b.x || a.y - b.y);
  const front = [];
  let bestY = Infinity;
  for (const point of sorted) {
    if (point.y < bestY) {
      front.push(point);
      bestY = point.y;
    }
  }
  return front;
}

/** One CSV cell: quoted when needed; text that a spreadsheet would run as a formula is neutralised. */
export function csvCell(value) {
  if (value === null || value === undefined) return "";
  if (typeof value === "number") return Number.isFinite(value) ? String(value) : "";
  let text = String(value);
  if (/^[=+\-@\t\r]/.test(text)) text = `'${text}`;
  return /[",\n\r]/.test(text) ? `"${text.replace(/"/g, '""')}"` : text;
}

export function toCsv(header, rows) {
  return `${[header, ...rows].map((row) => row.map(csvCell).join(",")).join("\r\n")}\r\n`;
}

/** "0, 0.001, 0.01" -> [0, 0.001, 0.01]; "0-4" (integers) -> [0..4]. Throws on bad tokens. */
export function parseNumberList(text, { integers = false } = {}) {
  const values = [];
  for (const token of String(text)
    .split(/[\s,;]+/)
    .filter(Boolean)) {
    const range = integers ? /^(\d+)\s*(?:-|\.\.)\s*(\d+)$/.exec(token) : null;
    if (range) {
      const start = Number(range[1]);
      const end = Number(range[2]);
      if (end < start || end - start > 1000) throw new Error(`bad range "${token}"`);
      for (let v = start; v <= end; v += 1) values.push(v);
      continue;
    }
    const value = Number(token);
    if (token === "" || !Number.isFinite(value)) throw new Error(`"${token}" is not a number`);
    if (integers && !Number.isInteger(value)) throw new Error(`"${token}" is not an integer`);
    values.push(value);
  }
  return values;
}
