// The algorithm catalogue's presentation (GET /api/algorithms: display_name, order, family per
// algorithm, declared once beside each algorithm's hyperparameters, plugins included), fetched
// once before the views run so that tables can sort and label synchronously. While the server
// is unreachable the catalogue is empty: names are shown as they are, sorted by name.
import { endpoints } from "./api.js";

async function loadCatalogue() {
  try {
    const catalogue = await endpoints.algorithms();
    return new Map((catalogue?.items || []).map((item) => [item.name, item]));
  } catch {
    return new Map();
  }
}

const CATALOGUE = await loadCatalogue();

/** "DDQN+LSTM+PER" for ddqn_lstm_per; an unknown name as it is. */
export function displayName(name) {
  return CATALOGUE.get(name)?.display_name ?? name;
}

/** Compare two algorithm names by the catalogue's order (plugins after the built-ins), then name. */
export function byAlgorithmOrder(a, b) {
  const rank = (name) => CATALOGUE.get(name)?.order ?? Number.MAX_SAFE_INTEGER;
  return rank(a) - rank(b) || String(a).localeCompare(String(b));
}

/** A method label with its algorithm's display name: "ddqn[k-obs]" -> "DDQN[k-obs]". */
export function displayMethod(label, algorithm) {
  return label.startsWith(algorithm)
    ? `${displayName(algorithm)}${label.slice(algorithm.length)}`
    : label;
}
