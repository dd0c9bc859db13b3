// The run page's "Evaluations" card: the run's own final evaluation and every re-evaluation of
// its stored checkpoints (GET /api/runs/{id}/evaluations), one table row per model and start set
// (n, cost mean ± std, median, A_f, E_mpc, outcome counts), and a small "Re-evaluate" form
// (POST /api/runs/{id}/evaluations) that changes evaluation settings only: the action selection
// and the number of validation and test starts. Field errors appear beside the inputs.
import { ApiError, endpoints, ServerUnreachable } from "../api.js";
import { h, replaceChildren, scrollRegion, toast } from "../dom.js";
import { setFieldError } from "../fields.js";
import { formatMetric, formatNumber, statusBadge, TERMINAL_STATUSES } from "../format.js";
import { LIMITS } from "../limits.js";
import { createPoller } from "../poller.js";

const POLL_MS = 3000; // while a re-evaluation is queued or running
const MAX_STARTS = LIMITS.max_evaluation_starts;
const MODEL_ORDER = ["final", "best"];
const SET_ORDER = ["x0", "random", "validation", "test"];
const SET_LABELS = {
  x0: "x0 (paper)",
  random: "randomised",
  validation: "validation",
  test: "test",
};
const MODEL_LABELS = { final: "final model", best: "best model" };
const ACTION_SELECTIONS = ["auto", "greedy", "sample"];
// The form's inputs -> the override keys the API names in its 422s.
const FORM_FIELDS = {
  action_selection: "evaluation.action_selection",
  validation_starts: "evaluation.validation_starts",
  test_starts: "evaluation.test_starts",
};

function byOrder(order) {
  return (a, b) => {
    const ia = order.indexOf(a);
    const ib = order.indexOf(b);
    return (
      (ia < 0 ? order.length : ia) - (ib < 0 ? order.length : ib)
      || String(a).localeCompare(String(b))
    );
  };
}

/** "2 ok · 1 off path" from an aggregate or a summary (outcome_* counts); "–" without counts. */
export function describeOutcomes(values) {
  const parts = [
    ["outcome_ok", "ok"],
    ["outcome_off_path", "off path"],
    ["outcome_left_band", "left band"],
  ]
    .filter(([key]) => typeof values?.[key] === "number")
    .map(([key, label]) => [values[key], label]);
  if (!parts.length) return "–";
  const shown = parts.filter(([count], index) => count > 0 || index === 0);
  return shown.map(([count, label]) => `${formatNumber(count)} ${label}`).join(" · ");
}

/** The sets a summary is taken over, from an evaluation JSON ("summary_sets" or "summary_set"). */
export function summarySets(evaluation) {
  if (!evaluation) return [];
  if (Array.isArray(evaluation.summary_sets)) return evaluation.summary_sets.map(String);
  return typeof evaluation.summary_set === "string" ? [evaluation.summary_set] : [];
}

function meanStd(aggregate) {
  if (typeof aggregate.cost !== "number") return "–";
  const n = aggregate.n ?? 0;
  return n > 1 && typeof aggregate.cost_std === "number"
    ? `${formatMetric(aggregate.cost)} ± ${formatMetric(aggregate.cost_std)}`
    : formatMetric(aggregate.cost);
}

