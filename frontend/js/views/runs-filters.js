// The runs view's controls: the filter bar (name and notes search, status, algorithm, sweep,
// the tag chip) and, with a sweep filter, the sweep's buttons (compare, rename, delete).
import { byAlgorithmOrder, displayName } from "../algorithms.js";
import { ApiError, endpoints } from "../api.js";
import { debounce, h, toast } from "../dom.js";
import { STATUSES } from "../format.js";
import { navigate } from "../router.js";
import { hasFilters, sweepRunIds } from "./runs-data.js";
import { select } from "./runs-table.js";

function reportFailure(error) {
  toast(error instanceof ApiError ? error.message : "Cannot reach the server", { error: true });
}

/** The filter bar. on.set(key, value) for one filter, on.clear() for all. */
export function buildFilters(state, on) {
  const textFilter = (key, attrs) => {
    const input = h("input", { value: state[key], ...attrs });
    input.addEventListener(
      "input",
      debounce(() => on.set(key, input.value.trim()), 250),
    );
    return input;
  };
  const searchInput = textFilter("q", {
    type: "search",
    placeholder: "Search names…",
    "aria-label": "Search run names",
  });
  const notesInput = textFilter("notes", {
    type: "text",
    id: "notes-filter",
    placeholder: "Search notes…",
    "aria-label": "Search run notes",
  });
  const choice = (key, name, first, label) => {
    const element = select([["", first]], state[key], (v) => on.set(key, v), label);
    element.name = name;
    return element;
  };
  const statusSelect = choice("status", "status", "All statuses", "Filter by status");
  for (const status of STATUSES)
    statusSelect.appendChild(
      h("option", { value: status, selected: status === state.status }, status),
    );
  const algorithmSelect = choice("algorithm", "algorithm", "All algorithms", "Filter by algorithm");
  const sweepSelect = choice("sweep_id", "sweep", "All sweeps", "Filter by sweep");
  const clearButton = h(
    "button",
    { class: "btn btn-ghost btn-small", type: "button", onclick: () => on.clear() },
    "Clear filters",
  );
  const tagText = h("span", {}, "");
  const tagChip = h(
    "span",
    { class: "chip", id: "tag-filter", hidden: true },
    tagText,
    h(
      "button",
      {
        type: "button",
        title: "Remove the tag filter",
        "aria-label": "Remove the tag filter",
        onclick: () => on.set("tag", ""),
      },
      "×",
    ),
  );
  const element = h(
    "div",
    { class: "filters" },
    searchInput,
    notesInput,
    statusSelect,
    algorithmSelect,
    sweepSelect,
    tagChip,
    clearButton,
  );

  function sweepOption(sweepId) {
    return [...sweepSelect.options].find((option) => option.value === sweepId);
  }

  return {
    element,
    sweepOption,
    /** The chip and the clear button follow `state`. */
    sync() {
      clearButton.hidden = !hasFilters(state);
      tagChip.hidden = !state.tag;
      tagText.textContent = `tag: ${state.tag}`;
    },
    /** Every control shows `state` (after the filters were cleared). */
    reset() {
      searchInput.value = state.q;
      notesInput.value = state.notes;
      statusSelect.value = state.status;
      algorithmSelect.value = state.algorithm;
      sweepSelect.value = state.sweep_id;
    },
    showOptions({ algorithms, sweeps }) {
      for (const algorithm of [...algorithms].sort((a, b) => byAlgorithmOrder(a.name, b.name)))
        algorithmSelect.appendChild(
          h(
            "option",
            { value: algorithm.name, selected: algorithm.name === state.algorithm },
            displayName(algorithm.name),
          ),
        );
      for (const sweep of sweeps) {
        const value = String(sweep.id);
        sweepSelect.appendChild(
          h(
            "option",
            { value, selected: value === state.sweep_id, dataset: { name: sweep.name || "" } },
            `#${sweep.id} ${sweep.name || ""}`.trim(),
          ),
        );
      }
      if (state.sweep_id && !sweepOption(state.sweep_id))
        sweepSelect.appendChild(
          h("option", { value: state.sweep_id, selected: true }, `#${state.sweep_id}`),
        );
    },
  };
}

/** Compare, rename and delete the filtered sweep; hidden without a sweep filter. */
export function buildSweepButtons(state, filters, on) {
  const button = (id, label, onclick, danger = false) =>
    h(
      "button",
      { class: danger ? "btn btn-danger" : "btn", type: "button", id, hidden: true, onclick },
      label,
    );

  async function renameSweep() {
    const sweepId = state.sweep_id;
    const current = filters.sweepOption(sweepId)?.dataset.name || "";
    const name = window.prompt(`New name of sweep #${sweepId}`, current);
    if (name === null || !name.trim() || name.trim() === current) return;
    try {
      const sweep = await endpoints.renameSweep(sweepId, name.trim());
      const option = filters.sweepOption(sweepId);
      if (option) {
        option.dataset.name = sweep.name;
        option.textContent = `#${sweep.id} ${sweep.name}`;
      }
      toast(`Sweep #${sweep.id} renamed`);
    } catch (error) {
      reportFailure(error);
    }
  }

  async function deleteSweep() {
    const sweepId = state.sweep_id;
    if (!window.confirm(`Delete sweep #${sweepId} with all its runs and their data?`)) return;
    try {
      try {
        await endpoints.deleteSweep(sweepId);
      } catch (error) {
        // 409: runs of it are queued or running; deleting them too takes a second yes.
        if (!(error instanceof ApiError && error.status === 409)) throw error;
        if (!window.confirm(`${error.message}\n\nStop and delete those runs too?`)) return;
        await endpoints.deleteSweep(sweepId, { force: true });
      }
      filters.sweepOption(sweepId)?.remove();
      toast(`Sweep #${sweepId} deleted`);
      on.deleted();
    } catch (error) {
      reportFailure(error);
    }
  }

  async function compareSweep() {
    try {
      navigate(`/compare?ids=${(await sweepRunIds(state.sweep_id)).join(",")}`);
    } catch (error) {
      reportFailure(error);
    }
  }

  const buttons = [
    button("rename-sweep", "Rename sweep", renameSweep),
    button("delete-sweep", "Delete sweep", deleteSweep, true),
    button("compare-sweep", "Compare sweep", compareSweep),
  ];
  return {
    elements: buttons,
    sync() {
      for (const element of buttons) element.hidden = !state.sweep_id;
    },
  };
}
