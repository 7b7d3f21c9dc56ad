"""Figures of a planner benchmark (a :class:`leadfollow.sim.bench.records.BenchmarkResult`).

* :func:`boxplot_figure`: box plots of the solve time and of the path length per planner (and
  budget), the exact optimum as a line, the success count under each box;
* :func:`best_cost_figure`: OMPL's best cost over time (time-budget mode), median with an
  interquartile band per planner, the exact optimum as a line. A median is drawn only where
  more than half the runs have a solution (the median of costs that are mostly infinite is
  infinite);
* :func:`gap_figure`: the gap to the optimum against the iteration budget (iteration mode),
  median with interquartile error bars, every run as a dot.

OMPL's best cost is the cost of a path that ends within ``goal_tolerance`` of the goal, so it
can dip below the optimum to the goal itself by up to that tolerance; the lengths and gaps of
the other two figures are of our paths, joined exactly to the goal.

Examples
--------
>>> from leadfollow.sim.bench.driver import run_benchmark
>>> res = run_benchmark("paper", runs=2, time_limit=0.2)  # doctest: +SKIP
>>> fig = boxplot_figure(res)  # doctest: +SKIP
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.sim.bench.records import BenchmarkResult
from leadfollow.sim.figures.common import new_figure
from leadfollow.sim.outputs import save_figure
from matplotlib.axes import Axes
from matplotlib.figure import Figure

__all__ = ["best_cost_figure", "boxplot_figure", "gap_figure", "save_bench_figures"]

_OPT_STYLE = {"color": "k", "linestyle": "--", "linewidth": 1.0}


def _colors(names) -> dict[str, str]:
    cycle = [f"C{i}" for i in range(10)]
    return {n: cycle[i % len(cycle)] for i, n in enumerate(dict.fromkeys(names))}


def boxplot_figure(result: BenchmarkResult) -> Figure:
    """Box plots of solve time and path length per planner and budget.

    Examples
    --------
    >>> fig = boxplot_figure(result)  # doctest: +SKIP
    """
    groups = result.groups()
    fig, (ax_t, ax_l) = new_figure(ncols=2, size=(max(3.2, 1.1 * len(groups) + 1.6), 4.0))
    colors = _colors(g[0] for g in groups)
    labels = [
        f"{name}\n{_label(tlim, budget, result)}\n{sum(r.solved for r in recs)}/{len(recs)} solved"
        for name, tlim, budget, recs in groups
    ]
    times: list[list[float | None]] = [
        [r.seconds for r in recs if np.isfinite(r.seconds)] for *_, recs in groups
    ]
    lengths: list[list[float | None]] = [
        [r.length for r in recs if r.solved] for *_, recs in groups
    ]
    for ax, data, ylabel in (
        (ax_t, times, "solve time (s)"),
        (ax_l, lengths, "path length"),
    ):
        pos = np.arange(1, len(groups) + 1)
        keep = [i for i, d in enumerate(data) if len(d)]
        if keep:
            boxes = ax.boxplot(
                [data[i] for i in keep],
                positions=pos[keep],
                widths=0.6,
                patch_artist=True,
                medianprops={"color": "k"},
            )
            for i, patch in zip(keep, boxes["boxes"], strict=True):
                patch.set_facecolor(colors[groups[i][0]])
                patch.set_alpha(0.45)
        ax.set_xticks(pos, labels, fontsize=7)
        ax.set_xlim(0.4, len(groups) + 0.6)
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    if result.optimal_length is not None:
        ax_l.axhline(result.optimal_length, **_OPT_STYLE, label="exact optimum")
        ax_l.legend(fontsize=7, loc="upper right")
    if result.mode == "time":
        ax_t.axhline(result.time_limit, color="0.5", linestyle=":", linewidth=1.0)
    fig.suptitle(f"{result.scenario}: {_title(result)}", fontsize=9)
    return fig


def best_cost_figure(result: BenchmarkResult, points: int = 200) -> Figure | None:
    """OMPL's best cost over time, median and interquartile band per planner (time mode).

    Returns None when no run reported a best cost (iteration mode, or planners without one).

    Examples
    --------
    >>> best_cost_figure(result)  # doctest: +SKIP
    """
    if result.mode != "time":
        return None
    series: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for name, _, _, recs in result.groups():
        curves = [r.best_cost() for r in recs]
        curves = [c for c in curves if len(c[0])]
        if curves:
            series[name] = curves
    if not series:
        return None
    t_end = max(float(t.max()) for curves in series.values() for t, _ in curves)
    grid = np.linspace(0.0, max(t_end, result.time_limit), points)
    fig, ax = new_figure(size=(6.0, 4.0))
    colors = _colors(series)
    finite_hi: list[float] = []
    for name, curves in series.items():
        # Step interpolation: the best cost known at each grid time (inf before the first).
        values = np.full((len(curves), len(grid)), np.inf)
        for k, (t, c) in enumerate(curves):
            idx = np.searchsorted(t, grid, side="right") - 1
            ok = idx >= 0
            values[k, ok] = c[idx[ok]]
        q1, med, q3 = _step_quantiles(values)
        ax.plot(grid, med, color=colors[name], label=f"{name} (median of {len(curves)})")
        ax.fill_between(grid, q1, q3, color=colors[name], alpha=0.2, linewidth=0)
        finite_hi += [float(v) for v in q3[np.isfinite(q3)][:1]]
        finite_hi += [float(v) for v in med[np.isfinite(med)][:1]]
    if result.optimal_length is not None:
        ax.axhline(result.optimal_length, **_OPT_STYLE, label="exact optimum")
        top = max(finite_hi) if finite_hi else result.optimal_length * 1.5
        ax.set_ylim(result.optimal_length * 0.98, max(top * 1.02, result.optimal_length * 1.05))
    ax.set_xlim(0, grid[-1])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("best cost (OMPL, to the goal region)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(
        f"{result.scenario}: best cost over time, interquartile band "
        f"({result.runs_per_budget} runs, {result.time_limit:g} s)",
        fontsize=9,
    )
    return fig


def _step_quantiles(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Column quartiles of a matrix with +inf entries (no solution yet). A quartile that
    involves an infinite cost is infinite and drawn as a gap (NaN)."""
    with np.errstate(invalid="ignore"):
        q = np.quantile(values, [0.25, 0.5, 0.75], axis=0)
    q = np.where(np.isfinite(q), q, np.nan)
    return q[0], q[1], q[2]


