// The run page's plotly figures: the training curves card (cost −R, A_f, E_mpc per episode with
// the evaluations as markers; smoothing and log-y controls) and the evaluation episode card
// (tracking error, trigger command, path, inputs, MPC solve times, like the paper's figures).
// Each card draws from `state`, the page's run data (run-data.js): its run, episodes,
// evaluations and trace.
import { h } from "../dom.js";
import { TERMINAL_STATUSES } from "../format.js";
import { axisTitle, colorAt, drawPlot, translucent } from "../plots.js";
import { smooth } from "../stats.js";

const ACCENT = colorAt(0);
const SECOND = colorAt(1);
const FAIL_RED = "#b42318";

function plotCell(title, plot) {
  return h("div", {}, h("h3", { class: "muted", style: { marginBottom: "4px" } }, title), plot);
}

function neg(value) {
  return typeof value === "number" ? -value : null;
}

function emptyTrainingText(run) {
  if (!run) return "No episodes yet";
  if (run.status === "queued") return "Waiting for a worker";
  if (run.status === "running") return "Waiting for the first episode";
  return "This run recorded no episodes";
}

/** The "Training curves" card; draw() plots state.episodes and state.evaluations. */
export function buildTrainingCard(state) {
  const smoothingInput = h("input", {
    type: "range",
    min: "0",
    max: "0.98",
    step: "0.02",
    value: "0.6",
    id: "smoothing",
    "aria-label": "Smoothing",
  });
  const smoothingValue = h("span", { class: "mono" }, "0.60");
  const logInput = h("input", { type: "checkbox", id: "log-y" });
  const liveNode = h("span", { class: "live-dot", hidden: true }, "live");
  smoothingInput.addEventListener("input", () => {
    smoothingValue.textContent = Number(smoothingInput.value).toFixed(2);
    draw();
  });
  logInput.addEventListener("change", draw);

  const plotReturn = h("div", { class: "plot", id: "plot-train-return" });
  const plotAf = h("div", { class: "plot", id: "plot-train-af" });
  const plotEmpc = h("div", { class: "plot", id: "plot-train-empc" });
  const trainingMeta = h("span", { class: "muted" });
  const trainingEmpty = h("div", { class: "empty", id: "training-empty", hidden: true });
  const trainingPlots = h(
    "div",
    { class: "card-body grid-3" },
    plotCell("Cost −R per episode", plotReturn),
    plotCell("Trigger frequency A_f", plotAf),
    plotCell("Tracking cost E_mpc", plotEmpc),
  );
  const element = h(
    "div",
    { class: "card", id: "training-card" },
    h(
      "div",
      { class: "card-head" },
      h("h2", {}, "Training curves"),
      trainingMeta,
      liveNode,
      h(
        "div",
        { class: "tools" },
        h(
          "label",
          { class: "inline-control", for: "smoothing" },
          "Smoothing",
          smoothingInput,
          smoothingValue,
        ),
        h("label", { class: "inline-control", for: "log-y" }, logInput, "log y"),
      ),
    ),
    trainingEmpty,
    trainingPlots,
  );

  function draw() {
    const { run, episodes, evaluations } = state;
    trainingEmpty.hidden = episodes.length > 0;
    trainingPlots.hidden = episodes.length === 0;
    trainingEmpty.textContent = emptyTrainingText(run);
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
        {
          x,
          y: values,
          type: "scatter",
          mode: "lines",
          name: `${name} (raw)`,
          line: { color: translucent(color, 0.25), width: 1 },
          hoverinfo: "skip",
        },
        {
          x,
          y: smooth(values, alpha),
          type: "scatter",
          // One episode (a baseline's evaluation) is a point: a line of one point is invisible.
          mode: x.length === 1 ? "markers" : "lines",
          name,
          line: { color, width: 2 },
          marker: { color, size: 8 },
        },
      ];
      if (evalValues.length)
        traces.push({
          x: evalX,
          y: evalValues,
          type: "scatter",
          mode: "markers",
          name: "evaluation",
          marker: { color: SECOND, size: 6, symbol: "diamond" },
        });
      return traces;
    };
    const layout = (title) => ({
      // Whole episodes only: with a handful of points plotly would label 0.2, 0.4, ...; episode
      // numbers, costs, A_f and E_mpc are never negative, so neither are the axes (a single
      // point would otherwise sit on an axis from -1 to 1).
      xaxis: {
        title: axisTitle("episode"),
        dtick: episodes.length <= 10 ? 1 : undefined,
        tick0: 0,
        rangemode: "nonnegative",
      },
      // One tick per decade on a log axis: plotly's default labels 2 and 5 too, which crowds.
      yaxis: {
        title: axisTitle(title),
        type: logY ? "log" : "linear",
        dtick: logY ? 1 : undefined,
        rangemode: logY ? undefined : "tozero",
      },
      showlegend: false,
    });
    const emptyText = emptyTrainingText(run);
    // Plotted as cost (-R) like Table I, so that the log axis applies.
    drawPlot(
      plotReturn,
      series(
        episodes.map((e) => neg(e.train_return)),
        evaluations.map((e) => e.cost ?? neg(e.eval_return)),
        "cost",
        ACCENT,
      ),
      layout("−R"),
      { emptyText },
    );
    drawPlot(
      plotAf,
      series(
        episodes.map((e) => e.A_f),
        evaluations.map((e) => e.A_f),
        "A_f",
        ACCENT,
      ),
      layout("A_f"),
      { emptyText },
    );
    drawPlot(
      plotEmpc,
      series(
        episodes.map((e) => e.E_mpc),
        evaluations.map((e) => e.E_mpc),
        "E_mpc",
        ACCENT,
      ),
      layout("E_mpc"),
      { emptyText },
    );
    trainingMeta.textContent = episodes.length
      ? `${episodes.length} episode${episodes.length === 1 ? "" : "s"}, ${episodes[episodes.length - 1].env_step} env steps${evaluations.length ? `, ${evaluations.length} evaluation${evaluations.length === 1 ? "" : "s"}` : ""}`
      : "";
  }

  /** The "live" mark beside the title: shown while the page follows the run. */
  function setLive(live) {
    liveNode.hidden = !live;
  }

  return { element, draw, setLive };
}

