// The compare view's data: the comparison of the runs (GET /api/compare), their training
// episodes and their last evaluation traces, refreshed while a compared run is queued or
// running. No DOM: the view is told through callbacks and reads the state from the getters.
import { endpoints } from "../api.js";
import { ACTIVE_STATUSES } from "../format.js";
import { createPoller } from "../poller.js";

export const MAX_TRACE_OVERLAYS = 12; // beyond this the overlay is unreadable and costs many requests
const MAX_CURVE_RUNS = 60;
const LIVE_REFRESH_MS = 5000; // while a compared run is still queued or running
const TRACE_FIELDS = "t,tracking_error,a";
const TRACE_MAX_POINTS = 1000;

/**
 * view has: onLoading(), onComparison() (the runs, their diff and matrix), onRows() (episodes
 * and traces arrived), onError(error, {quiet}). load(ids) compares those runs.
 */
export function watchComparison(view) {
  let ids = [];
  let comparison = null;
  let serial = 0;
  const episodesById = new Map();
  const tracesById = new Map();
  // The first load of a selection shows "Loading"; the refreshes after it are quiet.
  const poller = createPoller(() => refresh({ quiet: comparison !== null }));

  function activeRuns() {
    return (comparison?.runs || []).filter((run) => ACTIVE_STATUSES.has(run.status));
  }

  async function refresh({ quiet = false } = {}) {
    const mine = ++serial;
    if (!quiet) view.onLoading();
    for (const run of quiet ? activeRuns() : []) {
      episodesById.delete(run.id); // their curves and traces grow: fetch them again
      tracesById.delete(run.id);
    }
    try {
      const answer = await endpoints.compare(ids);
      if (poller.stopped || mine !== serial) return null;
      comparison = answer;
    } catch (error) {
      if (poller.stopped || mine !== serial) return null;
      view.onError(error, { quiet });
      return quiet ? LIVE_REFRESH_MS : null;
    }
    view.onComparison();
    await Promise.all([loadEpisodes(), loadTraces()]);
    if (poller.stopped || mine !== serial) return null;
    view.onRows();
    return activeRuns().length ? LIVE_REFRESH_MS : null;
  }

  async function loadEpisodes() {
    const wanted = comparison.runs.slice(0, MAX_CURVE_RUNS).filter((r) => !episodesById.has(r.id));
    await Promise.all(
      wanted.map(async (run) => {
        try {
          const page = await endpoints.runEpisodes(run.id);
          episodesById.set(run.id, page.items || []);
        } catch {
          episodesById.set(run.id, []);
        }
      }),
    );
  }

  async function loadTraces() {
    const wanted = comparison.runs
      .slice(0, MAX_TRACE_OVERLAYS)
      .filter((r) => !tracesById.has(r.id));
    await Promise.all(
      wanted.map(async (run) => {
        try {
          const trace = await endpoints.runTrace(run.id, {
            maxPoints: TRACE_MAX_POINTS,
            fields: TRACE_FIELDS,
          });
          tracesById.set(run.id, trace);
        } catch {
          tracesById.set(run.id, null); // no trace yet (404) or the server went away (banner)
        }
      }),
    );
  }

  return {
    /** Compare `list` (run ids); nothing is fetched for an empty list. */
    load(list) {
      ids = list;
      poller.cancel();
      comparison = null;
      if (ids.length) poller.now();
    },
    dispose: () => poller.stop(),
    get comparison() {
      return comparison;
    },
    episodes: (id) => episodesById.get(id),
    trace: (id) => tracesById.get(id),
    get episodesById() {
      return episodesById;
    },
  };
}
