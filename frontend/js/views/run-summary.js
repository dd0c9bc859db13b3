// The run page's text parts, as nodes drawn from the run's data (run-data.js): the alerts, the
// summary metrics, the configuration, the environment and the downloads. No state, no requests.
import { displayName } from "../algorithms.js";
import { endpoints } from "../api.js";
import { h, scrollRegion } from "../dom.js";
import {
  ACTIVE_STATUSES,
  formatBytes,
  formatDuration,
  formatMetric,
  formatNumber,
  formatPercent,
  formatTimestamp,
  progressBar,
  runAlgorithm,
  runError,
  runRhoC,
  runSeed,
  runSummary,
  runSweepId,
  statusBadge,
} from "../format.js";
import { scenarioPath } from "../scenario-path.js";
import { describeOutcomes, summarySets } from "./run-evaluations.js";

function describeEvaluationSettings(config) {
  if (config.eval_episodes === undefined) return undefined;
  const evaluation = config.evaluation || {};
  const parts = [`${config.eval_episodes} x0 episode(s)`];
  if (config.eval_random_episodes) parts.push(`${config.eval_random_episodes} randomised`);
  if (evaluation.validation_starts) parts.push(`${evaluation.validation_starts} validation starts`);
  if (evaluation.test_starts) parts.push(`${evaluation.test_starts} test starts (scored)`);
  const every = config.reevaluation
    ? ""
    : `, every ${config.eval_every_episodes} training episodes`;
  return `${parts.join(" + ")}${every}; actions ${evaluation.action_selection || "auto"}`;
}

// Each kind's defaults (worker/config/paths.py), for a stored path that leaves one out.
const PATH_DEFAULTS = {
  sine: { amplitude_m: 4, period_m: 50 },
  double_lane_change: { start_m: 20, lateral_offset_m: 3.5 },
  constant_radius: { radius_m: 100, turn_angle_deg: 45, start_m: 20, direction: "left" },
};

/** "l_y = 4 sin(2π l_x / 50)", "double lane change (ISO 3888-1), offset 3.5 m from l_x = 20 m",
 * "constant radius 100 m, 45° left from l_x = 20 m", "waypoints: 60 points, l_x 0 to 300 m". */
export function describePath(scenario) {
  const stored = scenarioPath(scenario || {});
  if (!stored) return undefined;
  const path = { ...stored };
  for (const [key, value] of Object.entries(PATH_DEFAULTS[stored.kind] || {}))
    if (path[key] === undefined || path[key] === null) path[key] = value;
  switch (path.kind) {
    case "sine":
      return `l_y = ${path.amplitude_m} sin(2π l_x / ${path.period_m})`;
    case "double_lane_change":
      return `double lane change (ISO 3888-1), offset ${path.lateral_offset_m} m from l_x = ${path.start_m} m`;
    case "constant_radius":
      return `constant radius ${path.radius_m} m, ${path.turn_angle_deg}° ${path.direction} from l_x = ${path.start_m} m`;
    case "waypoints": {
      const points = Array.isArray(path.points) ? path.points : [];
      if (!points.length) return "waypoints: none";
      const xs = points.map((point) => (Array.isArray(point) ? point[0] : Number.NaN));
      return `waypoints: ${points.length} point${points.length === 1 ? "" : "s"}, l_x ${formatNumber(xs[0])} to ${formatNumber(xs[xs.length - 1])} m`;
    }
    default:
      return describeValue(path);
  }
}

// The scenario's vehicle, plant and measurement settings where they differ from the paper's.
function scenarioExtras(scenario) {
  const noise = scenario.measurement_noise_std;
  return [
    [
      "Vehicle (MPC model)",
      scenario.vehicle && scenario.vehicle !== "paper" ? scenario.vehicle : undefined,
    ],
    [
      "Plant mismatch",
      scenario.plant_mismatch && scenario.plant_mismatch !== "paper"
        ? scenario.plant_mismatch
        : undefined,
    ],
    [
      "Measurement noise",
      Array.isArray(noise) ? `std ${noise.join(", ")} (l_x, v_x, l_y, v_y, ψ, r)` : undefined,
    ],
  ];
}

