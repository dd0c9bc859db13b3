// The runs view's table: header with sortable columns and select-all, one row per run (status
// with progress, tags that filter, the row's actions), the empty states and the pager.
import { displayName } from "../algorithms.js";
import { h } from "../dom.js";
import {
  formatDuration,
  formatMetric,
  formatNumber,
  formatRelativeTime,
  formatTimestamp,
  progressBar,
  runAlgorithm,
  runRhoC,
  runSeed,
  runSummary,
  statusBadge,
} from "../format.js";
import { describeMarkers } from "../methods.js";
import { allowedRunActions, runActionButton } from "../run-actions.js";
import { PAGE_SIZES } from "./runs-data.js";

// key: the API's sort key (a column without one is not sortable: sortable false); numeric
// columns are right-aligned.
const COLUMNS = [
  { key: "id", label: "ID", numeric: true },
  { key: "name", label: "Name" },
  { key: "status", label: "Status" },
  { key: "algorithm", label: "Algorithm" },
  { key: "rho_c", label: "ρ_c", numeric: true },
  { key: "seed", label: "Seed", numeric: true },
  { key: "return", label: "Return", numeric: true },
  { key: "A_f", label: "A_f", numeric: true },
  { key: "E_mpc", label: "E_mpc", numeric: true },
  { key: "wall_time_s", label: "Wall time", numeric: true },
  { key: "created_at", label: "Created" },
  {
    key: "priority",
    label: "Priority",
    numeric: true,
    title: "Queue priority: workers claim the queued run of highest priority first",
  },
];

export function select(options, value, onchange, label) {
  return h(
    "select",
    { "aria-label": label, onchange: (event) => onchange(event.target.value) },
    options.map(([optionValue, text]) =>
      h("option", { value: optionValue, selected: optionValue === value }, text),
    ),
  );
}

/**
 * The table of `runs`. `on` has: toggle(id, checked), selectAll(checked), sort(key),
 * tag(tag), action(kind, run, outcome) after a row action.
 */
export function runsTable({ runs, sort, selected }, on) {
  return h(
    "table",
    { class: "data", id: "runs-table" },
    tableHead(runs, sort, selected, on),
    h(
      "tbody",
      {},
      runs.map((run) => runRow(run, selected, on)),
    ),
  );
}

function sortableHeader(column, sort, on) {
  const ascending = sort === column.key;
  const descending = sort === `-${column.key}`;
  return h(
    "th",
    {
      class: `sortable${column.numeric ? " num" : ""}`,
      "data-sort": column.key,
      "aria-sort": ascending ? "ascending" : descending ? "descending" : "none",
      title: `Sort by ${column.label}`,
      tabindex: "0",
      onclick: () => on.sort(column.key),
      onkeydown: (event) => {
        if (event.key === "Enter" || event.key === " ") {
          event.preventDefault();
          on.sort(column.key);
        }
      },
    },
    column.label,
    h("span", { class: "sort-mark" }, ascending ? "▲" : descending ? "▼" : ""),
  );
}

function tableHead(runs, sort, selected, on) {
  const selectAll = h("input", {
    type: "checkbox",
    "aria-label": "Select all shown runs",
    checked: runs.length > 0 && runs.every((r) => selected.has(r.id)),
    onchange: (event) => on.selectAll(event.target.checked),
  });
  const cells = COLUMNS.map((column) =>
    column.sortable === false
      ? h(
          "th",
          { class: column.numeric ? "num" : "", "data-col": column.key, title: column.title },
          column.label,
        )
      : sortableHeader(column, sort, on),
  );
  return h(
    "thead",
    {},
    h(
      "tr",
      {},
      h("th", {}, selectAll),
      cells,
      h("th", {}, h("span", { class: "visually-hidden" }, "Actions")),
    ),
  );
}

