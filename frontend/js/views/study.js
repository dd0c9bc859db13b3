// Study page: a hyperparameter study's trials and its Optuna-style charts (optimisation history,
// parallel coordinates, parameter importances, slice plots), with buttons that queue the best
// configuration as a run or as a sweep over N seeds, and one that stops the study.
import { ApiError, endpoints } from "../api.js";
import { h, replaceChildren, scrollRegion, toast } from "../dom.js";
import { formatNumber, formatTimestamp } from "../format.js";
import { LIMITS } from "../limits.js";
import { axisTitle, colorAt, drawPlot, plotlyAvailable } from "../plots.js";
import { createPoller } from "../poller.js";
import { navigate } from "../router.js";
import { studyBadge, trialProgress } from "./studies.js";

const POLL_MS = 2500;
// RunConfig fields a sweep sets per cell (its `base` may not).
const SWEEP_GRID_FIELDS = ["algorithm", "rho_c", "seed", "hyperparameters", "reevaluation"];
const STATE_COLORS = { complete: colorAt(0), pruned: colorAt(1), failed: colorAt(3) };

// --- data shaping (pure) -------------------------------------------------------------------

export function finishedTrials(study) {
  return study.trials.filter((t) => t.state !== "running" && Number.isFinite(t.value));
}

/** Best value so far after each complete trial, in trial order. */
export function bestSoFar(trials) {
  let best = Infinity;
  const xs = [];
  const ys = [];
  for (const trial of trials) {
    if (trial.state !== "complete" || !Number.isFinite(trial.value)) continue;
    best = Math.min(best, trial.value);
    xs.push(trial.number);
    ys.push(best);
  }
  return { x: xs, y: ys };
}

function isLog(parameter) {
  return parameter.type !== "categorical" && Boolean(parameter.log);
}

/** A parameter value on its chart axis: log10 for log-scale parameters, index for choices. */
function axisValue(parameter, value) {
  if (parameter.type === "categorical") return parameter.choices.indexOf(value);
  return isLog(parameter) ? Math.log10(value) : value;
}

function parameterLabel(parameter) {
  return isLog(parameter) ? `log10 ${parameter.name}` : parameter.name;
}

// --- charts --------------------------------------------------------------------------------

function drawHistory(element, study) {
  const traces = ["complete", "pruned"].map((state) => {
    const trials = finishedTrials(study).filter((t) => t.state === state);
    return {
      type: "scatter",
      mode: "markers",
      name: state,
      x: trials.map((t) => t.number),
      y: trials.map((t) => t.value),
      marker: { color: STATE_COLORS[state], size: 8 },
    };
  });
  const best = bestSoFar(study.trials);
  traces.push({
    type: "scatter",
    mode: "lines",
    name: "best so far",
    line: { shape: "hv", color: colorAt(2) },
    ...best,
  });
  drawPlot(
    element,
    traces.filter((t) => t.x.length),
    {
      xaxis: { title: axisTitle("trial") },
      yaxis: { title: axisTitle(study.objective) },
      showlegend: true,
      hovermode: "closest",
    },
    { emptyText: "No finished trial yet" },
  );
}

function drawParallel(element, study) {
  const trials = finishedTrials(study);
  if (!plotlyAvailable() || !trials.length) {
    drawPlot(element, [], {}, { emptyText: "No finished trial yet" });
    return;
  }
  const dimensions = study.search_space.map((parameter) => {
    const dimension = {
      label: parameterLabel(parameter),
      values: trials.map((t) => axisValue(parameter, t.params[parameter.name])),
    };
    if (parameter.type === "categorical") {
      dimension.tickvals = parameter.choices.map((_, i) => i);
      dimension.ticktext = parameter.choices.map(String);
    }
    return dimension;
  });
  dimensions.push({ label: study.objective, values: trials.map((t) => t.value) });
  const trace = {
    type: "parcoords",
    dimensions,
    line: {
      color: trials.map((t) => t.value),
      colorscale: "Viridis",
      reversescale: true,
      showscale: true,
    },
  };
  // drawPlot skips traces without x/y: parcoords has dimensions instead, so draw directly.
  element.dataset.empty = "";
  replaceChildren(element);
  window.Plotly.react(
    element,
    [trace],
    { margin: { l: 60, r: 60, t: 40, b: 20 }, font: { size: 11 } },
    { displaylogo: false, responsive: true },
  );
}

function drawImportances(element, study) {
  const entries = Object.entries(study.importances || {}).sort((a, b) => a[1] - b[1]);
  drawPlot(
    element,
    [
      {
        type: "bar",
        orientation: "h",
        x: entries.map((e) => e[1]),
        y: entries.map((e) => e[0]),
        marker: { color: colorAt(0) },
      },
    ],
    { xaxis: { title: axisTitle("importance") }, margin: { l: 150, r: 16, t: 12, b: 44 } },
    { emptyText: "Importances need 3 complete trials" },
  );
}

