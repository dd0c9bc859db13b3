// New run / sweep form, generated from GET /api/algorithms. Sweep mode takes lists
// (algorithms × rho_c × seeds) and shows the run count; "Reproduce Table I" swaps the form for
// the panel of reproduce-panel.js (POST /api/reproduce, the sweep `empc reproduce` queues).
// Validation errors from the API appear beside the field they name. The parts:
// new-run-identity.js (what is run), new-run-config.js (budget, scenario, MPC, safety),
// new-run-hyper.js (hyperparameters), new-run-submit.js (the request bodies and their errors).
import { byAlgorithmOrder } from "../algorithms.js";
import { endpoints, ServerUnreachable } from "../api.js";
import { h, replaceChildren } from "../dom.js";
import { LIMITS } from "../limits.js";
import { replaceQuery } from "../router.js";
import { buildConfigSections } from "./new-run-config.js";
import { buildHyperparameters } from "./new-run-hyper.js";
import { buildIdentity } from "./new-run-identity.js";
import { submitForm } from "./new-run-submit.js";
import { buildReproducePanel } from "./reproduce-panel.js";

const MAX_SWEEP_RUNS = LIMITS.max_sweep_runs ?? Infinity; // EMPC_MAX_SWEEP_RUNS
const MODES = ["single", "sweep", "table1"];

function loadFailure(error) {
  const message =
    error instanceof ServerUnreachable ? "The server is not reachable." : error.message;
  return h(
    "div",
    { class: "card" },
    h(
      "div",
      { class: "empty" },
      h("h2", {}, "Cannot load the algorithm list"),
      h("p", {}, message),
    ),
  );
}

export function mount(root, { params }) {
  document.title = "New run · eMPC dashboard";
  let disposed = false;
  replaceChildren(root, h("div", { class: "loading" }, "Loading algorithms…"));
  endpoints
    .algorithms()
    .then(async (catalog) => {
      if (disposed) return;
      const fromId = params.get("from");
      const source =
        fromId && /^\d+$/.test(fromId) ? await endpoints.getRun(fromId).catch(() => null) : null;
      if (!disposed) renderForm(root, catalog, params, source);
    })
    .catch((error) => {
      if (!disposed) replaceChildren(root, loadFailure(error));
    });
  return () => {
    disposed = true;
  };
}

function modeButtons(setMode) {
  const attrs = {
    single: { label: "Single run" },
    sweep: { label: "Sweep" },
    table1: {
      label: "Reproduce Table I",
      id: "preset-table1",
      title: "The paper's Table I grid, as `empc reproduce` queues it",
    },
  };
  return Object.fromEntries(
    MODES.map((mode) => [
      mode,
      h(
        "button",
        {
          class: "btn",
          type: "button",
          "aria-pressed": String(mode === "single"),
          id: attrs[mode].id,
          title: attrs[mode].title,
          onclick: () => setMode(mode),
        },
        attrs[mode].label,
      ),
    ]),
  );
}

function formSection(title, ...children) {
  return h("section", { class: "form-section" }, title ? h("h2", {}, title) : null, ...children);
}

function foldedSection(id, summary, controls) {
  return formSection(
    null,
    h(
      "details",
      { class: "advanced", id },
      h("summary", {}, summary),
      h("div", { class: "form-grid" }, controls),
    ),
  );
}

