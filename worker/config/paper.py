"""Table I of the paper (Dang, Chen, Chen, Li): the one copy of its printed numbers.

Served by ``GET /api/paper/table1`` (the dashboard shows it next to reproduced cells) and read
by the results report. The evaluation uses P = 50 m; returns are printed as positive costs (-R),
as the paper does. Some cells do not add up (e.g. LSTDQ at rho_c = 0.001): these are the
authors' numbers, not ground truth.

Imports nothing: the API may import this module (tests/test_import_rules.py).
"""

from __future__ import annotations

TABLE_ONE_SOURCE = "Dang, Chen, Chen, Li: Table I (evaluation with P = 50 m; return as cost -R)"
TABLE_ONE_COLUMNS: tuple[str, ...] = ("cost", "A_f", "E_mpc")

# algorithm -> rho_c -> (cost, A_f, E_mpc)
TABLE_ONE: dict[str, dict[float, tuple[float, float, float]]] = {
    "threshold": {0.0: (1.606, 0.118, 1.606), 0.001: (1.618, 0.118, 1.606), 0.01: (1.728, 0.118, 1.606)},
    "lstdq": {0.0: (0.062, 0.902, 0.062), 0.001: (0.157, 0.931, 0.157), 0.01: (0.66, 0.559, 0.66)},
    "sac": {0.0: (0.058, 0.99, 0.058), 0.001: (0.158, 0.98, 0.058), 0.01: (1.015, 0.922, 0.075)},
    "ddqn": {0.0: (0.056, 0.902, 0.056), 0.001: (0.152, 0.951, 0.055), 0.01: (0.627, 0.5, 0.117)},
    "ddqn_lstm_per": {0.0: (0.058, 0.99, 0.058), 0.001: (0.137, 0.794, 0.056), 0.01: (0.431, 0.255, 0.171)},
    "ppo": {0.0: (0.055, 0.99, 0.058), 0.001: (0.119, 0.594, 0.059), 0.01: (0.634, 0.515, 0.114)},
    "ppo_lstm": {0.0: (0.055, 0.99, 0.055), 0.001: (0.112, 0.594, 0.059), 0.01: (0.529, 0.515, 0.069)},
}  # fmt: skip


def table_one_cell(algorithm: str, rho_c: float) -> tuple[float, float, float] | None:
    """(cost, A_f, E_mpc) the paper reports for ``algorithm`` at ``rho_c``, or None."""
    for value, cell in TABLE_ONE.get(algorithm, {}).items():
        if abs(value - rho_c) < 1e-12:
            return cell
    return None