export function buildEvaluationsCard(runId) {
  let data = null; // the last GET /api/runs/{id}/evaluations
  const poller = createPoller(load); // while a re-evaluation is queued or running
  let loading = false;
  let disposed = false;
  let formFilled = false;

  const metaNode = h("span", { class: "muted", id: "evaluations-meta" });
  const tableNode = h(
    "div",
    { id: "evaluations-table-wrap" },
    h("p", { class: "field-help downloads-note" }, "Loading…"),
  );

  const actionSelect = h(
    "select",
    { id: "reeval-action-selection", name: "action_selection" },
    ACTION_SELECTIONS.map((value) => h("option", { value }, value)),
  );
  const validationInput = h("input", {
    type: "number",
    id: "reeval-validation-starts",
    name: "validation_starts",
    min: 0,
    max: MAX_STARTS,
    step: 1,
  });
  const testInput = h("input", {
    type: "number",
    id: "reeval-test-starts",
    name: "test_starts",
    min: 0,
    max: MAX_STARTS,
    step: 1,
  });
  const field = (name, label, input, help) =>
    h(
      "div",
      { class: "field", "data-field": FORM_FIELDS[name] },
      h("label", { for: input.id }, h("span", { class: "field-label" }, label)),
      input,
      help ? h("span", { class: "field-help" }, help) : null,
      h("span", { class: "field-error", hidden: true, "aria-live": "polite" }),
    );
  const submitButton = h(
    "button",
    { class: "btn btn-primary", type: "submit", id: "reeval-submit" },
    "Re-evaluate",
  );
  const formError = h("div", {
    class: "alert alert-error",
    id: "reeval-error",
    role: "alert",
    hidden: true,
  });
  const form = h(
    "form",
    { id: "reeval-form", class: "reeval-form", novalidate: true, onsubmit: submit },
    h("h3", { class: "downloads-heading" }, "Re-evaluate the stored checkpoints"),
    h(
      "p",
      { class: "field-help", style: { margin: "0 0 12px", maxWidth: "80ch" } },
      "Queues a run that scores this run's final (and best) model again, without training, with other evaluation settings. "
        + "Validation and test starts are seeded sets shared by every run (evaluation.starts_seed), so test episodes pair up across runs.",
    ),
    h(
      "div",
      { class: "form-grid" },
      field(
        "action_selection",
        "Action selection",
        actionSelect,
        "auto: sample stochastic policies (ppo, sac), else greedy; sample: stochastic policies only",
      ),
      field(
        "validation_starts",
        "Validation starts",
        validationInput,
        `0 … ${MAX_STARTS}; checkpoint selection looks at these`,
      ),
      field(
        "test_starts",
        "Test starts",
        testInput,
        `0 … ${MAX_STARTS}; when > 0 the summary is taken over them`,
      ),
    ),
    formError,
    h("div", { class: "reeval-actions" }, submitButton),
  );
  const formNote = h("p", {
    class: "field-help downloads-note",
    id: "reeval-unavailable",
    hidden: true,
  });

  const element = h(
    "div",
    { class: "card", id: "evaluations-card" },
    h("div", { class: "card-head" }, h("h2", {}, "Evaluations"), metaNode),
    h("div", { class: "card-body stack" }, tableNode, form, formNote),
  );
  form.hidden = true;

  // --- the table --------------------------------------------------------------------------
  function entryLabel(entry, own) {
    if (own) return h("span", {}, "this run");
    return h("a", { href: `#/runs/${entry.run_id}`, title: entry.name }, `#${entry.run_id}`);
  }

  function changedText(entry, own) {
    if (own) return "as trained";
    const changed = Object.entries(entry.changed || {});
    return changed.length
      ? changed
          .map(([key, value]) => `${key.replace(/^evaluation\./, "")} = ${JSON.stringify(value)}`)
          .join(", ")
      : "same settings";
  }

  function entryRows(entry, own) {
    const evaluation = entry.evaluation;
    const models =
      evaluation && typeof evaluation.models === "object" && evaluation.models
        ? evaluation.models
        : {};
    const scored = new Set(summarySets(evaluation));
    const head = [
      h("td", {}, entryLabel(entry, own)),
      h("td", {}, statusBadge(entry.status)),
      h("td", { class: "reeval-settings" }, changedText(entry, own)),
      h("td", {}, entry.action_selection || "–"),
    ];
    const rows = [];
    for (const model of Object.keys(models).sort(byOrder(MODEL_ORDER))) {
      const sets = models[model] || {};
      for (const set of Object.keys(sets).sort(byOrder(SET_ORDER))) {
        const aggregate = sets[set] || {};
        rows.push(
          h(
            "tr",
            {
              "data-run-id": entry.run_id,
              "data-model": model,
              "data-set": set,
              class: scored.has(set) ? "scored" : null,
            },
            ...(rows.length ? head.map(() => h("td", {})) : head),
            h("td", {}, MODEL_LABELS[model] || model),
            h(
              "td",
              { title: scored.has(set) ? "the summary is taken over this set" : null },
              SET_LABELS[set] || set,
              scored.has(set) ? " *" : "",
            ),
            h("td", { class: "num" }, formatNumber(aggregate.n)),
            h("td", { class: "num" }, meanStd(aggregate)),
            h("td", { class: "num" }, formatMetric(aggregate.cost_median)),
            h("td", { class: "num" }, formatMetric(aggregate.A_f)),
            h("td", { class: "num" }, formatMetric(aggregate.E_mpc)),
            h("td", {}, describeOutcomes(aggregate)),
          ),
        );
      }
    }
    if (!rows.length) {
      const note =
        entry.status === "failed"
          ? (entry.error || "failed").split("\n")[0]
          : TERMINAL_STATUSES.has(entry.status)
            ? "no per-set breakdown was recorded"
            : entry.status === "running"
              ? "running: scored when its evaluation ends"
              : "waiting for a worker";
      const summary = entry.summary || {};
      rows.push(
        h(
          "tr",
          { "data-run-id": entry.run_id },
          ...head,
          h("td", { colspan: 2, class: "muted" }, note),
          h("td", { class: "num" }, "–"),
          h("td", { class: "num" }, formatMetric(summary.cost)),
          h("td", { class: "num" }, "–"),
          h("td", { class: "num" }, formatMetric(summary.A_f)),
          h("td", { class: "num" }, formatMetric(summary.E_mpc)),
          h("td", {}, describeOutcomes(summary)),
        ),
      );
    }
    return rows;
  }

  function render() {
    if (!data) return;
    const entries = [[data.own, true], ...data.reevaluations.map((entry) => [entry, false])];
    const reevaluations = data.reevaluations.length;
    metaNode.textContent = reevaluations
      ? `${reevaluations} re-evaluation${reevaluations === 1 ? "" : "s"}`
      : "";
    replaceChildren(
      tableNode,
      h(
        "div",
        scrollRegion("Evaluations"),
        h(
          "table",
          { class: "data compact", id: "evaluations-table" },
          h(
            "thead",
            {},
            h(
              "tr",
              {},
              h("th", {}, "Evaluation"),
              h("th", {}, "Status"),
              h("th", {}, "Settings"),
              h("th", { title: "How actions were chosen" }, "Selection"),
              h("th", {}, "Model"),
              h("th", {}, "Starts"),
              h("th", { class: "num" }, "n"),
              h("th", { class: "num" }, "Cost −R (mean ± std)"),
              h("th", { class: "num" }, "Median"),
              h("th", { class: "num" }, "A_f"),
              h("th", { class: "num" }, "E_mpc"),
              h("th", {}, "Outcomes"),
            ),
          ),
          h(
            "tbody",
            {},
            entries.flatMap(([entry, own]) => entryRows(entry, own)),
          ),
        ),
      ),
      h(
        "p",
        { class: "field-help downloads-note" },
        "* the set the summary is taken over. ",
        h(
          "a",
          {
            href: endpoints.runEvaluationEpisodesCsvUrl(runId),
            download: "",
            id: "download-evaluation-episodes",
          },
          "Every episode as CSV",
        ),
      ),
    );
    form.hidden = !data.reevaluable;
    formNote.hidden = data.reevaluable;
    formNote.textContent = data.reason ? `Cannot re-evaluate: ${data.reason}.` : "";
    if (data.reevaluable && !formFilled) fillForm(data.own.settings || {});
  }

  function fillForm(settings) {
    const evaluation = settings.evaluation || {};
    actionSelect.value = evaluation.action_selection || "auto";
    validationInput.value = String(evaluation.validation_starts ?? 0);
    testInput.value = String(evaluation.test_starts ?? 0);
    formFilled = true;
  }

  // --- loading, polling -----------------------------------------------------------------------
  async function load() {
    if (loading || disposed) return;
    loading = true;
    try {
      data = await endpoints.runEvaluations(runId);
    } catch (error) {
      if (!(error instanceof ServerUnreachable)) console.warn("evaluations", error);
      return; // keep what is shown; the banner reports an outage
    } finally {
      loading = false;
    }
    if (disposed) return;
    render();
    schedulePoll();
  }

  function schedulePoll() {
    if (data?.reevaluations.some((entry) => !TERMINAL_STATUSES.has(entry.status)))
      poller.schedule(POLL_MS);
    else poller.cancel();
  }

  // --- the form ---------------------------------------------------------------------------
  function clearErrors() {
    formError.hidden = true;
    replaceChildren(formError);
    for (const container of form.querySelectorAll("[data-field]")) setFieldError(container, null);
  }

  function readOverrides() {
    const current = data?.own?.settings?.evaluation || {};
    const wanted = {
      "evaluation.action_selection": actionSelect.value,
      "evaluation.validation_starts": readCount(validationInput),
      "evaluation.test_starts": readCount(testInput),
    };
    // Only what differs from this run's settings (the new run's name lists them).
    return Object.fromEntries(
      Object.entries(wanted).filter(
        ([key, value]) => current[key.slice("evaluation.".length)] !== value,
      ),
    );
  }

  function readCount(input) {
    const raw = input.value.trim();
    const number = Number(raw);
    return raw !== "" && Number.isFinite(number) ? number : raw; // the API's message for bad values
  }

  function showErrors(error) {
    const unplaced = [];
    for (const [key, message] of Object.entries(error.fieldErrors || {})) {
      const container = form.querySelector(
        `[data-field="${CSS.escape(key.replace(/^overrides\./, ""))}"]`,
      );
      if (container) setFieldError(container, message);
      else unplaced.push(`${key.replace(/^overrides\./, "")}: ${message}`);
    }
    if (unplaced.length || !Object.keys(error.fieldErrors || {}).length) {
      formError.hidden = false;
      replaceChildren(formError, unplaced.length ? unplaced.join("; ") : error.message);
    }
  }

  async function submit(event) {
    event.preventDefault();
    clearErrors();
    submitButton.disabled = true;
    try {
      const created = await endpoints.createEvaluation(runId, {
        overrides: readOverrides(),
      });
      toast(`Re-evaluation queued as run #${created.id}`);
      await load();
    } catch (error) {
      if (error instanceof ApiError && (error.status === 422 || error.status === 409))
        showErrors(error);
      else toast(error.message, { error: true });
    } finally {
      submitButton.disabled = false;
    }
  }

  function dispose() {
    disposed = true;
    poller.stop();
  }

  return { element, load, dispose };
}
