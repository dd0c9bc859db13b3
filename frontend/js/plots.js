// Plotly wrappers: one look for every chart (fonts, grid, margins, colours).
import { h, replaceChildren } from "./dom.js";

// A restrained categorical palette (colour-blind friendly order, muted).
export const PALETTE = [
  "#2f5d8a",
  "#d1782c",
  "#3b8f5a",
  "#b03a48",
  "#7a5ba6",
  "#8c6d3f",
  "#c2619b",
  "#5f7280",
  "#a9a13a",
  "#3aa0a9",
];

export function colorAt(index) {
  return PALETTE[index % PALETTE.length];
}

/** rgba() of a palette hex colour, for translucent std bands. */
export function translucent(hex, alpha) {
  const value = parseInt(hex.slice(1), 16);
  return `rgba(${(value >> 16) & 255}, ${(value >> 8) & 255}, ${value & 255}, ${alpha})`;
}

const AXIS = {
  gridcolor: "#eceff3",
  zerolinecolor: "#cdd2da",
  linecolor: "#cdd2da",
  tickcolor: "#cdd2da",
  ticks: "outside",
  ticklen: 4,
  automargin: true,
};

export function baseLayout(overrides = {}) {
  const { xaxis, yaxis, ...rest } = overrides;
  return {
    font: {
      family: '-apple-system, "Segoe UI", Roboto, Arial, sans-serif',
      size: 12,
      color: "#1d2430",
    },
    paper_bgcolor: "#ffffff",
    plot_bgcolor: "#ffffff",
    margin: { l: 56, r: 16, t: 12, b: 44 },
    hovermode: "x unified",
    showlegend: false,
    legend: { orientation: "h", x: 0, y: 1.02, yanchor: "bottom", font: { size: 11 } },
    xaxis: { ...AXIS, ...(xaxis || {}) },
    yaxis: { ...AXIS, ...(yaxis || {}) },
    ...rest,
  };
}

export function axisTitle(text) {
  return { text, font: { size: 12, color: "#5b6575" } };
}

const CONFIG = {
  displaylogo: false,
  responsive: true,
  modeBarButtonsToRemove: ["select2d", "lasso2d", "autoScale2d"],
};

export function plotlyAvailable() {
  return typeof window.Plotly !== "undefined";
}

/** Draw (or update in place) a chart; shows `emptyText` instead when there are no points. */
export function drawPlot(element, traces, layout, { emptyText = "No data yet" } = {}) {
  if (!element) return;
  if (!plotlyAvailable()) {
    replaceChildren(
      element,
      h("div", { class: "plot-empty" }, "Charts unavailable: /vendor/plotly.min.js did not load."),
    );
    return;
  }
  const hasPoints = traces.some((t) => t.y?.length || t.x?.length);
  if (!hasPoints) {
    if (element.data) window.Plotly.purge(element);
    replaceChildren(element, h("div", { class: "plot-empty" }, emptyText));
    element.dataset.empty = "true";
    return;
  }
  if (element.dataset.empty === "true") {
    replaceChildren(element);
    delete element.dataset.empty;
  }
  window.Plotly.react(element, traces, baseLayout(layout), CONFIG);
}

export function purgePlots(root) {
  if (!plotlyAvailable() || !root) return;
  for (const element of root.querySelectorAll(".js-plotly-plot")) window.Plotly.purge(element);
}

/** Plotly must re-measure after the container changed size (e.g. a <details> opened). */
export function resizePlots(root) {
  if (!plotlyAvailable() || !root) return;
  for (const element of root.querySelectorAll(".js-plotly-plot"))
    window.Plotly.Plots.resize(element);
}
