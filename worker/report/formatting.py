"""How numbers and intervals are written in the report."""

from __future__ import annotations

import math
from pathlib import Path

from worker.report.aggregation import Comparison, PolicyStats
from worker.report.stats import PairedDifference, Spread


def num(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "—"


def mean_std(spread: Spread, digits: int = 3) -> str:
    if spread.n > 1:
        return f"{num(spread.mean, digits)} ± {num(spread.std, digits)}"
    return num(spread.mean, digits)


def median_iqr(spread: Spread) -> str:
    return f"{num(spread.median)} [{num(spread.q25)}, {num(spread.q75)}]"


def outcome_text(stats: PolicyStats) -> str:
    ok, off_path, left_band = stats.outcomes
    return f"{ok}/{off_path}/{left_band} of {stats.episodes}"


SIGNED_DECIMALS = 4


def signed(value: float) -> str:
    """A difference with its sign: 4 decimals, or 2 significant digits where 4 decimals would
    print a nonzero value as 0 ("+2.1e-05", never "+0.0000"); exactly 0 is "0"."""
    if not math.isfinite(value):
        return "—"
    if value == 0.0:
        return "0"
    if value != 0.0 and abs(value) < 0.5 * 10.0**-SIGNED_DECIMALS:
        return f"{value:+.2g}"
    return f"{value:+.{SIGNED_DECIMALS}f}"


def interval_text(difference: PairedDifference) -> str:
    return f"[{signed(difference.low)}, {signed(difference.high)}]"


def _or_no_runs(lines: list[str]) -> list[str]:
    return lines if lines else ["No runs.", ""]


def claim(comparison: Comparison) -> str:
    """One claim, stated only where the interval excludes 0."""
    d = comparison.difference
    what = f"mean paired difference {signed(d.mean)}, 95% interval {interval_text(d)}"
    where = f"at rho_c={comparison.rho_c:g}"
    if d.high < 0.0:
        return f"{comparison.learner} is cheaper than {comparison.baseline} {where} ({what})."
    if d.low > 0.0:
        return f"{comparison.learner} costs more than {comparison.baseline} {where} ({what})."
    return (
        f"{comparison.learner} vs {comparison.baseline} {where}: no difference shown "
        f"(interval {interval_text(d)} contains 0)."
    )


def counted(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def minutes_text(seconds: float) -> str:
    return f"{seconds / 60:.1f}"


def relative(path: Path, output: Path) -> str:
    try:
        return str(path.resolve().relative_to(output.resolve().parent))
    except ValueError:
        return str(path)
