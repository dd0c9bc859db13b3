// Compare view: the selected runs side by side. Their config differences (every dotted config
// key whose value differs, the equal ones folded away), Table I matrix (method × rho_c, best per
// row in bold), A_f vs E_mpc with the Pareto front, training curves with mean ± std bands over
// seeds, and the evaluation traces overlaid. compare-data.js fetches; compare-tables.js and
// compare-plots.js draw.
import { endpoints, ServerUnreachable } from "../api.js";
import { h, replaceChildren } from "../dom.js";
import { runLabel } from "../format.js";
import { colorAt } from "../plots.js";
import { parseIdList, replaceQuery } from "../router.js";
import { watchComparison } from "./compare-data.js";
import { drawCurves, drawScatter, drawTraceOverlays, METRICS } from "./compare-plots.js";
import { configDiffCard, matrixCard, summaryCard } from "./compare-tables.js";

function emptyCard(title, text, extra = null) {
  return h("div", { class: "card" }, h("div", { class: "empty" }, h("h2", {}, title), text, extra));
}

function card(title, tools, ...body) {
  return h(
    "div",
    { class: "card" },
    h("div", { class: "card-head" }, h("h2", {}, title), tools),
    ...body,
  );
}

/** The controls and plot hosts of the figures, kept across refreshes. */
function figureParts(redraw) {
  return {
    metric: h(
      "select",
      { id: "curve-metric", "aria-label": "Training metric", onchange: redraw },
      Object.entries(METRICS).map(([key, m]) => h("option", { value: key }, m.label)),
    ),
    smoothing: h("input", {
      type: "range",
      min: "0",
      max: "0.98",
      step: "0.02",
      value: "0.6",
      "aria-label": "Smoothing",
      oninput: redraw,
    }),
    logY: h("input", { type: "checkbox", id: "compare-log-y", onchange: redraw }),
    curves: h("div", { class: "plot plot-tall", id: "plot-compare-curves" }),
    scatter: h("div", { class: "plot plot-tall", id: "plot-pareto" }),
    tracking: h("div", { class: "plot plot-tall", id: "plot-compare-tracking" }),
    triggers: h("div", { class: "plot plot-tall", id: "plot-compare-triggers" }),
    note: h("span", { class: "muted" }),
  };
}

function figureCards(parts) {
  return [
    h(
      "div",
      { class: "grid-2", style: { marginBottom: "16px" } },
      card(
        "A_f vs E_mpc",
        h("span", { class: "muted" }, "Pareto front (fewer triggers and lower cost) highlighted"),
        h("div", { class: "card-body" }, parts.scatter),
      ),
      card(
        "Training curves",
        h(
          "div",
          { class: "tools" },
          parts.metric,
          h("label", { class: "inline-control" }, "Smoothing", parts.smoothing),
          h("label", { class: "inline-control", for: "compare-log-y" }, parts.logY, "log y"),
        ),
        h("div", { class: "card-body" }, parts.curves),
      ),
    ),
    card(
      "Evaluation traces",
      parts.note,
      h(
        "div",
        { class: "card-body grid-2" },
        h("div", {}, h("h3", { class: "muted" }, "Tracking error (m)"), parts.tracking),
        h("div", {}, h("h3", { class: "muted" }, "Trigger commands a_t"), parts.triggers),
      ),
    ),
  ];
}

function compareHead(idInput, csvLink, onAdd) {
  return h(
    "div",
    { class: "page-head" },
    h(
      "div",
      {},
      h("h1", {}, "Compare runs"),
      h(
        "div",
        { class: "subtitle" },
        "Runs of one method (algorithm and setting) at one ρ_c are aggregated over seeds (mean ± std).",
      ),
    ),
    h(
      "form",
      {
        class: "actions",
        onsubmit: (event) => {
          event.preventDefault();
          onAdd();
        },
      },
      idInput,
      h("button", { class: "btn", type: "submit" }, "Add"),
      csvLink,
    ),
  );
}

