"""Shared drawing helpers: a new figure, the workspace with its obstacles.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> fig, ax = new_figure()
>>> draw_workspace(ax, Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1]))
"""

from __future__ import annotations

from typing import Any

import numpy as np
from leadfollow.planner.geometry import Workspace
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

__all__ = ["draw_workspace", "new_figure"]


def new_figure(
    ncols: int = 1, nrows: int = 1, size: tuple[float, float] = (5.0, 5.0), **kwargs: Any
) -> tuple[Figure, Any]:
    """A Figure with ``nrows x ncols`` axes (each ``size`` inches), constrained layout."""
    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=True, **kwargs)
    return fig, axes


def draw_workspace(ax: Axes, ws: Workspace, *, color: str = "0.55") -> None:
    """Box limits, equal aspect, and the obstacles (the x-y projection of spheres in 3-D)."""
    for c, r in zip(ws.centers, ws.radii, strict=True):
        ax.add_patch(
            Circle((c[0], c[1]), r, facecolor=color, edgecolor="0.25", alpha=0.8, zorder=1)
        )
    ax.set_xlim(ws.lower[0], ws.upper[0])
    ax.set_ylim(ws.lower[1], ws.upper[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if ws.dim == 3:
        ax.set_title("x-y projection", fontsize=8, loc="right")


def as_xy(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First two coordinates of ``(..., d)`` points."""
    p = np.asarray(points)
    return p[..., 0], p[..., 1]
