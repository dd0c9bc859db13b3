// Methods: an algorithm plus what makes a run a different arm. The server computes the label and
// its parts (worker.config.method_parts); runs (GET /api/runs, /api/compare) and matrix cells
// carry them as columns: `method` ("periodic[k5,v20t50]"), `baseline_setting` ("k5", null for
// learners), `method_family` (the method without that setting), `observation` ("paper",
// "k-obs", "features", "+norm" when normalised) and `evaluation_protocol` ("x0", "v20t50",
// "+rand<N>" with randomised starts). Nothing here takes a label apart.

// Baselines whose setting (period, threshold, probability) is calibrated: by default the matrix
// shows one column for each, holding per rho_c the lowest-cost setting among the selected runs.
const CALIBRATED_BASELINES = new Set(["periodic", "threshold", "random"]);
// The parts of every method (and collapsed column) seen in a record, by label.
const known = new Map();

/** Whether `value` is a record with the server's method columns (a run or a matrix cell). */
function hasParts(value) {
  return Boolean(value) && typeof value === "object" && typeof value.method === "string";
}

/** The parts of a run's or a cell's method, from its columns (remembered by label). */
export function methodParts(record) {
  const observation = record.observation || "paper";
  const protocol = record.evaluation_protocol || "x0";
  const extraStarts = protocol.includes("+") ? protocol.slice(protocol.indexOf("+") + 1) : "";
  const parts = {
    method: record.method,
    algorithm: record.algorithm,
    setting: record.baseline_setting ? [record.baseline_setting] : [],
    family: record.method_family || record.method,
    observation,
    protocol,
    // What makes it another experiment than the paper's: never collapsed, no paper values.
    arm: [observation === "paper" ? "" : observation, extraStarts].filter(Boolean),
  };
  known.set(parts.method, parts);
  if (!known.has(parts.family))
    known.set(parts.family, { ...parts, method: parts.family, setting: [] });
  return parts;
}

/** The matrix column of a run or cell: calibrated baselines drop their setting when collapsing. */
export function columnOf(record, collapse) {
  const parts = methodParts(record);
  if (!collapse || !CALIBRATED_BASELINES.has(parts.algorithm) || !parts.setting.length)
    return parts.method;
  return parts.family;
}

/** { algorithm, setting, arm } of a run, a cell, or a label (or column) seen in one. */
export function parseMethod(recordOrLabel) {
  if (hasParts(recordOrLabel)) return methodParts(recordOrLabel);
  const label = String(recordOrLabel);
  const parts = known.get(label);
  if (!parts) throw new Error(`method ${label}: no run or cell with its columns was seen`);
  return parts;
}

/** Whether the paper's Table I numbers belong next to this run, cell or column. */
export function comparesToPaper(recordOrLabel) {
  return parseMethod(recordOrLabel).arm.length === 0;
}