// {"torch": "2.13.0", "numpy": "2.4.6"} -> "torch 2.13.0, numpy 2.4.6" (readable, wraps).
function describeValue(value) {
  if (value === null || value === undefined) return "–";
  if (Array.isArray(value)) return value.map(describeValue).join(", ");
  if (typeof value === "object")
    return Object.entries(value)
      .map(([k, v]) => `${k} ${describeValue(v)}`)
      .join(", ");
  return String(value);
}

// Where each attempt ran (the Ray executor records it): attempt, executor, node id, address.
function placementTable(placements) {
  return h(
    "table",
    { class: "data placements", "data-testid": "placements" },
    h("caption", { class: "muted" }, "Where each attempt ran"),
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        ["Attempt", "Executor", "Node id", "Node address"].map((t) => h("th", {}, t)),
      ),
    ),
    h(
      "tbody",
      {},
      placements.map((p) =>
        h(
          "tr",
          {},
          h("td", {}, String(p.attempt ?? "–")),
          h("td", {}, String(p.executor ?? "–")),
          h(
            "td",
            { class: "mono", title: String(p.node_id ?? "") },
            String(p.node_id ?? "–").slice(0, 12),
          ),
          h("td", { class: "mono" }, String(p.node_address ?? "–")),
        ),
      ),
    ),
  );
}

function kvTable(rows) {
  return h(
    "table",
    { class: "kv" },
    h(
      "tbody",
      {},
      rows.map(([key, value]) =>
        h("tr", {}, h("td", {}, key), h("td", { class: "mono" }, String(value))),
      ),
    ),
  );
}
/** The failed / cancelled / queued notice under the header. */
export function alertNodes({ run, episodes }) {
  const error = runError(run);
  const nodes = [];
  if (run.status === "failed") {
    nodes.push(
      h(
        "div",
        { class: "alert alert-error", id: "run-error", role: "alert" },
        h("h3", {}, "This run failed"),
        h("pre", {}, error || "The worker recorded no error message."),
      ),
    );
  } else if (run.status === "cancelled") {
    nodes.push(
      h(
        "div",
        { class: "alert alert-warn", id: "run-cancelled" },
        h("h3", {}, "This run was cancelled"),
        episodes.length
          ? `It stopped after ${episodes.length} episode${episodes.length === 1 ? "" : "s"}; what it recorded is kept below.`
          : "It stopped before recording any episode.",
      ),
    );
  } else if (run.status === "queued") {
    nodes.push(
      h(
        "div",
        { class: "alert alert-info", id: "run-queued" },
        "Queued: waiting for a free worker. This page updates by itself.",
      ),
    );
  }
  return nodes;
}

/** The summary metric cards. */
export function metricCards({ run, episodes }) {
  const summary = runSummary(run);
  // The summary is a mean over the scored episodes (the test starts when there are any, else
  // x0 plus the randomised ones): with several, show their spread (population std) beside it.
  const testStarts = run.config?.evaluation?.test_starts ?? 0;
  const evalEpisodes =
    testStarts > 0
      ? testStarts
      : (run.config?.eval_episodes ?? 1) + (run.config?.eval_random_episodes ?? 0);
  const withSpread = (value, std) =>
    evalEpisodes > 1 && typeof std === "number"
      ? `${formatMetric(value)} ± ${formatMetric(std)}`
      : formatMetric(value);
  const sets = summarySets(run.evaluation);
  const cards = [
    ["Return", formatMetric(summary.return)],
    ["Cost −R", withSpread(summary.cost, summary.cost_std)],
    ["A_f", withSpread(summary.A_f, summary.A_f_std)],
    ["E_mpc", withSpread(summary.E_mpc, summary.E_mpc_std)],
    ["MPC solves", formatNumber(summary.mpc_solves)],
    ["MPC time / episode", formatDuration(summary.mpc_time_s)],
    ["Wall time", formatDuration(summary.wall_time_s)],
    ["Episodes", String(episodes.length)],
    ["Action selection", run.action_selection || "–", "How the final evaluation chose actions"],
    [
      "MPC solve",
      run.evaluation?.mpc_backend || "–",
      run.evaluation?.mpc_backend_note
        || "Which SQP implementation solved the MPC (compiled C or the Python reference)",
    ],
    [
      "Outcomes",
      describeOutcomes(summary),
      sets.length
        ? `Scored episodes (${sets.join(", ")} starts): on the path, off it (E_mpc > 1), left the band`
        : "Scored episodes: on the path, off it (E_mpc > 1), left the band",
    ],
  ];
  if (typeof summary.validation_cost === "number")
    cards.push([
      "Validation cost",
      formatMetric(summary.validation_cost),
      "The final model's mean cost on the validation starts",
    ]);
  if (typeof summary.best_cost === "number")
    cards.push([
      "Best model cost",
      formatMetric(summary.best_cost),
      "The checkpoint selected on validation starts, on the scored episodes",
    ]);
  return cards.map(([label, value, title]) =>
    h(
      "div",
      { class: "metric-card", "data-metric": label, title },
      h("div", { class: "label" }, label),
      h("div", { class: "value" }, value),
    ),
  );
}

