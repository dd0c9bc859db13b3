// What can be done to a run (cancel, retry, clone, delete), in one place for the runs table and
// the run page: which actions a status allows, the confirmation a delete needs, the request, and
// the toast that reports it. The caller says what happens next (refresh, navigate).
import { ApiError, endpoints } from "./api.js";
import { h, toast } from "./dom.js";
import { ACTIVE_STATUSES } from "./format.js";

export const RUN_ACTIONS = {
  cancel: {
    label: "Cancel",
    title: "Cancel this run",
    allowed: (run) => ACTIVE_STATUSES.has(run.status),
    request: (run) => endpoints.cancelRun(run.id),
    done: (run, updated) =>
      updated?.status === "cancelled"
        ? `Run #${run.id} cancelled`
        : `Run #${run.id}: cancel requested; the worker stops at the next episode`,
  },
  retry: {
    label: "Retry",
    title: "Queue this run again as a new attempt",
    allowed: (run) => run.status === "failed" || run.status === "cancelled",
    request: (run) => endpoints.retryRun(run.id),
    done: (run) => `Run #${run.id} queued again`,
  },
  clone: {
    label: "Clone",
    title: "Queue a copy with the same config",
    allowed: () => true,
    request: (run) => endpoints.cloneRun(run.id),
    done: (run, copy) => `Run #${run.id} cloned as run #${copy.id}`,
  },
  delete: {
    label: "Delete",
    title: "Delete this run and its data",
    danger: true,
    allowed: (run) => run.status !== "running",
    confirm: (run) => `Delete run #${run.id} and all its data?`,
    request: (run) => endpoints.deleteRun(run.id),
    done: (run) => `Run #${run.id} deleted`,
  },
};

/** The actions `run`'s status allows, in the order the buttons show them. */
export function allowedRunActions(run) {
  return Object.keys(RUN_ACTIONS).filter((kind) => RUN_ACTIONS[kind].allowed(run));
}

/**
 * Confirm (delete), send, toast. Resolves with {done: true, result} (the API's answer: the
 * updated run, the copy), or {done: false} when the user declined or the request failed (the
 * failure is toasted).
 */
export async function performRunAction(kind, run) {
  const action = RUN_ACTIONS[kind];
  if (action.confirm && !window.confirm(action.confirm(run))) return { done: false };
  try {
    const result = await action.request(run);
    toast(action.done(run, result));
    return { done: true, result };
  } catch (error) {
    toast(error instanceof ApiError ? error.message : "Cannot reach the server", { error: true });
    return { done: false };
  }
}

/**
 * The button of one action. `onSettled({done, result})` runs after the click was dealt with
 * (`done` false: declined or failed); `small` for table rows; `id` for the run page's buttons.
 */
export function runActionButton(kind, run, { onSettled, small = false, id } = {}) {
  const action = RUN_ACTIONS[kind];
  return h(
    "button",
    {
      class: `btn${small ? " btn-small" : ""}${action.danger ? " btn-danger" : ""}`,
      type: "button",
      id,
      title: action.title,
      "data-action": kind,
      onclick: async () => {
        const outcome = await performRunAction(kind, run);
        if (onSettled) onSettled(outcome);
      },
    },
    action.label,
  );
}