function runRow(run, selected, on) {
  const summary = runSummary(run);
  const checkbox = h("input", {
    type: "checkbox",
    "aria-label": `Select run ${run.id}`,
    checked: selected.has(run.id),
    onchange: (event) => {
      event.target.closest("tr").classList.toggle("selected", event.target.checked);
      on.toggle(run.id, event.target.checked);
    },
  });
  const status = h(
    "div",
    { class: "status-cell" },
    statusBadge(run.status),
    run.status === "running" ? progressBar(run.progress) : null,
  );
  const tags = (run.tags || []).map((tag) =>
    h(
      "button",
      {
        class: "tag",
        type: "button",
        title: `Show runs tagged ${tag}`,
        onclick: () => on.tag(tag),
      },
      tag,
    ),
  );
  const actions = allowedRunActions(run).map((kind) =>
    runActionButton(kind, run, {
      small: true,
      onSettled: (outcome) => on.action(kind, run, outcome),
    }),
  );
  return h(
    "tr",
    {
      class: selected.has(run.id) ? "selected" : "",
      "data-run-id": run.id,
      "data-status": run.status,
    },
    h("td", {}, checkbox),
    h("td", { class: "num" }, h("a", { href: `#/runs/${run.id}` }, String(run.id))),
    h(
      "td",
      { class: "name", title: [run.name || "", ...describeMarkers([run.name])].join("\n") },
      h("a", { href: `#/runs/${run.id}` }, run.name || `run ${run.id}`),
      " ",
      tags,
    ),
    h("td", {}, status),
    h("td", { "data-algorithm": runAlgorithm(run) }, displayName(runAlgorithm(run))),
    h("td", { class: "num" }, formatNumber(runRhoC(run))),
    h("td", { class: "num" }, String(runSeed(run) ?? "–")),
    h("td", { class: "num", "data-col": "return" }, formatMetric(summary.return)),
    h("td", { class: "num" }, formatMetric(summary.A_f)),
    h("td", { class: "num" }, formatMetric(summary.E_mpc)),
    h("td", { class: "num" }, formatDuration(summary.wall_time_s)),
    h("td", { title: formatTimestamp(run.created_at) }, formatRelativeTime(run.created_at)),
    h("td", { class: "num", "data-col": "priority" }, String(run.priority ?? 0)),
    h("td", { class: "actions" }, actions),
  );
}

/** The table's place when there is nothing to show: filters that match nothing, or no runs
 * (then also "Load the published results": loadPublished(onProgress) restores them). */
export function runsEmpty(filtered, clearFilters, loadPublished) {
  if (filtered) {
    return h(
      "div",
      { class: "empty" },
      h("h2", {}, "No runs match these filters"),
      h("p", {}, "Try another status, algorithm, search or notes text."),
      h(
        "div",
        { class: "actions" },
        h("button", { class: "btn", type: "button", onclick: clearFilters }, "Clear filters"),
      ),
    );
  }
  const publishedStatus = h("p", { role: "status", id: "published-status" });
  const publishedButton = h(
    "button",
    { class: "btn", type: "button", id: "load-published" },
    "Load the published results",
  );
  publishedButton.onclick = async () => {
    publishedButton.disabled = true;
    publishedStatus.textContent = "Restoring the published results…";
    try {
      await loadPublished((status) => {
        publishedStatus.textContent = `Restoring sweep ${status.step} of ${status.steps}: ${status.sweep}…`;
      });
    } catch (error) {
      publishedStatus.textContent = `Could not load the published results: ${error.message}`;
      publishedButton.disabled = false;
    }
  };
  return h(
    "div",
    { class: "empty", id: "runs-empty" },
    h("h2", {}, "No runs yet"),
    h(
      "p",
      {},
      "Queue a single run, a sweep over algorithms × ρ_c × seeds, or the paper's Table I grid.",
    ),
    h(
      "p",
      {},
      "The fastest way to see what the tool does: load the published results (Table I, the "
        + "robust and the trade-off grids from docs/results), restored in seconds.",
    ),
    h(
      "div",
      { class: "actions" },
      h("a", { class: "btn btn-primary", href: "#/new" }, "New run"),
      h("a", { class: "btn", href: "#/new?preset=table1" }, "Reproduce Table I"),
      publishedButton,
    ),
    publishedStatus,
  );
}

/** "1–50 of 120", the page size and previous/next. on: limit(n), offset(n). */
export function runsPager({ offset, limit, shown, total }, on) {
  const last = offset + shown;
  return [
    h("span", {}, `${offset + 1}–${last} of ${total}`),
    h("span", { class: "spacer" }),
    select(
      PAGE_SIZES.map((n) => [String(n), `${n} per page`]),
      String(limit),
      (v) => on.limit(Number(v)),
      "Runs per page",
    ),
    h(
      "button",
      {
        class: "btn btn-small",
        type: "button",
        disabled: offset === 0,
        onclick: () => on.offset(Math.max(0, offset - limit)),
      },
      "‹ Previous",
    ),
    h(
      "button",
      {
        class: "btn btn-small",
        type: "button",
        disabled: last >= total,
        onclick: () => on.offset(offset + limit),
      },
      "Next ›",
    ),
  ];
}
