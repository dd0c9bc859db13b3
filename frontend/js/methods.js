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

// What each marker of a method label means (worker.config.methods.method_label writes them).
const MARKER_TEXTS = [
  [
    /^v(\d+)t(\d+)$/,
    (m) =>
      `${m[1]} validation start${m[1] === "1" ? " picks" : "s pick"} the best checkpoint; scored on ${m[2]} test start${m[2] === "1" ? "" : "s"}`,
  ],
  [/^rand(\d+)$/, (m) => `the final evaluation adds ${m[1]} randomised starts`],
  [/^k(\d+)$/, (m) => `a trigger at least every ${m[1]} steps`],
  [/^p=(.+)$/, (m) => `triggers with probability ${m[1]} per step`],
  [
    /^(tracking_error|tracking_error_or_steps|[a-z_]+)=([\d.e+-]+)$/,
    (m) => `triggers when ${m[1].replace(/_/g, " ")} exceeds ${m[2]}`,
  ],
  [/^k-obs$/, () => "the policy observes the steps since the last event"],
  [/^features$/, () => "the features observation"],
  [/^norm$/, () => "normalised observations"],
  [/^stale=model$/, () => "the prediction rolls forward past the horizon with the model"],
  [/^guard=(.+)$/, (m) => `the safety guard's bounds ${m[1]}`],
  [/^train-noise(=.+)?$/, () => "randomised training starts"],
  [/^rs=(.+)$/, (m) => `reward scaled by ${m[1]}`],
  [/^sep$/, () => "separate actor and critic networks"],
  [/^path=(.+)$/, (m) => `the ${m[1].replace(/_/g, " ")} path`],
  [/^vehicle=(.+)$/, (m) => `the ${m[1]} vehicle`],
  [/^plant=(.+)$/, (m) => `plant mismatch ${m[1]}`],
  [/^meas-noise$/, () => "noisy measurements"],
  [/^(greedy|sample)$/, (m) => `${m[1]} action selection`],
  [/^re-eval$/, () => "a re-evaluation of stored checkpoints"],
];

/** The markers in the brackets of a label ("periodic[k5,v20t50]" -> ["k5", "v20t50"]). */
export function labelMarkers(label) {
  const match = /\[([^\]]*)\]/.exec(String(label || ""));
  return match ? match[1].split(",").filter(Boolean) : [];
}

/** "v20t50: 20 validation starts pick the best checkpoint; scored on 50 test starts". */
export function describeMarker(marker) {
  for (const [pattern, text] of MARKER_TEXTS) {
    const match = pattern.exec(marker);
    if (match) return `${marker}: ${text(match)}`;
  }
  return marker;
}

/** Every marker of the labels, explained once each, in the order first seen. */
export function describeMarkers(labels) {
  const seen = [...new Set(labels.flatMap(labelMarkers))];
  return seen.map(describeMarker);
}
