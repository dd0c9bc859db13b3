// The runs view's data: the URL state (filters, sort, page), the page of runs it selects
// (GET /api/runs), refreshed while a shown run is active, and the filter options (algorithms,
// sweeps). No DOM: the view is told through callbacks.
import { endpoints } from "../api.js";
import { ACTIVE_STATUSES } from "../format.js";
import { createPoller } from "../poller.js";

const POLL_ACTIVE_MS = 2000; // while something is queued or running
const POLL_IDLE_MS = 10000; // to pick up runs submitted elsewhere
export const PAGE_SIZES = [25, 50, 100, 500];
export const DEFAULT_PAGE_SIZE = 50;
export const DEFAULT_SORT = "-id";
export const FILTER_KEYS = ["status", "algorithm", "sweep_id", "tag", "q", "notes"];

export function readState(params) {
  const limit = Number(params.get("limit"));
  const state = Object.fromEntries(FILTER_KEYS.map((key) => [key, params.get(key) || ""]));
  return {
    ...state,
    sort: params.get("sort") || DEFAULT_SORT,
    limit: PAGE_SIZES.includes(limit) ? limit : DEFAULT_PAGE_SIZE,
    offset: Math.max(0, Number(params.get("offset")) || 0),
  };
}

export function hasFilters(state) {
  return FILTER_KEYS.some((key) => Boolean(state[key]));
}

/** The GET /api/runs query of `state` (also the CSV export's: the rows shown). */
export function listParams(state) {
  const params = Object.fromEntries(FILTER_KEYS.map((key) => [key, state[key]]));
  return { ...params, sort: state.sort, limit: state.limit, offset: state.offset };
}

/** The URL query of `state`: defaults left out. */
export function urlParams(state) {
  return {
    ...listParams(state),
    sort: state.sort === DEFAULT_SORT ? "" : state.sort,
    limit: state.limit === DEFAULT_PAGE_SIZE ? "" : state.limit,
    offset: state.offset || "",
  };
}

/**
 * The page of runs `state` selects. view.onPage({runs, total, changed}) after each answer
 * (`changed`: it differs from the one before); view.onError(error, {quiet}) when a request
 * failed. refresh({quiet}) asks again now (quiet: a poll; its failure keeps what is shown).
 */
export function watchRuns(state, view) {
  let runs = [];
  let total = 0;
  let serial = 0;
  let snapshot = "";
  const poller = createPoller(() => refresh({ quiet: true }));

  async function refresh({ quiet = false } = {}) {
    const mine = ++serial;
    try {
      const page = await endpoints.listRuns(listParams(state));
      if (poller.stopped || mine !== serial) return null;
      runs = page.items || [];
      total = page.total ?? runs.length;
      if (!runs.length && total > 0 && state.offset > 0) {
        state.offset = 0; // the page emptied (deletes): go back to the first
        return refresh();
      }
      // Polls that bring nothing new leave the table alone (no flicker, hover and focus kept).
      const next = JSON.stringify([total, state, runs]);
      const changed = next !== snapshot;
      snapshot = next;
      view.onPage({ runs, total, changed });
    } catch (error) {
      if (poller.stopped || mine !== serial) return null;
      if (!quiet || !runs.length) snapshot = "";
      view.onError(error, { quiet: quiet && runs.length > 0 });
    }
    const active = runs.some((run) => ACTIVE_STATUSES.has(run.status));
    poller.schedule(active ? POLL_ACTIVE_MS : POLL_IDLE_MS);
    return null;
  }

  return {
    refresh,
    dispose: () => poller.stop(),
    get runs() {
      return runs;
    },
    get total() {
      return total;
    },
    get disposed() {
      return poller.stopped;
    },
  };
}

/** The filter options: algorithm names and sweeps ({id, name}); empty lists if unavailable. */
export async function loadFilterOptions() {
  const [algorithms, sweeps] = await Promise.all([
    endpoints.algorithms().catch(() => ({ items: [] })),
    endpoints.listSweeps({ limit: 500 }).catch(() => ({ items: [] })),
  ]);
  return { algorithms: algorithms.items || [], sweeps: sweeps.items || [] };
}

/** Every run id of a sweep, in id order (what "Compare sweep" compares). */
export async function sweepRunIds(sweepId) {
  const page = await endpoints.listRuns({ sweep_id: sweepId, sort: "id", limit: 200 });
  return page.items.map((run) => run.id);
}

const PUBLISHED_POLL_MS = 300;

/**
 * Restore the published results (POST /api/published-results, seconds); while it runs, asks
 * GET /api/published-results for the sweep it is at and calls onProgress(status). Resolves with
 * the POST's answer.
 */
export async function loadPublishedResults(onProgress) {
  let done = false;
  const restoring = endpoints.restorePublishedResults().finally(() => {
    done = true;
  });
  while (!done) {
    await new Promise((resolve) => setTimeout(resolve, PUBLISHED_POLL_MS));
    const status = await endpoints.publishedResults().catch(() => null);
    if (!done && status?.restoring) onProgress(status);
  }
  return restoring;
}
