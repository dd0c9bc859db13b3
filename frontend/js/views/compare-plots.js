// The compare view's figures: A_f vs E_mpc with the Pareto front, the training curves with
// mean ± std bands over seeds, and the evaluation traces overlaid. Drawn from the data of
// compare-data.js; no requests.
import { displayName } from "../algorithms.js";
import { axisTitle, colorAt, drawPlot, translucent } from "../plots.js";
import { meanStd, paretoFront, smooth } from "../stats.js";
import { MAX_TRACE_OVERLAYS } from "./compare-data.js";

const TRIGGER_LANE_HEIGHT = 1.5; // vertical spacing of the stacked a_t step plots

export const METRICS = {
  cost: {
    label: "Cost −R",
    episode: (e) => (typeof e.train_return === "number" ? -e.train_return : null),
  },
  A_f: { label: "A_f", episode: (e) => e.A_f },
  E_mpc: { label: "E_mpc", episode: (e) => e.E_mpc },
};

function algorithmColor(runs, algorithm) {
  const algorithms = [...new Set(runs.map((r) => r.algorithm))];
  return colorAt(algorithms.indexOf(algorithm));
}

/** A_f vs E_mpc, one marker per finished run, the Pareto front outlined. */
export function drawScatter(plot, runs) {
  const points = runs
    .filter(
      (r) => r.summary && typeof r.summary.A_f === "number" && typeof r.summary.E_mpc === "number",
    )
    .map((r) => ({ x: r.summary.A_f, y: r.summary.E_mpc, run: r }));
  const front = paretoFront(points);
  const frontIds = new Set(front.map((p) => p.run.id));
  const byAlgorithm = new Map();
  for (const point of points) {
    if (!byAlgorithm.has(point.run.algorithm)) byAlgorithm.set(point.run.algorithm, []);
    byAlgorithm.get(point.run.algorithm).push(point);
  }
  const traces = [
    {
      x: front.map((p) => p.x),
      y: front.map((p) => p.y),
      type: "scatter",
      mode: "lines",
      name: "Pareto front",
      line: { color: "#1d2430", width: 1.5, dash: "dot", shape: "hv" },
      hoverinfo: "skip",
    },
  ];
  for (const [algorithm, list] of byAlgorithm) {
    traces.push({
      x: list.map((p) => p.x),
      y: list.map((p) => p.y),
      type: "scatter",
      mode: "markers",
      name: displayName(algorithm),
      text: list.map(
        (p) =>
          `#${p.run.id} ρ_c=${p.run.rho_c} seed ${p.run.seed}${frontIds.has(p.run.id) ? " (Pareto)" : ""}`,
      ),
      hovertemplate: `%{text}<br>A_f %{x:.3f}, E_mpc %{y:.4f}<extra>${algorithm}</extra>`,
      marker: {
        color: algorithmColor(runs, algorithm),
        size: list.map((p) => (frontIds.has(p.run.id) ? 13 : 9)),
        line: {
          color: list.map((p) => (frontIds.has(p.run.id) ? "#1d2430" : "#ffffff")),
          width: list.map((p) => (frontIds.has(p.run.id) ? 2 : 1)),
        },
      },
    });
  }
  // Diverged runs can cost 1000× more than good ones: a log axis keeps the good ones apart.
  const costs = points.map((p) => p.y).filter((y) => y > 0);
  const logY = costs.length > 1 && Math.max(...costs) / Math.min(...costs) > 50;
  drawPlot(
    plot,
    points.length ? traces : [],
    {
      xaxis: { title: axisTitle("A_f (trigger frequency)"), rangemode: "tozero" },
      yaxis: {
        title: axisTitle(logY ? "E_mpc (tracking cost, log)" : "E_mpc (tracking cost)"),
        type: logY ? "log" : "linear",
        dtick: logY ? 1 : undefined,
        rangemode: logY ? undefined : "tozero", // costs are never negative
      },
      showlegend: true,
      hovermode: "closest",
    },
    { emptyText: "No finished run to place yet" },
  );
}

/**
 * Training curves; runs of one algorithm and rho_c as their mean ± std band. options:
 * metric (a METRICS key), alpha (smoothing), logY.
 */
