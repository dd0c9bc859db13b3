// Table I of the paper (Dang, Chen, Chen, Li), evaluation with P = 50 m, for reference next to
// reproduced cells. Returns are printed as positive costs (-R), as the paper does. Some cells
// do not add up (e.g. LSTDQ at rho_c = 0.001): these are the authors' numbers, not ground truth.

// algorithm -> rho_c -> [cost, A_f, E_mpc]
export const PAPER_TABLE_ONE = {
  threshold: { 0: [1.606, 0.118, 1.606], 0.001: [1.618, 0.118, 1.606], 0.01: [1.728, 0.118, 1.606] },
  lstdq: { 0: [0.062, 0.902, 0.062], 0.001: [0.157, 0.931, 0.157], 0.01: [0.66, 0.559, 0.66] },
  sac: { 0: [0.058, 0.99, 0.058], 0.001: [0.158, 0.98, 0.058], 0.01: [1.015, 0.922, 0.075] },
  ddqn: { 0: [0.056, 0.902, 0.056], 0.001: [0.152, 0.951, 0.055], 0.01: [0.627, 0.5, 0.117] },
  ddqn_lstm_per: { 0: [0.058, 0.99, 0.058], 0.001: [0.137, 0.794, 0.056], 0.01: [0.431, 0.255, 0.171] },
  ppo: { 0: [0.055, 0.99, 0.058], 0.001: [0.119, 0.594, 0.059], 0.01: [0.634, 0.515, 0.114] },
  ppo_lstm: { 0: [0.055, 0.99, 0.055], 0.001: [0.112, 0.594, 0.059], 0.01: [0.529, 0.515, 0.069] },
};

/** {cost, A_f, E_mpc} the paper reports for this cell, or null. */
export function paperCell(algorithm, rhoC) {
  const row = PAPER_TABLE_ONE[algorithm];
  if (!row) return null;
  const key = Object.keys(row).find((k) => Math.abs(Number(k) - rhoC) < 1e-12);
  if (key === undefined) return null;
  const [cost, A_f, E_mpc] = row[key];
  return { cost, A_f, E_mpc };
}
