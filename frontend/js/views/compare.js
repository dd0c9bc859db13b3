// Compare view: the selected runs side by side. Their config differences (every dotted config
// key whose value differs, the equal ones folded away), Table I matrix (method × rho_c, best per
// row in bold), A_f vs E_mpc with the Pareto front, training curves with mean ± std bands over
// seeds, and the evaluation traces overlaid.
import { api, ServerUnreachable } from "../api.js";
import { h, replaceChildren } from "../dom.js";
import { formatNumber, runLabel, statusBadge } from "../format.js";
import { columnOf, parseMethod } from "../methods.js";
import { paperCell } from "../paper.js";
import { axisTitle, colorAt, drawPlot, translucent } from "../plots.js";
import { parseIdList, replaceQuery } from "../router.js";
import { meanStd, paretoFront, smooth } from "../stats.js";

const MAX_TRACE_OVERLAYS = 12; // beyond this the overlay is unreadable and costs many requests
const MAX_CURVE_RUNS = 60;
const TRIGGER_LANE_HEIGHT = 1.5; // vertical spacing of the stacked a_t step plots

// Table I's column order (baselines, then the paper's learners), other algorithms after.
const ALGORITHM_ORDER = [
  "always",
  "periodic",
  "random",
  "threshold",
  "lstdq",
  "sac",
  "ddqn",
  "ddqn_per",
  "ddqn_lstm",
  "ddqn_lstm_per",
  "ppo",
  "ppo_lstm",
];
const LIVE_REFRESH_MS = 5000; // while a compared run is still queued or running

function algorithmRank(name) {
  const index = ALGORITHM_ORDER.indexOf(name);
  return index === -1 ? ALGORITHM_ORDER.length : index;
}

const METRICS = {
  cost: {
    label: "Cost −R",
    episode: (e) => (typeof e.train_return === "number" ? -e.train_return : null),
  },
  A_f: { label: "A_f", episode: (e) => e.A_f },
  E_mpc: { label: "E_mpc", episode: (e) => e.E_mpc },
};

/** A config value as text: strings as they are, everything else as JSON. */
function configText(value) {
  return typeof value === "string" ? value : JSON.stringify(value);
}

/** A std next to its mean: same fixed decimals, never an exponent. */
function formatSpread(value) {
  return Math.abs(value) >= 100 ? value.toFixed(0) : value.toFixed(3);
}

