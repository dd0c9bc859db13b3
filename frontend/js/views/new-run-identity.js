// The New run form's "Run" section: what is run. A single run's algorithm, rho_c and seed; a
// sweep's ticked algorithms and its lists of rho_c values and seeds; the name, tags and (single
// runs only) the queue priority.
import { displayName } from "../algorithms.js";
import { h } from "../dom.js";
import { buildField, parseTags } from "../fields.js";
import { LIMITS } from "../limits.js";
import { parseNumberList } from "../stats.js";

// The submission's queue priority (POST /api/runs; not part of RunConfig, so not in
// run_config.fields). Bounds as the API's (GET /api/limits).
const PRIORITY_FIELD = {
  name: "priority",
  type: "integer",
  default: 0,
  minimum: LIMITS.priority_limit === undefined ? undefined : -LIMITS.priority_limit,
  maximum: LIMITS.priority_limit,
  nullable: false,
  description: "Higher is claimed first; grid runs get their expected seconds",
};

function field(path, label, input, help) {
  return h(
    "div",
    { class: "field", "data-field": path },
    h("label", { for: input.id }, h("span", { class: "field-label" }, label)),
    input,
    help ? h("span", { class: "field-help" }, help) : null,
    h("span", { class: "field-error", hidden: true }),
  );
}

function listField(path, label, placeholder, help, oninput) {
  const input = h("input", {
    type: "text",
    id: `f-${path}`,
    name: path,
    placeholder,
    spellcheck: "false",
    oninput,
  });
  return { input, element: field(path, label, input, help) };
}

/** How many of the list's distinct values parse (0 while it does not). */
function distinctCount(text, options) {
  try {
    return new Set(parseNumberList(text, options)).size;
  } catch {
    return 0;
  }
}

/** on: algorithmChange(), sweepChange(). */
export function buildIdentity(algorithms, fieldsByPath, on) {
  const algorithmSelect = h(
    "select",
    { id: "f-algorithm", name: "algorithm", onchange: () => on.algorithmChange() },
    algorithms.map((a) => h("option", { value: a.name }, displayName(a.name))),
  );
  const algorithmDescription = h("div", { class: "algo-description" });
  const algorithmField = field("algorithm", "Algorithm", algorithmSelect);
  algorithmField.insertBefore(algorithmDescription, algorithmField.querySelector(".field-error"));
  const rho = buildField(
    fieldsByPath.rho_c || { name: "rho_c", type: "number", default: 0.01, minimum: 0 },
    "rho_c",
    { label: "rho_c" },
  );
  rho.element.querySelector(".field-label").firstChild.textContent = "ρ_c (trigger cost)";
  const seed = buildField(
    fieldsByPath.seed || { name: "seed", type: "integer", default: 0, minimum: 0 },
    "seed",
  );

  const algorithmChecks = h(
    "div",
    { class: "check-list", id: "sweep-algorithms" },
    algorithms.map((a) =>
      h(
        "label",
        { title: a.description },
        h("input", {
          type: "checkbox",
          value: a.name,
          name: "algorithms",
          onchange: () => on.sweepChange(),
        }),
        displayName(a.name),
      ),
    ),
  );
  const sweepAlgorithmsField = h(
    "div",
    { class: "field", "data-field": "algorithms", style: { gridColumn: "1 / -1" } },
    h("span", { class: "field-label" }, "Algorithms"),
    algorithmChecks,
    h("span", { class: "field-error", hidden: true }),
  );
  const sweepChange = () => on.sweepChange();
  const rhoList = listField(
    "sweep.rho_c",
    "ρ_c values",
    "0, 0.001, 0.01",
    "Comma separated numbers.",
    sweepChange,
  );
  const seedList = listField(
    "sweep.seeds",
    "Seeds",
    "0, 1, 2",
    "Comma separated, or a range like 0-4.",
    sweepChange,
  );

  const nameInput = h("input", {
    type: "text",
    id: "f-name",
    name: "name",
    placeholder: "automatic",
    maxlength: LIMITS.name_max_chars,
  });
  const tagsInput = h("input", {
    type: "text",
    id: "f-tags",
    name: "tags",
    placeholder: "e.g. baseline, paper",
  });
  // Single runs only: POST /api/sweeps sets each run's priority itself (seed rounds, longest
  // run first within a round: worker.config.grids.planned_priority).
  const priority = buildField(PRIORITY_FIELD, "priority");

  const selectedAlgorithms = () =>
    [...algorithmChecks.querySelectorAll("input:checked")].map((i) => i.value);

  return {
    algorithmSelect,
    algorithmDescription,
    rho,
    seed,
    rhoList,
    seedList,
    nameInput,
    tagsInput,
    priority,
    single: h("div", { class: "form-grid" }, algorithmField, rho.element, seed.element),
    sweep: h(
      "div",
      { class: "form-grid" },
      sweepAlgorithmsField,
      rhoList.element,
      seedList.element,
    ),
    meta: h(
      "div",
      { class: "form-grid" },
      field("name", "Name", nameInput),
      field("tags", "Tags", tagsInput, "Comma separated."),
      priority.element,
    ),
    selectedAlgorithms,
    tags: () => parseTags(tagsInput.value),
    /** The sweep's size as typed: algorithms × distinct rho_c × distinct seeds. */
    sweepSize() {
      const algorithmCount = selectedAlgorithms().length;
      const rhoCount = distinctCount(rhoList.input.value);
      const seedCount = distinctCount(seedList.input.value, { integers: true });
      return { algorithmCount, rhoCount, seedCount, total: algorithmCount * rhoCount * seedCount };
    },
    /** Tick the single run's algorithm when none is ticked (entering sweep mode). */
    tickSelectedAlgorithm() {
      if (selectedAlgorithms().length) return;
      const box = algorithmChecks.querySelector(
        `input[value="${CSS.escape(algorithmSelect.value)}"]`,
      );
      if (box) box.checked = true;
    },
    defaultPriority: PRIORITY_FIELD.default,
  };
}
