// The run page's data: the run, its episodes and evaluations (GET /api/runs/{id} and
// /episodes), the last evaluation trace (asked for once an evaluation with a trace is listed, so
// a fresh run's page makes no failing request), the checkpoint files (/artifacts), and live
// updates from server-sent events (/events), with polling as the fallback. No DOM: the page is told
// through the callbacks of watchRun and reads the state from its getters.
import { ApiError, endpoints, ServerUnreachable } from "../api.js";
import { ACTIVE_STATUSES, TERMINAL_STATUSES } from "../format.js";
import { createPoller } from "../poller.js";

const TRACE_REFRESH_THROTTLE_MS = 2000;
const POLL_FALLBACK_MS = 2000; // when server-sent events are not available
const TRACE_MAX_POINTS = 2000;

/**
 * The state of run `id` and the requests that fill it. `view` has the callbacks:
 * - onRun(run, statusChanged): a new version of the run (header, status, progress);
 * - onRows(): live episodes or evaluations arrived (redraw, throttled by the page);
 * - onTrace(): the last evaluation trace was (re)loaded;
 * - onArtifacts(): the checkpoint list was loaded;
 * - onFinished(): the run ended and its rows were fetched once more;
 * - onLive(live): whether live updates (stream or polling) are on.
 * load() fetches the run and its rows (rejects like api.get); openLive() follows the run.
 */