export function mount(root, { params }) {
  let disposed = false;
  let ids = parseIdList(params.get("ids"));
  let data = null; // /api/compare response
  const episodesById = new Map();
  const tracesById = new Map();

  const idInput = h("input", {
    type: "text",
    id: "compare-add",
    placeholder: "run IDs, e.g. 4, 7",
    "aria-label": "Add run IDs",
    style: { width: "180px" },
  });
  const addButton = h("button", { class: "btn", type: "submit" }, "Add");
  const chips = h("div", { class: "chips", id: "compare-chips" });
  const csvLink = h(
    "a",
    { class: "btn", href: "#", download: "", id: "export-compare-csv" },
    "Export CSV",
  );
  const head = h(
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
          addIds(idInput.value);
        },
      },
      idInput,
      addButton,
      csvLink,
    ),
  );
  const body = h("div", {});
  replaceChildren(
    root,
    head,
    h("div", { class: "card" }, h("div", { class: "card-body" }, chips)),
    body,
  );

  function addIds(text) {
    const extra = parseIdList(text).filter((id) => !ids.includes(id));
    idInput.value = "";
    if (!extra.length) return;
    ids = ids.concat(extra);
    load();
  }

  function removeId(id) {
    ids = ids.filter((x) => x !== id);
    load();
  }

  function runColor(id) {
    return colorAt(Math.max(0, ids.indexOf(id)));
  }

  function renderChips() {
    const byId = new Map((data ? data.runs : []).map((r) => [r.id, r]));
    replaceChildren(
      chips,
      ids.length
        ? ids.map((id) => {
            const run = byId.get(id);
            return h(
              "span",
              { class: "chip", "data-run-id": id },
              h("span", { class: "swatch", style: { background: runColor(id) } }),
              h("a", { href: `#/runs/${id}` }, run ? runLabel(run) : `#${id}`),
              h(
                "button",
                {
                  type: "button",
                  title: `Remove run ${id}`,
                  "aria-label": `Remove run ${id}`,
                  onclick: () => removeId(id),
                },
                "×",
              ),
            );
          })
        : h(
            "span",
            { class: "muted" },
            "No runs selected. Tick runs in the Runs table and press “Compare selected”, or add IDs here.",
          ),
    );
  }

  let refreshTimer = null;

  async function load({ quiet = false } = {}) {
    clearTimeout(refreshTimer);
    document.title = `Compare ${ids.length} run${ids.length === 1 ? "" : "s"} · eMPC dashboard`;
    replaceQuery({ ids });
    csvLink.href = `/api/compare.csv?ids=${ids.join(",")}`;
    csvLink.hidden = !ids.length;
    renderChips();
    if (!ids.length) {
      replaceChildren(
        body,
        h(
          "div",
          { class: "card" },
          h(
            "div",
            { class: "empty" },
            h("h2", {}, "Nothing to compare yet"),
            h(
              "p",
              {},
              "Pick two or more runs: same algorithm and ρ_c over several seeds gives mean ± std bands.",
            ),
            h("a", { class: "btn btn-primary", href: "#/runs" }, "Choose runs"),
          ),
        ),
      );
      return;
    }
    if (!quiet) replaceChildren(body, h("div", { class: "loading" }, "Loading comparison…"));
    try {
      data = await api.get(`/api/compare?ids=${ids.join(",")}`);
    } catch (error) {
      if (disposed) return;
      if (quiet) {
        scheduleRefresh();
        return;
      }
      const message =
        error instanceof ServerUnreachable
          ? "The server is not reachable; this page reloads when it is back."
          : error.message;
      replaceChildren(
        body,
        h(
          "div",
          { class: "card" },
          h(
            "div",
            { class: "empty" },
            h("h2", {}, "Cannot compare these runs"),
            h("p", { id: "compare-error" }, message),
          ),
        ),
      );
      return;
    }
    if (disposed) return;
    renderChips();
    renderBody();
    await Promise.all([loadEpisodes(), loadTraces()]);
    if (disposed) return;
    drawCurves();
    drawTraceOverlays();
    scheduleRefresh();
  }

  function scheduleRefresh() {
    const active = data?.runs.filter((r) => r.status === "queued" || r.status === "running");
    if (disposed || !active || !active.length) return;
    refreshTimer = setTimeout(() => {
      for (const run of active) {
        episodesById.delete(run.id); // their curves and traces grow: fetch them again
        tracesById.delete(run.id);
      }
      load({ quiet: true });
    }, LIVE_REFRESH_MS);
  }

  async function loadEpisodes() {
    const wanted = data.runs.slice(0, MAX_CURVE_RUNS).filter((r) => !episodesById.has(r.id));
    await Promise.all(
      wanted.map(async (run) => {
        try {
          const page = await api.get(`/api/runs/${run.id}/episodes`);
          episodesById.set(run.id, page.items || []);
        } catch {
          episodesById.set(run.id, []);
        }
      }),
    );
  }

  async function loadTraces() {
    const wanted = data.runs.slice(0, MAX_TRACE_OVERLAYS).filter((r) => !tracesById.has(r.id));
    await Promise.all(
      wanted.map(async (run) => {
        try {
          tracesById.set(
            run.id,
            await api.get(
              `/api/runs/${run.id}/trace?episode=last&max_points=1000&fields=t,tracking_error,a`,
            ),
          );
        } catch {
          tracesById.set(run.id, null); // no trace yet (404) or the server went away (banner)
        }
      }),
    );
  }

  // --- layout ----------------------------------------------------------------------------
  const metricSelect = h(
    "select",
    { id: "curve-metric", "aria-label": "Training metric", onchange: () => drawCurves() },
    Object.entries(METRICS).map(([key, m]) => h("option", { value: key }, m.label)),
  );
  const smoothingInput = h("input", {
    type: "range",
    min: "0",
    max: "0.98",
    step: "0.02",
    value: "0.6",
    "aria-label": "Smoothing",
    oninput: () => drawCurves(),
  });
  const logInput = h("input", {
    type: "checkbox",
    id: "compare-log-y",
    onchange: () => drawCurves(),
  });
  const plotCurves = h("div", { class: "plot plot-tall", id: "plot-compare-curves" });
  const plotScatter = h("div", { class: "plot plot-tall", id: "plot-pareto" });
  const plotTracking = h("div", { class: "plot plot-tall", id: "plot-compare-tracking" });
  const plotTriggers = h("div", { class: "plot plot-tall", id: "plot-compare-triggers" });
  const traceNote = h("span", { class: "muted" });
  const redrawMatrix = () => {
    const current = body.querySelector("#table-one");
    if (current && data) current.replaceWith(renderMatrix());
  };
  const showPaper = h("input", { type: "checkbox", id: "show-paper", onchange: redrawMatrix });
  const bestVariant = h("input", {
    type: "checkbox",
    id: "best-variant",
    checked: true,
    onchange: redrawMatrix,
  });

  function renderBody() {
    replaceChildren(
      body,
      renderSummaryTable(),
      renderConfigDiff(),
      renderMatrix(),
      h(
        "div",
        { class: "grid-2", style: { marginBottom: "16px" } },
        h(
          "div",
          { class: "card" },
          h(
            "div",
            { class: "card-head" },
            h("h2", {}, "A_f vs E_mpc"),
            h(
              "span",
              { class: "muted" },
              "Pareto front (fewer triggers and lower cost) highlighted",
            ),
          ),
          h("div", { class: "card-body" }, plotScatter),
        ),
        h(
          "div",
          { class: "card" },
          h(
            "div",
            { class: "card-head" },
            h("h2", {}, "Training curves"),
            h(
              "div",
              { class: "tools" },
              metricSelect,
              h("label", { class: "inline-control" }, "Smoothing", smoothingInput),
              h("label", { class: "inline-control", for: "compare-log-y" }, logInput, "log y"),
            ),
          ),
          h("div", { class: "card-body" }, plotCurves),
        ),
      ),
      h(
        "div",
        { class: "card" },
        h("div", { class: "card-head" }, h("h2", {}, "Evaluation traces"), traceNote),
        h(
          "div",
          { class: "card-body grid-2" },
          h("div", {}, h("h3", { class: "muted" }, "Tracking error (m)"), plotTracking),
          h("div", {}, h("h3", { class: "muted" }, "Trigger commands a_t"), plotTriggers),
        ),
      ),
    );
    drawScatter();
    drawCurves();
    drawTraceOverlays();
  }

  function renderSummaryTable() {
    const rows = data.runs.map((run) => {
      const s = run.summary || {};
      return h(
        "tr",
        { "data-run-id": run.id },
        h(
          "td",
          {},
          h("span", {
            class: "chip-swatch",
            style: {
              display: "inline-block",
              width: "9px",
              height: "9px",
              borderRadius: "2px",
              background: runColor(run.id),
              marginRight: "8px",
            },
          }),
          h("a", { href: `#/runs/${run.id}` }, `#${run.id}`),
        ),
        h("td", { class: "name" }, run.name || ""),
        h("td", {}, statusBadge(run.status)),
        h("td", {}, run.algorithm),
        h("td", { class: "num" }, formatNumber(run.rho_c)),
        h("td", { class: "num" }, String(run.seed ?? "–")),
        h("td", { class: "num" }, formatNumber(s.return)),
        h("td", { class: "num" }, formatNumber(s.A_f)),
        h("td", { class: "num" }, formatNumber(s.E_mpc)),
        h("td", { class: "num" }, formatNumber(s.mpc_solves)),
      );
    });
    return h(
      "div",
      { class: "card" },
      h("div", { class: "card-head" }, h("h2", {}, `Runs (${data.runs.length})`)),
      h(
        "div",
        { class: "table-wrap" },
        h(
          "table",
          { class: "data", id: "compare-runs" },
          h(
            "thead",
            {},
            h(
              "tr",
              {},
              [
                "Run",
                "Name",
                "Status",
                "Algorithm",
                "ρ_c",
                "Seed",
                "Return",
                "A_f",
                "E_mpc",
                "MPC solves",
              ].map((label, i) => h("th", { class: i >= 4 ? "num" : "" }, label)),
            ),
          ),
          h("tbody", {}, rows),
        ),
      ),
    );
  }

  // Every config key whose value differs among the runs, one column per run; the keys equal in
  // all of them are folded into a <details> line ("N equal keys hidden").
  let equalKeysShown = false;
  function renderConfigDiff() {
    const diff = data.config_diff || { run_ids: [], differing: [], equal: [] };
    const runIds = diff.run_ids;
    const csvHref = `/api/compare/config.csv?ids=${runIds.join(",")}`;
    const head = h(
      "div",
      { class: "card-head" },
      h("h2", {}, "Config differences"),
      h(
        "a",
        { class: "btn btn-small", href: csvHref, download: "", id: "export-config-csv" },
        "Export CSV",
      ),
    );
    const rows = diff.differing.map((row) => {
      const absent = new Set(row.absent);
      const first = absent.has(runIds[0]) ? undefined : configText(row.values[0]);
      return h(
        "tr",
        { "data-key": row.key },
        h("td", { class: "mono" }, row.key),
        row.values.map((value, index) => {
          if (absent.has(runIds[index]))
            return h("td", { class: "mono absent", title: "Not in this run's config" }, "–");
          const text = configText(value);
          return h("td", { class: index > 0 && text !== first ? "mono changed" : "mono" }, text);
        }),
      );
    });
    const message =
      runIds.length < 2
        ? "Add another run to see how their configs differ."
        : diff.differing.length
          ? null
          : "The configs are identical.";
    const equal = diff.equal.length
      ? h(
          "details",
          {
            class: "config-equal",
            id: "config-equal",
            open: equalKeysShown, // kept across the live refreshes
            ontoggle: (event) => {
              equalKeysShown = event.target.open;
            },
          },
          h(
            "summary",
            {},
            `${diff.equal.length} equal key${diff.equal.length === 1 ? "" : "s"} hidden`,
          ),
          h(
            "div",
            { class: "table-wrap" },
            h(
              "table",
              { class: "data compact" },
              h(
                "tbody",
                {},
                diff.equal.map((item) =>
                  h(
                    "tr",
                    { "data-key": item.key },
                    h("td", { class: "mono" }, item.key),
                    h("td", { class: "mono" }, configText(item.value)),
                  ),
                ),
              ),
            ),
          ),
        )
      : null;
    return h(
      "div",
      { class: "card", id: "config-diff-card" },
      head,
      message ? h("div", { class: "card-body muted", id: "config-diff-note" }, message) : null,
      diff.differing.length
        ? h(
            "div",
            { class: "table-wrap" },
            h(
              "table",
              { class: "data compact", id: "config-diff" },
              h(
                "thead",
                {},
                h(
                  "tr",
                  {},
                  h("th", {}, "Key"),
                  runIds.map((runId) =>
                    h("th", {}, h("a", { href: `#/runs/${runId}` }, `#${runId}`)),
                  ),
                ),
              ),
              h("tbody", {}, rows),
            ),
          )
        : null,
      equal,
    );
  }

  function cellText(cell, key) {
    const mean = cell.mean ? cell.mean[key] : null;
    const std = cell.std ? cell.std[key] : null;
    return [
      formatNumber(mean),
      cell.n > 1 && typeof std === "number"
        ? h("span", { class: "std" }, ` ±${formatSpread(std)}`)
        : null,
    ];
  }

  function renderMatrix() {
    const matrix = data.matrix || { algorithms: [], methods: [], rho_c: [], cells: [] };
    if (!matrix.cells.length) {
      return h(
        "div",
        { class: "card", id: "table-one" },
        h("div", { class: "card-head" }, h("h2", {}, "Table I")),
        h(
          "div",
          { class: "card-body muted" },
          "Only succeeded runs enter the matrix; none of the selected runs has finished yet.",
        ),
      );
    }
    // One column per method (runs that differ only in seed); calibrated baselines optionally
    // collapsed to their best setting per rho_c, which the cell then names.
    const collapse = bestVariant.checked;
    const columns = [];
    const byColumn = new Map(); // `${column}|${rho}` -> best cell
    for (const cell of matrix.cells) {
      const column = columnOf(cell, collapse);
      if (!columns.includes(column)) columns.push(column);
      const key = `${column}|${cell.rho_c}`;
      const held = byColumn.get(key);
      if (!held || (cell.mean?.cost ?? Infinity) < (held.mean?.cost ?? Infinity))
        byColumn.set(key, cell);
    }
    columns.sort(
      (a, b) =>
        algorithmRank(parseMethod(a).algorithm) - algorithmRank(parseMethod(b).algorithm)
        || a.localeCompare(b),
    );
    const rows = [];
    for (const rho of matrix.rho_c) {
      const cells = columns.map((column) => byColumn.get(`${column}|${rho}`) || null);
      const costs = cells.map((c) =>
        c?.mean && typeof c.mean.cost === "number" ? c.mean.cost : Infinity,
      );
      const best = Math.min(...costs);
      // The paper's numbers belong to its protocol: only under columns without arm markers.
      const paper = columns.map((column) =>
        showPaper.checked && !parseMethod(column).arm.length
          ? paperCell(parseMethod(column).algorithm, rho)
          : null,
      );
      const paperNote = (i, text) =>
        paper[i]
          ? h(
              "div",
              { class: "paper-value", title: "Table I of the paper" },
              `paper ${text(paper[i])}`,
            )
          : null;
      const settingNote = (c, i) =>
        c && c.method !== columns[i]
          ? h(
              "div",
              { class: "variant-note muted", title: "lowest-cost setting at this ρ_c" },
              parseMethod(c.method).setting.join(","),
            )
          : null;
      rows.push(
        h(
          "tr",
          { class: "group-start", "data-rho-c": rho },
          h("td", { rowspan: 2 }, h("strong", {}, `ρ_c = ${rho}`)),
          h("td", { class: "metric" }, "cost −R"),
          cells.map((c, i) =>
            h(
              "td",
              {
                class: c && costs[i] === best && Number.isFinite(best) ? "best" : "",
                "data-algorithm": parseMethod(columns[i]).algorithm,
                "data-method": columns[i],
                title: c
                  ? `${c.method}: ${c.n} run(s): ${c.run_ids.join(", ")}`
                  : "no finished run",
              },
              c ? cellText(c, "cost") : "–",
              settingNote(c, i),
              paperNote(i, (v) => formatNumber(v.cost)),
            ),
          ),
        ),
      );
      rows.push(
        h(
          "tr",
          { "data-rho-c": rho },
          h("td", { class: "metric" }, "A_f / E_mpc"),
          cells.map((c, i) =>
            h(
              "td",
              {},
              c ? [formatNumber(c.mean.A_f), " / ", formatNumber(c.mean.E_mpc)] : "–",
              paperNote(i, (v) => `${formatNumber(v.A_f)} / ${formatNumber(v.E_mpc)}`),
            ),
          ),
        ),
      );
    }
    return h(
      "div",
      { class: "card", id: "table-one" },
      h(
        "div",
        { class: "card-head" },
        h("h2", {}, "Table I"),
        h(
          "span",
          { class: "muted" },
          "evaluation cost −R (lower is better; best per row in bold), trigger frequency A_f and tracking cost E_mpc; mean ± std over seeds of one method (k-obs: observes steps-since-event; randN: N randomised evaluation starts)",
        ),
        h(
          "div",
          { class: "tools" },
          h(
            "label",
            {
              class: "inline-control",
              for: "best-variant",
              title:
                "Periodic, threshold and random baselines: one column each, with the lowest-cost setting per ρ_c",
            },
            bestVariant,
            "best calibrated setting",
          ),
          h(
            "label",
            {
              class: "inline-control",
              for: "show-paper",
              title: "The paper's numbers (P = 50 m, its budgets) under each cell",
            },
            showPaper,
            "paper values",
          ),
        ),
      ),
      h(
        "div",
        { class: "table-wrap" },
        h(
          "table",
          { class: "data matrix", id: "table-one-matrix" },
          h(
            "thead",
            {},
            h(
              "tr",
              {},
              h("th", {}, "ρ_c"),
              h("th", {}, ""),
              columns.map((column) => h("th", { "data-method": column }, column)),
            ),
          ),
          h("tbody", {}, rows),
        ),
      ),
    );
  }

  // --- plots -----------------------------------------------------------------------------
  function algorithmColor(algorithm) {
    const algorithms = [...new Set(data.runs.map((r) => r.algorithm))];
    return colorAt(algorithms.indexOf(algorithm));
  }

  function drawScatter() {
    const points = data.runs
      .filter(
        (r) =>
          r.summary && typeof r.summary.A_f === "number" && typeof r.summary.E_mpc === "number",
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
        name: algorithm,
        text: list.map(
          (p) =>
            `#${p.run.id} ρ_c=${p.run.rho_c} seed ${p.run.seed}${frontIds.has(p.run.id) ? " (Pareto)" : ""}`,
        ),
        hovertemplate: `%{text}<br>A_f %{x:.3f}, E_mpc %{y:.4f}<extra>${algorithm}</extra>`,
        marker: {
          color: algorithmColor(algorithm),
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
      plotScatter,
      points.length ? traces : [],
      {
        xaxis: { title: axisTitle("A_f (trigger frequency)"), rangemode: "tozero" },
        yaxis: {
          title: axisTitle(logY ? "E_mpc (tracking cost, log)" : "E_mpc (tracking cost)"),
          type: logY ? "log" : "linear",
          dtick: logY ? 1 : undefined,
        },
        showlegend: true,
        hovermode: "closest",
      },
      { emptyText: "No finished run to place yet" },
    );
  }

  function drawCurves() {
    if (!data) return;
    const metric = METRICS[metricSelect.value] || METRICS.cost;
    const alpha = Number(smoothingInput.value);
    const groups = new Map();
    for (const run of data.runs) {
      const rows = episodesById.get(run.id);
      if (!rows?.length) continue;
      const key = `${run.algorithm}|${run.rho_c}`;
      if (!groups.has(key))
        groups.set(key, { algorithm: run.algorithm, rho_c: run.rho_c, runs: [] });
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
      plotCurves,
      traces,
      {
        xaxis: { title: axisTitle("episode"), dtick: maxEpisodes <= 10 ? 1 : undefined, tick0: 0 },
        yaxis: {
          title: axisTitle(metric.label),
          type: logInput.checked ? "log" : "linear",
          dtick: logInput.checked ? 1 : undefined,
        },
        showlegend: true,
        hovermode: "closest",
      },
      { emptyText: "No episodes recorded yet" },
    );
  }

  function drawTraceOverlays() {
    if (!data) return;
    const shown = data.runs.slice(0, MAX_TRACE_OVERLAYS).filter((r) => tracesById.get(r.id));
    traceNote.textContent =
      data.runs.length > MAX_TRACE_OVERLAYS
        ? `first ${MAX_TRACE_OVERLAYS} of ${data.runs.length} runs`
        : "";
    const tracking = shown.map((run) => {
      const p = tracesById.get(run.id).points || {};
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
      plotTracking,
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
      const p = tracesById.get(run.id).points || {};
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
      plotTriggers,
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

  load();
  return () => {
    disposed = true;
    clearTimeout(refreshTimer);
  };
}
