// Methods: an algorithm plus what makes a run a different arm (GET /api/compare's `method`,
// e.g. "periodic[k5]", "threshold[tracking_error=0.01]", "ddqn[k-obs,rand20]").

// Baselines whose setting (period, threshold, probability) is calibrated: by default the matrix
// shows one column for each, holding per rho_c the lowest-cost setting among the selected runs.
const CALIBRATED_BASELINES = new Set(["periodic", "threshold", "random"]);
// Markers of a different experiment arm, never collapsed away (see GET /api/compare: method).
const ARM_MARKER = /^(k-obs|rand\d+)$/;

/** "periodic[k5,rand20]" -> { algorithm: "periodic", setting: ["k5"], arm: ["rand20"] }. */
export function parseMethod(method) {
  const match = /^([^[]+)(?:\[(.*)\])?$/.exec(method) || [null, method, ""];
  const parts = match[2] ? match[2].split(",") : [];
  return { algorithm: match[1], setting: parts.filter((p) => !ARM_MARKER.test(p)), arm: parts.filter((p) => ARM_MARKER.test(p)) };
}

/** The matrix column of a method: calibrated baselines drop their setting when collapsing. */
export function columnOf(method, collapse) {
  const { algorithm, setting, arm } = parseMethod(method);
  if (!collapse || !CALIBRATED_BASELINES.has(algorithm) || !setting.length) return method;
  return arm.length ? `${algorithm}[${arm.join(",")}]` : algorithm;
}