/** The configuration card: the main settings, hyperparameters and the full JSON. */
export function configNodes({ run }) {
  const config = run.config || {};
  const scenario = config.scenario || {};
  const mpc = config.mpc || {};
  const rows = [
    ["Algorithm", config.algorithm],
    ["ρ_c", config.rho_c],
    ["Seed", config.seed],
    [
      "Training budget",
      config.total_steps !== undefined ? `${config.total_steps} steps` : undefined,
    ],
    ["Evaluation", describeEvaluationSettings(config)],
    [
      "Re-evaluates",
      config.reevaluation
        ? `run #${config.reevaluation.source_run_id}: ${Object.keys(config.reevaluation.checkpoints || {}).join(", ")} checkpoint(s)`
        : undefined,
    ],
    ["Stale prediction", scenario.stale_prediction],
    [
      "Episode",
      scenario.episode_duration_s !== undefined
        ? `${scenario.episode_duration_s} s at dt = ${scenario.dt_s} s`
        : undefined,
    ],
    ["Path", describePath(scenario)],
    ...scenarioExtras(scenario),
    [
      "MPC",
      mpc.horizon !== undefined
        ? `horizon ${mpc.horizon}, Q_t = ${mpc.q_tracking}, |T_f| ≤ ${mpc.torque_bound_nm} N·m, |β_f| ≤ ${mpc.steering_bound_rad} rad`
        : undefined,
    ],
    ["Tags", (run.tags || []).join(", ") || undefined],
    ["Started", run.started_at ? formatTimestamp(run.started_at) : undefined],
    ["Finished", run.finished_at ? formatTimestamp(run.finished_at) : undefined],
    ["Attempt", run.attempt ? String(run.attempt) : undefined],
  ].filter(([, value]) => value !== undefined && value !== null);
  const hyper = config.hyperparameters || {};
  return [
    kvTable(rows),
    Object.keys(hyper).length
      ? h(
          "details",
          { class: "advanced" },
          h("summary", {}, `Hyperparameters (${Object.keys(hyper).length})`),
          kvTable(
            Object.entries(hyper).map(([k, v]) => [k, Array.isArray(v) ? v.join(", ") : String(v)]),
          ),
        )
      : null,
    h(
      "details",
      { class: "advanced" },
      h("summary", {}, "Full config (JSON)"),
      h("pre", { class: "config" }, JSON.stringify(config, null, 2)),
    ),
  ];
}

/** The environment card: software versions and where each attempt ran. */
export function environmentNodes({ run }) {
  const environment = run.environment;
  if (!environment || typeof environment !== "object" || !Object.keys(environment).length) {
    return [
      h(
        "p",
        { class: "muted", style: { margin: 0 } },
        ACTIVE_STATUSES.has(run.status) && run.status === "queued"
          ? "Recorded when a worker picks the run up."
          : "No environment was recorded.",
      ),
    ];
  }
  const { placement: _current, placements, ...software } = environment;
  return [
    kvTable(Object.entries(software).map(([k, v]) => [k, describeValue(v)])),
    Array.isArray(placements) && placements.length ? placementTable(placements) : null,
  ];
}

