"""The trade-off figure: mean A_f vs mean E_mpc per method, one panel per rho_c."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from worker.config.grids.planning import TABLE_ONE_PERIODS
from worker.config.sink import (
    MODEL_FINAL,
    SET_TEST,
)
from worker.report.aggregation import ReportData, calibrate, learner_methods, set_episodes
from worker.report.headroom import bound_point, has_oracle
from worker.report.methods import ARM_SAFE, GridMethod


def _figure_points(data: ReportData, rho_c: float) -> list[tuple[GridMethod, float, float]]:
    """(label, mean A_f, mean E_mpc) on the test starts: learners of both arms, periodic k1..k8,
    the threshold setting and the guarded threshold rule chosen on validation starts."""
    rows = set_episodes(data, SET_TEST, rho_c)
    rows = rows[rows["model"] == MODEL_FINAL]
    calibration = calibrate(data, rho_c)
    methods = [*learner_methods(data), *learner_methods(data, ARM_SAFE)]
    methods += [
        label
        for label, m in data.methods.items()
        if m.algorithm == "periodic" and m.setting in {f"k{k}" for k in TABLE_ONE_PERIODS}
    ]
    for chosen in (calibration.threshold, calibration.guarded):
        if chosen is not None and chosen not in methods:  # the two may be the same setting
            methods.append(chosen)
    points = []
    for method in methods:
        subset = rows[rows["method"] == method]
        if len(subset):
            a_f, e_mpc = float(subset["A_f"].mean()), float(subset["E_mpc"].mean())
            points.append((data.methods[method], a_f, e_mpc))
    return points


FIGURE_COLUMNS = 2


def _bounds_on(ax: Any, data: ReportData, rho_c: float) -> None:
    """The oracle and the best calibrated rule of a headroom sweep on one panel."""
    oracle = bound_point(data, rho_c)
    if oracle is not None:
        ax.scatter([oracle[0]], [oracle[1]], marker="X", s=60, c="red", label="oracle (bound)")
    best = calibrate(data, rho_c).best_rule
    rows = set_episodes(data, SET_TEST, rho_c)
    rows = rows[(rows["model"] == MODEL_FINAL) & (rows["method"] == best)]
    if len(rows):
        a_f, e_mpc = float(rows["A_f"].mean()), float(rows["E_mpc"].mean())
        ax.scatter(
            [a_f],
            [e_mpc],
            marker="s",
            s=90,
            facecolors="none",
            edgecolors="green",
            label=f"best rule: {data.methods[str(best)].display}",
        )


def tradeoff_figure(data: ReportData, rhos: Sequence[float], path: Path) -> bool:
    """A_f vs E_mpc per rho_c panel (test starts, final model); False when there is no point.
    With a headroom sweep, each panel also draws the oracle and the best calibrated rule."""
    panels = [(rho_c, _figure_points(data, rho_c)) for rho_c in rhos]
    panels = [(r, p) for r, p in panels if p]
    if not panels:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # a grid of at most FIGURE_COLUMNS panels a row, so that it reads at page width
    columns = min(FIGURE_COLUMNS, len(panels))
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(5.0 * columns, 4.4 * rows), squeeze=False)
    with_bounds = has_oracle(data)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (rho_c, points) in zip(axes.flat, panels, strict=False):
        periodic = sorted((p for p in points if p[0].algorithm == "periodic"), key=lambda p: -p[1])
        if periodic:
            xs, ys = [p[1] for p in periodic], [p[2] for p in periodic]
            ax.plot(xs, ys, "k.-", lw=0.8, label="periodic k1..k8")
            for method, a_f, e_mpc in periodic:
                ax.annotate(method.setting, (a_f, e_mpc), fontsize=6, alpha=0.7)
        for method, a_f, e_mpc in points:
            if method.algorithm == "periodic":
                continue
            safe = method.arm == ARM_SAFE  # its display name says "safe arm"
            marker = "*" if method.algorithm == "threshold" else ("D" if safe else "o")
            ax.scatter([a_f], [e_mpc], marker=marker, s=30 if safe else 36, label=method.display)
        if with_bounds:
            _bounds_on(ax, data, rho_c)
        if all(p[2] > 0 for p in points):
            ax.set_yscale("log")
        ax.set_title(f"rho_c = {rho_c:g}")
        ax.set_xlabel("trigger frequency A_f")
        ax.set_ylabel("MPC cost E_mpc")
        ax.legend(fontsize=6)
    fig.suptitle("Test starts, final models: mean A_f vs mean E_mpc per method")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def figure_section(
    data: ReportData, rhos: Sequence[float], path: Path, link: str, headroom: Sequence[object] = ()
) -> list[str]:
    head = ["## Trade-off: A_f vs E_mpc", ""]
    if not tradeoff_figure(data, rhos, path):
        return [*head, "No runs.", ""]
    return [
        *head,
        "Mean over seeds and test starts per method (learners: final model, circles the paper "
        "arm, diamonds the robust grid's safe arm; every period k1..k8; the threshold setting "
        "and the guarded threshold rule chosen on validation starts); one panel per rho_c, two a row."
        + (
            " With the headroom grid: the oracle (red cross, a bound) and the best calibrated "
            "rule over every family (green square) on each panel."
            if headroom
            else ""
        ),
        "",
        f"![A_f vs E_mpc]({link})",
        "",
    ]
