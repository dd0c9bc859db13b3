// "Reproduce Table I": the same sweep as `empc reproduce`, through POST /api/reproduce. Pick the
// budget and the seeds; a dry run (?dry_run=true) counts what a submit would queue, including
// whether the named sweep already exists (then a submit resumes it: finished runs are kept,
// failed and cancelled ones queued again). After the submit the runs table shows the sweep.
// The grids (Table I by default, and those beyond the paper) come from GET /api/grids, the
// registry `empc reproduce --grid` uses: each is its own named sweep. A rerun label plans the grid
// again from scratch in a sweep of its own (`empc reproduce --rerun LABEL`), e.g. to time a code
// change against the grid's earlier sweep.
import { ApiError, endpoints, ServerUnreachable } from "../api.js";
import { debounce, h, replaceChildren, toast } from "../dom.js";
import { LIMITS } from "../limits.js";
import { navigate } from "../router.js";

const FALLBACK_SEEDS = 5; // until GET /api/grids says the server's default
const MAX_SEEDS = LIMITS.max_grid_seeds ?? Infinity;
const PREVIEW_DELAY_MS = 250; // typing "12" asks for one preview, not two
const MAX_RERUN_CHARS = LIMITS.rerun_label_max_chars ?? Infinity;
// Queueing more runs than this asks first: a paper-budget grid is hours of CPU time.
export const CONFIRM_ABOVE_RUNS = 10;

const RESUME_TEXT =
  " Submitting again resumes the sweep: queued, running and finished runs are kept, failed and cancelled ones are queued again.";

function plural(count, word) {
  return `${count} ${word}${count === 1 ? "" : "s"}`;
}

/** "0 new, 2 requeued, 55 kept": what a submit did (arrays of ids) or would do (counts). */
export function describeResumeCounts(created, requeued, kept) {
  return `${created} new, ${requeued} requeued, ${kept} kept`;
}

function parseSeeds(text) {
  const value = String(text).trim();
  if (!/^\d+$/.test(value)) return { error: "a whole number of seeds" };
  const seeds = Number(value);
  if (seeds < 1 || seeds > MAX_SEEDS)
    return { error: Number.isFinite(MAX_SEEDS) ? `between 1 and ${MAX_SEEDS}` : "at least 1" };
  return { seeds };
}

/** The rerun label: null for none (the grid's own sweep), or an error to show. */
export function parseRerun(text) {
  const value = String(text).trim();
  if (!value) return { rerun: null };
  if (value.length > MAX_RERUN_CHARS) return { error: `at most ${MAX_RERUN_CHARS} characters` };
  return { rerun: value };
}

