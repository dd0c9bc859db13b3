// Run detail: status, summary, notes (run-notes.js: name, tags and notes edited in place),
// config and environment; live training curves from server-sent events; the evaluation episode
// plotted like the paper's figures; the run's evaluations and re-evaluations
// (run-evaluations.js); downloads. This module lays out the page and wires the parts:
// run-data.js fetches the run and follows it live, run-summary.js draws the text parts,
// run-plots.js the figures, run-actions.js runs the buttons.
import { ApiError, ServerUnreachable } from "../api.js";
import { h, replaceChildren } from "../dom.js";
import { TERMINAL_STATUSES } from "../format.js";
import { resizePlots } from "../plots.js";
import { navigate } from "../router.js";
import { allowedRunActions, runActionButton } from "../run-actions.js";
import { watchRun } from "./run-data.js";
import { buildEvaluationsCard } from "./run-evaluations.js";
import { buildNotesCard } from "./run-notes.js";
import { buildTraceCard, buildTrainingCard } from "./run-plots.js";
import {
  alertNodes,
  configNodes,
  downloadNodes,
  environmentNodes,
  metricCards,
  statusNodes,
  subtitleNodes,
} from "./run-summary.js";

export { describePath } from "./run-summary.js";

const REDRAW_THROTTLE_MS = 400; // many episodes can land per second; redraw at most this often

function card(title, body, attrs = {}) {
  return h(
    "div",
    { class: "card", ...attrs },
    h("div", { class: "card-head" }, h("h2", {}, title)),
    h("div", { class: "card-body" }, body),
  );
}

function loadFailure(id, error) {
  const notFound = error instanceof ApiError && error.status === 404;
  const reason = notFound
    ? "It may have been deleted."
    : error instanceof ServerUnreachable
      ? "The server is not reachable; this page reloads when it is back."
      : error.message;
  return h(
    "div",
    { class: "card" },
    h(
      "div",
      { class: "empty" },
      h("h2", {}, notFound ? `Run #${id} does not exist` : `Cannot load run #${id}`),
      h("p", {}, reason),
      h("a", { class: "btn", href: "#/runs" }, "Back to runs"),
    ),
  );
}

// After a button's request: the run page follows what the action made.
const AFTER_ACTION = {
  cancel: (data, result) => data.applyRun(result),
  retry: (_data, _result, id) => navigate(`/runs/${id}`), // a fresh view: no episodes yet
  clone: (_data, copy) => navigate(`/runs/${copy.id}`),
  delete: () => navigate("/runs"),
};

function headerActions(run, data) {
  const button = (kind) =>
    runActionButton(kind, run, {
      id: `${kind}-run`,
      onSettled: ({ done, result }) => done && AFTER_ACTION[kind](data, result, run.id),
    });
  const allowed = allowedRunActions(run);
  return [
    allowed.filter((kind) => kind !== "delete").map(button),
    h(
      "a",
      { class: "btn", href: `#/new?from=${run.id}`, title: "Open the form with this run's config" },
      "Edit & rerun",
    ),
    h("a", { class: "btn", href: `#/compare?ids=${run.id}` }, "Compare"),
    allowed.includes("delete") ? button("delete") : null,
  ];
}

