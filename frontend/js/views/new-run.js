// New run / sweep form, generated from GET /api/algorithms. Sweep mode takes lists
// (algorithms × rho_c × seeds) and shows the run count; "Reproduce Table I" swaps the form for
// the panel of reproduce-panel.js (POST /api/reproduce, the sweep `empc reproduce` queues).
// Validation errors from the API appear beside the field they name. A discriminated union of
// run_config.fields (scenario.path: sine, double lane change, ...) shows its selector and only
// the selected kind's fields, and is sent as one object of the kind and its fields.
import { ApiError, api, ServerUnreachable } from "../api.js";
import { h, replaceChildren, toast } from "../dom.js";
import { buildField, getPath, setFieldError, setPath } from "../fields.js";
import { navigate, replaceQuery } from "../router.js";
import { parseNumberList } from "../stats.js";
import { buildReproducePanel } from "./reproduce-panel.js";

const MAX_SWEEP_RUNS = 500; // the API's cap (docs/api.md)
// The submission's queue priority (POST /api/runs; not part of RunConfig, so not in
// run_config.fields). Bounds as the API's.
const PRIORITY_FIELD = {
  name: "priority",
  type: "integer",
  default: 0,
  minimum: -1000000,
  maximum: 1000000,
  nullable: false,
  description: "Higher is claimed first; grid runs get their expected seconds",
};

// evaluation.* (action selection, validation and test starts) sit with the budget fields.
const SECTION_OF_PREFIX = {
  scenario: "Scenario",
  mpc: "MPC",
  evaluation: "Budget",
  observation: "Safety",
  guard: "Safety",
};

function parentPath(name) {
  return name.slice(0, Math.max(0, name.lastIndexOf(".")));
}

function lastPart(name) {
  return name.slice(name.lastIndexOf(".") + 1);
}

/** scenario.path of a config stored before paths had kinds (path_amplitude_m, path_period_m). */
function legacySinePath(scenario) {
  if (!scenario || typeof scenario !== "object") return undefined;
  if (scenario.path_amplitude_m === undefined && scenario.path_period_m === undefined)
    return undefined;
  const path = { kind: "sine" };
  if (scenario.path_amplitude_m !== undefined) path.amplitude_m = scenario.path_amplitude_m;
  if (scenario.path_period_m !== undefined) path.period_m = scenario.path_period_m;
  return path;
}

function parseTags(text) {
  return String(text || "")
    .split(",")
    .map((t) => t.trim())
    .filter(Boolean);
}

export function mount(root, { params }) {
  document.title = "New run · eMPC dashboard";
  let disposed = false;
  replaceChildren(root, h("div", { class: "loading" }, "Loading algorithms…"));
  api
    .get("/api/algorithms")
    .then(async (catalog) => {
      if (disposed) return;
      let source = null;
      const fromId = params.get("from");
      if (fromId && /^\d+$/.test(fromId)) {
        source = await api.get(`/api/runs/${fromId}`).catch(() => null);
      }
      if (disposed) return;
      renderForm(root, catalog, params, source);
    })
    .catch((error) => {
      if (disposed) return;
      const message =
        error instanceof ServerUnreachable ? "The server is not reachable." : error.message;
      replaceChildren(
        root,
        h(
          "div",
          { class: "card" },
          h(
            "div",
            { class: "empty" },
            h("h2", {}, "Cannot load the algorithm list"),
            h("p", {}, message),
          ),
        ),
      );
    });
  return () => {
    disposed = true;
  };
}