export function buildReproducePanel() {
  const state = {
    budget: "paper",
    grid: "table1",
    grids: new Map(), // name -> GET /api/grids entry
    preview: null,
    previewSerial: 0,
    seedsTyped: false,
  };

  let gridButtons = [];
  const gridGroup = h("div", {
    class: "btn-group",
    role: "group",
    "aria-label": "Grid",
    id: "reproduce-grid",
  });
  const gridField = h(
    "div",
    { class: "field", "data-field": "grid", style: { gridColumn: "span 2" } },
    h("span", { class: "field-label" }, "Grid"),
    gridGroup,
  );
  const gridText = h("p", {
    class: "muted",
    id: "reproduce-grid-text",
    style: { margin: "0 0 16px", maxWidth: "72ch" },
  });

  const budgetButtons = ["paper", "short"].map((budget) =>
    h(
      "button",
      {
        class: "btn",
        type: "button",
        "data-budget": budget,
        "aria-pressed": String(budget === state.budget),
        onclick: () => setBudget(budget),
      },
      budget,
    ),
  );
  const budgetHelp = h("span", { class: "field-help", id: "reproduce-budget-help" });
  const budgetField = h(
    "div",
    { class: "field", "data-field": "budget" },
    h("span", { class: "field-label" }, "Training budget"),
    h(
      "div",
      {
        class: "btn-group",
        role: "group",
        "aria-label": "Training budget",
        id: "reproduce-budget",
      },
      budgetButtons,
    ),
    budgetHelp,
    h("span", { class: "field-error", hidden: true }),
  );

  const seedsInput = h("input", {
    type: "number",
    id: "reproduce-seeds",
    name: "seeds",
    min: 1,
    max: LIMITS.max_grid_seeds,
    step: 1,
    value: FALLBACK_SEEDS,
    oninput: () => {
      state.seedsTyped = true; // from now on the sweep's seed count no longer replaces it
      onSeedsInput();
    },
  });
  const seedsError = h("span", { class: "field-error", hidden: true });
  const seedsField = h(
    "div",
    { class: "field", "data-field": "seeds" },
    h("label", { for: "reproduce-seeds" }, h("span", { class: "field-label" }, "Seeds")),
    seedsInput,
    h(
      "span",
      { class: "field-help" },
      "Per learner and ρ_c (seeds 0 … n−1); the deterministic baselines run once.",
    ),
    seedsError,
  );

  const rerunInput = h("input", {
    type: "text",
    id: "reproduce-rerun",
    name: "rerun",
    maxlength: LIMITS.rerun_label_max_chars,
    placeholder: "none: the grid's own sweep",
    oninput: onRerunInput,
  });
  const rerunError = h("span", { class: "field-error", hidden: true });
  const rerunField = h(
    "div",
    { class: "field", "data-field": "rerun" },
    h("label", { for: "reproduce-rerun" }, h("span", { class: "field-label" }, "Rerun label")),
    rerunInput,
    h(
      "span",
      { class: "field-help" },
      "Optional: run the grid again from scratch in a sweep of its own (to time a code change); the same label resumes it.",
    ),
    rerunError,
  );

  const sweepNameNode = h("div", { class: "mono", id: "reproduce-sweep-name" });
  const planNode = h("span", { class: "summary", id: "reproduce-count" }, "Counting runs…");
  const formError = h("div", {
    class: "alert alert-error form-error",
    role: "alert",
    hidden: true,
    id: "reproduce-error",
  });
  const submitButton = h(
    "button",
    { class: "btn btn-primary", type: "submit", id: "submit-reproduce", disabled: true },
    "Queue grid",
  );

  const panel = h(
    "form",
    { class: "card", id: "reproduce-panel", novalidate: true, onsubmit: onSubmit },
    h(
      "div",
      { class: "card-head" },
      h("h2", {}, "Reproduce a grid"),
      h("span", { class: "muted" }, "same sweep as empc reproduce"),
    ),
    formError,
    h(
      "div",
      { class: "card-body" },
      gridText,
      h(
        "div",
        { class: "form-grid" },
        gridField,
        budgetField,
        seedsField,
        rerunField,
        h(
          "div",
          { class: "field", style: { gridColumn: "span 2" } },
          h("span", { class: "field-label" }, "Sweep"),
          sweepNameNode,
        ),
      ),
    ),
    h(
      "div",
      { class: "form-footer" },
      planNode,
      h("span", { class: "spacer" }),
      h("a", { class: "btn btn-ghost", href: "#/runs" }, "Cancel"),
      submitButton,
    ),
  );

  const requestPreviewSoon = debounce(requestPreview, PREVIEW_DELAY_MS);

  function gridTitle() {
    return state.grids.get(state.grid)?.title ?? state.grid;
  }

  /** Until the user types a number, the seeds are the grid's default (or its sweep's). */
  function resetSeeds() {
    const chosen = state.grids.get(state.grid);
    if (!state.seedsTyped && chosen) seedsInput.value = String(chosen.default_seeds);
  }

  function setGrid(grid) {
    state.grid = grid;
    resetSeeds();
    for (const button of gridButtons)
      button.setAttribute("aria-pressed", String(button.dataset.grid === grid));
    const summary = state.grids.get(grid)?.summary ?? "";
    gridText.textContent = `${summary.charAt(0).toUpperCase()}${summary.slice(1)}.${RESUME_TEXT}`;
    requestPreview();
  }

  function showGrids(grids) {
    state.grids = new Map(grids.map((grid) => [grid.name, grid]));
    if (!state.grids.has(state.grid) && grids.length) state.grid = grids[0].name;
    gridButtons = grids.map((grid) =>
      h(
        "button",
        {
          class: "btn",
          type: "button",
          "data-grid": grid.name,
          "aria-pressed": String(grid.name === state.grid),
          onclick: () => setGrid(grid.name),
        },
        grid.title,
      ),
    );
    replaceChildren(gridGroup, ...gridButtons);
    setGrid(state.grid);
  }

  async function loadGrids() {
    try {
      showGrids(await endpoints.listGrids());
    } catch (error) {
      if (!(error instanceof ApiError || error instanceof ServerUnreachable)) throw error;
      planNode.textContent =
        error instanceof ServerUnreachable
          ? "The server is not reachable."
          : `Cannot list the grids: ${error.message}`;
    }
  }

  function setBudget(budget) {
    state.budget = budget;
    resetSeeds();
    for (const button of budgetButtons)
      button.setAttribute("aria-pressed", String(button.dataset.budget === budget));
    budgetHelp.textContent =
      budget === "paper"
        ? "Each learner's paper budget: 50,000 env steps off-policy, 100,000 on-policy. Hours of CPU time."
        : "A smoke version: 300 env steps per learner, to check the grid end to end in minutes.";
    requestPreview();
  }

  function onSeedsInput() {
    const parsed = parseSeeds(seedsInput.value);
    showSeedsError(parsed.error || null);
    if (parsed.error) {
      state.preview = null;
      planNode.textContent = "Give the number of seeds.";
      submitButton.textContent = "Queue grid";
      submitButton.disabled = true;
      return;
    }
    requestPreviewSoon();
  }

  function onRerunInput() {
    const parsed = parseRerun(rerunInput.value);
    showFieldError(rerunInput, rerunError, parsed.error || null);
    if (parsed.error) {
      state.preview = null;
      planNode.textContent = "Shorten the rerun label.";
      submitButton.textContent = "Queue grid";
      submitButton.disabled = true;
      return;
    }
    requestPreviewSoon();
  }

  function showFieldError(input, node, message) {
    node.hidden = !message;
    node.textContent = message || "";
    if (message) input.setAttribute("aria-invalid", "true");
    else input.removeAttribute("aria-invalid");
  }

  function showSeedsError(message) {
    showFieldError(seedsInput, seedsError, message);
  }

  function currentBody() {
    const parsed = parseSeeds(seedsInput.value);
    const rerun = parseRerun(rerunInput.value);
    if (parsed.error || rerun.error) return null;
    const body = { grid: state.grid, budget: state.budget, seeds: parsed.seeds };
    return rerun.rerun === null ? body : { ...body, rerun: rerun.rerun };
  }

  async function requestPreview() {
    const body = currentBody();
    if (!body || !state.grids.size) return; // the grids are not listed yet
    // The same request as the one shown (a seed count typed again): nothing to count anew.
    const key = JSON.stringify(body);
    if (state.preview && key === state.previewKey) return;
    state.previewKey = key;
    const serial = ++state.previewSerial; // only the latest answer is shown
    submitButton.disabled = true;
    planNode.textContent = "Counting runs…";
    try {
      const preview = await endpoints.reproduce(body, { dryRun: true });
      if (serial !== state.previewSerial) return;
      if (await adoptSweepSeeds(preview, body, serial)) return;
      state.preview = preview;
      renderPreview(preview);
    } catch (error) {
      if (serial !== state.previewSerial) return;
      state.preview = null;
      submitButton.textContent = `Queue ${gridTitle()}`;
      submitButton.disabled = false; // a submit reports the same trouble beside the form
      planNode.textContent =
        error instanceof ApiError && error.status === 401
          ? "Set the API token in Settings (top right) to count and queue the runs."
          : error instanceof ServerUnreachable
            ? "The server is not reachable."
            : `Cannot count the runs: ${error.message}`;
    }
  }

  // The seed default follows the sweep that exists: a grid restored or queued with 3 seeds
  // offers to resume it with 3, not to grow it to the default 5. True when the seeds changed
  // (then a new preview is on its way).
  async function adoptSweepSeeds(preview, body, serial) {
    if (state.seedsTyped || preview.sweep_id === null) return false;
    let sweep;
    try {
      sweep = await endpoints.getSweep(preview.sweep_id);
    } catch {
      return false;
    }
    const seeds = sweep?.grid?.seeds;
    if (serial !== state.previewSerial || !Number.isInteger(seeds) || seeds === body.seeds)
      return serial !== state.previewSerial;
    seedsInput.value = String(seeds);
    requestPreview();
    return true;
  }

  /** The number of runs a submit queues, from the last preview (null: not counted). */
  function runsToQueue() {
    const preview = state.preview;
    if (!preview) return null;
    return preview.sweep_id === null ? preview.planned : preview.new + preview.requeued;
  }

  function renderPreview(preview) {
    sweepNameNode.textContent = preview.name;
    if (preview.sweep_id === null) {
      planNode.textContent = `${plural(preview.planned, "run")} will be queued (new sweep).`;
      submitButton.textContent = `Queue ${plural(preview.planned, "run")}`;
    } else {
      const toQueue = preview.new + preview.requeued;
      replaceChildren(
        planNode,
        "Sweep ",
        h("a", { href: `#/runs?sweep_id=${preview.sweep_id}` }, `#${preview.sweep_id}`),
        ` exists: ${describeResumeCounts(preview.new, preview.requeued, preview.kept)} of ${preview.planned} runs.`,
      );
      submitButton.textContent = toQueue
        ? `Resume: queue ${plural(toQueue, "run")}`
        : "Resume (nothing to queue)";
    }
    submitButton.disabled = false;
  }

  async function onSubmit(event) {
    event.preventDefault();
    formError.hidden = true;
    const body = currentBody();
    if (!body) return;
    const count = runsToQueue();
    if (
      count !== null
      && count > CONFIRM_ABOVE_RUNS
      && !window.confirm(
        `Queue ${plural(count, "run")} of ${gridTitle()} (${state.budget} budget)?${state.budget === "paper" ? " The paper budget takes hours of CPU time." : ""}`,
      )
    )
      return;
    submitButton.disabled = true;
    try {
      const result = await endpoints.reproduce(body);
      const counts = describeResumeCounts(
        result.created.length,
        result.requeued.length,
        result.kept.length,
      );
      toast(
        result.created.length && !result.kept.length && !result.requeued.length
          ? `Sweep #${result.sweep.id}: ${plural(result.created.length, "run")} queued`
          : `Sweep #${result.sweep.id} resumed: ${counts}`,
      );
      navigate(`/runs?sweep_id=${result.sweep.id}`);
    } catch (error) {
      submitButton.disabled = false;
      if (!(error instanceof ApiError || error instanceof ServerUnreachable)) throw error;
      const message =
        error instanceof ServerUnreachable
          ? "The server is not reachable; nothing was queued."
          : error.status === 401
            ? "Not authorised: set the API token in Settings (top right)."
            : error.message;
      if (error instanceof ApiError && error.fieldErrors.seeds)
        showSeedsError(error.fieldErrors.seeds);
      if (error instanceof ApiError && error.fieldErrors.rerun)
        showFieldError(rerunInput, rerunError, error.fieldErrors.rerun);
      formError.hidden = false;
      replaceChildren(formError, h("strong", {}, "The server rejected the request. "), message);
    }
  }

  setBudget(state.budget);
  loadGrids();
  return panel;
}