function drawSlices(container, study) {
  const trials = finishedTrials(study);
  const plots = study.search_space.map((parameter) => {
    const element = h("div", { class: "plot slice-plot", "data-param": parameter.name });
    return { parameter, element };
  });
  replaceChildren(
    container,
    plots.map(({ parameter, element }) =>
      h("div", { class: "slice" }, h("div", { class: "muted" }, parameter.name), element),
    ),
  );
  for (const { parameter, element } of plots) {
    const categorical = parameter.type === "categorical";
    drawPlot(
      element,
      [
        {
          type: "scatter",
          mode: "markers",
          x: trials.map((t) =>
            categorical ? String(t.params[parameter.name]) : t.params[parameter.name],
          ),
          y: trials.map((t) => t.value),
          marker: { color: trials.map((t) => STATE_COLORS[t.state]), size: 7 },
          text: trials.map((t) => `trial ${t.number} (${t.state})`),
        },
      ],
      {
        xaxis: { type: categorical ? "category" : isLog(parameter) ? "log" : "linear" },
        yaxis: { title: axisTitle(study.objective) },
        hovermode: "closest",
      },
      { emptyText: "No finished trial yet" },
    );
  }
}

// --- queueing the best configuration --------------------------------------------------------

export function bestRunBody(study) {
  return { ...study.best_config, name: `${study.name}: best (trial ${study.best_trial})` };
}

export function bestSweepBody(study, seeds) {
  const config = study.best_config;
  const base = Object.fromEntries(
    Object.entries(config).filter(([key]) => !SWEEP_GRID_FIELDS.includes(key)),
  );
  return {
    name: `${study.name}: best (trial ${study.best_trial}) over ${seeds} seeds`,
    algorithms: [config.algorithm],
    rho_c: [config.rho_c],
    seeds: Array.from({ length: seeds }, (_, i) => i),
    base,
    hyperparameters: { [config.algorithm]: config.hyperparameters },
  };
}

// --- the page ------------------------------------------------------------------------------

function trialRow(trial, study) {
  const runs = trial.runs.map((run) =>
    run.run_id === null
      ? h("span", { class: "muted" }, "deleted")
      : h("a", { href: `#/runs/${run.run_id}`, class: "run-link" }, `#${run.run_id}`),
  );
  return h(
    "tr",
    { "data-trial": trial.number, "data-state": trial.state },
    h("td", { class: "num" }, String(trial.number)),
    h("td", {}, trialBadge(trial.state)),
    h("td", { class: "num" }, formatNumber(trial.value)),
    study.search_space.map((p) => h("td", { class: "num" }, formatParam(trial.params[p.name]))),
    h("td", {}, runs),
    h("td", { class: "muted", title: trial.error || "" }, trial.error ? "error" : ""),
  );
}

// A trial's state in the colours of the run status it resembles (complete: succeeded, ...).
function trialBadge(state) {
  const colour = {
    running: "running",
    complete: "succeeded",
    pruned: "cancelled",
    failed: "failed",
  };
  return h(
    "span",
    { class: `badge badge-${colour[state] || "queued"}`, "data-state": state },
    state,
  );
}

function formatParam(value) {
  return typeof value === "number" ? formatNumber(value, 4) : String(value);
}

/** The study's facts: progress, best value and parameters, best run. */
function summaryFacts(study) {
  const best = study.best_params
    ? Object.entries(study.best_params)
        .map(([k, v]) => `${k} = ${formatParam(v)}`)
        .join(", ")
    : "–";
  return h(
    "dl",
    { class: "facts" },
    h("dt", {}, "Trials finished"),
    h("dd", { id: "study-progress" }, trialProgress(study)),
    h("dt", {}, "Pruned"),
    h("dd", {}, String(study.trial_counts.pruned || 0)),
    h("dt", {}, "Best value"),
    h("dd", { id: "study-best-value" }, formatNumber(study.best_value, 4)),
    h("dt", {}, "Best parameters"),
    h("dd", { id: "study-best-params" }, best),
    h("dt", {}, "Best run"),
    h(
      "dd",
      {},
      study.best_run_id
        ? h("a", { href: `#/runs/${study.best_run_id}` }, `#${study.best_run_id}`)
        : "–",
    ),
    h("dt", {}, "Created"),
    h("dd", {}, formatTimestamp(study.created_at)),
  );
}

/** One row per trial: state, value, its parameters, its runs. */
function trialsTable(study) {
  return h(
    "table",
    { class: "data", id: "study-trials" },
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        h("th", {}, "#"),
        h("th", {}, "State"),
        h("th", {}, "Value"),
        study.search_space.map((p) => h("th", {}, p.name)),
        h("th", {}, "Runs"),
        h("th", {}, h("span", { class: "visually-hidden" }, "Actions")),
      ),
    ),
    h(
      "tbody",
      {},
      study.trials.map((t) => trialRow(t, study)),
    ),
  );
}