function renderForm(root, catalog, params, source) {
  const algorithms = catalog.items || [];
  const byName = Object.fromEntries(algorithms.map((a) => [a.name, a]));
  const configFields = catalog.run_config?.fields || [];
  const fieldsByPath = Object.fromEntries(configFields.map((f) => [f.name, f]));
  const state = {
    mode:
      params.get("preset") === "table1"
        ? "table1"
        : params.get("mode") === "sweep"
          ? "sweep"
          : "single",
  };
  const controls = new Map(); // field path -> control from buildField
  const hyperControls = new Map(); // algorithm -> Map(name -> control)

  // --- mode switch and preset ---------------------------------------------------------
  const singleButton = h(
    "button",
    { class: "btn", type: "button", "aria-pressed": "true", onclick: () => setMode("single") },
    "Single run",
  );
  const sweepButton = h(
    "button",
    { class: "btn", type: "button", "aria-pressed": "false", onclick: () => setMode("sweep") },
    "Sweep",
  );
  const presetButton = h(
    "button",
    {
      class: "btn",
      type: "button",
      "aria-pressed": "false",
      id: "preset-table1",
      title: "The paper's Table I grid, as `empc reproduce` queues it",
      onclick: () => setMode("table1"),
    },
    "Reproduce Table I",
  );
  const head = h(
    "div",
    { class: "page-head" },
    h(
      "div",
      {},
      h("h1", {}, source ? `New run from #${source.id}` : "New run"),
      h(
        "div",
        { class: "subtitle" },
        "Queue one run, a sweep over algorithms × ρ_c × seeds, or the paper's Table I grid.",
      ),
    ),
    h(
      "div",
      { class: "actions" },
      h(
        "div",
        { class: "btn-group", role: "group", "aria-label": "Mode" },
        singleButton,
        sweepButton,
        presetButton,
      ),
    ),
  );

  // --- single-run identity ------------------------------------------------------------
  const algorithmSelect = h(
    "select",
    { id: "f-algorithm", name: "algorithm" },
    algorithms.map((a) => h("option", { value: a.name }, a.name)),
  );
  const algorithmDescription = h("div", { class: "algo-description" });
  const algorithmField = h(
    "div",
    { class: "field", "data-field": "algorithm" },
    h("label", { for: "f-algorithm" }, h("span", { class: "field-label" }, "Algorithm")),
    algorithmSelect,
    algorithmDescription,
    h("span", { class: "field-error", hidden: true }),
  );
  const rhoField = buildField(
    fieldsByPath.rho_c || { name: "rho_c", type: "number", default: 0.01, minimum: 0 },
    "rho_c",
    { label: "rho_c" },
  );
  rhoField.element.querySelector(".field-label").firstChild.textContent = "ρ_c (trigger cost)";
  const seedField = buildField(
    fieldsByPath.seed || { name: "seed", type: "integer", default: 0, minimum: 0 },
    "seed",
  );
  controls.set("rho_c", rhoField);
  controls.set("seed", seedField);

  // --- sweep lists --------------------------------------------------------------------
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
          onchange: onSweepChange,
        }),
        a.name,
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
  const listField = (path, label, placeholder, help) => {
    const input = h("input", {
      type: "text",
      id: `f-${path}`,
      name: path,
      placeholder,
      spellcheck: "false",
      oninput: onSweepChange,
    });
    return {
      input,
      element: h(
        "div",
        { class: "field", "data-field": path },
        h("label", { for: `f-${path}` }, h("span", { class: "field-label" }, label)),
        input,
        h("span", { class: "field-help" }, help),
        h("span", { class: "field-error", hidden: true }),
      ),
    };
  };
  const rhoList = listField(
    "sweep.rho_c",
    "ρ_c values",
    "0, 0.001, 0.01",
    "Comma separated numbers.",
  );
  const seedList = listField(
    "sweep.seeds",
    "Seeds",
    "0, 1, 2",
    "Comma separated, or a range like 0-4.",
  );
  const runCount = h("span", { class: "summary", id: "run-count" });

  // --- name and tags ------------------------------------------------------------------
  const nameInput = h("input", {
    type: "text",
    id: "f-name",
    name: "name",
    placeholder: "automatic",
    maxlength: 200,
  });
  const nameField = h(
    "div",
    { class: "field", "data-field": "name" },
    h("label", { for: "f-name" }, h("span", { class: "field-label" }, "Name")),
    nameInput,
    h("span", { class: "field-error", hidden: true }),
  );
  const tagsInput = h("input", {
    type: "text",
    id: "f-tags",
    name: "tags",
    placeholder: "e.g. baseline, paper",
  });
  const tagsField = h(
    "div",
    { class: "field", "data-field": "tags" },
    h("label", { for: "f-tags" }, h("span", { class: "field-label" }, "Tags")),
    tagsInput,
    h("span", { class: "field-help" }, "Comma separated."),
    h("span", { class: "field-error", hidden: true }),
  );
  // Single runs only: POST /api/sweeps sets each run's priority itself (seed rounds, longest
  // run first within a round: worker.config.grids.planned_priority).
  const priorityField = buildField(PRIORITY_FIELD, "priority");

  const singleIdentity = h(
    "div",
    { class: "form-grid" },
    algorithmField,
    rhoField.element,
    seedField.element,
  );
  const sweepIdentity = h(
    "div",
    { class: "form-grid" },
    sweepAlgorithmsField,
    rhoList.element,
    seedList.element,
  );

  // --- budget, scenario, MPC sections from run_config.fields ---------------------------
  // A discriminated union (backend/form_schema.py): its fields are tagged with `variants`, the
  // kinds they belong to; its selector is the one field under the same parent without tags.
  // Union fields are kept apart from `controls`: collectUnion sends the selected kind's only.
  const unionPrefixes = new Set(
    configFields.filter((f) => Array.isArray(f.variants)).map((f) => parentPath(f.name)),
  );
  const nameCounts = {};
  for (const field of configFields) nameCounts[field.name] = (nameCounts[field.name] || 0) + 1;
  const unions = new Map(); // union path -> {prefix, selector, selectorField, entries}
  const sections = { Budget: [], Scenario: [], MPC: [], Safety: [] };
  for (const field of configFields) {
    if (field.name === "rho_c" || field.name === "seed") continue;
    const prefix = field.name.includes(".") ? field.name.split(".")[0] : "";
    const section = SECTION_OF_PREFIX[prefix] || (prefix ? null : "Budget");
    if (!section) continue;
    const unionPrefix = unionPrefixes.has(parentPath(field.name)) ? parentPath(field.name) : null;
    if (unionPrefix) {
      if (!unions.has(unionPrefix))
        unions.set(unionPrefix, { prefix: unionPrefix, selector: null, entries: [] });
      const union = unions.get(unionPrefix);
      const tagged = Array.isArray(field.variants);
      // A name two kinds declare differently is listed once per kind: distinct controls.
      const path =
        tagged && nameCounts[field.name] > 1
          ? `${field.name}@${field.variants.join("+")}`
          : field.name;
      // The selector is labelled after its union: "Path kind", not "Kind".
      const label = tagged ? undefined : `${lastPart(unionPrefix)}_${lastPart(field.name)}`;
      const control = buildField(field, path, { label });
      if (tagged) {
        control.element.dataset.variants = field.variants.join(" ");
        union.entries.push({ field, control, key: lastPart(field.name) });
      } else {
        union.selector = control;
        union.selectorField = field;
        control.input.addEventListener("change", () => showUnionKind(union));
      }
      sections[section].push(control.element);
      continue;
    }
    const control = buildField(field, field.name);
    controls.set(field.name, control);
    sections[section].push(control.element);
  }
  for (const union of unions.values()) showUnionKind(union);
  const totalSteps = controls.get("total_steps");

  const hyperHost = h("div", { id: "hyperparameters" });
  const formError = h("div", {
    class: "alert alert-error form-error",
    role: "alert",
    hidden: true,
    id: "form-error",
  });
  const submitButton = h(
    "button",
    { class: "btn btn-primary", type: "submit", id: "submit-run" },
    "Queue run",
  );

  const form = h(
    "form",
    { class: "card", id: "new-run-form", novalidate: true, onsubmit: onSubmit },
    formError,
    h(
      "div",
      { class: "card-body" },
      h("section", { class: "form-section" }, h("h3", {}, "Run"), singleIdentity, sweepIdentity),
      h(
        "section",
        { class: "form-section" },
        h("div", { class: "form-grid" }, nameField, tagsField, priorityField.element),
      ),
      h(
        "section",
        { class: "form-section" },
        h("h3", {}, "Budget and evaluation"),
        h("div", { class: "form-grid" }, sections.Budget),
      ),
      h("section", { class: "form-section" }, h("h3", {}, "Hyperparameters"), hyperHost),
      h(
        "section",
        { class: "form-section" },
        h(
          "details",
          { class: "advanced", id: "advanced-scenario" },
          h("summary", {}, "Scenario (path, episode length, timing, vehicle)"),
          h("div", { class: "form-grid" }, sections.Scenario),
        ),
      ),
      h(
        "section",
        { class: "form-section" },
        h(
          "details",
          { class: "advanced", id: "advanced-mpc" },
          h("summary", {}, "MPC (horizon, weights, bounds, solver)"),
          h("div", { class: "form-grid" }, sections.MPC),
        ),
      ),
      h(
        "section",
        { class: "form-section" },
        h(
          "details",
          { class: "advanced", id: "advanced-safety" },
          h("summary", {}, "Observation and guard (beyond the paper: safe eMPC)"),
          h("div", { class: "form-grid" }, sections.Safety),
        ),
      ),
    ),
    h(
      "div",
      { class: "form-footer" },
      runCount,
      h("span", { class: "spacer" }),
      h("a", { class: "btn btn-ghost", href: "#/runs" }, "Cancel"),
      submitButton,
    ),
  );

  let reproducePanel = null; // built on first use: it asks the server for a dry run
  replaceChildren(root, head, form);

  // --- behaviour ----------------------------------------------------------------------
  function unionKind(union) {
    return union.selector ? union.selector.read().value : undefined;
  }

  /** Show the selected kind's fields of `union`, hide the other kinds'. */
  function showUnionKind(union) {
    const kind = unionKind(union);
    for (const { field, control } of union.entries)
      control.element.hidden = union.selector ? !field.variants.includes(kind) : false;
  }

  /** `union` into `target` as {kind, ...that kind's fields}; left out while all at defaults. */
  function collectUnion(union, target, errors) {
    if (!union.selector) return;
    const kind = unionKind(union);
    const active = union.entries.filter(({ field }) => field.variants.includes(kind));
    if (union.selector.isDefault() && active.every(({ control }) => control.isDefault())) return;
    const value = { [lastPart(union.selectorField.name)]: kind };
    for (const { field, control, key } of active) {
      const result = control.read();
      if (result.error) errors[control.path] = result.error;
      else if (result.value !== undefined) value[key] = result.value;
      else if (field.default === null && !field.nullable) errors[control.path] = "required";
    }
    setPath(target, union.prefix, value);
  }

  /** The container of a union's field an API error names: `scenario.path.waypoints.points.3`
   * (pydantic puts the kind in the location) or `scenario.path.points`. */
  function unionContainer(key) {
    for (const union of unions.values()) {
      if (!union.selector) continue;
      if (key === union.prefix) return union.selector.element;
      if (!key.startsWith(`${union.prefix}.`)) continue;
      const rest = key.slice(union.prefix.length + 1).split(".");
      const kinds = union.selectorField.enum || [];
      const kind = kinds.includes(rest[0]) ? rest.shift() : unionKind(union);
      const entry = union.entries.find(
        ({ field, key: name }) => name === rest[0] && field.variants.includes(kind),
      );
      return entry ? entry.control.element : union.selector.element;
    }
    return null;
  }

  function selectedSweepAlgorithms() {
    return [...algorithmChecks.querySelectorAll("input:checked")].map((i) => i.value);
  }

  function hyperSection(algorithmName, { collapsible }) {
    const spec = byName[algorithmName];
    const fields = spec?.hyperparameters?.fields || [];
    if (!hyperControls.has(algorithmName)) {
      const map = new Map();
      for (const field of fields)
        map.set(field.name, buildField(field, `hyperparameters.${algorithmName}.${field.name}`));
      hyperControls.set(algorithmName, map);
    }
    const map = hyperControls.get(algorithmName);
    const grid = map.size
      ? h(
          "div",
          { class: "form-grid" },
          [...map.values()].map((c) => c.element),
        )
      : h("p", { class: "muted" }, `${algorithmName} has no hyperparameters.`);
    if (!collapsible) return grid;
    return h(
      "details",
      { class: "advanced", "data-algorithm": algorithmName },
      h("summary", {}, `${algorithmName} (${map.size})`),
      grid,
    );
  }

  function renderHyperparameters() {
    if (state.mode === "single") {
      replaceChildren(hyperHost, hyperSection(algorithmSelect.value, { collapsible: false }));
    } else {
      const chosen = selectedSweepAlgorithms();
      replaceChildren(
        hyperHost,
        chosen.length
          ? chosen.map((name) => hyperSection(name, { collapsible: true }))
          : h("p", { class: "muted" }, "Pick algorithms to see their hyperparameters."),
      );
    }
  }

  function onAlgorithmChange() {
    const spec = byName[algorithmSelect.value];
    algorithmDescription.textContent = spec
      ? `${spec.description}${spec.learned ? "" : " Baseline: nothing to train, the budget is ignored."}`
      : "";
    if (totalSteps && spec) totalSteps.write(spec.default_total_steps);
    renderHyperparameters();
  }

  function sweepSize() {
    const algorithmCount = selectedSweepAlgorithms().length;
    let rhoCount = 0;
    let seedCount = 0;
    try {
      rhoCount = new Set(parseNumberList(rhoList.input.value)).size;
    } catch {
      rhoCount = 0;
    }
    try {
      seedCount = new Set(parseNumberList(seedList.input.value, { integers: true })).size;
    } catch {
      seedCount = 0;
    }
    return { algorithmCount, rhoCount, seedCount, total: algorithmCount * rhoCount * seedCount };
  }

  function onSweepChange() {
    if (state.mode !== "sweep") return;
    const size = sweepSize();
    runCount.textContent =
      `${size.algorithmCount} algorithm${size.algorithmCount === 1 ? "" : "s"} × ${size.rhoCount} ρ_c × ${size.seedCount} seed${size.seedCount === 1 ? "" : "s"} = ${size.total} run${size.total === 1 ? "" : "s"}`
      + (size.total > MAX_SWEEP_RUNS ? ` (the server accepts at most ${MAX_SWEEP_RUNS})` : "");
    runCount.classList.toggle("field-error", size.total > MAX_SWEEP_RUNS);
    submitButton.textContent = size.total
      ? `Queue ${size.total} run${size.total === 1 ? "" : "s"}`
      : "Queue sweep";
    renderHyperparameters();
  }

  function setMode(mode) {
    state.mode = mode;
    singleButton.setAttribute("aria-pressed", String(mode === "single"));
    sweepButton.setAttribute("aria-pressed", String(mode === "sweep"));
    presetButton.setAttribute("aria-pressed", String(mode === "table1"));
    form.hidden = mode === "table1";
    if (mode === "table1" && !reproducePanel) {
      reproducePanel = buildReproducePanel();
      root.appendChild(reproducePanel);
    }
    if (reproducePanel) reproducePanel.hidden = mode !== "table1";
    if (mode === "table1") {
      replaceQuery({ preset: "table1" });
      return;
    }
    singleIdentity.hidden = mode !== "single";
    sweepIdentity.hidden = mode !== "sweep";
    priorityField.element.hidden = mode !== "single";
    nameInput.placeholder = mode === "single" ? "automatic" : "sweep name";
    if (totalSteps) {
      totalSteps.element.querySelector(".field-help").textContent =
        mode === "sweep"
          ? "Training budget in env steps; empty = each algorithm's paper default."
          : "Training budget in env steps (baselines ignore it).";
    }
    if (mode === "single") {
      const spec = byName[algorithmSelect.value];
      if (totalSteps && spec && totalSteps.read().value === undefined)
        totalSteps.write(spec.default_total_steps);
      runCount.textContent = "1 run";
      runCount.classList.remove("field-error");
      submitButton.textContent = "Queue run";
      renderHyperparameters();
    } else {
      if (totalSteps && !rhoList.input.value && !seedList.input.value) totalSteps.write("");
      if (!rhoList.input.value) rhoList.input.value = String(rhoField.read().value ?? "0.01");
      if (!seedList.input.value) seedList.input.value = String(seedField.read().value ?? "0");
      if (!selectedSweepAlgorithms().length) {
        const box = algorithmChecks.querySelector(
          `input[value="${CSS.escape(algorithmSelect.value)}"]`,
        );
        if (box) box.checked = true;
      }
      onSweepChange();
    }
    replaceQuery({ mode: mode === "sweep" ? "sweep" : "" });
  }

  function clearErrors() {
    formError.hidden = true;
    replaceChildren(formError);
    for (const container of form.querySelectorAll("[data-field]")) setFieldError(container, null);
  }

  function showErrors(fieldErrors, fallbackMessage) {
    const unplaced = [];
    let firstInvalid = null;
    for (const [key, message] of Object.entries(fieldErrors)) {
      const container = findFieldContainer(key);
      if (container) {
        setFieldError(container, message);
        firstInvalid = firstInvalid || container;
      } else {
        unplaced.push(`${key === "_" ? "" : `${key}: `}${message}`);
      }
    }
    if (unplaced.length || !firstInvalid) {
      formError.hidden = false;
      replaceChildren(
        formError,
        h("strong", {}, "The server rejected the request. "),
        unplaced.length ? unplaced.join("; ") : fallbackMessage,
      );
    }
    if (firstInvalid) {
      const details = firstInvalid.closest("details");
      if (details) details.open = true;
      const input = firstInvalid.querySelector("input, select, textarea");
      if (input) input.focus({ preventScroll: true });
      firstInvalid.scrollIntoView({ block: "center" });
    } else {
      formError.scrollIntoView({ block: "nearest" });
    }
  }

  // API field paths -> the form's data-field names.
  function findFieldContainer(key) {
    const candidates = [key];
    const parts = key.split(".");
    if (state.mode === "sweep") {
      if (key === "rho_c" || key.startsWith("rho_c.")) candidates.unshift("sweep.rho_c");
      if (key === "seeds" || key.startsWith("seeds.")) candidates.unshift("sweep.seeds");
      if (key.startsWith("algorithms")) candidates.unshift("algorithms");
      if (parts[0] === "base") candidates.unshift(parts.slice(1).join("."));
    } else if (parts[0] === "hyperparameters" && parts.length >= 2) {
      candidates.unshift(`hyperparameters.${algorithmSelect.value}.${parts.slice(1).join(".")}`);
    }
    if (key.startsWith("tags")) candidates.unshift("tags");
    if (key.startsWith("scenario.initial_state")) candidates.unshift(parts.slice(0, 2).join("."));
    for (const candidate of candidates) {
      const container =
        unionContainer(candidate) || form.querySelector(`[data-field="${CSS.escape(candidate)}"]`);
      if (container) return container;
    }
    return null;
  }

  /** Collect config values (changed from their defaults) into `target`; returns client errors. */
  function collectConfig(target, { skip = [] } = {}) {
    const errors = {};
    for (const [path, control] of controls) {
      if (skip.includes(path)) continue;
      const result = control.read();
      if (result.error) {
        errors[path] = result.error;
        continue;
      }
      if (result.value === undefined || (control.isDefault() && path !== "total_steps")) continue;
      setPath(target, path, result.value);
    }
    for (const union of unions.values()) collectUnion(union, target, errors);
    return errors;
  }

  function collectHyperparameters(algorithmName) {
    const values = {};
    const errors = {};
    for (const [name, control] of hyperControls.get(algorithmName) || []) {
      const result = control.read();
      if (result.error) errors[control.path] = result.error;
      else if (result.value !== undefined && !control.isDefault()) values[name] = result.value;
    }
    return { values, errors };
  }

  function buildSingleBody() {
    const body = { algorithm: algorithmSelect.value };
    const errors = collectConfig(body);
    if (body.rho_c === undefined && rhoField.read().value !== undefined)
      body.rho_c = rhoField.read().value;
    const hyper = collectHyperparameters(algorithmSelect.value);
    Object.assign(errors, hyper.errors);
    if (Object.keys(hyper.values).length) body.hyperparameters = hyper.values;
    if (nameInput.value.trim()) body.name = nameInput.value.trim();
    const tags = parseTags(tagsInput.value);
    if (tags.length) body.tags = tags;
    const priority = priorityField.read();
    if (priority.value !== undefined && !priorityField.isDefault()) body.priority = priority.value;
    return { body, errors };
  }

  function buildSweepBody() {
    const errors = {};
    const algorithmsChosen = selectedSweepAlgorithms();
    if (!algorithmsChosen.length) errors.algorithms = "pick at least one algorithm";
    let rhoValues = [];
    let seedValues = [];
    try {
      rhoValues = parseNumberList(rhoList.input.value);
    } catch (e) {
      errors["sweep.rho_c"] = e.message;
    }
    try {
      seedValues = parseNumberList(seedList.input.value, { integers: true });
    } catch (e) {
      errors["sweep.seeds"] = e.message;
    }
    if (!errors["sweep.rho_c"] && !rhoValues.length)
      errors["sweep.rho_c"] = "give at least one value";
    if (!errors["sweep.seeds"] && !seedValues.length)
      errors["sweep.seeds"] = "give at least one seed";
    const base = {};
    Object.assign(errors, collectConfig(base, { skip: ["rho_c", "seed"] }));
    if (base.total_steps === null) delete base.total_steps;
    const hyperparameters = {};
    for (const name of algorithmsChosen) {
      const hyper = collectHyperparameters(name);
      Object.assign(errors, hyper.errors);
      if (Object.keys(hyper.values).length) hyperparameters[name] = hyper.values;
    }
    const body = {
      name:
        nameInput.value.trim()
        || `sweep ${new Date().toISOString().slice(0, 16).replace("T", " ")}`,
      algorithms: algorithmsChosen,
      rho_c: rhoValues,
      seeds: seedValues,
      base,
    };
    if (Object.keys(hyperparameters).length) body.hyperparameters = hyperparameters;
    const tags = parseTags(tagsInput.value);
    if (tags.length) body.tags = tags;
    return { body, errors };
  }

  async function onSubmit(event) {
    event.preventDefault();
    clearErrors();
    const { body, errors } = state.mode === "single" ? buildSingleBody() : buildSweepBody();
    if (Object.keys(errors).length) {
      showErrors(errors, "Fix the highlighted fields.");
      return;
    }
    submitButton.disabled = true;
    try {
      if (state.mode === "single") {
        const run = await api.post("/api/runs", body);
        toast(`Run #${run.id} queued`);
        navigate(`/runs/${run.id}`);
      } else {
        const created = await api.post("/api/sweeps", body);
        toast(`Sweep #${created.sweep.id}: ${created.runs.length} runs queued`);
        navigate(`/runs?sweep_id=${created.sweep.id}`);
      }
    } catch (error) {
      submitButton.disabled = false;
      if (error instanceof ApiError) {
        const message =
          error.status === 401
            ? "Not authorised: set the API token in Settings (top right)."
            : error.message;
        showErrors(error.status === 422 ? error.fieldErrors : {}, message);
      } else if (error instanceof ServerUnreachable) {
        showErrors({}, "The server is not reachable; nothing was queued.");
      } else {
        throw error;
      }
    }
  }

  function loadFromRun(run) {
    const config = run.config || {};
    algorithmSelect.value = config.algorithm;
    onAlgorithmChange();
    for (const [path, control] of controls) {
      const value = getPath(config, path);
      if (value !== undefined) control.write(value);
    }
    for (const union of unions.values()) {
      let value = getPath(config, union.prefix);
      if (value === undefined && union.prefix === "scenario.path")
        value = legacySinePath(config.scenario);
      if (!union.selector || !value || typeof value !== "object") continue;
      const selectorKey = lastPart(union.selectorField.name);
      if (value[selectorKey] !== undefined) union.selector.write(value[selectorKey]);
      const kind = unionKind(union);
      for (const { field, control, key } of union.entries)
        if (field.variants.includes(kind) && value[key] !== undefined) control.write(value[key]);
      showUnionKind(union);
    }
    for (const [name, control] of hyperControls.get(config.algorithm) || []) {
      if (config.hyperparameters && name in config.hyperparameters)
        control.write(config.hyperparameters[name]);
    }
    tagsInput.value = (run.tags || []).join(", ");
    priorityField.write(run.priority ?? PRIORITY_FIELD.default);
  }

  algorithmSelect.addEventListener("change", onAlgorithmChange);
  onAlgorithmChange();
  setMode(state.mode);
  if (source?.config) {
    setMode("single");
    loadFromRun(source);
  }
}
