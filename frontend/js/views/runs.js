// Runs view: filterable (name and notes text, status, algorithm, sweep, tag), sortable table of
// runs with live status, multi-select to compare, cancel/retry/clone/delete actions, a CSV export
// of exactly the rows shown, and with a sweep filter: compare, rename or delete that sweep.
// runs-data.js holds the state and fetches; runs-table.js and runs-filters.js draw.
import { ApiError, endpoints } from "../api.js";
import { h, replaceChildren, scrollRegion } from "../dom.js";
import { navigate, replaceQuery } from "../router.js";
import {
  FILTER_KEYS,
  hasFilters,
  listParams,
  loadFilterOptions,
  loadPublishedResults,
  readState,
  urlParams,
  watchRuns,
} from "./runs-data.js";
import { buildFilters, buildSweepButtons } from "./runs-filters.js";
import { runsEmpty, runsPager, runsTable } from "./runs-table.js";

export function mount(root, { params }) {
  document.title = "Runs · eMPC dashboard";
  const state = readState(params);
  const selected = new Set();

  const subtitle = h("div", { class: "subtitle" }, "");
  const compareButton = h(
    "button",
    {
      class: "btn",
      type: "button",
      disabled: true,
      onclick: () => navigate(`/compare?ids=${[...selected].join(",")}`),
    },
    "Compare selected",
  );
  const exportLink = h(
    "a",
    {
      class: "btn",
      href: "#",
      download: "",
      id: "export-runs-csv",
      title: "The rows shown, as CSV",
    },
    "Export CSV",
  );
  const filters = buildFilters(state, { set: setFilter, clear: clearFilters });
  const sweepButtons = buildSweepButtons(state, filters, {
    deleted: () => setFilter("sweep_id", ""),
  });
  const tableHost = h("div", scrollRegion("Runs"), h("div", { class: "loading" }, "Loading runs…"));
  const pager = h("div", { class: "pager" });
  replaceChildren(
    root,
    h(
      "div",
      { class: "page-head" },
      h("div", {}, h("h1", {}, "Runs"), subtitle),
      h(
        "div",
        { class: "actions" },
        sweepButtons.elements,
        compareButton,
        exportLink,
        h("a", { class: "btn btn-primary", href: "#/new" }, "New run"),
      ),
    ),
    h("div", { class: "card" }, filters.element, tableHost, pager),
  );

  const data = watchRuns(state, {
    onPage({ total, changed }) {
      subtitle.textContent = `${total} run${total === 1 ? "" : "s"}${hasFilters(state) ? " match" : ""}`;
      if (changed) renderTable();
      updateSelectionUi();
    },
    onError(error, { quiet }) {
      if (quiet) return;
      const message =
        error instanceof ApiError
          ? error.message
          : "The server is not reachable; the list reloads when it is back.";
      replaceChildren(
        tableHost,
        h("div", { class: "empty" }, h("h2", {}, "Cannot load runs"), h("p", {}, message)),
      );
      pager.hidden = true;
    },
  });

  const tableEvents = {
    toggle(id, checked) {
      if (checked) selected.add(id);
      else selected.delete(id);
      updateSelectionUi();
    },
    selectAll(checked) {
      for (const run of data.runs) {
        if (checked) selected.add(run.id);
        else selected.delete(run.id);
      }
      renderTable();
      updateSelectionUi();
    },
    sort(key) {
      state.sort = state.sort === key ? `-${key}` : key;
      refresh();
    },
    tag: (tag) => setFilter("tag", tag),
    action(kind, run, outcome) {
      if (kind === "delete" && outcome.done) selected.delete(run.id);
      refresh();
    },
  };
  const pagerEvents = {
    limit(limit) {
      state.limit = limit;
      state.offset = 0;
      refresh();
    },
    offset(offset) {
      state.offset = offset;
      refresh();
    },
  };

  function renderTable() {
    const { runs, total } = data;
    pager.hidden = !runs.length;
    if (!runs.length) {
      replaceChildren(tableHost, runsEmpty(hasFilters(state), clearFilters, loadPublished));
      return;
    }
    replaceChildren(tableHost, runsTable({ runs, sort: state.sort, selected }, tableEvents));
    const shown = { offset: state.offset, limit: state.limit, shown: runs.length, total };
    replaceChildren(pager, runsPager(shown, pagerEvents));
  }

  async function loadPublished(onProgress) {
    await loadPublishedResults(onProgress);
    await refresh();
  }

  function updateSelectionUi() {
    compareButton.disabled = selected.size < 1;
    compareButton.textContent = selected.size
      ? `Compare selected (${selected.size})`
      : "Compare selected";
  }

  function refresh() {
    replaceQuery(urlParams(state));
    exportLink.href = endpoints.runsCsvUrl(listParams(state));
    filters.sync();
    sweepButtons.sync();
    return data.refresh();
  }

  function setFilter(key, value) {
    if (state[key] === value) return;
    state[key] = value;
    state.offset = 0;
    refresh();
  }

  function clearFilters() {
    for (const key of FILTER_KEYS) state[key] = "";
    state.offset = 0;
    filters.reset();
    refresh();
  }

  loadFilterOptions().then((options) => {
    if (!data.disposed) filters.showOptions(options);
  });
  refresh();
  return () => data.dispose();
}
