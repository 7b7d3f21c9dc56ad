"""Hypothesis strategies shared by the graph and gain tests."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from leadfollow.consensus.graph import adjacency_from_edges

__all__ = ["connected_pinned"]


@st.composite
def connected_pinned(draw: st.DrawFn, max_followers: int = 6) -> np.ndarray:
    """Random connected graph on leader + N followers (a random tree plus extra edges)."""
    n = draw(st.integers(1, max_followers))
    edges = {(draw(st.integers(0, i - 1)), i) for i in range(1, n + 1)}
    for i in range(n + 1):
        for j in range(i + 1, n + 1):
            if draw(st.booleans()) and draw(st.booleans()):
                edges.add((i, j))
    return adjacency_from_edges(n + 1, sorted(edges))
