"""Greedy exact shortcutting: from each kept vertex, jump to the farthest later vertex that
the straight segment reaches freely (exact test).

Every jump replaces a sub-polyline by a straight segment between its ends, so by the triangle
inequality the path never gets longer, and every new segment is checked with
:meth:`~leadfollow.planner.geometry.Workspace.segments_free` (no sampling), so it stays free.
It runs after OMPL's ``PathSimplifier``, whose densify-and-smooth rounds leave thousands of
vertices along the arcs; this keeps the few that matter.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1])
>>> shortcut(ws, [[1, 1], [2, 1], [3, 1], [9, 1], [9, 9]]).tolist()
[[1.0, 1.0], [9.0, 1.0], [9.0, 9.0]]
"""

from __future__ import annotations

import numpy as np
from leadfollow.planner.geometry import Workspace
from numpy.typing import ArrayLike, NDArray

__all__ = ["shortcut"]


def shortcut(workspace: Workspace, waypoints: ArrayLike) -> NDArray[np.float64]:
    """The greedy farthest-visible shortcut of a free polyline (see the module docstring).

    Parameters
    ----------
    workspace : Workspace
    waypoints : array_like, shape (k, d)
        A free path.

    Returns
    -------
    ndarray, shape (k', d)
        A sub-sequence of ``waypoints`` with the same ends, no longer and free.
    """
    pts = np.asarray(waypoints, dtype=float)
    if len(pts) < 3:
        return pts.copy()
    keep = [0]
    i, last = 0, len(pts) - 1
    while i < last:
        later = np.arange(i + 1, last + 1)
        free = workspace.segments_free(
            np.broadcast_to(pts[i], (len(later), pts.shape[1])), pts[later]
        )
        free[0] = True  # the path's own segment (free by assumption)
        i = int(later[np.flatnonzero(free)[-1]])
        keep.append(i)
    return pts[keep]
