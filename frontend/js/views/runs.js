// Runs view: filterable (name and notes text, status, algorithm, sweep, tag), sortable table of
// runs with live status, multi-select to compare, cancel/clone/delete actions, a CSV export of
// exactly the rows shown, and with a sweep filter: compare, rename or delete that sweep.
import { ApiError, api, query } from "../api.js";
import { debounce, h, replaceChildren, toast } from "../dom.js";
import {
  ACTIVE_STATUSES,
  formatDuration,
  formatNumber,
  formatRelativeTime,
  formatTimestamp,
  progressBar,
  runAlgorithm,
  runRhoC,
  runSeed,
  runSummary,
  STATUSES,
  statusBadge,
} from "../format.js";
import { navigate, replaceQuery } from "../router.js";

const POLL_ACTIVE_MS = 2000; // while something is queued or running
const POLL_IDLE_MS = 10000; // to pick up runs submitted elsewhere
const PAGE_SIZES = [25, 50, 100, 500];
const DEFAULT_SORT = "-id";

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

function readState(params) {
  const limit = Number(params.get("limit"));
  return {
    status: params.get("status") || "",
    algorithm: params.get("algorithm") || "",
    sweep_id: params.get("sweep_id") || "",
    tag: params.get("tag") || "",
    q: params.get("q") || "",
    notes: params.get("notes") || "",
    sort: params.get("sort") || DEFAULT_SORT,
    limit: PAGE_SIZES.includes(limit) ? limit : 50,
    offset: Math.max(0, Number(params.get("offset")) || 0),
  };
}

function hasFilters(state) {
  return Boolean(
    state.status || state.algorithm || state.sweep_id || state.tag || state.q || state.notes,
  );
}

function listQuery(state) {
  return query({
    status: state.status,
    algorithm: state.algorithm,
    sweep_id: state.sweep_id,
    tag: state.tag,
    q: state.q,
    notes: state.notes,
    sort: state.sort,
    limit: state.limit,
    offset: state.offset,
  });
}

function select(options, value, onchange, label) {
  return h(
    "select",
    { "aria-label": label, onchange: (event) => onchange(event.target.value) },
    options.map(([optionValue, text]) =>
      h("option", { value: optionValue, selected: optionValue === value }, text),
    ),
  );
}

