"""How the report writes differences (worker.report.formatting)."""

from worker.report import formatting, stats


def test_a_tiny_difference_keeps_significant_digits() -> None:
    assert formatting.signed(2.1e-05) == "+2.1e-05"  # never "+0.0000"
    assert formatting.signed(-4.9e-05) == "-4.9e-05"
    assert formatting.signed(0.0) == "0"
    assert formatting.signed(0.00005) == "+0.0001"  # 4 decimals show it
    assert formatting.signed(-0.0253) == "-0.0253"
    assert formatting.signed(float("nan")) == "—"
    d = stats.PairedDifference(1.8e-05, 0.0, 4.9e-05, 3, 50)
    assert formatting.interval_text(d) == "[0, +4.9e-05]"


def test_a_single_value_has_no_spread() -> None:
    assert formatting.mean_std(stats.summarize([0.4321])) == "0.432"
    assert formatting.mean_std(stats.summarize([0.4, 0.6])) == "0.500 ± 0.141"  # n - 1
