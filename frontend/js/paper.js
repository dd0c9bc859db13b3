// Table I of the paper (Dang, Chen, Chen, Li), for reference next to reproduced cells: served by
// GET /api/paper/table1 (the one copy is worker/config/paper.py). Costs are the paper's -R.
import { endpoints } from "./api.js";

const RHO_TOLERANCE = 1e-12;

async function loadTable() {
  try {
    const table = await endpoints.paperTableOne();
    return Array.isArray(table?.cells) ? table.cells : [];
  } catch {
    return []; // no reference values while the server is unreachable
  }
}

// Fetched once, before the importing views run, so that paperCell stays synchronous.
const CELLS = await loadTable();

/** {cost, A_f, E_mpc} the paper reports for this cell, or null. */
export function paperCell(algorithm, rhoC) {
  const cell = CELLS.find(
    (c) => c.algorithm === algorithm && Math.abs(c.rho_c - rhoC) < RHO_TOLERANCE,
  );
  return cell ? { cost: cell.cost, A_f: cell.A_f, E_mpc: cell.E_mpc } : null;
}