/** The form: the Run section, the budget, hyperparameters and the folded sections, the footer. */
function formLayout({ identity, config, hyper }, { formError, runCount, submitButton, onSubmit }) {
  return h(
    "form",
    { class: "card", id: "new-run-form", novalidate: true, onsubmit: onSubmit },
    formError,
    h(
      "div",
      { class: "card-body" },
      formSection("Run", identity.single, identity.sweep),
      formSection(null, identity.meta),
      formSection(
        "Budget and evaluation",
        h("div", { class: "form-grid" }, config.sections.Budget),
      ),
      formSection("Hyperparameters", hyper.element),
      foldedSection(
        "advanced-scenario",
        "Scenario (path, episode length, timing, vehicle)",
        config.sections.Scenario,
      ),
      foldedSection("advanced-mpc", "MPC (horizon, weights, bounds, solver)", config.sections.MPC),
      foldedSection(
        "advanced-safety",
        "Observation and guard (beyond the paper: safe eMPC)",
        config.sections.Safety,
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
}

function pageHead(source, buttons) {
  return h(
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
      h("div", { class: "btn-group", role: "group", "aria-label": "Mode" }, Object.values(buttons)),
    ),
  );
}

function renderForm(root, catalog, params, source) {
  const algorithms = [...(catalog.items || [])].sort((a, b) => byAlgorithmOrder(a.name, b.name));
  const byName = Object.fromEntries(algorithms.map((a) => [a.name, a]));
  const configFields = catalog.run_config?.fields || [];
  const fieldsByPath = Object.fromEntries(configFields.map((f) => [f.name, f]));
  const preset = params.get("preset") === "table1" ? "table1" : null;
  const state = { mode: preset || (params.get("mode") === "sweep" ? "sweep" : "single") };

  const identity = buildIdentity(algorithms, fieldsByPath, {
    algorithmChange: onAlgorithmChange,
    sweepChange: onSweepChange,
  });
  const config = buildConfigSections(configFields);
  const hyper = buildHyperparameters(byName);
  const parts = { identity, config, hyper };
  const totalSteps = config.controls.get("total_steps");
  // The budget last written for an algorithm, not typed by the user: picking another algorithm
  // replaces it with that one's default, and keeps a value the user typed.
  let stepsDefault = totalSteps ? totalSteps.read().value : null;
  const buttons = modeButtons(setMode);
  const runCount = h("span", { class: "summary", id: "run-count" });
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
  const form = formLayout(parts, { formError, runCount, submitButton, onSubmit });
  const head = pageHead(source, buttons);
  let reproducePanel = null; // built on first use: it asks the server for a dry run
  replaceChildren(root, head, form);

  function renderHyperparameters() {
    if (state.mode === "single") hyper.showSingle(identity.algorithmSelect.value);
    else hyper.showSweep(identity.selectedAlgorithms());
  }

  function onAlgorithmChange() {
    const spec = byName[identity.algorithmSelect.value];
    identity.algorithmDescription.textContent = spec
      ? `${spec.description}${spec.learned ? "" : " Baseline: nothing to train, the budget is ignored."}`
      : "";
    if (totalSteps && spec) {
      const current = totalSteps.read().value;
      if (current === undefined || current === null || current === stepsDefault)
        totalSteps.write(spec.default_total_steps);
      stepsDefault = spec.default_total_steps;
    }
    renderHyperparameters();
  }

  function onSweepChange() {
    if (state.mode !== "sweep") return;
    const size = identity.sweepSize();
    const plural = (n, word) => `${n} ${word}${n === 1 ? "" : "s"}`;
    const tooMany = size.total > MAX_SWEEP_RUNS;
    runCount.textContent =
      `${plural(size.algorithmCount, "algorithm")} × ${size.rhoCount} ρ_c × ${plural(size.seedCount, "seed")} = ${plural(size.total, "run")}`
      + (tooMany ? ` (the server accepts at most ${MAX_SWEEP_RUNS})` : "");
    runCount.classList.toggle("field-error", tooMany);
    submitButton.textContent = size.total ? `Queue ${plural(size.total, "run")}` : "Queue sweep";
    renderHyperparameters();
  }

  function showReproducePanel(shown) {
    if (shown && !reproducePanel) {
      reproducePanel = buildReproducePanel();
      root.appendChild(reproducePanel);
    }
    if (reproducePanel) reproducePanel.hidden = !shown;
  }

  function enterSingle() {
    const spec = byName[identity.algorithmSelect.value];
    if (totalSteps && spec && totalSteps.read().value === undefined)
      totalSteps.write(spec.default_total_steps);
    runCount.textContent = "1 run";
    runCount.classList.remove("field-error");
    submitButton.textContent = "Queue run";
    renderHyperparameters();
  }

  function enterSweep() {
    const { rhoList, seedList } = identity;
    if (totalSteps && !rhoList.input.value && !seedList.input.value) totalSteps.write("");
    if (!rhoList.input.value) rhoList.input.value = String(identity.rho.read().value ?? "0.01");
    if (!seedList.input.value) seedList.input.value = String(identity.seed.read().value ?? "0");
    identity.tickSelectedAlgorithm();
    onSweepChange();
  }

  function setMode(mode) {
    state.mode = mode;
    for (const [name, button] of Object.entries(buttons))
      button.setAttribute("aria-pressed", String(mode === name));
    form.hidden = mode === "table1";
    showReproducePanel(mode === "table1");
    if (mode === "table1") {
      replaceQuery({ preset: "table1" });
      return;
    }
    identity.single.hidden = mode !== "single";
    identity.sweep.hidden = mode !== "sweep";
    identity.priority.element.hidden = mode !== "single";
    identity.nameInput.placeholder = mode === "single" ? "automatic" : "sweep name";
    if (totalSteps)
      totalSteps.element.querySelector(".field-help").textContent =
        mode === "sweep"
          ? "Training budget in env steps; empty = each algorithm's paper default."
          : "Training budget in env steps (baselines ignore it).";
    if (mode === "single") enterSingle();
    else enterSweep();
    replaceQuery({ mode: mode === "sweep" ? "sweep" : "" });
  }

  function onSubmit(event) {
    event.preventDefault();
    submitForm(state.mode, parts, {
      form,
      formError,
      submitButton,
      algorithm: identity.algorithmSelect.value,
      container: config.container,
    });
  }

  function loadFromRun(run) {
    const stored = run.config || {};
    identity.algorithmSelect.value = stored.algorithm;
    onAlgorithmChange();
    config.load(stored);
    identity.rho.write(stored.rho_c ?? identity.rho.read().value);
    if (stored.seed !== undefined) identity.seed.write(stored.seed);
    hyper.load(stored.algorithm, stored.hyperparameters);
    identity.tagsInput.value = (run.tags || []).join(", ");
    identity.priority.write(run.priority ?? identity.defaultPriority);
  }

  onAlgorithmChange();
  setMode(state.mode);
  if (source?.config) {
    setMode("single");
    loadFromRun(source);
  }
}
