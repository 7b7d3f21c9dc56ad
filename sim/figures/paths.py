"""The paper's Fig. 1: the leader's RRT* path after several iteration budgets, side by side,
with the tree and the exact optimum, and (2-D) a last panel with the ``exact`` planner's path:
the tangent-graph optimum sampled into waypoints, what the leader drives with
``planner.algorithm = "exact"``.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> fig = paths_figure(load_scenario("paper"), budgets=(300, 600))  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from leadfollow.planner.exact_path import EXACT_PLANNER
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.sim.figures.common import as_xy, draw_workspace, new_figure
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.scenario import Scenario
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from numpy.typing import NDArray

__all__ = ["PathsFigure", "draw_plan", "paths_figure"]


def _draw(ax: Axes, scenario: Scenario) -> None:
    """The obstacles, and (dotted) the radii grown by ``planner.clearance`` that the planner
    and the exact optimum avoid."""
    draw_workspace(ax, scenario.workspace)
    margin = scenario.planner.clearance
    if margin:
        ws = scenario.workspace
        for c, r in zip(ws.centers, ws.radii, strict=True):
            ax.add_patch(Circle((c[0], c[1]), r + margin, fill=False, ls=":", color="0.35"))


@dataclass(frozen=True, eq=False)
class PathsFigure:
    """The figure and the plans drawn in it (one per budget, and the exact planner's in 2-D)."""

    figure: Figure
    results: tuple[PlanResult, ...]
    optimal_length: float | None
    exact: PlanResult | None = None


def paths_figure(
    scenario: Scenario,
    budgets: Sequence[int] = (1000, 2000, 3000, 5000),
    *,
    seed: int | None = None,
    simplify: bool = False,
) -> PathsFigure:
    """Plan with each iteration budget (same seed) and draw the panels of Fig. 1, then (2-D)
    the ``exact`` planner's path in a last panel. A scenario whose algorithm is ``exact`` gets
    RRT* in the budget panels."""
    algorithm = "rrtstar" if scenario.planner.algorithm == EXACT_PLANNER else None
    results = tuple(
        plan_scenario(
            scenario,
            iterations=n,
            seed=seed,
            simplify=simplify,
            record_tree=True,
            algorithm=algorithm,
        )
        for n in budgets
    )
    exact = plan_scenario(scenario, algorithm=EXACT_PLANNER) if scenario.dim == 2 else None
    # the plans carry their optimum (None: unreachable, 3-D, or above the optimum's caps)
    opt = next((r for r in (*results, exact) if r is not None and r.optimal_exact), None)
    opt_pts = opt.optimal_path if opt is not None else None
    opt_len = opt.optimal_length if opt is not None else None
    fig, axes = new_figure(ncols=len(budgets) + (exact is not None), size=(4.0, 4.2))
    axes = np.atleast_1d(axes)
    for i, (ax, res) in enumerate(zip(axes, results, strict=False)):
        _budget_panel(ax, scenario, res, _LETTERS[i % len(_LETTERS)], opt_pts, opt_len)
    if exact is not None:
        _exact_panel(axes[len(results)], scenario, exact, _LETTERS[len(results) % len(_LETTERS)])
    fig.suptitle(
        f"Leader path, {scenario.name}: {results[0].planner}, "
        f"range {scenario.planner.range:g}, seed {results[0].seed}"
        + (", and the exact planner" if exact is not None else "")
    )
    return PathsFigure(figure=fig, results=results, optimal_length=opt_len, exact=exact)


_LETTERS = "abcdefghij"


def _budget_panel(
    ax: Axes,
    scenario: Scenario,
    res: PlanResult,
    letter: str,
    opt_pts: NDArray[np.float64] | None,
    opt_len: float | None,
) -> None:
    """One budget's panel: the tree, the exact optimum (dashed) and the planner's path."""
    _draw(ax, scenario)
    if len(res.tree):
        ax.add_collection(
            LineCollection(list(res.tree[:, :, :2]), colors="0.75", linewidths=0.4, zorder=2)
        )
    if opt_pts is not None:
        ax.plot(*as_xy(opt_pts), "k--", lw=1.2, zorder=3, label=f"exact optimum {opt_len:.2f}")
    ax.plot(
        *as_xy(res.waypoints),
        "-",
        color="tab:red",
        lw=2,
        zorder=4,
        label=f"{_label(res.planner)} {res.length:.2f}"
        + (f" (+{100 * res.gap:.1f} %)" if res.gap is not None else ""),
    )
    _ends(ax, scenario)
    runs = f", {len(res.restarts)} restarts" if res.restarts else ""
    ax.set_title(f"({letter}) {res.iterations} iterations{runs}")
    ax.legend(loc="lower right", fontsize=7)


def _exact_panel(ax: Axes, scenario: Scenario, exact: PlanResult, letter: str) -> None:
    """The last panel (2-D): the ``exact`` planner's waypoints."""
    _draw(ax, scenario)
    ax.plot(
        *as_xy(exact.waypoints),
        ".-",
        color="tab:green",
        lw=1.5,
        ms=3,
        zorder=4,
        label=f"exact {exact.length:.2f} (+{100 * (exact.gap or 0.0):.3f} %)",
    )
    _ends(ax, scenario)
    ax.set_title(f"({letter}) exact: {len(exact.waypoints)} waypoints")
    ax.legend(loc="lower right", fontsize=7)


def _label(planner: str) -> str:
    return {"rrtstar": "RRT*"}.get(planner, planner)


def _ends(ax: Axes, scenario: Scenario) -> None:
    ax.plot(
        *as_xy(np.array([scenario.leader.start, scenario.leader.goal])),
        "o",
        color="tab:blue",
        ms=5,
        zorder=5,
    )


def draw_plan(scenario: Scenario, result: PlanResult) -> Figure:
    """One panel: the obstacles, the planner's tree (if recorded), its path and the optimum."""
    fig, ax = new_figure(size=(5.5, 5.5))
    _draw(ax, scenario)
    if len(result.tree):
        ax.add_collection(LineCollection(list(result.tree[:, :, :2]), colors="0.8", linewidths=0.4))
    opt = result.optimal_path  # the plan's own optimum (None: see optimum_note)
    if scenario.dim == 2 and opt is not None and result.optimal_length is not None:
        ax.plot(*as_xy(opt), "k--", lw=1.2, label=f"exact optimum {result.optimal_length:.2f}")
    ax.plot(
        *as_xy(result.waypoints),
        "-",
        color="tab:red",
        lw=2,
        label=f"{result.planner} {result.length:.2f}",
    )
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(f"{scenario.name}: {result.iterations} iterations, seed {result.seed}")
    return fig
