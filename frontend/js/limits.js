// The server's request bounds (GET /api/limits: the sweep cap as configured, seeds, label and
// text lengths), fetched once before the views run so that forms can check them synchronously.
// While the server is unreachable they are unknown ({}): the forms then leave the check to the
// server, which refuses with the same bounds.
import { endpoints } from "./api.js";

async function loadLimits() {
  try {
    return (await endpoints.limits()) || {};
  } catch {
    return {};
  }
}

export const LIMITS = Object.freeze(await loadLimits());