def gap_figure(result: BenchmarkResult) -> Figure | None:
    """Gap to the optimum (%) against the iteration budget (iteration mode).

    Returns None in time mode or without an exact optimum.

    Examples
    --------
    >>> gap_figure(result)  # doctest: +SKIP
    """
    if result.mode != "iterations" or result.optimal_length is None:
        return None
    fig, ax = new_figure(size=(6.0, 4.0))
    by_planner: dict[str, list] = {}
    for name, _, budget, recs in result.groups():
        by_planner.setdefault(name, []).append((budget, recs))
    colors = _colors(by_planner)
    for name, entries in by_planner.items():
        _gap_series(ax, name, entries, colors[name])
    budgets = sorted({b for entries in by_planner.values() for b, _ in entries})
    pad = 0.1 * ((budgets[-1] - budgets[0]) or budgets[0])
    ax.set_xticks(budgets)
    ax.set_xlim(budgets[0] - pad, budgets[-1] + pad)
    ax.set_xlabel("iteration budget n")
    ax.set_ylabel("gap to the exact optimum (%)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(
        f"{result.scenario}: gap to the exact optimum ({result.optimal_length:.2f}) against "
        f"iterations\n{result.runs_per_budget} seeds per budget; solved/runs beside each bar, "
        "x: no path",
        fontsize=9,
    )
    return fig


def _gap_series(ax: Axes, name: str, entries: list, color: Any) -> None:
    """One planner's gaps: every run (dots), the median and interquartile range per budget
    (error bars, ``solved/runs`` beside), an ``x`` where no run of a budget found a path."""
    xs, med, lo, hi = [], [], [], []
    for budget, recs in entries:
        gaps = np.array([100 * r.gap for r in recs if r.gap is not None])
        ax.scatter(np.full(len(gaps), budget), gaps, s=10, color=color, alpha=0.35, zorder=2)
        solved = sum(r.solved for r in recs)
        if len(gaps):
            q1, m, q3 = np.percentile(gaps, [25, 50, 75])
            xs.append(budget)
            med.append(m)
            lo.append(m - q1)
            hi.append(q3 - m)
            note, at = f"{solved}/{len(recs)}", (budget, q3)
        else:
            ax.scatter([budget], [0.0], marker="x", color=color, zorder=3)
            note, at = f"0/{len(recs)} solved", (budget, 0)
        ax.annotate(note, at, textcoords="offset points", xytext=(4, 4), fontsize=7, color=color)
    if xs:
        ax.errorbar(
            xs,
            med,
            yerr=[lo, hi],
            color=color,
            marker="o",
            capsize=3,
            label=f"{name}: median, interquartile range",
            zorder=3,
        )


def save_bench_figures(
    result: BenchmarkResult, out: str | os.PathLike[str], dpi: int = 120
) -> dict[str, Path]:
    """Draw every figure that applies and save them as PNGs in ``out`` (atomically).

    Returns
    -------
    dict
        ``{"boxplot": path, "best_cost": path}`` (time mode) or ``{"boxplot": ...,
        "gap": ...}`` (iteration mode).

    Examples
    --------
    >>> save_bench_figures(result, "out/bench")  # doctest: +SKIP
    {'boxplot': PosixPath('out/bench/boxplot.png'), ...}
    """
    out_dir = Path(out)
    files: dict[str, Path] = {}
    for key, fname, draw in (
        ("boxplot", "boxplot.png", boxplot_figure),
        ("best_cost", "best_cost.png", best_cost_figure),
        ("gap", "gap_vs_iterations.png", gap_figure),
    ):
        fig = draw(result)
        if fig is not None:
            save_figure(fig, out_dir / fname, dpi=dpi)
            files[key] = out_dir / fname
    return files


def _label(time_limit: float, budget: int, result: BenchmarkResult) -> str:
    return f"n = {budget}" if budget else f"{time_limit:g} s"


def _title(result: BenchmarkResult) -> str:
    if result.mode == "time":
        return f"{result.runs_per_budget} runs of {result.time_limit:g} s (OMPL Benchmark)"
    budgets = ", ".join(map(str, result.budgets))
    return f"{result.runs_per_budget} seeds at n = {budgets} iterations"
