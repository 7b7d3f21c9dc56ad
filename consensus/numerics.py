"""Numerical settings shared by the NumPy laws, the neighbour search and the compiled kernels.

This module imports nothing from the package, so every other module can use it. It holds the
distance clamp of the repulsion laws, the thresholds at which the closed loop changes method
(KD-tree for many obstacles, compiled kernels for many agents) and the KD-tree options.

Examples
--------
>>> import numpy as np
>>> MIN_DISTANCE_FRACTION * 2.0  # the clamp for a cut-off d_b = 2
0.002
>>> build_tree(np.zeros((3, 2))).n
3
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "COMPILED_MIN_AGENTS",
    "LEADER_INFO",
    "LEAFSIZE",
    "MIN_DISTANCE_FRACTION",
    "MODELS",
    "SAFETY",
    "SAFETY_UPDATE",
    "TREE_OBSTACLES",
    "Backend",
    "Measure",
    "build_tree",
]

#: What the followers know of the leader (``ProtocolParams.leader_info``): ``"direct"`` (the
#: paper), ``"observer"`` (a leader-velocity observer) or ``"relay"`` (a multi-hop relay); the
#: compiled kernels' codes are the indices. Re-exported by ``leadfollow.consensus.params``.
LEADER_INFO = ("direct", "observer", "relay")

#: The safety modes (``ProtocolParams.safety``): the paper's potential fields, the CBF filter
#: in their place, or the potential fields then the filter (``leadfollow.consensus.cbf``).
SAFETY = ("apf", "cbf", "apf+cbf")

#: When the CBF filter is evaluated (``ProtocolParams.cbf_update``): at every stage of the
#: integrator (``"stage"``, the filter as a continuous-time law) or once per step, its output
#: held over the step (``"step"``, a zero-order hold: ``leadfollow.consensus.cbf``, Guarantees).
SAFETY_UPDATE = ("stage", "step")

#: The followers' body models (``ProtocolParams.model``): ``"single"`` (the paper's points,
#: ``dx/dt = u``) or ``"unicycle"`` (differential drive through the look-ahead point,
#: ``leadfollow.consensus.unicycle``).
MODELS = ("single", "unicycle")

#: Default clamp of repulsion distances, as a fraction of the cut-off (d_b or d_c).
MIN_DISTANCE_FRACTION = 1e-3

#: Above this many obstacles, obstacle repulsion uses a KD-tree instead of an (N, M) broadcast.
TREE_OBSTACLES = 32

#: From this many agents on, ``backend="auto"`` uses the compiled kernels of
#: ``leadfollow.consensus.kernels`` (numba). They are faster per call at every size (an RK4 step
#: with a Verlet list, ``benchmarks/sim_scaling.py``: 0.34 vs 1.3 ms for 4 followers, 0.6 vs 2.0 ms
#: for 1000, 3.4 vs 12 ms for 10 000), but the first use in a process costs about 0.5 s of CPU
#: with a warm cache (importing numba, loading the machine code), and with a cold one about
#: 2 s more per dimension (cell list) and per (dimension, controller order) (closed loop),
#: which small groups - the paper run, the test suite's many short runs - need not pay.
COMPILED_MIN_AGENTS = 500

#: Leaf size of the KD-trees built by :func:`build_tree` (measured fastest for build +
#: query_pairs at 10^4 points).
LEAFSIZE = 16

#: Which implementation computes the closed loop: vectorised NumPy, the compiled kernels, or
#: the compiled ones from :data:`COMPILED_MIN_AGENTS` agents on.
Backend = Literal["auto", "numpy", "numba"]

#: Obstacle distance: from the obstacle's surface (default) or, the paper's literal reading,
#: from its centre.
Measure = Literal["surface", "center"]


def build_tree(points: NDArray[np.float64]) -> cKDTree:
    """The KD-tree used for radius queries, with the fastest measured build options.

    ``balanced_tree=False`` (sliding midpoint), ``compact_nodes=False`` and ``leafsize=16`` build
    about 2.5x faster than the defaults for 10^4 spread-out points (1.0 vs 2.7 ms here) and
    ``query_pairs`` is as fast (3.4 vs 3.6 ms for 30 000 pairs).

    Examples
    --------
    >>> build_tree(np.zeros((3, 2))).n
    3
    """
    return cKDTree(points, leafsize=LEAFSIZE, balanced_tree=False, compact_nodes=False)