export function mount(root, { params }) {
  document.title = "Runs · eMPC dashboard";
  const state = readState(params);
  const selected = new Set();
  let runs = [];
  let total = 0;
  let pollTimer = null;
  let requestSerial = 0;
  let renderedSnapshot = "";
  let disposed = false;

  const title = h("div", {}, h("h1", {}, "Runs"), h("div", { class: "subtitle" }, ""));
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
  const compareSweepButton = h(
    "button",
    { class: "btn", type: "button", id: "compare-sweep", hidden: true, onclick: compareWholeSweep },
    "Compare sweep",
  );
  const renameSweepButton = h(
    "button",
    { class: "btn", type: "button", id: "rename-sweep", hidden: true, onclick: renameSweep },
    "Rename sweep",
  );
  const deleteSweepButton = h(
    "button",
    {
      class: "btn btn-danger",
      type: "button",
      id: "delete-sweep",
      hidden: true,
      onclick: deleteSweep,
    },
    "Delete sweep",
  );
  const head = h(
    "div",
    { class: "page-head" },
    title,
    h(
      "div",
      { class: "actions" },
      renameSweepButton,
      deleteSweepButton,
      compareSweepButton,
      compareButton,
      exportLink,
      h("a", { class: "btn btn-primary", href: "#/new" }, "New run"),
    ),
  );

  const searchInput = h("input", {
    type: "search",
    placeholder: "Search names…",
    value: state.q,
    "aria-label": "Search run names",
  });
  searchInput.addEventListener(
    "input",
    debounce(() => setFilter("q", searchInput.value.trim()), 250),
  );
  const notesInput = h("input", {
    type: "text",
    id: "notes-filter",
    placeholder: "Search notes…",
    value: state.notes,
    "aria-label": "Search run notes",
  });
  notesInput.addEventListener(
    "input",
    debounce(() => setFilter("notes", notesInput.value.trim()), 250),
  );
  const statusSelect = select(
    [["", "All statuses"], ...STATUSES.map((s) => [s, s])],
    state.status,
    (v) => setFilter("status", v),
    "Filter by status",
  );
  statusSelect.name = "status";
  const algorithmSelect = select(
    [["", "All algorithms"]],
    state.algorithm,
    (v) => setFilter("algorithm", v),
    "Filter by algorithm",
  );
  algorithmSelect.name = "algorithm";
  const sweepSelect = select(
    [["", "All sweeps"]],
    state.sweep_id,
    (v) => setFilter("sweep_id", v),
    "Filter by sweep",
  );
  sweepSelect.name = "sweep";
  const countLabel = h("span", { class: "count" });
  const clearButton = h(
    "button",
    { class: "btn btn-ghost btn-small", type: "button", onclick: clearFilters },
    "Clear filters",
  );
  const tagChip = h(
    "span",
    { class: "chip", id: "tag-filter", hidden: true },
    h("span", {}, ""),
    h(
      "button",
      {
        type: "button",
        title: "Remove the tag filter",
        "aria-label": "Remove the tag filter",
        onclick: () => setFilter("tag", ""),
      },
      "×",
    ),
  );
  const filters = h(
    "div",
    { class: "filters" },
    searchInput,
    notesInput,
    statusSelect,
    algorithmSelect,
    sweepSelect,
    tagChip,
    clearButton,
    countLabel,
  );

  const tableHost = h(
    "div",
    { class: "table-wrap" },
    h("div", { class: "loading" }, "Loading runs…"),
  );
  const pager = h("div", { class: "pager" });
  const card = h("div", { class: "card" }, filters, tableHost, pager);
  replaceChildren(root, head, card);

  function syncUrl() {
    replaceQuery({
      status: state.status,
      algorithm: state.algorithm,
      sweep_id: state.sweep_id,
      tag: state.tag,
      q: state.q,
      notes: state.notes,
      sort: state.sort === DEFAULT_SORT ? "" : state.sort,
      limit: state.limit === 50 ? "" : state.limit,
      offset: state.offset || "",
    });
    exportLink.href = `/api/runs.csv${listQuery(state)}`;
    clearButton.hidden = !hasFilters(state);
    tagChip.hidden = !state.tag;
    tagChip.querySelector("span").textContent = `tag: ${state.tag}`;
    compareSweepButton.hidden = !state.sweep_id;
    renameSweepButton.hidden = !state.sweep_id;
    deleteSweepButton.hidden = !state.sweep_id;
  }

  function sweepOption() {
    return [...sweepSelect.options].find((option) => option.value === state.sweep_id);
  }

  async function renameSweep() {
    const sweepId = state.sweep_id;
    const current = sweepOption()?.dataset.name || "";
    const name = window.prompt(`New name of sweep #${sweepId}`, current);
    if (name === null || !name.trim() || name.trim() === current) return;
    try {
      const sweep = await api.patch(`/api/sweeps/${sweepId}`, { name: name.trim() });
      const option = sweepOption();
      if (option) {
        option.dataset.name = sweep.name;
        option.textContent = `#${sweep.id} ${sweep.name}`;
      }
      toast(`Sweep #${sweep.id} renamed`);
    } catch (error) {
      toast(error instanceof ApiError ? error.message : "Cannot reach the server", { error: true });
    }
  }

  async function deleteSweep() {
    const sweepId = state.sweep_id;
    if (!window.confirm(`Delete sweep #${sweepId} with all its runs and their data?`)) return;
    try {
      try {
        await api.delete(`/api/sweeps/${sweepId}`);
      } catch (error) {
        // 409: runs of it are queued or running; deleting them too takes a second yes.
        if (!(error instanceof ApiError && error.status === 409)) throw error;
        if (!window.confirm(`${error.message}\n\nStop and delete those runs too?`)) return;
        await api.delete(`/api/sweeps/${sweepId}?force=true`);
      }
      sweepOption()?.remove();
      toast(`Sweep #${sweepId} deleted`);
      setFilter("sweep_id", "");
      sweepSelect.value = "";
    } catch (error) {
      toast(error instanceof ApiError ? error.message : "Cannot reach the server", { error: true });
    }
  }

  async function compareWholeSweep() {
    try {
      const page = await api.get(
        `/api/runs${query({ sweep_id: state.sweep_id, sort: "id", limit: 200 })}`,
      );
      navigate(`/compare?ids=${page.items.map((r) => r.id).join(",")}`);
    } catch (error) {
      toast(error instanceof ApiError ? error.message : "Cannot reach the server", { error: true });
    }
  }

  function setFilter(key, value) {
    if (state[key] === value) return;
    state[key] = value;
    state.offset = 0;
    refresh();
  }

  function clearFilters() {
    Object.assign(state, {
      status: "",
      algorithm: "",
      sweep_id: "",
      tag: "",
      q: "",
      notes: "",
      offset: 0,
    });
    searchInput.value = "";
    notesInput.value = "";
    statusSelect.value = "";
    algorithmSelect.value = "";
    sweepSelect.value = "";
    refresh();
  }

  function toggleSort(key) {
    state.sort = state.sort === key ? `-${key}` : key;
    refresh();
  }

  function updateSelectionUi() {
    compareButton.disabled = selected.size < 1;
    compareButton.textContent = selected.size
      ? `Compare selected (${selected.size})`
      : "Compare selected";
  }

  async function act(label, action) {
    try {
      await action();
      toast(label);
    } catch (error) {
      toast(error instanceof ApiError ? error.message : "Cannot reach the server", { error: true });
    }
    refresh();
  }

  function actionButtons(run) {
    const buttons = [];
    if (ACTIVE_STATUSES.has(run.status)) {
      buttons.push(
        h(
          "button",
          {
            class: "btn btn-small",
            type: "button",
            title: "Cancel this run",
            "data-action": "cancel",
            onclick: () =>
              act(`Run #${run.id} cancelled`, () => api.post(`/api/runs/${run.id}/cancel`, {})),
          },
          "Cancel",
        ),
      );
    }
    if (run.status === "failed" || run.status === "cancelled") {
      buttons.push(
        h(
          "button",
          {
            class: "btn btn-small",
            type: "button",
            title: "Queue this run again as a new attempt",
            "data-action": "retry",
            onclick: () =>
              act(`Run #${run.id} queued again`, () => api.post(`/api/runs/${run.id}/retry`, {})),
          },
          "Retry",
        ),
      );
    }
    buttons.push(
      h(
        "button",
        {
          class: "btn btn-small",
          type: "button",
          title: "Queue a copy with the same config",
          "data-action": "clone",
          onclick: () =>
            act(`Run #${run.id} cloned`, () => api.post(`/api/runs/${run.id}/clone`, {})),
        },
        "Clone",
      ),
    );
    if (run.status !== "running") {
      buttons.push(
        h(
          "button",
          {
            class: "btn btn-small btn-danger",
            type: "button",
            title: "Delete this run and its data",
            "data-action": "delete",
            onclick: () => {
              if (!window.confirm(`Delete run #${run.id} and all its data?`)) return;
              selected.delete(run.id);
              act(`Run #${run.id} deleted`, () => api.delete(`/api/runs/${run.id}`));
            },
          },
          "Delete",
        ),
      );
    }
    return buttons;
  }

  function renderRow(run) {
    const summary = runSummary(run);
    const checkbox = h("input", {
      type: "checkbox",
      "aria-label": `Select run ${run.id}`,
      checked: selected.has(run.id),
      onchange: (event) => {
        if (event.target.checked) selected.add(run.id);
        else selected.delete(run.id);
        event.target.closest("tr").classList.toggle("selected", event.target.checked);
        updateSelectionUi();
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
          onclick: () => setFilter("tag", tag),
        },
        tag,
      ),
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
        { class: "name", title: run.name || "" },
        h("a", { href: `#/runs/${run.id}` }, run.name || `run ${run.id}`),
        " ",
        tags,
      ),
      h("td", {}, status),
      h("td", {}, runAlgorithm(run)),
      h("td", { class: "num" }, formatNumber(runRhoC(run))),
      h("td", { class: "num" }, String(runSeed(run) ?? "–")),
      h("td", { class: "num", "data-col": "return" }, formatNumber(summary.return)),
      h("td", { class: "num" }, formatNumber(summary.A_f)),
      h("td", { class: "num" }, formatNumber(summary.E_mpc)),
      h("td", { class: "num" }, formatDuration(summary.wall_time_s)),
      h("td", { title: formatTimestamp(run.created_at) }, formatRelativeTime(run.created_at)),
      h("td", { class: "num", "data-col": "priority" }, String(run.priority ?? 0)),
      h("td", { class: "actions" }, actionButtons(run)),
    );
  }

  function renderHeader() {
    const allShownSelected = runs.length > 0 && runs.every((r) => selected.has(r.id));
    const selectAll = h("input", {
      type: "checkbox",
      "aria-label": "Select all shown runs",
      checked: allShownSelected,
      onchange: (event) => {
        for (const run of runs) {
          if (event.target.checked) selected.add(run.id);
          else selected.delete(run.id);
        }
        renderTable();
        updateSelectionUi();
      },
    });
    const cells = COLUMNS.map((column) => {
      if (column.sortable === false) {
        return h(
          "th",
          { class: column.numeric ? "num" : "", "data-col": column.key, title: column.title },
          column.label,
        );
      }
      const ascending = state.sort === column.key;
      const descending = state.sort === `-${column.key}`;
      const mark = ascending ? "▲" : descending ? "▼" : "";
      return h(
        "th",
        {
          class: `sortable${column.numeric ? " num" : ""}`,
          "data-sort": column.key,
          "aria-sort": ascending ? "ascending" : descending ? "descending" : "none",
          title: `Sort by ${column.label}`,
          tabindex: "0",
          onclick: () => toggleSort(column.key),
          onkeydown: (event) => {
            if (event.key === "Enter" || event.key === " ") {
              event.preventDefault();
              toggleSort(column.key);
            }
          },
        },
        column.label,
        h("span", { class: "sort-mark" }, mark),
      );
    });
    return h("thead", {}, h("tr", {}, h("th", {}, selectAll), cells, h("th", {}, "")));
  }

  function renderEmpty() {
    if (hasFilters(state)) {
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
        "div",
        { class: "actions" },
        h("a", { class: "btn btn-primary", href: "#/new" }, "New run"),
        h("a", { class: "btn", href: "#/new?preset=table1" }, "Reproduce Table I"),
      ),
    );
  }

  function renderTable() {
    if (!runs.length) {
      replaceChildren(tableHost, renderEmpty());
      pager.hidden = true;
      return;
    }
    replaceChildren(
      tableHost,
      h(
        "table",
        { class: "data", id: "runs-table" },
        renderHeader(),
        h("tbody", {}, runs.map(renderRow)),
      ),
    );
    renderPager();
  }

  function renderPager() {
    pager.hidden = false;
    const first = state.offset + 1;
    const last = state.offset + runs.length;
    const sizeSelect = select(
      PAGE_SIZES.map((n) => [String(n), `${n} per page`]),
      String(state.limit),
      (v) => {
        state.limit = Number(v);
        state.offset = 0;
        refresh();
      },
      "Runs per page",
    );
    replaceChildren(
      pager,
      h("span", {}, `${first}–${last} of ${total}`),
      h("span", { class: "spacer" }),
      sizeSelect,
      h(
        "button",
        {
          class: "btn btn-small",
          type: "button",
          disabled: state.offset === 0,
          onclick: () => {
            state.offset = Math.max(0, state.offset - state.limit);
            refresh();
          },
        },
        "‹ Previous",
      ),
      h(
        "button",
        {
          class: "btn btn-small",
          type: "button",
          disabled: last >= total,
          onclick: () => {
            state.offset += state.limit;
            refresh();
          },
        },
        "Next ›",
      ),
    );
  }

  function schedulePoll() {
    clearTimeout(pollTimer);
    if (disposed) return;
    const active = runs.some((run) => ACTIVE_STATUSES.has(run.status));
    pollTimer = setTimeout(() => refresh({ quiet: true }), active ? POLL_ACTIVE_MS : POLL_IDLE_MS);
  }

  async function refresh({ quiet = false } = {}) {
    syncUrl();
    const serial = ++requestSerial;
    try {
      const page = await api.get(`/api/runs${listQuery(state)}`);
      if (disposed || serial !== requestSerial) return;
      runs = page.items || [];
      total = page.total ?? runs.length;
      if (!runs.length && total > 0 && state.offset > 0) {
        state.offset = 0; // the page emptied (deletes): go back to the first
        refresh();
        return;
      }
      title.querySelector(".subtitle").textContent =
        `${total} run${total === 1 ? "" : "s"}${hasFilters(state) ? " match" : ""}`;
      countLabel.textContent = "";
      // Polls that bring nothing new leave the table alone (no flicker, hover and focus kept).
      const snapshot = JSON.stringify([total, state, runs]);
      if (snapshot !== renderedSnapshot) {
        renderedSnapshot = snapshot;
        renderTable();
      }
      updateSelectionUi();
    } catch (error) {
      if (disposed || serial !== requestSerial) return;
      if (!quiet || !runs.length) {
        const message =
          error instanceof ApiError
            ? error.message
            : "The server is not reachable; the list reloads when it is back.";
        replaceChildren(
          tableHost,
          h("div", { class: "empty" }, h("h2", {}, "Cannot load runs"), h("p", {}, message)),
        );
        renderedSnapshot = "";
        pager.hidden = true;
      }
    }
    schedulePoll();
  }

  async function loadFilterOptions() {
    try {
      const [algorithms, sweeps] = await Promise.all([
        api.get("/api/algorithms"),
        api.get("/api/sweeps?limit=500").catch(() => ({ items: [] })),
      ]);
      if (disposed) return;
      for (const algorithm of algorithms.items || []) {
        algorithmSelect.appendChild(
          h(
            "option",
            { value: algorithm.name, selected: algorithm.name === state.algorithm },
            algorithm.name,
          ),
        );
      }
      for (const sweep of sweeps.items || []) {
        const value = String(sweep.id);
        sweepSelect.appendChild(
          h(
            "option",
            { value, selected: value === state.sweep_id, dataset: { name: sweep.name || "" } },
            `#${sweep.id} ${sweep.name || ""}`.trim(),
          ),
        );
      }
      if (state.sweep_id && ![...sweepSelect.options].some((o) => o.value === state.sweep_id)) {
        sweepSelect.appendChild(
          h("option", { value: state.sweep_id, selected: true }, `#${state.sweep_id}`),
        );
      }
    } catch {
      /* the filters still work with what the URL says */
    }
  }

  loadFilterOptions();
  refresh();

  return () => {
    disposed = true;
    clearTimeout(pollTimer);
  };
}