export function mount(root, { id }) {
  let disposed = false;
  let redrawTimer = null;

  // The run's data and its live updates (run-data.js); these callbacks redraw what changed and
  // are only called once load() has resolved, when the page below exists.
  const data = watchRun(id, {
    onRun(run, statusChanged) {
      renderHeader();
      notesCard.render(run);
      if (statusChanged) {
        renderInfo();
        evaluationsPanel.load(); // its own row follows the run's status
      }
    },
    onRows: scheduleTrainingRedraw,
    onTrace() {
      traceCard.draw();
      renderDownloads();
    },
    onArtifacts: renderDownloads,
    onFinished() {
      trainingCard.draw();
      replaceChildren(metricsNode, metricCards(data));
      replaceChildren(alertsNode, alertNodes(data));
      evaluationsPanel.load();
    },
    onLive: (live) => trainingCard.setLive(live),
  });

  replaceChildren(root, h("div", { class: "loading" }, `Loading run #${id}…`));

  // --- static skeleton, filled in as data arrives ---------------------------------------
  const titleNode = h("h1", {});
  const subtitleNode = h("div", { class: "subtitle" });
  const statusNode = h("div", { class: "status-cell" });
  const actionsNode = h("div", { class: "actions" });
  const alertsNode = h("div", {});
  const metricsNode = h("div", { class: "metrics", id: "run-metrics" });
  const trainingCard = buildTrainingCard(data); // training curves, smoothing and log-y controls
  const traceCard = buildTraceCard(data); // the last evaluation episode
  const evaluationsPanel = buildEvaluationsCard(id); // own final evaluation, re-evaluations, form
  const notesCard = buildNotesCard(id, {
    onSaved(updated) {
      data.applyRun(updated); // header (name) and this card
      replaceChildren(configNode, configNodes(data)); // its tags row
    },
  });
  const downloadsNode = h("div", { id: "downloads" }); // CSV buttons above the checkpoint list
  const configNode = h("div", {});
  const environmentNode = h("div", {});
  const infoRow = h(
    "div",
    { class: "grid-2" },
    card("Configuration", configNode),
    h(
      "div",
      { class: "stack" },
      card("Downloads", downloadsNode),
      card("Environment", environmentNode),
    ),
  );

  function renderHeader() {
    const { run } = data;
    titleNode.textContent = run.name || `Run #${run.id}`;
    document.title = `#${run.id} ${run.status} · eMPC dashboard`;
    replaceChildren(subtitleNode, subtitleNodes(run));
    replaceChildren(statusNode, statusNodes(run));
    replaceChildren(actionsNode, headerActions(run, data));
    replaceChildren(alertsNode, alertNodes(data));
    replaceChildren(metricsNode, metricCards(data));
  }

  function renderDownloads() {
    replaceChildren(downloadsNode, downloadNodes(data));
  }

  function renderInfo() {
    replaceChildren(configNode, configNodes(data));
    replaceChildren(environmentNode, environmentNodes(data));
    renderDownloads();
  }

  function scheduleTrainingRedraw() {
    if (redrawTimer) return;
    redrawTimer = setTimeout(() => {
      redrawTimer = null;
      if (disposed) return;
      trainingCard.draw();
      replaceChildren(metricsNode, metricCards(data));
    }, REDRAW_THROTTLE_MS);
  }

  // --- first load ----------------------------------------------------------------------
  (async () => {
    try {
      await data.load();
    } catch (error) {
      if (!disposed) replaceChildren(root, loadFailure(id, error));
      return;
    }
    if (disposed) return;
    replaceChildren(
      root,
      h(
        "div",
        { class: "page-head" },
        h("div", {}, titleNode, subtitleNode),
        statusNode,
        actionsNode,
      ),
      alertsNode,
      metricsNode,
      notesCard.element,
      trainingCard.element,
      traceCard.element,
      evaluationsPanel.element,
      infoRow,
    );
    for (const details of root.querySelectorAll("details"))
      details.addEventListener("toggle", () => resizePlots(root));
    renderHeader();
    notesCard.render(data.run);
    replaceChildren(configNode, configNodes(data));
    replaceChildren(environmentNode, environmentNodes(data));
    data.loadArtifacts();
    trainingCard.draw();
    traceCard.draw();
    evaluationsPanel.load();
    await data.loadTrace();
    if (disposed) return;
    if (!TERMINAL_STATUSES.has(data.run.status)) data.openLive();
  })();

  return () => {
    disposed = true;
    evaluationsPanel.dispose();
    data.dispose();
    clearTimeout(redrawTimer);
  };
}
