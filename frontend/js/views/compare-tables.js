// The compare view's tables: the runs' summaries, their config differences and the Table I
// matrix, drawn from GET /api/compare. No state, no requests.
import { byAlgorithmOrder, displayMethod } from "../algorithms.js";
import { endpoints } from "../api.js";
import { h, scrollRegion } from "../dom.js";
import { formatMetric, formatNumber, statusBadge } from "../format.js";
import { columnOf, describeMarkers, parseMethod } from "../methods.js";
import { paperCell } from "../paper.js";

/** A config value as text: strings as they are, everything else as JSON. */
function configText(value) {
  return typeof value === "string" ? value : JSON.stringify(value);
}

/** A std next to its mean: same fixed decimals, never an exponent. */
function formatSpread(value) {
  return Math.abs(value) >= 100 ? value.toFixed(0) : value.toFixed(3);
}

/** The compared runs' summaries, each with its colour swatch. */
export function summaryCard(runs, runColor) {
  const rows = runs.map((run) => {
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
      h("td", { class: "num" }, formatMetric(s.return)),
      h("td", { class: "num" }, formatMetric(s.A_f)),
      h("td", { class: "num" }, formatMetric(s.E_mpc)),
      h("td", { class: "num" }, formatNumber(s.mpc_solves)),
    );
  });
  return h(
    "div",
    { class: "card" },
    h("div", { class: "card-head" }, h("h2", {}, `Runs (${runs.length})`)),
    h(
      "div",
      scrollRegion("Compared runs"),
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

/**
 * Every config key whose value differs among the runs, one column per run; the keys equal in
 * all of them are folded into a <details> line ("N equal keys hidden"); `fold.open` keeps it
 * open across the live refreshes.
 */
export function configDiffCard(configDiff, fold) {
  const diff = configDiff || { run_ids: [], differing: [], equal: [] };
  const runIds = diff.run_ids;
  const csvHref = endpoints.compareConfigCsvUrl(runIds);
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
          open: fold.open,
          ontoggle: (event) => {
            fold.open = event.target.open;
          },
        },
        h(
          "summary",
          {},
          `${diff.equal.length} equal key${diff.equal.length === 1 ? "" : "s"} hidden`,
        ),
        h(
          "div",
          scrollRegion("Equal config keys"),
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
          scrollRegion("Config differences"),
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
    formatMetric(mean),
    cell.n > 1 && typeof std === "number"
      ? h("span", { class: "std" }, ` ±${formatSpread(std)}`)
      : null,
  ];
}

/**
 * The Table I matrix (rows rho_c, columns methods). `bestVariant` and `showPaper` are the
 * card's checkboxes: calibrated baselines collapsed to their best setting, the paper's values.
 */
export function matrixCard(comparisonMatrix, { bestVariant, showPaper }) {
  const matrix = comparisonMatrix || { algorithms: [], methods: [], rho_c: [], cells: [] };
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
      byAlgorithmOrder(parseMethod(a).algorithm, parseMethod(b).algorithm) || a.localeCompare(b),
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
              title: c ? `${c.method}: ${c.n} run(s): ${c.run_ids.join(", ")}` : "no finished run",
            },
            c ? cellText(c, "cost") : "–",
            settingNote(c, i),
            paperNote(i, (v) => formatMetric(v.cost)),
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
            c ? [formatMetric(c.mean.A_f), " / ", formatMetric(c.mean.E_mpc)] : "–",
            paperNote(i, (v) => `${formatMetric(v.A_f)} / ${formatMetric(v.E_mpc)}`),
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
      scrollRegion("Table I matrix"),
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
            h("th", {}, "Metric"),
            columns.map((column) =>
              h(
                "th",
                { "data-method": column, title: describeMarkers([column]).join("\n") || undefined },
                displayMethod(column, parseMethod(column).algorithm),
              ),
            ),
          ),
        ),
        h("tbody", {}, rows),
      ),
    ),
    markerLegend(columns),
  );
}

/** What the bracketed markers of the column labels mean ("v20t50: ..."), one line each. */
function markerLegend(columns) {
  const lines = describeMarkers(columns);
  if (!lines.length) return null;
  return h(
    "ul",
    { class: "field-help marker-legend", id: "marker-legend", "aria-label": "Method markers" },
    lines.map((line) => h("li", {}, line)),
  );
}