export function watchRun(id, view) {
  let disposed = false;
  let run = null;
  const episodes = [];
  const evaluations = [];
  let lastEpisode = -1;
  let trace = null;
  let eventSource = null;
  const poller = createPoller(poll); // the fallback while the stream is down
  let traceTimer = null;
  let traceLoading = false;
  let artifacts = null; // GET /api/runs/{id}/artifacts: the current attempt's checkpoint files
  let artifactsLoading = false;

  async function load() {
    run = await endpoints.getRun(id);
    await fetchEpisodes();
  }

  function applyRun(updated) {
    const statusChanged = !run || run.status !== updated.status;
    run = updated;
    view.onRun(run, statusChanged);
    if (statusChanged) loadArtifacts();
  }

  // --- trace and checkpoints -----------------------------------------------------------
  // Whether the rows list an evaluation with a trace: only then is there one to ask for (GET
  // /trace of a run without one answers 204 while it runs and 404 once it finished).
  function hasTrace() {
    return evaluations.some((row) => row.has_trace !== false);
  }

  async function loadTrace() {
    if (traceLoading) return;
    if (!hasTrace()) {
      trace = null;
      if (!disposed) view.onTrace(); // the empty card's text follows the run's status
      return;
    }
    traceLoading = true;
    try {
      // null (204) when the run was requeued and its new attempt has no trace yet
      trace = await endpoints.runTrace(id, { maxPoints: TRACE_MAX_POINTS });
    } catch (error) {
      if (!(error instanceof ApiError && error.status === 404)) console.warn("trace", error);
      if (error instanceof ApiError && error.status === 404) trace = null;
    } finally {
      traceLoading = false;
    }
    if (disposed) return;
    view.onTrace();
    if (ACTIVE_STATUSES.has(run.status)) loadArtifacts(); // a "best" checkpoint follows evaluations
  }

  function scheduleTraceRefresh() {
    if (traceTimer) return;
    traceTimer = setTimeout(() => {
      traceTimer = null;
      if (!disposed) loadTrace();
    }, TRACE_REFRESH_THROTTLE_MS);
  }

  async function loadArtifacts() {
    if (artifactsLoading) return;
    artifactsLoading = true;
    try {
      artifacts = await endpoints.runArtifacts(id);
    } catch (error) {
      if (!(error instanceof ServerUnreachable)) console.warn("artifacts", error);
      return; // keep what was shown; the banner reports an outage
    } finally {
      artifactsLoading = false;
    }
    if (!disposed) view.onArtifacts();
  }

  // --- episodes and evaluations ----------------------------------------------------------
  function addEpisodes(rows) {
    let added = false;
    for (const row of rows) {
      if (typeof row.episode !== "number" || row.episode <= lastEpisode) continue;
      episodes.push(row);
      lastEpisode = row.episode;
      added = true;
    }
    return added;
  }

  function addEvaluations(rows) {
    let withTrace = false;
    for (const row of rows) {
      if (evaluations.some((e) => e.episode === row.episode)) continue;
      evaluations.push(row);
      if (row.has_trace !== false) withTrace = true;
    }
    evaluations.sort((x, y) => x.episode - y.episode);
    return withTrace;
  }

  async function fetchEpisodes() {
    const page = await endpoints.runEpisodes(id, { after: lastEpisode });
    const newEvaluations = addEvaluations(page.evaluations || []);
    addEpisodes(page.items || []);
    if (newEvaluations) scheduleTraceRefresh();
    return page;
  }

  // --- live data: server-sent events, polling as fallback ---------------------------------
  function onFinished(finalRun) {
    if (finalRun) applyRun(finalRun);
    stopLive();
    // Fetch everything once more: the stream may have been cut before the last rows.
    fetchEpisodes()
      .then(() => {
        if (disposed) return;
        loadTrace();
        loadArtifacts();
        view.onFinished();
      })
      .catch(() => {
        /* the server went away: the banner shows it and the view re-renders when it is back */
      });
  }

  function openLive() {
    if (typeof EventSource === "undefined") {
      startPolling();
      return;
    }
    eventSource = new EventSource(endpoints.runEventsUrl(id, { after: lastEpisode }));
    view.onLive(true);
    eventSource.addEventListener("run", (event) => {
      const updated = parse(event.data);
      if (updated) applyRun(updated);
    });
    eventSource.addEventListener("episode", (event) => {
      const row = parse(event.data);
      if (row && addEpisodes([row])) view.onRows();
    });
    eventSource.addEventListener("evaluation", (event) => {
      const row = parse(event.data);
      if (row && addEvaluations([row])) scheduleTraceRefresh();
      view.onRows();
    });
    eventSource.addEventListener("end", (event) => onFinished(parse(event.data)));
    eventSource.onerror = () => {
      // The stream broke (server restarted or went away): poll, which also drives the banner.
      if (disposed) return;
      stopEvents();
      startPolling();
    };
  }

  function parse(text) {
    try {
      return JSON.parse(text);
    } catch {
      return null;
    }
  }

  function stopEvents() {
    if (eventSource) {
      eventSource.close();
      eventSource = null;
    }
  }

  function stopLive() {
    stopEvents();
    poller.cancel();
    view.onLive(false);
  }

  function startPolling() {
    view.onLive(true);
    poller.schedule(POLL_FALLBACK_MS);
  }

  /** One poll: the run and its new rows; back to the stream once the server answers again. */
  async function poll() {
    if (disposed) return null;
    try {
      const [updated] = await Promise.all([endpoints.getRun(id), fetchEpisodes()]);
      if (disposed) return null;
      applyRun(updated);
      view.onRows();
      if (TERMINAL_STATUSES.has(updated.status)) {
        onFinished(null);
        return null;
      }
      if (!eventSource) {
        openLive();
        return null;
      }
    } catch {
      /* the banner shows the outage; keep trying */
    }
    return POLL_FALLBACK_MS;
  }

  function dispose() {
    disposed = true;
    stopLive();
    poller.stop();
    clearTimeout(traceTimer);
  }

  return {
    get run() {
      return run;
    },
    get episodes() {
      return episodes;
    },
    get evaluations() {
      return evaluations;
    },
    get trace() {
      return trace;
    },
    get artifacts() {
      return artifacts;
    },
    load,
    applyRun,
    loadTrace,
    loadArtifacts,
    openLive,
    dispose,
  };
}