/** The downloads card: CSV links and the checkpoint list. */
export function downloadNodes(data) {
  const { run, trace } = data;
  const links = [
    h(
      "a",
      {
        class: "btn",
        href: endpoints.runEpisodesCsvUrl(run.id),
        download: "",
        id: "download-episodes",
      },
      "Episodes CSV",
    ),
    trace
      ? h(
          "a",
          {
            class: "btn",
            href: endpoints.runTraceCsvUrl(run.id, trace.episode),
            download: "",
            id: "download-trace",
          },
          "Trace CSV",
        )
      : null,
  ];
  return [h("div", { class: "downloads" }, links), checkpointList(data)];
}

// Model checkpoints ("final", "best", ...) of the run's current attempt, one row per file.
function checkpointList({ run, artifacts }) {
  const heading = h("h3", { class: "downloads-heading" }, "Model checkpoints");
  if (artifacts === null)
    return h(
      "div",
      { id: "artifacts" },
      heading,
      h("p", { class: "field-help downloads-note" }, "Loading…"),
    );
  if (!artifacts.length) {
    const note = ACTIVE_STATUSES.has(run.status)
      ? "None yet: learners save theirs during and after training."
      : "This run saved no model checkpoint (baselines have no model).";
    return h(
      "div",
      { id: "artifacts" },
      heading,
      h("p", { class: "field-help downloads-note", id: "artifacts-empty" }, note),
    );
  }
  const rows = artifacts.map((artifact) =>
    h(
      "tr",
      { "data-kind": artifact.kind },
      h("td", {}, artifact.kind),
      h("td", { class: "num" }, formatBytes(artifact.size_bytes)),
      h(
        "td",
        { class: "mono", title: `SHA-256 ${artifact.sha256}` },
        String(artifact.sha256).slice(0, 12),
      ),
      h(
        "td",
        { class: "actions" },
        h(
          "a",
          {
            class: "btn btn-small",
            href: artifact.url,
            download: "",
            "data-artifact-id": artifact.id,
          },
          "Download",
        ),
      ),
    ),
  );
  return h(
    "div",
    { id: "artifacts" },
    heading,
    h(
      "div",
      scrollRegion("Model checkpoints"),
      h(
        "table",
        { class: "data compact", id: "artifacts-table" },
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            h("th", {}, "Kind"),
            h("th", { class: "num" }, "Size"),
            h("th", {}, "SHA-256"),
            h("th", {}, h("span", { class: "visually-hidden" }, "Download")),
          ),
        ),
        h("tbody", {}, rows),
      ),
    ),
  );
}
/** "#12 · ddqn · ρ_c = 0.01 · seed 0 · sweep #3 · created …" under the run's name. */
export function subtitleNodes(run) {
  const sweepId = runSweepId(run);
  return [
    `#${run.id} · ${displayName(runAlgorithm(run))} · ρ_c = ${formatNumber(runRhoC(run))} · seed ${runSeed(run) ?? "–"}`,
    sweepId !== null
      ? [" · ", h("a", { href: `#/runs?sweep_id=${sweepId}` }, `sweep #${sweepId}`)]
      : null,
    run.source_run_id
      ? [
          " · re-evaluation of ",
          h(
            "a",
            { href: `#/runs/${run.source_run_id}`, id: "source-run-link" },
            `run #${run.source_run_id}`,
          ),
        ]
      : null,
    " · created ",
    formatTimestamp(run.created_at),
  ];
}

/** The status badge, with the progress while the run is active. */
export function statusNodes(run) {
  return [
    statusBadge(run.status),
    ACTIVE_STATUSES.has(run.status)
      ? [
          progressBar(run.progress, true),
          h("span", { class: "muted mono", id: "progress-text" }, formatPercent(run.progress)),
        ]
      : null,
  ];
}