export function mount(root, { id }) {
  let disposed = false;
  const poller = createPoller(load);
  let study = null;
  const title = h("h1", {}, `Study ${id}`);
  const subtitle = h("div", { class: "subtitle" });
  const seedsInput = h("input", {
    type: "number",
    id: "best-sweep-seeds",
    min: "1",
    max: LIMITS.max_sweep_runs,
    value: "5",
    style: { width: "70px" },
    "aria-label": "Seeds of the sweep",
  });
  const runButton = h(
    "button",
    { class: "btn btn-primary", type: "button", id: "queue-best-run", disabled: true },
    "Queue the best configuration as a run",
  );
  const sweepButton = h(
    "button",
    { class: "btn", type: "button", id: "queue-best-sweep", disabled: true },
    "As a sweep over N seeds",
  );
  const stopButton = h(
    "button",
    { class: "btn btn-danger", type: "button", id: "stop-study", hidden: true },
    "Stop study",
  );
  const csvLink = h(
    "a",
    { class: "btn", href: endpoints.studyTrialsCsvUrl(id), download: "" },
    "Trials CSV",
  );
  const summary = h("div", { class: "card-body", id: "study-summary" });
  const history = h("div", { class: "plot plot-tall", id: "plot-study-history" });
  const parallel = h("div", { class: "plot plot-tall", id: "plot-study-parallel" });
  const importances = h("div", { class: "plot", id: "plot-study-importances" });
  const slices = h("div", { class: "grid-3", id: "plot-study-slices" });
  const trialsHost = h("div", scrollRegion("Trials"));

  const card = (heading, ...children) =>
    h(
      "div",
      { class: "card" },
      h("div", { class: "card-head" }, h("h2", {}, heading)),
      ...children,
    );

  root.append(
    h(
      "div",
      { class: "page-head" },
      h("div", {}, title, subtitle),
      h(
        "div",
        { class: "actions" },
        runButton,
        sweepButton,
        h("label", {}, " N = ", seedsInput),
        csvLink,
        stopButton,
      ),
    ),
    card("Summary", summary),
    h(
      "div",
      { class: "grid-2", style: { marginBottom: "16px" } },
      card("Optimisation history", h("div", { class: "card-body" }, history)),
      card("Parameter importances", h("div", { class: "card-body" }, importances)),
    ),
    card("Parallel coordinates", h("div", { class: "card-body" }, parallel)),
    card("Slice plots", h("div", { class: "card-body" }, slices)),
    card("Trials", trialsHost),
  );

  async function queue(kind) {
    if (!study?.best_config) return;
    try {
      if (kind === "run") {
        const run = await endpoints.createRun(bestRunBody(study));
        toast(`Queued run ${run.id}`);
        navigate(`/runs/${run.id}`);
      } else {
        const seeds = Math.max(
          1,
          Math.min(LIMITS.max_sweep_runs ?? Infinity, Number(seedsInput.value) || 1),
        );
        const created = await endpoints.createSweep(bestSweepBody(study, seeds));
        toast(`Queued sweep ${created.sweep.id} (${created.runs.length} runs)`);
        navigate(`/runs?sweep_id=${created.sweep.id}`);
      }
    } catch (error) {
      toast(error instanceof ApiError ? error.message : String(error), { error: true });
    }
  }
  runButton.addEventListener("click", () => queue("run"));
  sweepButton.addEventListener("click", () => queue("sweep"));
  stopButton.addEventListener("click", async () => {
    try {
      study = await endpoints.stopStudy(id);
      render();
    } catch (error) {
      toast(String(error.message || error), { error: true });
    }
  });

  function render() {
    title.textContent = `Study ${study.id}: ${study.name}`;
    replaceChildren(
      subtitle,
      studyBadge(study.status),
      ` ${study.algorithm}, ρ_c = ${formatNumber(study.rho_c)}, minimising ${study.objective} (${study.sampler} sampler, ${study.pruner === "none" ? "no" : study.pruner} pruner, ${study.seeds_per_trial} seed(s) per trial)`,
    );
    replaceChildren(summary, summaryFacts(study));
    runButton.disabled = !study.best_config;
    sweepButton.disabled = !study.best_config;
    stopButton.hidden = study.status !== "running";
    drawHistory(history, study);
    drawImportances(importances, study);
    drawParallel(parallel, study);
    drawSlices(slices, study);
    replaceChildren(trialsHost, trialsTable(study));
  }

  async function load() {
    try {
      study = await endpoints.getStudy(id);
      if (disposed) return null;
      render();
      return study.status === "running" || study.trial_counts.running ? POLL_MS : null;
    } catch (error) {
      if (disposed) return null;
      replaceChildren(summary, h("div", { class: "empty error" }, String(error.message || error)));
      return null;
    }
  }
  poller.now();
  return () => {
    disposed = true;
    poller.stop();
  };
}
