// Studies view: every hyperparameter study (Optuna search) with its progress and best value.
import { endpoints } from "../api.js";
import { h, replaceChildren, scrollRegion } from "../dom.js";
import { formatNumber, formatRelativeTime, formatTimestamp } from "../format.js";
import { createPoller } from "../poller.js";

const POLL_MS = 3000;

export function studyBadge(status) {
  const kind = { running: "running", stopped: "cancelled", completed: "succeeded" }[status];
  return h("span", { class: `badge badge-${kind || "queued"}` }, status);
}

export function trialProgress(study) {
  const counts = study.trial_counts || {};
  const finished = (counts.complete || 0) + (counts.pruned || 0) + (counts.failed || 0);
  return `${finished} / ${study.n_trials}`;
}

function row(study) {
  const counts = study.trial_counts || {};
  return h(
    "tr",
    { "data-study-id": study.id },
    h("td", { class: "num" }, h("a", { href: `#/studies/${study.id}` }, String(study.id))),
    h("td", { class: "name" }, h("a", { href: `#/studies/${study.id}` }, study.name)),
    h("td", {}, studyBadge(study.status)),
    h("td", {}, study.algorithm),
    h("td", { class: "num" }, formatNumber(study.rho_c)),
    h("td", { class: "num" }, trialProgress(study)),
    h("td", { class: "num" }, String(counts.pruned || 0)),
    h("td", {}, study.objective),
    h("td", { class: "num" }, formatNumber(study.best_value)),
    h("td", { title: formatTimestamp(study.created_at) }, formatRelativeTime(study.created_at)),
  );
}

export function mount(root) {
  let disposed = false;
  const poller = createPoller(load);
  const host = h("div", scrollRegion("Studies"), h("div", { class: "loading" }, "Loading…"));
  root.append(
    h(
      "div",
      { class: "page-head" },
      h(
        "div",
        {},
        h("h1", {}, "Studies"),
        h(
          "div",
          { class: "subtitle" },
          "Optuna searches over a learner's hyperparameters; every trial is a run. Start one with POST /api/studies or empc study create.",
        ),
      ),
    ),
    h("div", { class: "card" }, host),
  );

  async function load() {
    try {
      const page = await endpoints.listStudies({ limit: 500 });
      if (disposed) return null;
      if (!page.items.length) {
        replaceChildren(
          host,
          h("div", { class: "empty", id: "studies-empty" }, h("p", {}, "No studies yet.")),
        );
      } else {
        const headers = [
          "ID",
          "Name",
          "Status",
          "Algorithm",
          "ρ_c",
          "Trials",
          "Pruned",
          "Objective",
          "Best",
          "Created",
        ];
        replaceChildren(
          host,
          h(
            "table",
            { class: "data", id: "studies-table" },
            h(
              "thead",
              {},
              h(
                "tr",
                {},
                headers.map((label) => h("th", {}, label)),
              ),
            ),
            h("tbody", {}, page.items.map(row)),
          ),
        );
      }
      const active = page.items.some((study) => study.status === "running");
      return active ? POLL_MS : POLL_MS * 3;
    } catch (error) {
      if (disposed) return null;
      replaceChildren(host, h("div", { class: "empty error" }, String(error.message || error)));
      return POLL_MS * 3;
    }
  }
  poller.now();
  return () => {
    disposed = true;
    poller.stop();
  };
}
