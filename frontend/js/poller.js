// The one polling loop of the dashboard: a view says what to fetch and, each time, how long to
// wait before the next fetch (or not to fetch again). One timer per poller; a stopped poller
// never fires, so a view that unmounted makes no more requests.

/**
 * createPoller(task): `task()` (may be async) fetches; it returns the delay in ms before the
 * next call, or null to stop until `schedule` is called again. `schedule(ms)` (re)starts the
 * wait, `now()` calls the task at once, `cancel()` drops the pending call, `stop()` ends the
 * poller for good (on unmount).
 */
export function createPoller(task) {
  let timer = null;
  let stopped = false;

  async function run() {
    cancel();
    if (stopped) return;
    let next = null;
    try {
      next = await task();
    } catch (error) {
      console.warn("poll", error); // the task reports its own errors; keep the loop alive
    }
    if (typeof next === "number") schedule(next);
  }

  function schedule(delayMs) {
    cancel();
    if (!stopped) timer = setTimeout(run, delayMs);
  }

  function cancel() {
    clearTimeout(timer);
    timer = null;
  }

  function stop() {
    stopped = true;
    cancel();
  }

  return {
    schedule,
    now: run,
    cancel,
    stop,
    get pending() {
      return timer !== null;
    },
    get stopped() {
      return stopped;
    },
  };
}
