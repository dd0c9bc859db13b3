// Run detail: status, summary, config and environment; live training curves from
// server-sent events; the evaluation episode plotted like the paper's figures; the run's
// evaluations and re-evaluations (run-evaluations.js); downloads.
import { ApiError, ServerUnreachable, api } from "../api.js";
import { h, replaceChildren, toast } from "../dom.js";
import {
  ACTIVE_STATUSES,
  TERMINAL_STATUSES,
  formatBytes,
  formatDuration,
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
import { axisTitle, colorAt, drawPlot, resizePlots, translucent } from "../plots.js";
import { navigate } from "../router.js";
import { smooth } from "../stats.js";
import { buildEvaluationsCard, describeOutcomes, summarySets } from "./run-evaluations.js";

const REDRAW_THROTTLE_MS = 400; // many episodes can land per second; redraw at most this often
const TRACE_REFRESH_THROTTLE_MS = 2000;
const POLL_FALLBACK_MS = 2000; // when server-sent events are not available
const TRACE_MAX_POINTS = 2000;
const ACCENT = colorAt(0);
const SECOND = colorAt(1);
const FAIL_RED = "#b42318";

export function mount(root, { id }) {
  let disposed = false;
  let run = null;
  let episodes = [];
  let evaluations = [];
  let lastEpisode = -1;
  let trace = null;
  let eventSource = null;
  let pollTimer = null;
  let redrawTimer = null;
  let traceTimer = null;
  let traceLoading = false;
  let artifacts = null; // GET /api/runs/{id}/artifacts: the current attempt's checkpoint files
  let artifactsLoading = false;

  replaceChildren(root, h("div", { class: "loading" }, `Loading run #${id}…`));

  // --- static skeleton, filled in as data arrives ---------------------------------------
  const titleNode = h("h1", {});
  const subtitleNode = h("div", { class: "subtitle" });
  const statusNode = h("div", { class: "status-cell" });
  const actionsNode = h("div", { class: "actions" });
  const alertsNode = h("div", {});
  const metricsNode = h("div", { class: "metrics", id: "run-metrics" });

  const smoothingInput = h("input", { type: "range", min: "0", max: "0.98", step: "0.02", value: "0.6", id: "smoothing", "aria-label": "Smoothing" });
  const smoothingValue = h("span", { class: "mono" }, "0.60");
  const logInput = h("input", { type: "checkbox", id: "log-y" });
  const liveNode = h("span", { class: "live-dot", hidden: true }, "live");
  smoothingInput.addEventListener("input", () => {
    smoothingValue.textContent = Number(smoothingInput.value).toFixed(2);
    drawTraining();
  });
  logInput.addEventListener("change", drawTraining);

  const plotReturn = h("div", { class: "plot", id: "plot-train-return" });
  const plotAf = h("div", { class: "plot", id: "plot-train-af" });
  const plotEmpc = h("div", { class: "plot", id: "plot-train-empc" });
  const trainingMeta = h("span", { class: "muted" });
  const trainingEmpty = h("div", { class: "empty", id: "training-empty", hidden: true });
  const trainingPlots = h("div", { class: "card-body grid-3" },
    plotCell("Cost −R per episode", plotReturn), plotCell("Trigger frequency A_f", plotAf), plotCell("Tracking cost E_mpc", plotEmpc));
  const trainingCard = h("div", { class: "card", id: "training-card" },
    h("div", { class: "card-head" }, h("h2", {}, "Training curves"), trainingMeta, liveNode,
      h("div", { class: "tools" },
        h("label", { class: "inline-control", for: "smoothing" }, "Smoothing", smoothingInput, smoothingValue),
        h("label", { class: "inline-control", for: "log-y" }, logInput, "log y"))),
    trainingEmpty,
    trainingPlots);

  const plotTracking = h("div", { class: "plot", id: "plot-tracking" });
  const plotTriggers = h("div", { class: "plot", id: "plot-triggers" });
  const plotPath = h("div", { class: "plot plot-tall", id: "plot-path" });
  const plotInputs = h("div", { class: "plot plot-tall", id: "plot-inputs" });
  const plotSolves = h("div", { class: "plot plot-tall", id: "plot-solve-times" });
  const traceMeta = h("span", { class: "muted", id: "trace-meta" });
  const solveMeta = h("span", { class: "muted" });
  const traceEmpty = h("div", { class: "empty", id: "trace-empty", hidden: true });
  const evaluationCard = h("div", { class: "card", id: "evaluation-card" },
    h("div", { class: "card-head" }, h("h2", {}, "Evaluation episode"), traceMeta),
    traceEmpty,
    h("div", { class: "card-body stack", id: "trace-plots" },
      h("div", { class: "grid-2" }, plotCell("Tracking error l_y − l_y,ref (m)", plotTracking), plotCell("Trigger command a_t", plotTriggers)),
      plotCell("Path: l_x vs l_y with the reference", plotPath),
      h("div", { class: "grid-2" }, plotCell("Inputs: torque T_f and steering β_f", plotInputs), plotCell(["MPC solve time per trigger ", solveMeta], plotSolves))));

  const evaluationsPanel = buildEvaluationsCard(id); // own final evaluation, re-evaluations, form

  const downloadsNode = h("div", { id: "downloads" }); // CSV buttons above the checkpoint list
  const configNode = h("div", {});
  const environmentNode = h("div", {});
  const infoRow = h("div", { class: "grid-2" },
    h("div", { class: "card" }, h("div", { class: "card-head" }, h("h2", {}, "Configuration")), h("div", { class: "card-body" }, configNode)),
    h("div", { class: "stack" },
      h("div", { class: "card" }, h("div", { class: "card-head" }, h("h2", {}, "Downloads")), h("div", { class: "card-body" }, downloadsNode)),
      h("div", { class: "card" }, h("div", { class: "card-head" }, h("h2", {}, "Environment")), h("div", { class: "card-body" }, environmentNode))));

  function plotCell(title, plot) {
    return h("div", {}, h("h3", { class: "muted", style: { marginBottom: "4px" } }, title), plot);
  }

  // --- header, alerts, metrics ----------------------------------------------------------
  function renderHeader() {
    titleNode.textContent = run.name || `Run #${run.id}`;
    document.title = `#${run.id} ${run.status} · eMPC dashboard`;
    const sweepId = runSweepId(run);
    replaceChildren(subtitleNode,
      `#${run.id} · ${runAlgorithm(run)} · ρ_c = ${formatNumber(runRhoC(run))} · seed ${runSeed(run) ?? "–"}`,
      sweepId !== null ? [" · ", h("a", { href: `#/runs?sweep_id=${sweepId}` }, `sweep #${sweepId}`)] : null,
      run.source_run_id ? [" · re-evaluation of ", h("a", { href: `#/runs/${run.source_run_id}`, id: "source-run-link" }, `run #${run.source_run_id}`)] : null,
      " · created ", formatTimestamp(run.created_at));
    replaceChildren(statusNode, statusBadge(run.status),
      run.status === "running" || run.status === "queued" ? [progressBar(run.progress, true), h("span", { class: "muted mono", id: "progress-text" }, formatPercent(run.progress))] : null);
    const buttons = [];
    if (ACTIVE_STATUSES.has(run.status)) buttons.push(h("button", { class: "btn", type: "button", id: "cancel-run", onclick: cancelRun }, "Cancel"));
    if (run.status === "failed" || run.status === "cancelled") {
      buttons.push(h("button", { class: "btn", type: "button", id: "retry-run", onclick: retryRun, title: "Queue this run again as a new attempt" }, "Retry"));
    }
    buttons.push(h("button", { class: "btn", type: "button", id: "clone-run", onclick: cloneRun, title: "Queue a copy with the same config" }, "Clone"));
    buttons.push(h("a", { class: "btn", href: `#/new?from=${run.id}`, title: "Open the form with this run's config" }, "Edit & rerun"));
    buttons.push(h("a", { class: "btn", href: `#/compare?ids=${run.id}` }, "Compare"));
    if (run.status !== "running") buttons.push(h("button", { class: "btn btn-danger", type: "button", id: "delete-run", onclick: deleteRun }, "Delete"));
    replaceChildren(actionsNode, buttons);
    renderAlerts();
    renderMetrics();
  }

  function renderAlerts() {
    const error = runError(run);
    const nodes = [];
    if (run.status === "failed") {
      nodes.push(h("div", { class: "alert alert-error", id: "run-error", role: "alert" },
        h("h3", {}, "This run failed"), h("pre", {}, error || "The worker recorded no error message.")));
    } else if (run.status === "cancelled") {
      nodes.push(h("div", { class: "alert alert-warn", id: "run-cancelled" },
        h("h3", {}, "This run was cancelled"),
        episodes.length ? `It stopped after ${episodes.length} episode${episodes.length === 1 ? "" : "s"}; what it recorded is kept below.` : "It stopped before recording any episode."));
    } else if (run.status === "queued") {
      nodes.push(h("div", { class: "alert alert-info", id: "run-queued" }, "Queued: waiting for a free worker. This page updates by itself."));
    }
    replaceChildren(alertsNode, nodes);
  }

  function renderMetrics() {
    const summary = runSummary(run);
    // The summary is a mean over the scored episodes (the test starts when there are any, else
    // x0 plus the randomised ones): with several, show their spread (population std) beside it.
    const testStarts = run.config?.evaluation?.test_starts ?? 0;
    const evalEpisodes = testStarts > 0 ? testStarts : (run.config?.eval_episodes ?? 1) + (run.config?.eval_random_episodes ?? 0);
    const withSpread = (value, std) =>
      evalEpisodes > 1 && typeof std === "number" ? `${formatNumber(value)} ± ${formatNumber(std)}` : formatNumber(value);
    const sets = summarySets(run.evaluation);
    const cards = [
      ["Return", formatNumber(summary.return)],
      ["Cost −R", withSpread(summary.cost, summary.cost_std)],
      ["A_f", withSpread(summary.A_f, summary.A_f_std)],
      ["E_mpc", withSpread(summary.E_mpc, summary.E_mpc_std)],
      ["MPC solves", formatNumber(summary.mpc_solves)],
      ["MPC time / episode", formatDuration(summary.mpc_time_s)],
      ["Wall time", formatDuration(summary.wall_time_s)],
      ["Episodes", String(episodes.length)],
      ["Action selection", run.action_selection || "–", "How the final evaluation chose actions"],
      ["Outcomes", describeOutcomes(summary), sets.length ? `Scored episodes (${sets.join(", ")} starts): on the path, off it (E_mpc > 1), left the band` : "Scored episodes: on the path, off it (E_mpc > 1), left the band"],
    ];
    if (typeof summary.validation_cost === "number") cards.push(["Validation cost", formatNumber(summary.validation_cost), "The final model's mean cost on the validation starts"]);
    if (typeof summary.best_cost === "number") cards.push(["Best model cost", formatNumber(summary.best_cost), "The checkpoint selected on validation starts, on the scored episodes"]);
    replaceChildren(metricsNode, cards.map(([label, value, title]) => h("div", { class: "metric-card", "data-metric": label, title },
      h("div", { class: "label" }, label), h("div", { class: "value" }, value))));
  }

  function describeEvaluationSettings(config) {
    if (config.eval_episodes === undefined) return undefined;
    const evaluation = config.evaluation || {};
    const parts = [`${config.eval_episodes} x0 episode(s)`];
    if (config.eval_random_episodes) parts.push(`${config.eval_random_episodes} randomised`);
    if (evaluation.validation_starts) parts.push(`${evaluation.validation_starts} validation starts`);
    if (evaluation.test_starts) parts.push(`${evaluation.test_starts} test starts (scored)`);
    const every = config.reevaluation ? "" : `, every ${config.eval_every_episodes} training episodes`;
    return `${parts.join(" + ")}${every}; actions ${evaluation.action_selection || "auto"}`;
  }

  function renderConfig() {
    const config = run.config || {};
    const scenario = config.scenario || {};
    const mpc = config.mpc || {};
    const rows = [
      ["Algorithm", config.algorithm],
      ["ρ_c", config.rho_c],
      ["Seed", config.seed],
      ["Training budget", config.total_steps !== undefined ? `${config.total_steps} steps` : undefined],
      ["Evaluation", describeEvaluationSettings(config)],
      ["Re-evaluates", config.reevaluation ? `run #${config.reevaluation.source_run_id}: ${Object.keys(config.reevaluation.checkpoints || {}).join(", ")} checkpoint(s)` : undefined],
      ["Stale prediction", scenario.stale_prediction],
      ["Episode", scenario.episode_duration_s !== undefined ? `${scenario.episode_duration_s} s at dt = ${scenario.dt_s} s` : undefined],
      ["Path", scenario.path_period_m !== undefined ? `l_y = ${scenario.path_amplitude_m} sin(2π l_x / ${scenario.path_period_m})` : undefined],
      ["MPC", mpc.horizon !== undefined ? `horizon ${mpc.horizon}, Q_t = ${mpc.q_tracking}, |T_f| ≤ ${mpc.torque_bound_nm} N·m, |β_f| ≤ ${mpc.steering_bound_rad} rad` : undefined],
      ["Tags", (run.tags || []).join(", ") || undefined],
      ["Started", run.started_at ? formatTimestamp(run.started_at) : undefined],
      ["Finished", run.finished_at ? formatTimestamp(run.finished_at) : undefined],
      ["Attempt", run.attempt ? String(run.attempt) : undefined],
    ].filter(([, value]) => value !== undefined && value !== null);
    const hyper = config.hyperparameters || {};
    replaceChildren(configNode,
      kvTable(rows),
      Object.keys(hyper).length ? h("details", { class: "advanced" }, h("summary", {}, `Hyperparameters (${Object.keys(hyper).length})`), kvTable(Object.entries(hyper).map(([k, v]) => [k, Array.isArray(v) ? v.join(", ") : String(v)]))) : null,
      h("details", { class: "advanced" }, h("summary", {}, "Full config (JSON)"), h("pre", { class: "config" }, JSON.stringify(config, null, 2))));
  }

  function renderEnvironment() {
    const environment = run.environment;
    if (!environment || typeof environment !== "object" || !Object.keys(environment).length) {
      replaceChildren(environmentNode, h("p", { class: "muted", style: { margin: 0 } }, ACTIVE_STATUSES.has(run.status) && run.status === "queued" ? "Recorded when a worker picks the run up." : "No environment was recorded."));
      return;
    }
    replaceChildren(environmentNode, kvTable(Object.entries(environment).map(([k, v]) => [k, describeValue(v)])));
  }

  function renderDownloads() {
    const links = [
      h("a", { class: "btn", href: `/api/runs/${run.id}/episodes.csv`, download: "", id: "download-episodes" }, "Episodes CSV"),
      trace ? h("a", { class: "btn", href: `/api/runs/${run.id}/trace.csv?episode=${trace.episode}`, download: "", id: "download-trace" }, "Trace CSV") : null,
    ];
    replaceChildren(downloadsNode, h("div", { class: "downloads" }, links), checkpointList());
  }

  // Model checkpoints ("final", "best", ...) of the run's current attempt, one row per file.
  function checkpointList() {
    const heading = h("h3", { class: "downloads-heading" }, "Model checkpoints");
    if (artifacts === null) return h("div", { id: "artifacts" }, heading, h("p", { class: "field-help downloads-note" }, "Loading…"));
    if (!artifacts.length) {
      const note = ACTIVE_STATUSES.has(run.status)
        ? "None yet: learners save theirs during and after training."
        : "This run saved no model checkpoint (baselines have no model).";
      return h("div", { id: "artifacts" }, heading, h("p", { class: "field-help downloads-note", id: "artifacts-empty" }, note));
    }
    const rows = artifacts.map((artifact) => h("tr", { "data-kind": artifact.kind },
      h("td", {}, artifact.kind),
      h("td", { class: "num" }, formatBytes(artifact.size_bytes)),
      h("td", { class: "mono", title: `SHA-256 ${artifact.sha256}` }, String(artifact.sha256).slice(0, 12)),
      h("td", { class: "actions" }, h("a", { class: "btn btn-small", href: artifact.url, download: "", "data-artifact-id": artifact.id }, "Download"))));
    return h("div", { id: "artifacts" }, heading,
      h("div", { class: "table-wrap" }, h("table", { class: "data compact", id: "artifacts-table" },
        h("thead", {}, h("tr", {}, h("th", {}, "Kind"), h("th", { class: "num" }, "Size"), h("th", {}, "SHA-256"), h("th", {}, ""))),
        h("tbody", {}, rows))));
  }

  async function loadArtifacts() {
    if (artifactsLoading) return;
    artifactsLoading = true;
    try {
      artifacts = await api.get(`/api/runs/${id}/artifacts`);
    } catch (error) {
      if (!(error instanceof ServerUnreachable)) console.warn("artifacts", error);
      return; // keep what was shown; the banner reports an outage
    } finally {
      artifactsLoading = false;
    }
    if (!disposed) renderDownloads();
  }

  // {"torch": "2.13.0", "numpy": "2.4.6"} -> "torch 2.13.0, numpy 2.4.6" (readable, wraps).
  function describeValue(value) {
    if (value === null || value === undefined) return "–";
    if (Array.isArray(value)) return value.map(describeValue).join(", ");
    if (typeof value === "object") return Object.entries(value).map(([k, v]) => `${k} ${describeValue(v)}`).join(", ");
    return String(value);
  }

  function kvTable(rows) {
    return h("table", { class: "kv" }, h("tbody", {}, rows.map(([key, value]) => h("tr", {}, h("td", {}, key), h("td", { class: "mono" }, String(value))))));
  }

  // --- plots -----------------------------------------------------------------------------
  function drawTraining() {
    trainingEmpty.hidden = episodes.length > 0;
    trainingPlots.hidden = episodes.length === 0;
    trainingEmpty.textContent = emptyTrainingText();
    if (!episodes.length) {
      trainingMeta.textContent = "";
      return;
    }
    const alpha = Number(smoothingInput.value);
    const logY = logInput.checked;
    const x = episodes.map((e) => e.episode);
    const evalX = evaluations.map((e) => e.episode);
    const series = (values, evalValues, name, color) => {
      const traces = [
        { x, y: values, type: "scatter", mode: "lines", name: `${name} (raw)`, line: { color: translucent(color, 0.25), width: 1 }, hoverinfo: "skip" },
        { x, y: smooth(values, alpha), type: "scatter", mode: "lines", name, line: { color, width: 2 } },
      ];
      if (evalValues.length) traces.push({ x: evalX, y: evalValues, type: "scatter", mode: "markers", name: "evaluation", marker: { color: SECOND, size: 6, symbol: "diamond" } });
      return traces;
    };
    const layout = (title) => ({
      // Whole episodes only: with a handful of points plotly would label 0.2, 0.4, ...
      xaxis: { title: axisTitle("episode"), dtick: episodes.length <= 10 ? 1 : undefined, tick0: 0 },
      // One tick per decade on a log axis: plotly's default labels 2 and 5 too, which crowds.
      yaxis: { title: axisTitle(title), type: logY ? "log" : "linear", dtick: logY ? 1 : undefined },
      showlegend: false,
    });
    // Plotted as cost (-R) like Table I, so that the log axis applies.
    drawPlot(plotReturn, series(episodes.map((e) => neg(e.train_return)), evaluations.map((e) => e.cost ?? neg(e.eval_return)), "cost", ACCENT), layout("−R"), { emptyText: emptyTrainingText() });
    drawPlot(plotAf, series(episodes.map((e) => e.A_f), evaluations.map((e) => e.A_f), "A_f", ACCENT), layout("A_f"), { emptyText: emptyTrainingText() });
    drawPlot(plotEmpc, series(episodes.map((e) => e.E_mpc), evaluations.map((e) => e.E_mpc), "E_mpc", ACCENT), layout("E_mpc"), { emptyText: emptyTrainingText() });
    trainingMeta.textContent = episodes.length
      ? `${episodes.length} episode${episodes.length === 1 ? "" : "s"}, ${episodes[episodes.length - 1].env_step} env steps${evaluations.length ? `, ${evaluations.length} evaluation${evaluations.length === 1 ? "" : "s"}` : ""}`
      : "";
  }

  function emptyTrainingText() {
    if (!run) return "No episodes yet";
    if (run.status === "queued") return "Waiting for a worker";
    if (run.status === "running") return "Waiting for the first episode";
    return "This run recorded no episodes";
  }

  function neg(value) {
    return typeof value === "number" ? -value : null;
  }

  function scheduleTrainingRedraw() {
    if (redrawTimer) return;
    redrawTimer = setTimeout(() => {
      redrawTimer = null;
      if (!disposed) {
        drawTraining();
        renderMetrics();
      }
    }, REDRAW_THROTTLE_MS);
  }

  function drawTrace() {
    const empty = run && run.status === "failed" ? "The run failed before an evaluation" : run && TERMINAL_STATUSES.has(run.status) ? "No evaluation trace was recorded" : "Appears after the first evaluation";
    const tracePlots = evaluationCard.querySelector("#trace-plots");
    traceEmpty.hidden = Boolean(trace);
    tracePlots.hidden = !trace;
    if (!trace) {
      traceEmpty.textContent = empty;
      traceMeta.textContent = "";
      solveMeta.textContent = "";
      return;
    }
    const p = trace.points || {};
    const t = p.t || [];
    traceMeta.textContent = `after training episode ${trace.episode} · ${trace.original_points} steps${trace.downsampled ? ` (showing ${trace.returned_points}, spikes kept)` : ""}`;
    drawPlot(plotTracking, [
      { x: t, y: p.tracking_error, type: "scatter", mode: "lines", name: "error", line: { color: ACCENT, width: 2 } },
    ], { xaxis: { title: axisTitle("t (s)") }, yaxis: { title: axisTitle("m"), zeroline: true } });

    const a = p.a || [];
    const triggerT = t.filter((_, i) => a[i] === 1);
    drawPlot(plotTriggers, [
      { x: t, y: a, type: "scatter", mode: "lines", name: "a_t", line: { color: ACCENT, width: 1.5, shape: "hv" }, fill: "tozeroy", fillcolor: translucent(ACCENT, 0.12) },
      { x: triggerT, y: triggerT.map(() => 1), type: "scatter", mode: "markers", name: "MPC solve", marker: { color: ACCENT, size: 5 } },
    ], { xaxis: { title: axisTitle("t (s)") }, yaxis: { title: axisTitle("a_t"), range: [-0.1, 1.15], tickvals: [0, 1] } });

    const lx = p.l_x || [];
    const ly = p.l_y || [];
    drawPlot(plotPath, [
      { x: lx, y: p.l_y_ref, type: "scatter", mode: "lines", name: "reference", line: { color: "#8a93a3", width: 2, dash: "dash" } },
      { x: lx, y: ly, type: "scatter", mode: "lines", name: "vehicle", line: { color: ACCENT, width: 2 } },
      { x: lx.filter((_, i) => a[i] === 1), y: ly.filter((_, i) => a[i] === 1), type: "scatter", mode: "markers", name: "trigger (a_t = 1)", marker: { color: SECOND, size: 5 } },
    ], { xaxis: { title: axisTitle("l_x (m)") }, yaxis: { title: axisTitle("l_y (m)") }, showlegend: true, hovermode: "closest" });

    drawPlot(plotInputs, [
      { x: t, y: p.T_f, type: "scatter", mode: "lines", name: "T_f", line: { color: ACCENT, width: 1.8, shape: "hv" }, yaxis: "y" },
      { x: t, y: p.beta_f, type: "scatter", mode: "lines", name: "β_f", line: { color: SECOND, width: 1.8, shape: "hv" }, xaxis: "x2", yaxis: "y2" },
    ], {
      grid: { rows: 2, columns: 1, pattern: "independent", roworder: "top to bottom" },
      xaxis: { matches: "x2", showticklabels: false },
      yaxis: { title: axisTitle("T_f (N·m)") },
      xaxis2: { title: axisTitle("t (s)"), gridcolor: "#eceff3", linecolor: "#cdd2da", ticks: "outside", tickcolor: "#cdd2da", automargin: true },
      yaxis2: { title: axisTitle("β_f (rad)"), gridcolor: "#eceff3", zerolinecolor: "#cdd2da", linecolor: "#cdd2da", ticks: "outside", tickcolor: "#cdd2da", automargin: true },
    });

    const solveTime = p.solve_time_s || [];
    const status = p.solver_status || [];
    const solvedIdx = t.map((_, i) => i).filter((i) => a[i] === 1 || (solveTime[i] || 0) > 0);
    const failedIdx = solvedIdx.filter((i) => status[i] === 2);
    const okIdx = solvedIdx.filter((i) => status[i] !== 2);
    const ms = (i) => (solveTime[i] || 0) * 1000;
    // Bars one step wide at most, so a few solves do not turn into slabs.
    const stepS = t.length > 1 ? t[1] - t[0] : 0.2;
    const barWidth = stepS * 0.6;
    drawPlot(plotSolves, [
      { x: okIdx.map((i) => t[i]), y: okIdx.map(ms), type: "bar", name: "solved", marker: { color: ACCENT }, width: barWidth },
      { x: failedIdx.map((i) => t[i]), y: failedIdx.map(ms), type: "bar", name: "solver failed", marker: { color: FAIL_RED }, width: barWidth },
    ], { xaxis: { title: axisTitle("t (s)"), range: [0, (t[t.length - 1] || 0) + stepS / 2] }, yaxis: { title: axisTitle("ms") }, bargap: 0.3, showlegend: failedIdx.length > 0 }, { emptyText: "No MPC solves in this episode" });
    const times = solvedIdx.map(ms).sort((x, y) => x - y);
    solveMeta.textContent = times.length
      ? `(${times.length} solves, median ${times[Math.floor(times.length / 2)].toFixed(1)} ms, max ${times[times.length - 1].toFixed(1)} ms${failedIdx.length ? `, ${failedIdx.length} failed` : ""})`
      : "";
  }

  async function loadTrace() {
    if (traceLoading) return;
    traceLoading = true;
    try {
      trace = await api.get(`/api/runs/${id}/trace?episode=last&max_points=${TRACE_MAX_POINTS}`);
    } catch (error) {
      if (!(error instanceof ApiError && error.status === 404)) console.warn("trace", error);
      if (error instanceof ApiError && error.status === 404) trace = null;
    } finally {
      traceLoading = false;
    }
    if (disposed) return;
    drawTrace();
    renderDownloads();
    if (ACTIVE_STATUSES.has(run.status)) loadArtifacts(); // a "best" checkpoint follows evaluations
  }

  function scheduleTraceRefresh() {
    if (traceTimer) return;
    traceTimer = setTimeout(() => {
      traceTimer = null;
      if (!disposed) loadTrace();
    }, TRACE_REFRESH_THROTTLE_MS);
  }

  // --- live data: server-sent events, polling as fallback ---------------------------------
  function addEpisodes(rows) {
    let added = false;
    for (const row of rows) {
      if (typeof row.episode !== "number" || row.episode <= lastEpisode) continue;
      episodes.push(row);
      lastEpisode = row.episode;
      added = true;
    }
    return added;
  }

  function addEvaluations(rows) {
    let withTrace = false;
    for (const row of rows) {
      if (evaluations.some((e) => e.episode === row.episode)) continue;
      evaluations.push(row);
      if (row.has_trace !== false) withTrace = true;
    }
    evaluations.sort((x, y) => x.episode - y.episode);
    return withTrace;
  }

  function applyRun(updated) {
    const statusChanged = !run || run.status !== updated.status;
    run = updated;
    renderHeader();
    if (statusChanged) {
      renderConfig();
      renderEnvironment();
      renderDownloads();
      loadArtifacts();
    }
  }

  function onFinished(finalRun) {
    if (finalRun) applyRun(finalRun);
    stopLive();
    // Fetch everything once more: the stream may have been cut before the last rows.
    fetchEpisodes().then(() => {
      if (disposed) return;
      drawTraining();
      renderMetrics();
      renderAlerts();
      loadTrace();
      loadArtifacts();
      evaluationsPanel.load();
    }).catch(() => {
      /* the server went away: the banner shows it and the view re-renders when it is back */
    });
  }

  function openEvents() {
    if (typeof EventSource === "undefined") {
      startPolling();
      return;
    }
    eventSource = new EventSource(`/api/runs/${id}/events?after=${lastEpisode}`);
    liveNode.hidden = false;
    eventSource.addEventListener("run", (event) => {
      const updated = parse(event.data);
      if (updated) applyRun(updated);
    });
    eventSource.addEventListener("episode", (event) => {
      const row = parse(event.data);
      if (row && addEpisodes([row])) scheduleTrainingRedraw();
    });
    eventSource.addEventListener("evaluation", (event) => {
      const row = parse(event.data);
      if (row && addEvaluations([row])) scheduleTraceRefresh();
      scheduleTrainingRedraw();
    });
    eventSource.addEventListener("end", (event) => onFinished(parse(event.data)));
    eventSource.onerror = () => {
      // The stream broke (server restarted or went away): poll, which also drives the banner.
      if (disposed) return;
      stopEvents();
      startPolling();
    };
  }

  function parse(text) {
    try {
      return JSON.parse(text);
    } catch {
      return null;
    }
  }

  function stopEvents() {
    if (eventSource) {
      eventSource.close();
      eventSource = null;
    }
  }

  function stopLive() {
    stopEvents();
    clearTimeout(pollTimer);
    pollTimer = null;
    liveNode.hidden = true;
  }

  function startPolling() {
    clearTimeout(pollTimer);
    liveNode.hidden = false;
    pollTimer = setTimeout(async () => {
      if (disposed) return;
      try {
        const [updated] = await Promise.all([api.get(`/api/runs/${id}`), fetchEpisodes()]);
        if (disposed) return;
        applyRun(updated);
        scheduleTrainingRedraw();
        if (TERMINAL_STATUSES.has(updated.status)) {
          onFinished(null);
          return;
        }
        // Back to the stream once the server answers again.
        if (!eventSource) {
          clearTimeout(pollTimer);
          openEvents();
          return;
        }
      } catch {
        /* the banner shows the outage; keep trying */
      }
      if (!disposed) startPolling();
    }, POLL_FALLBACK_MS);
  }

  async function fetchEpisodes() {
    const page = await api.get(`/api/runs/${id}/episodes?after=${lastEpisode}`);
    const newEvaluations = addEvaluations(page.evaluations || []);
    addEpisodes(page.items || []);
    if (newEvaluations) scheduleTraceRefresh();
    return page;
  }

  // --- actions -------------------------------------------------------------------------
  async function cancelRun() {
    try {
      applyRun(await api.post(`/api/runs/${id}/cancel`, {}));
      toast(run.status === "cancelled" ? "Run cancelled" : "Cancel requested; the worker stops at the next episode");
    } catch (error) {
      toast(error.message, { error: true });
    }
  }

  async function retryRun() {
    try {
      await api.post(`/api/runs/${id}/retry`, {});
      toast(`Run #${id} queued again`);
      navigate(`/runs/${id}`); // a fresh view: the new attempt starts with no episodes
    } catch (error) {
      toast(error.message, { error: true });
    }
  }

  async function cloneRun() {
    try {
      const copy = await api.post(`/api/runs/${id}/clone`, {});
      toast(`Cloned as run #${copy.id}`);
      navigate(`/runs/${copy.id}`);
    } catch (error) {
      toast(error.message, { error: true });
    }
  }

  async function deleteRun() {
    if (!window.confirm(`Delete run #${id} and all its data?`)) return;
    try {
      await api.delete(`/api/runs/${id}`);
      toast(`Run #${id} deleted`);
      navigate("/runs");
    } catch (error) {
      toast(error.message, { error: true });
    }
  }

  // --- first load ----------------------------------------------------------------------
  (async () => {
    try {
      run = await api.get(`/api/runs/${id}`);
      await fetchEpisodes();
    } catch (error) {
      if (disposed) return;
      const notFound = error instanceof ApiError && error.status === 404;
      replaceChildren(root, h("div", { class: "card" }, h("div", { class: "empty" },
        h("h2", {}, notFound ? `Run #${id} does not exist` : `Cannot load run #${id}`),
        h("p", {}, notFound ? "It may have been deleted." : error instanceof ServerUnreachable ? "The server is not reachable; this page reloads when it is back." : error.message),
        h("a", { class: "btn", href: "#/runs" }, "Back to runs"))));
      return;
    }
    if (disposed) return;
    replaceChildren(root,
      h("div", { class: "page-head" }, h("div", {}, titleNode, subtitleNode), statusNode, actionsNode),
      alertsNode, metricsNode, trainingCard, evaluationCard, evaluationsPanel.element, infoRow);
    for (const details of root.querySelectorAll("details")) details.addEventListener("toggle", () => resizePlots(root));
    applyRun(run);
    renderConfig();
    renderEnvironment();
    loadArtifacts();
    drawTraining();
    drawTrace();
    evaluationsPanel.load();
    await loadTrace();
    if (disposed) return;
    if (!TERMINAL_STATUSES.has(run.status)) openEvents();
  })();

  return () => {
    disposed = true;
    evaluationsPanel.dispose();
    stopLive();
    clearTimeout(redrawTimer);
    clearTimeout(traceTimer);
  };
}