/** One chip per compared run (its colour, its label, a remove button). */
function chipNodes(ids, runs, runColor, remove) {
  if (!ids.length)
    return h(
      "span",
      { class: "muted" },
      "No runs selected. Tick runs in the Runs table and press “Compare selected”, or add IDs here.",
    );
  const byId = new Map(runs.map((r) => [r.id, r]));
  return ids.map((id) =>
    h(
      "span",
      { class: "chip", "data-run-id": id },
      h("span", { class: "swatch", style: { background: runColor(id) } }),
      h("a", { href: `#/runs/${id}` }, byId.has(id) ? runLabel(byId.get(id)) : `#${id}`),
      h(
        "button",
        {
          type: "button",
          title: `Remove run ${id}`,
          "aria-label": `Remove run ${id}`,
          onclick: () => remove(id),
        },
        "×",
      ),
    ),
  );
}

export function mount(root, { params }) {
  let ids = parseIdList(params.get("ids"));
  const fold = { open: false }; // the config diff's equal keys, kept across refreshes
  const idInput = h("input", {
    type: "text",
    id: "compare-add",
    placeholder: "run IDs, e.g. 4, 7",
    "aria-label": "Add run IDs",
    style: { width: "180px" },
  });
  const chips = h("div", { class: "chips", id: "compare-chips" });
  const csvLink = h(
    "a",
    { class: "btn", href: "#", download: "", id: "export-compare-csv" },
    "Export CSV",
  );
  const body = h("div", {});
  const figures = figureParts(() => drawCurvesNow());
  const redrawMatrix = () => {
    const current = body.querySelector("#table-one");
    if (current && data.comparison) current.replaceWith(matrix());
  };
  const matrixOptions = {
    showPaper: h("input", { type: "checkbox", id: "show-paper", onchange: redrawMatrix }),
    bestVariant: h("input", {
      type: "checkbox",
      id: "best-variant",
      checked: true,
      onchange: redrawMatrix,
    }),
  };
  replaceChildren(
    root,
    compareHead(idInput, csvLink, () => addIds(idInput.value)),
    h("div", { class: "card" }, h("div", { class: "card-body" }, chips)),
    body,
  );

  const data = watchComparison({
    onLoading: () => replaceChildren(body, h("div", { class: "loading" }, "Loading comparison…")),
    onComparison() {
      renderChips();
      renderBody();
    },
    onRows() {
      drawCurvesNow();
      drawTracesNow();
    },
    onError(error, { quiet }) {
      if (quiet) return;
      const message =
        error instanceof ServerUnreachable
          ? "The server is not reachable; this page reloads when it is back."
          : error.message;
      replaceChildren(
        body,
        emptyCard("Cannot compare these runs", h("p", { id: "compare-error" }, message)),
      );
    },
  });

  const runs = () => data.comparison?.runs || [];
  const runColor = (id) => colorAt(Math.max(0, ids.indexOf(id)));
  const matrix = () => matrixCard(data.comparison.matrix, matrixOptions);

  function drawCurvesNow() {
    drawCurves(figures.curves, runs(), data.episodesById, {
      metric: figures.metric.value,
      alpha: Number(figures.smoothing.value),
      logY: figures.logY.checked,
    });
  }

  function drawTracesNow() {
    drawTraceOverlays(figures, runs(), data.trace, runColor);
  }

  function addIds(text) {
    const extra = parseIdList(text).filter((id) => !ids.includes(id));
    idInput.value = "";
    if (!extra.length) return;
    ids = ids.concat(extra);
    load();
  }

  function renderChips() {
    const remove = (id) => {
      ids = ids.filter((x) => x !== id);
      load();
    };
    replaceChildren(chips, chipNodes(ids, runs(), runColor, remove));
  }

  function renderBody() {
    const comparison = data.comparison;
    replaceChildren(
      body,
      summaryCard(comparison.runs, runColor),
      configDiffCard(comparison.config_diff, fold),
      matrix(),
      figureCards(figures),
    );
    drawScatter(figures.scatter, comparison.runs);
    drawCurvesNow();
    drawTracesNow();
  }

  function load() {
    document.title = `Compare ${ids.length} run${ids.length === 1 ? "" : "s"} · eMPC dashboard`;
    replaceQuery({ ids });
    csvLink.href = endpoints.compareCsvUrl(ids);
    csvLink.hidden = !ids.length;
    renderChips();
    if (!ids.length) {
      const text = h(
        "p",
        {},
        "Pick two or more runs: same algorithm and ρ_c over several seeds gives mean ± std bands.",
      );
      const choose = h("a", { class: "btn btn-primary", href: "#/runs" }, "Choose runs");
      replaceChildren(body, emptyCard("Nothing to compare yet", text, choose));
    }
    data.load(ids);
  }

  load();
  return () => data.dispose();
}