/** The "Evaluation episode" card; draw() plots state.trace, the last evaluation's steps. */
export function buildTraceCard(state) {
  const plotTracking = h("div", { class: "plot", id: "plot-tracking" });
  const plotTriggers = h("div", { class: "plot", id: "plot-triggers" });
  const plotPath = h("div", { class: "plot plot-tall", id: "plot-path" });
  const plotInputs = h("div", { class: "plot plot-tall", id: "plot-inputs" });
  const plotSolves = h("div", { class: "plot plot-tall", id: "plot-solve-times" });
  const traceMeta = h("span", { class: "muted", id: "trace-meta" });
  const solveMeta = h("span", { class: "muted" });
  const traceEmpty = h("div", { class: "empty", id: "trace-empty", hidden: true });
  const tracePlots = h(
    "div",
    { class: "card-body stack", id: "trace-plots" },
    h(
      "div",
      { class: "grid-2" },
      plotCell("Tracking error l_y − l_y,ref (m)", plotTracking),
      plotCell("Trigger command a_t", plotTriggers),
    ),
    plotCell("Path: l_x vs l_y with the reference", plotPath),
    h(
      "div",
      { class: "grid-2" },
      plotCell("Inputs: torque T_f and steering β_f", plotInputs),
      plotCell(["MPC solve time per trigger ", solveMeta], plotSolves),
    ),
  );
  const element = h(
    "div",
    { class: "card", id: "evaluation-card" },
    h("div", { class: "card-head" }, h("h2", {}, "Evaluation episode"), traceMeta),
    traceEmpty,
    tracePlots,
  );

  function draw() {
    const { run, trace } = state;
    const empty =
      run && run.status === "failed"
        ? "The run failed before an evaluation"
        : run && TERMINAL_STATUSES.has(run.status)
          ? "No evaluation trace was recorded"
          : "Appears after the first evaluation";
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
    drawPlot(
      plotTracking,
      [
        {
          x: t,
          y: p.tracking_error,
          type: "scatter",
          mode: "lines",
          name: "error",
          line: { color: ACCENT, width: 2 },
        },
      ],
      { xaxis: { title: axisTitle("t (s)") }, yaxis: { title: axisTitle("m"), zeroline: true } },
    );

    const a = p.a || [];
    const triggerT = t.filter((_, i) => a[i] === 1);
    drawPlot(
      plotTriggers,
      [
        {
          x: t,
          y: a,
          type: "scatter",
          mode: "lines",
          name: "a_t",
          line: { color: ACCENT, width: 1.5, shape: "hv" },
          fill: "tozeroy",
          fillcolor: translucent(ACCENT, 0.12),
        },
        {
          x: triggerT,
          y: triggerT.map(() => 1),
          type: "scatter",
          mode: "markers",
          name: "MPC solve",
          marker: { color: ACCENT, size: 5 },
        },
      ],
      {
        xaxis: { title: axisTitle("t (s)") },
        yaxis: { title: axisTitle("a_t"), range: [-0.1, 1.15], tickvals: [0, 1] },
      },
    );

    const lx = p.l_x || [];
    const ly = p.l_y || [];
    drawPlot(
      plotPath,
      [
        {
          x: lx,
          y: p.l_y_ref,
          type: "scatter",
          mode: "lines",
          name: "reference",
          line: { color: "#8a93a3", width: 2, dash: "dash" },
        },
        {
          x: lx,
          y: ly,
          type: "scatter",
          mode: "lines",
          name: "vehicle",
          line: { color: ACCENT, width: 2 },
        },
        {
          x: lx.filter((_, i) => a[i] === 1),
          y: ly.filter((_, i) => a[i] === 1),
          type: "scatter",
          mode: "markers",
          name: "trigger (a_t = 1)",
          marker: { color: SECOND, size: 5 },
        },
      ],
      {
        xaxis: { title: axisTitle("l_x (m)") },
        yaxis: { title: axisTitle("l_y (m)") },
        showlegend: true,
        hovermode: "closest",
      },
    );

    drawPlot(
      plotInputs,
      [
        {
          x: t,
          y: p.T_f,
          type: "scatter",
          mode: "lines",
          name: "T_f",
          line: { color: ACCENT, width: 1.8, shape: "hv" },
          yaxis: "y",
        },
        {
          x: t,
          y: p.beta_f,
          type: "scatter",
          mode: "lines",
          name: "β_f",
          line: { color: SECOND, width: 1.8, shape: "hv" },
          xaxis: "x2",
          yaxis: "y2",
        },
      ],
      {
        grid: { rows: 2, columns: 1, pattern: "independent", roworder: "top to bottom" },
        xaxis: { matches: "x2", showticklabels: false },
        yaxis: { title: axisTitle("T_f (N·m)") },
        xaxis2: {
          title: axisTitle("t (s)"),
          gridcolor: "#eceff3",
          linecolor: "#cdd2da",
          ticks: "outside",
          tickcolor: "#cdd2da",
          automargin: true,
        },
        yaxis2: {
          title: axisTitle("β_f (rad)"),
          gridcolor: "#eceff3",
          zerolinecolor: "#cdd2da",
          linecolor: "#cdd2da",
          ticks: "outside",
          tickcolor: "#cdd2da",
          automargin: true,
        },
      },
    );

    const solveTime = p.solve_time_s || [];
    const status = p.solver_status || [];
    const solvedIdx = t.map((_, i) => i).filter((i) => a[i] === 1 || (solveTime[i] || 0) > 0);
    const failedIdx = solvedIdx.filter((i) => status[i] === 2);
    const okIdx = solvedIdx.filter((i) => status[i] !== 2);
    const ms = (i) => (solveTime[i] || 0) * 1000;
    // Bars one step wide at most, so a few solves do not turn into slabs.
    const stepS = t.length > 1 ? t[1] - t[0] : 0.2;
    const barWidth = stepS * 0.6;
    drawPlot(
      plotSolves,
      [
        {
          x: okIdx.map((i) => t[i]),
          y: okIdx.map(ms),
          type: "bar",
          name: "solved",
          marker: { color: ACCENT },
          width: barWidth,
        },
        {
          x: failedIdx.map((i) => t[i]),
          y: failedIdx.map(ms),
          type: "bar",
          name: "solver failed",
          marker: { color: FAIL_RED },
          width: barWidth,
        },
      ],
      {
        xaxis: { title: axisTitle("t (s)"), range: [0, (t[t.length - 1] || 0) + stepS / 2] },
        yaxis: { title: axisTitle("ms") },
        bargap: 0.3,
        showlegend: failedIdx.length > 0,
      },
      { emptyText: "No MPC solves in this episode" },
    );
    const times = solvedIdx.map(ms).sort((x, y) => x - y);
    solveMeta.textContent = times.length
      ? `(${times.length} solves, median ${times[Math.floor(times.length / 2)].toFixed(1)} ms, max ${times[times.length - 1].toFixed(1)} ms${failedIdx.length ? `, ${failedIdx.length} failed` : ""})`
      : "";
  }

  return { element, draw };
}
