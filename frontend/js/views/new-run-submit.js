// The New run form's requests: the body of a single run (POST /api/runs) or a sweep (POST
// /api/sweeps) from the form's parts, with the client-side errors, and the server's field errors
// placed beside the fields they name.
import { ApiError, endpoints, ServerUnreachable } from "../api.js";
import { h, replaceChildren, toast } from "../dom.js";
import { setFieldError } from "../fields.js";
import { navigate } from "../router.js";
import { parseNumberList } from "../stats.js";

/** parts: {identity, config, hyper}; resolves {body, errors} of one run. */
export function singleBody({ identity, config, hyper }) {
  const algorithm = identity.algorithmSelect.value;
  const body = { algorithm };
  const errors = config.collect(body);
  for (const control of [identity.rho, identity.seed]) {
    const result = control.read();
    if (result.error) errors[control.path] = result.error;
    else if (result.value !== undefined && (!control.isDefault() || control === identity.rho))
      body[control.path] = result.value;
  }
  const hyperparameters = hyper.collect(algorithm);
  Object.assign(errors, hyperparameters.errors);
  if (Object.keys(hyperparameters.values).length) body.hyperparameters = hyperparameters.values;
  const name = identity.nameInput.value.trim();
  if (name) body.name = name;
  const tags = identity.tags();
  if (tags.length) body.tags = tags;
  const priority = identity.priority.read();
  if (priority.value !== undefined && !identity.priority.isDefault())
    body.priority = priority.value;
  return { body, errors };
}

function parsedList(input, key, errors, options) {
  try {
    const values = parseNumberList(input.value, options);
    if (!values.length)
      errors[key] = options ? "give at least one seed" : "give at least one value";
    return values;
  } catch (error) {
    errors[key] = error.message;
    return [];
  }
}

/** parts: {identity, config, hyper}; resolves {body, errors} of a sweep. */
export function sweepBody({ identity, config, hyper }) {
  const errors = {};
  const algorithms = identity.selectedAlgorithms();
  if (!algorithms.length) errors.algorithms = "pick at least one algorithm";
  const rhoValues = parsedList(identity.rhoList.input, "sweep.rho_c", errors);
  const seedValues = parsedList(identity.seedList.input, "sweep.seeds", errors, {
    integers: true,
  });
  const base = {};
  Object.assign(errors, config.collect(base, { skip: ["rho_c", "seed"] }));
  if (base.total_steps === null) delete base.total_steps;
  const hyperparameters = {};
  for (const name of algorithms) {
    const collected = hyper.collect(name);
    Object.assign(errors, collected.errors);
    if (Object.keys(collected.values).length) hyperparameters[name] = collected.values;
  }
  const body = {
    name:
      identity.nameInput.value.trim()
      || `sweep ${new Date().toISOString().slice(0, 16).replace("T", " ")}`,
    algorithms,
    rho_c: rhoValues,
    seeds: seedValues,
    base,
  };
  if (Object.keys(hyperparameters).length) body.hyperparameters = hyperparameters;
  const tags = identity.tags();
  if (tags.length) body.tags = tags;
  return { body, errors };
}

/** The form's data-field names an API error path may mean, most specific first. */
function candidateFields(key, mode, algorithm) {
  const candidates = [key];
  const parts = key.split(".");
  if (mode === "sweep") {
    if (key === "rho_c" || key.startsWith("rho_c.")) candidates.unshift("sweep.rho_c");
    if (key === "seeds" || key.startsWith("seeds.")) candidates.unshift("sweep.seeds");
    if (key.startsWith("algorithms")) candidates.unshift("algorithms");
    if (parts[0] === "base") candidates.unshift(parts.slice(1).join("."));
  } else if (parts[0] === "hyperparameters" && parts.length >= 2) {
    candidates.unshift(`hyperparameters.${algorithm}.${parts.slice(1).join(".")}`);
  }
  if (key.startsWith("tags")) candidates.unshift("tags");
  if (key.startsWith("scenario.initial_state")) candidates.unshift(parts.slice(0, 2).join("."));
  return candidates;
}

/**
 * Errors beside their fields (the first one opened, focused and scrolled to); what names no
 * field goes into `formError` with `fallbackMessage`. where: {form, formError, mode, algorithm,
 * container(key) (a union field's container)}.
 */
export function showErrors(fieldErrors, fallbackMessage, where) {
  const { form, formError } = where;
  const unplaced = [];
  let firstInvalid = null;
  for (const [key, message] of Object.entries(fieldErrors)) {
    let container = null;
    for (const candidate of candidateFields(key, where.mode, where.algorithm)) {
      container =
        where.container(candidate) || form.querySelector(`[data-field="${CSS.escape(candidate)}"]`);
      if (container) break;
    }
    if (container) {
      setFieldError(container, message);
      firstInvalid = firstInvalid || container;
    } else {
      unplaced.push(`${key === "_" ? "" : `${key}: `}${message}`);
    }
  }
  if (unplaced.length || !firstInvalid) {
    formError.hidden = false;
    replaceChildren(
      formError,
      h("strong", {}, "The server rejected the request. "),
      unplaced.length ? unplaced.join("; ") : fallbackMessage,
    );
  }
  if (firstInvalid) {
    const details = firstInvalid.closest("details");
    if (details) details.open = true;
    const input = firstInvalid.querySelector("input, select, textarea");
    if (input) input.focus({ preventScroll: true });
    firstInvalid.scrollIntoView({ block: "center" });
  } else {
    formError.scrollIntoView({ block: "nearest" });
  }
}

/** No error shown anywhere in the form. */
export function clearErrors(form, formError) {
  formError.hidden = true;
  replaceChildren(formError);
  for (const container of form.querySelectorAll("[data-field]")) setFieldError(container, null);
}

/**
 * Check and send the form: a single run (POST /api/runs, then its page) or a sweep (POST
 * /api/sweeps, then the runs table filtered by it). where: {form, formError, submitButton,
 * algorithm, container}.
 */
export async function submitForm(mode, parts, where) {
  const { form, formError, submitButton } = where;
  clearErrors(form, formError);
  const single = mode === "single";
  const { body, errors } = single ? singleBody(parts) : sweepBody(parts);
  const placed = { ...where, mode };
  if (Object.keys(errors).length) {
    showErrors(errors, "Fix the highlighted fields.", placed);
    return;
  }
  submitButton.disabled = true;
  try {
    if (single) {
      const run = await endpoints.createRun(body);
      toast(`Run #${run.id} queued`);
      navigate(`/runs/${run.id}`);
    } else {
      const created = await endpoints.createSweep(body);
      toast(`Sweep #${created.sweep.id}: ${created.runs.length} runs queued`);
      navigate(`/runs?sweep_id=${created.sweep.id}`);
    }
  } catch (error) {
    submitButton.disabled = false;
    if (error instanceof ApiError) {
      const message =
        error.status === 401
          ? "Not authorised: set the API token in Settings (top right)."
          : error.message;
      showErrors(error.status === 422 ? error.fieldErrors : {}, message, placed);
    } else if (error instanceof ServerUnreachable) {
      showErrors({}, "The server is not reachable; nothing was queued.", placed);
    } else {
      throw error;
    }
  }
}