export function drawCurves(plot, runs, episodesById, { metric: metricKey, alpha, logY }) {
  const metric = METRICS[metricKey] || METRICS.cost;
  const groups = new Map();
  for (const run of runs) {
    const rows = episodesById.get(run.id);
    if (!rows?.length) continue;
    const key = `${run.algorithm}|${run.rho_c}`;
    if (!groups.has(key)) groups.set(key, { algorithm: run.algorithm, rho_c: run.rho_c, runs: [] });
    groups.get(key).runs.push({
      run,
      values: smooth(rows.map(metric.episode), alpha),
      episodes: rows.map((e) => e.episode),
    });
  }
  const traces = [];
  const maxEpisodes = Math.max(0, ...[...episodesById.values()].map((rows) => rows.length));
  let groupIndex = 0;
  for (const group of groups.values()) {
    const color = colorAt(groupIndex);
    groupIndex += 1;
    const name = `${group.algorithm} ρ_c=${group.rho_c}`;
    if (group.runs.length === 1) {
      const only = group.runs[0];
      traces.push({
        x: only.episodes,
        y: only.values,
        type: "scatter",
        mode: "lines",
        name: `${name} (#${only.run.id})`,
        line: { color, width: 2 },
      });
      continue;
    }
    const stats = meanStd(
      group.runs.map((r) => r.values),
      2,
    );
    const upper = stats.mean.map((m, i) => m + stats.std[i]);
    const lower = stats.mean.map((m, i) => m - stats.std[i]);
    traces.push({
      x: stats.index,
      y: upper,
      type: "scatter",
      mode: "lines",
      line: { width: 0 },
      showlegend: false,
      hoverinfo: "skip",
      legendgroup: name,
    });
    traces.push({
      x: stats.index,
      y: lower,
      type: "scatter",
      mode: "lines",
      line: { width: 0 },
      fill: "tonexty",
      fillcolor: translucent(color, 0.18),
      showlegend: false,
      hoverinfo: "skip",
      legendgroup: name,
    });
    traces.push({
      x: stats.index,
      y: stats.mean,
      type: "scatter",
      mode: "lines",
      name: `${name} (mean of ${group.runs.length})`,
      line: { color, width: 2 },
      legendgroup: name,
    });
  }
  drawPlot(
    plot,
    traces,
    {
      xaxis: { title: axisTitle("episode"), dtick: maxEpisodes <= 10 ? 1 : undefined, tick0: 0 },
      yaxis: {
        title: axisTitle(metric.label),
        type: logY ? "log" : "linear",
        dtick: logY ? 1 : undefined,
      },
      showlegend: true,
      hovermode: "closest",
    },
    { emptyText: "No episodes recorded yet" },
  );
}

/**
 * The first runs' last evaluation traces overlaid: tracking error, and a_t in stacked lanes.
 * plots: {tracking, triggers, note}; trace(id) the run's trace or null.
 */
export function drawTraceOverlays(plots, runs, trace, runColor) {
  const shown = runs.slice(0, MAX_TRACE_OVERLAYS).filter((r) => trace(r.id));
  plots.note.textContent =
    runs.length > MAX_TRACE_OVERLAYS ? `first ${MAX_TRACE_OVERLAYS} of ${runs.length} runs` : "";
  const tracking = shown.map((run) => {
    const p = trace(run.id).points || {};
    return {
      x: p.t,
      y: p.tracking_error,
      type: "scatter",
      mode: "lines",
      name: `#${run.id} ${run.algorithm}`,
      line: { color: runColor(run.id), width: 1.8 },
    };
  });
  drawPlot(
    plots.tracking,
    tracking,
    {
      xaxis: { title: axisTitle("t (s)") },
      yaxis: { title: axisTitle("l_y − l_y,ref (m)") },
      showlegend: true,
      hovermode: "closest",
    },
    { emptyText: "No evaluation traces yet" },
  );
  // One lane per run, stacked, so that simultaneous triggers stay distinguishable.
  const triggers = shown.map((run, lane) => {
    const p = trace(run.id).points || {};
    const offset = (shown.length - 1 - lane) * TRIGGER_LANE_HEIGHT;
    return {
      x: p.t,
      y: (p.a || []).map((a) => a + offset),
      type: "scatter",
      mode: "lines",
      name: `#${run.id} ${run.algorithm}`,
      line: { color: runColor(run.id), width: 1.5, shape: "hv" },
      customdata: p.a,
      hovertemplate: `a_t = %{customdata}<extra>#${run.id}</extra>`,
    };
  });
  drawPlot(
    plots.triggers,
    triggers,
    {
      xaxis: { title: axisTitle("t (s)") },
      yaxis: {
        tickvals: shown.map((_, lane) => (shown.length - 1 - lane) * TRIGGER_LANE_HEIGHT + 0.5),
        ticktext: shown.map((run) => `#${run.id}`),
        zeroline: false,
        showgrid: false,
        range: [-0.2, (shown.length - 1) * TRIGGER_LANE_HEIGHT + 1.2],
      },
      hovermode: "closest",
    },
    { emptyText: "No evaluation traces yet" },
  );
}
