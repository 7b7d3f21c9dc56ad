"""Leader path planning with OMPL (2.x nanobind bindings).

A bounded ``RealVectorStateSpace(d)`` with

* a state validity checker over the obstacles (box test plus strict "outside every circle or
  sphere"), with ``clearance()`` returning the distance to the nearest surface;
* an **exact** motion validator: a segment is valid iff its distance to every obstacle centre
  exceeds that obstacle's radius (closest point on the segment, no resolution sampling that
  could cut a corner). The box is convex, so a segment between two states in it stays in it.

Both loop over the obstacles in plain Python floats (cheaper than a NumPy call for a few
obstacles). Above :data:`~leadfollow.planner.geometry.GRID_MIN_OBSTACLES` obstacles they test
only the obstacles listed in the grid cells the state or segment meets
(:class:`~leadfollow.planner.geometry.ScalarIndex`, built once per workspace): the same
arithmetic over a superset of the obstacles that can matter, so the same answers.

The returned path starts at the start and ends exactly at the goal. OMPL's RRT* optimises the
cost to the goal *region* (``goal_tolerance``), so the segment that joins its solution to the
exact goal is a cost the optimiser never saw (a kink of up to ``goal_tolerance``). :func:`plan`
therefore optimises the approach itself, over everything the planner built: with the planner's
graph (tree or roadmap, ``getPlannerData``) it takes the vertex ``v`` minimising
cost-to-come(v) + |v - goal| among those whose straight segment to the goal is free (exact
check), and follows the graph's shortest path to it. The planner's own solution and every
vertex of it are candidates, so this is never longer than the plain join. Where the graph is
not available (BIT*, see the registry) the solution's earliest vertex with a free segment to
the goal is joined instead, which by the triangle inequality is never longer either.

Determinism
    OMPL draws every planner's and sampler's seed from one process-wide seed generator, which
    ``ompl.util.RNG.setSeed`` can only set "before first use" (it logs an error afterwards).
    The generator *is* reseeded even after first use, so :func:`plan` reseeds it immediately
    before it builds the space, the planner and their samplers; every random stream of that
    plan then derives from ``config.seed`` alone, however many plans ran before in the process.
    The test suite checks this with interleaved plans. The expected error line is muted.

Seeds
    ``ompl.util.RNG.setSeed`` takes an unsigned 64-bit seed and treats 0 as "pick a random
    seed", so it accepts ``1 .. 2**64 - 1``. Seed ``s`` is passed as ``s + 1``: an injective map
    of ``planner.seed`` in ``[0, SEED_MAX]``, ``SEED_MAX = 2**64 - 2``, onto that range (seeds
    below ``2**32 - 1`` keep the paths they always had). Larger or negative seeds are refused
    with one line naming ``planner.seed``, never reduced modulo something (which would alias).

Output
    OMPL logs at ``LOG_NONE`` unless :func:`set_log_level` raises it (``--verbose``). The
    bindings' Python subclasses (our checker and validator) are owned by C++ shared pointers;
    nanobind reports them as "leaked" at interpreter exit when the ``SpaceInformation`` that
    holds them is still alive in a reference cycle. :func:`plan` owns every OMPL object in a
    local scope and releases the checker/validator references before returning, so nothing
    leaks and nothing is printed at exit.

Examples
--------
>>> from leadfollow.planner.geometry import Workspace
>>> ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[2])
>>> res = plan(PlanningProblem(ws, (1, 1), (9, 9)), PlannerConfig(iterations=500, seed=3))
>>> res.waypoints[0].tolist(), res.waypoints[-1].tolist()
([1.0, 1.0], [9.0, 9.0])
>>> ws.path_free(res.waypoints)
True
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.geometry import Workspace, point_meets, segment_meets
from leadfollow.planner.registry import planner_info
from leadfollow.planner.shortcut import shortcut
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "SEED_MAX",
    "Optimum",
    "PlanResult",
    "PlannerConfig",
    "PlanningProblem",
    "build_planner",
    "build_space_information",
    "configure_planner",
    "join_goal",
    "join_to_goal",
    "log_level",
    "optimum",
    "path_states",
    "plan",
    "planner_graph",
    "polyline_length",
    "resample",
    "reseed",
    "set_log_level",
    "simplify_path",
    "termination_condition",
]

#: Largest planner seed: OMPL takes nonzero 64-bit seeds and :func:`plan` passes ``seed + 1``.
SEED_MAX = 2**64 - 2

_LOG_LEVEL_NAMES = ("none", "error", "warn", "info", "debug")
_user_log_level = "none"


def set_log_level(level: str) -> None:
    """Set OMPL's console log level: ``none`` (default), ``error``, ``warn``, ``info``, ``debug``.

    Examples
    --------
    >>> set_log_level("none")
    """
    global _user_log_level
    if level not in _LOG_LEVEL_NAMES:
        raise PlannerInputError("log level", level, "one of " + ", ".join(_LOG_LEVEL_NAMES))
    _user_log_level = level
    _apply_log_level(level)


def log_level() -> str:
    """OMPL's console log level as last set by :func:`set_log_level` (``"none"`` by default).

    A worker process (:mod:`leadfollow.planner.benchmark.worker`) is given this level so it logs
    like the caller.

    Examples
    --------
    >>> log_level()
    'none'
    """
    return _user_log_level


def _apply_log_level(level: str) -> None:
    from ompl import util as ou

    ou.setLogLevel(
        {
            "none": ou.LogLevel.LOG_NONE,
            "error": ou.LogLevel.LOG_ERROR,
            "warn": ou.LogLevel.LOG_WARN,
            "info": ou.LogLevel.LOG_INFO,
            "debug": ou.LogLevel.LOG_DEBUG,
        }[level]
    )


def reseed(seed: int) -> None:
    """Reseed OMPL's process-wide seed generator (see "Determinism" above).

    Every planner and sampler built after the call draws its random streams from ``seed``
    alone. OMPL ignores seed 0 ("choose a random seed"), so ``seed`` in ``[0, SEED_MAX]``
    maps one-to-one to OMPL's ``seed + 1`` (others raise). OMPL's "already started" error line
    is muted and the log level of :func:`set_log_level` restored.

    Parameters
    ----------
    seed : int
        A seed in ``[0, SEED_MAX]``.

    Raises
    ------
    PlannerInputError
        ``seed`` outside that range.

    Examples
    --------
    >>> reseed(3)
    """
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    # OMPL ignores seed 0 ("choose a random seed"): seeds 0 .. SEED_MAX map one-to-one onto
    # OMPL's 1 .. 2**64 - 1 (PlannerConfig refuses the others).
    if not 0 <= int(seed) <= SEED_MAX:
        raise PlannerInputError("planner.seed", seed, f"an integer in [0, {SEED_MAX}]")
    ou.RNG.setSeed(int(seed) + 1)
    _apply_log_level(_user_log_level)


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """Where to plan: a workspace, a start and a goal.

    ``shortest`` is the exact shortest path of this problem when a caller has already solved it
    (:func:`leadfollow.planner.optimal.shortest_path`, e.g. the admission's reachability test):
    :func:`optimum` and the ``exact`` planner then reuse it instead of solving it again.

    Raises
    ------
    PlannerInputError
        When the start or goal is outside the box or inside an obstacle.
    """

    workspace: Workspace
    start: tuple[float, ...]
    goal: tuple[float, ...]
    shortest: Any = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("start", "goal"):
            p = tuple(float(v) for v in getattr(self, name))
            if len(p) != self.workspace.dim or not all(map(math.isfinite, p)):
                raise PlannerInputError(
                    f"leader.{name}", list(p), f"{self.workspace.dim} finite coordinates"
                )
            if not self.workspace.point_free(p)[0]:
                raise PlannerInputError(
                    f"leader.{name}", list(p), "a point in the bounds and outside every obstacle"
                )
            object.__setattr__(self, name, p)


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings.

    Attributes
    ----------
    algorithm : str
        A name from :mod:`leadfollow.planner.registry`.
    range : float
        Steering step (the paper's epsilon); ignored by planners without one.
    iterations : int
        Iteration budget (0: time limit only). See :mod:`leadfollow.planner.registry` for what
        counts.
    time_limit : float
        Wall-clock limit in seconds (0: none).
    seed : int
        Seed of every random stream of the plan, in ``[0, SEED_MAX]`` (``2**64 - 2``; OMPL's
        seeds are unsigned 64-bit and nonzero, see the module notes).
    goal_tolerance : float
        Radius of OMPL's goal region; the path is then joined exactly to the goal.
    simplify : bool
        Run OMPL's ``PathSimplifier.simplifyMax`` and re-validate the result exactly.
    neighbors : str
        RRT* rewiring: ``knearest`` (OMPL's default, k = rewire_factor * e * (1 + 1/d) * log n)
        or ``radius`` (r = rewire_factor * r_rrt * (log n / n)^(1/d), capped at ``range``).
    rewire_factor : float
        OMPL's rewire factor.
    goal_bias : float
        Probability of sampling the goal (OMPL's default 0.05).
    record_tree : bool
        Keep the planner's tree/roadmap edges in the result (for figures).
    """

    algorithm: str = "rrtstar"
    range: float = 1.0
    iterations: int = 5000
    time_limit: float = 0.0
    seed: int = 1
    goal_tolerance: float = 0.5
    simplify: bool = False
    neighbors: str = "knearest"
    rewire_factor: float = 1.1
    goal_bias: float = 0.05
    record_tree: bool = False

    def __post_init__(self) -> None:
        info = planner_info(self.algorithm)
        checks = (
            ("planner.range", self.range, self.range > 0, "a positive number"),
            (
                "planner.iterations",
                self.iterations,
                isinstance(self.iterations, int) and self.iterations >= 0,
                "an integer >= 0",
            ),
            ("planner.time_limit", self.time_limit, self.time_limit >= 0, "a number >= 0"),
            (
                "planner.seed",
                self.seed,
                isinstance(self.seed, int)
                and not isinstance(self.seed, bool)
                and 0 <= self.seed <= SEED_MAX,
                f"an integer in [0, {SEED_MAX}] (OMPL seeds are 64-bit)",
            ),
            (
                "planner.goal_tolerance",
                self.goal_tolerance,
                self.goal_tolerance > 0,
                "a positive number",
            ),
            (
                "planner.neighbors",
                self.neighbors,
                self.neighbors in ("knearest", "radius"),
                "'knearest' or 'radius'",
            ),
            (
                "planner.rewire_factor",
                self.rewire_factor,
                self.rewire_factor > 0,
                "a positive number",
            ),
            ("planner.goal_bias", self.goal_bias, 0 <= self.goal_bias <= 1, "a number in [0, 1]"),
        )
        for name, value, ok, expected in checks:
            if not ok or (isinstance(value, float) and not math.isfinite(value)):
                raise PlannerInputError(name, value, expected)
        if self.iterations == 0 and self.time_limit == 0:
            raise PlannerInputError(
                "planner.iterations", 0, "a positive budget, or a time limit > 0"
            )
        if info.budget == "samples" and self.iterations == 0:
            raise PlannerInputError(
                "planner.iterations", 0, f"a sample count > 0 ({info.name} draws a fixed number)"
            )


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Outcome of :func:`plan`.

    Attributes
    ----------
    planner : str
    seed : int
    iterations : int
        Iterations (or milestones, samples, checks; see the registry) actually run.
    seconds : float
        The planner's own solve time (``solve()`` only, not set-up or simplification).
    waypoints : ndarray, shape (k, d)
        From the start to exactly the goal; collision-free (checked exactly); at most
        ``range`` apart (``resample``: long segments, such as the goal join or a
        simplified path's, are split so the leader is never sent a distant waypoint).
    length : float
        Euclidean length of ``waypoints``.
    raw_length : float
        Length before simplification (equal to ``length`` without it).
    simplified : bool
        Whether the simplified path was kept (it is dropped if it failed re-validation).
    n_vertices : int or None
        Size of the planner's tree or roadmap; None for planners whose ``getPlannerData`` is
        not safe in the bindings (BIT*, see :mod:`leadfollow.planner.registry`).
    tree : ndarray, shape (e, 2, d)
        Tree edges when ``record_tree`` was set (and the planner data is available), else
        empty.
    clearance : float
        Minimum distance from the path to an obstacle surface.
    optimal_length : float or None
        Shortest length, see :mod:`leadfollow.planner.optimal`: exact in 2-D; in 3-D the
        straight-line distance, a lower bound (exact only when the straight line is free).
        None where not computed.
    gap : float or None
        ``(length - optimal_length) / optimal_length``; an upper bound on the true gap when
        ``optimal_exact`` is False.
    optimal_exact : bool or None
        Whether ``optimal_length`` is the exact optimum (False: a lower bound).
    restarts : tuple of PlanResult
        With ``planner.restarts = R > 1`` (``leadfollow.planner.restarts``): each restart's
        own result; empty for a single run.
    hybrid_length : float or None
        With restarts: the length of the hybridized path before its simplification.
    failed_seeds : tuple of int
        With restarts: the seeds of the restarts that found no path (left out of the hybrid).
    optimum_note : str or None
        Why ``optimal_length`` is None (3-D, no path in the exact graph, or the problem is
        above the documented size caps of :mod:`leadfollow.planner.optimal`); None when it is
        set.
    optimal_path : ndarray, shape (K, d), or None
        The optimum's polyline (``waypoints`` of :class:`leadfollow.planner.optimal.OptimalPath`: in
        3-D the straight line of the lower bound), kept so nothing downstream recomputes it;
        None where ``optimal_length`` is None.

    Examples
    --------
    >>> from leadfollow.planner.geometry import Workspace
    >>> ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[2])
    >>> res = plan(PlanningProblem(ws, (1, 1), (9, 9)), PlannerConfig(iterations=500, seed=3))
    >>> res.planner, res.iterations, res.length >= res.optimal_length, res.gap >= 0
    ('rrtstar', 500, True, True)
    """

    planner: str
    seed: int
    iterations: int
    seconds: float
    waypoints: NDArray[np.float64]
    length: float
    raw_length: float
    simplified: bool
    n_vertices: int | None
    tree: NDArray[np.float64] = field(repr=False)
    clearance: float
    optimal_length: float | None = None
    gap: float | None = None
    optimal_exact: bool | None = None
    restarts: tuple[PlanResult, ...] = field(default=(), repr=False)
    hybrid_length: float | None = None
    failed_seeds: tuple[int, ...] = ()
    optimum_note: str | None = None
    optimal_path: NDArray[np.float64] | None = field(default=None, repr=False)


def polyline_length(points: ArrayLike) -> float:
    """Euclidean length of a polyline ``(k, d)``.

    Examples
    --------
    >>> polyline_length([[0, 0], [3, 4], [3, 5]])
    6.0
    """
    p = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0


def resample(points: ArrayLike, step: float) -> NDArray[np.float64]:
    """Split every segment longer than ``step`` into equal pieces of at most ``step``.

    The vertices are kept, so the polyline (and its length, and whether it is collision-free:
    a piece of a free segment is free) does not change; only the leader gets waypoints at most
    ``step`` apart.

    Examples
    --------
    >>> resample([[0.0, 0.0], [2.5, 0.0]], 1.0).round(3).tolist()
    [[0.0, 0.0], [0.833, 0.0], [1.667, 0.0], [2.5, 0.0]]
    """
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return p.copy()
    seg = np.diff(p, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step - 1e-12)).astype(int)
    pieces = [p[i] + seg[i] * (np.arange(k)[:, None] / k) for i, k in enumerate(n.tolist())]
    return np.vstack([*pieces, p[-1:]])


def _checker_classes(indexed: bool = False):  # built lazily: importing this does not import OMPL
    validity, indexed_validity = _validity_checkers()
    motion, indexed_motion = _motion_validators()
    return (indexed_validity, indexed_motion) if indexed else (validity, motion)


def _validity_checkers():
    """The state validity checker over every obstacle, and over a grid index's."""
    from ompl import base as ob

    class ValidityChecker(ob.StateValidityChecker):
        """Box test plus strictly-outside-every-obstacle; plain Python floats (fast for few
        obstacles: a NumPy call costs more than this loop for M <= ~30)."""

        def __init__(self, si, workspace: Workspace) -> None:
            super().__init__(si)
            self._d = workspace.dim
            self._lo = workspace.lower
            self._hi = workspace.upper
            self._obs = tuple(
                (tuple(float(v) for v in c), float(r), float(r) * float(r))
                for c, r in zip(workspace.centers, workspace.radii, strict=True)
            )

        def _in_box(self, p: list[float]) -> bool:
            for v, lo, hi in zip(p, self._lo, self._hi, strict=True):
                if v < lo or v > hi:
                    return False
            return True

        def isValid(self, state) -> bool:
            p = [state[i] for i in range(self._d)]
            return self._in_box(p) and not point_meets(p, self._obs)

        def clearance(self, state) -> float:
            p = [state[i] for i in range(self._d)]
            best = math.inf
            for c, r, _ in self._obs:
                best = min(best, math.dist(p, c) - r)
            return best

    class IndexedValidityChecker(ValidityChecker):
        """Many obstacles: the same test over the obstacles listed in the state's grid cell
        only (:class:`~leadfollow.planner.geometry.ScalarIndex`, built once per workspace)."""

        def __init__(self, si, workspace: Workspace) -> None:
            super().__init__(si, workspace)
            self._index = workspace.scalar_index

        def isValid(self, state) -> bool:
            p = [state[i] for i in range(self._d)]
            return self._in_box(p) and not self._index.point_hit(p)

    return ValidityChecker, IndexedValidityChecker


def _motion_validators():
    """The exact motion validator over every obstacle, and over a grid index's."""
    from ompl import base as ob

    class ExactMotionValidator(ob.MotionValidator):
        """Segment-obstacle test: distance from each centre to the closest point of [a, b]."""

        def __init__(self, si, workspace: Workspace) -> None:
            super().__init__(si)
            self._d = workspace.dim
            self._obs = tuple(
                (tuple(float(v) for v in c), float(r) * float(r))
                for c, r in zip(workspace.centers, workspace.radii, strict=True)
            )

        def checkMotion(self, a, b) -> bool:
            d = self._d
            return not segment_meets([a[i] for i in range(d)], [b[i] for i in range(d)], self._obs)

    class IndexedMotionValidator(ExactMotionValidator):
        """Many obstacles: the same test over the obstacles listed in the cells the segment
        meets only."""

        def __init__(self, si, workspace: Workspace) -> None:
            super().__init__(si, workspace)
            self._index = workspace.scalar_index

        def checkMotion(self, a, b) -> bool:
            d = self._d
            return not self._index.segment_hit([a[i] for i in range(d)], [b[i] for i in range(d)])

    return ExactMotionValidator, IndexedMotionValidator


def build_space_information(workspace: Workspace, *, exact: bool = True):
    """A set-up ``SpaceInformation`` for the workspace.

    Parameters
    ----------
    workspace : Workspace
    exact : bool
        True: our validity checker and exact motion validator. False: OMPL's
        ``AllValidStateValidityChecker`` (every state valid; the benchmark baseline).

    Returns
    -------
    (space, si, keepalive)
        ``keepalive`` holds the Python checker objects; drop it with the ``si``.
    """
    from ompl import base as ob

    d = workspace.dim
    space = ob.RealVectorStateSpace(d)
    bounds = ob.RealVectorBounds(d)
    for i in range(d):
        bounds.setLow(i, workspace.lower[i])
        bounds.setHigh(i, workspace.upper[i])
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    keep: list[object] = []
    if exact:
        checker_cls, validator_cls = _checker_classes(workspace.indexed)
        checker = checker_cls(si, workspace)
        validator = validator_cls(si, workspace)
        si.setStateValidityChecker(checker)
        si.setMotionValidator(validator)
        keep += [checker, validator]
    else:
        checker = ob.AllValidStateValidityChecker(si)
        si.setStateValidityChecker(checker)
        keep.append(checker)
    si.setup()
    return space, si, keep


def configure_planner(si, config: PlannerConfig):
    """Build and configure the OMPL planner of ``config.algorithm`` on ``si``."""
    from ompl import geometric as og

    info = planner_info(config.algorithm)
    planner = getattr(og, info.ompl_class)(si)
    if info.uses_range and hasattr(planner, "setRange"):
        planner.setRange(config.range)
    if hasattr(planner, "setGoalBias"):
        planner.setGoalBias(config.goal_bias)
    if hasattr(planner, "setKNearest"):
        planner.setKNearest(config.neighbors == "knearest")
    if hasattr(planner, "setUseKNearest"):
        planner.setUseKNearest(config.neighbors == "knearest")
    if hasattr(planner, "setRewireFactor"):
        planner.setRewireFactor(config.rewire_factor)
    if info.budget == "samples" and config.iterations:
        planner.setNumSamples(config.iterations)
    return planner


def termination_condition(planner, info, config: PlannerConfig, clock: list[float]):
    """The termination condition :func:`plan` solves with: the budget of ``config``.

    Parameters
    ----------
    planner : ompl.base.Planner
        The configured planner (its ``numIterations`` / ``milestoneCount`` are read).
    info : leadfollow.planner.registry.PlannerInfo
        The planner's registry entry (its budget kind).
    config : PlannerConfig
        ``iterations`` (0: no count budget) and ``time_limit`` (0: none).
    clock : list of float
        ``[t0]``, the ``time.perf_counter()`` the time limit counts from; set ``clock[0]``
        right before ``solve``.

    Returns
    -------
    (ompl.base.PlannerTerminationCondition, callable)
        The condition, and ``used()``: the iterations (milestones, checks, samples) spent.
    """
    from ompl import base as ob

    n = config.iterations
    limit = config.time_limit
    counter = [0]

    def done() -> bool:
        counter[0] += 1
        if limit and time.perf_counter() - clock[0] >= limit:
            return True
        if not n:
            return False
        if info.budget == "iterations":
            return planner.numIterations() >= n
        if info.budget == "milestones":
            return planner.milestoneCount() >= n
        if info.budget == "checks":
            return counter[0] > n
        return False  # samples: the planner stops by itself

    def used() -> int:
        if info.budget == "iterations":
            return int(planner.numIterations())
        if info.budget == "milestones":
            return int(planner.milestoneCount())
        if info.budget == "checks":
            return max(counter[0] - 1, 0)
        return n

    return ob.PlannerTerminationCondition(done), used


def path_states(path, d: int) -> NDArray[np.float64]:
    """The states of an OMPL ``PathGeometric`` as an array of shape ``(n_states, d)``."""
    return np.array(
        [[path.getState(i)[j] for j in range(d)] for i in range(path.getStateCount())],
        dtype=float,
    ).reshape(-1, d)


def planner_graph(si, planner, d: int):
    """The planner's graph (``getPlannerData``): vertex states ``(n, d)``, edges ``(e, 2)`` and
    the start vertices' indices. Not for planners whose ``planner_data`` is False (BIT*)."""
    from ompl import base as ob

    pd = ob.PlannerData(si)
    planner.getPlannerData(pd)
    n = pd.numVertices()
    verts = np.array(
        [[pd.getVertex(i).getState()[j] for j in range(d)] for i in range(n)], dtype=float
    ).reshape(n, d)
    edges = np.array([(i, j) for i in range(n) for j in pd.getEdges(i)], dtype=np.intp)
    starts = [int(pd.getStartIndex(k)) for k in range(pd.numStartVertices())]
    return verts, edges.reshape(-1, 2), starts


def _tail_join(ws: Workspace, pts: NDArray[np.float64], goal: NDArray[np.float64]):
    """Join the goal from the *earliest* vertex of ``pts`` with a free segment to it (never
    longer than joining the last one, by the triangle inequality)."""
    ok = np.flatnonzero(ws.segments_free(pts, np.broadcast_to(goal, pts.shape)))
    if not len(ok):
        return None
    k = int(ok[0])
    return pts[: k + 1] if np.array_equal(pts[k], goal) else np.vstack([pts[: k + 1], goal])


def join_to_goal(
    workspace: Workspace,
    solution: ArrayLike,
    goal: ArrayLike,
    graph: tuple[NDArray[Any], NDArray[Any], NDArray[Any]] | None = None,
) -> NDArray[np.float64] | None:
    """The path that ends exactly at ``goal``, with the approach optimised (module docstring).

    Parameters
    ----------
    workspace : Workspace
    solution : array_like, shape (k, d)
        The planner's solution (ending in the goal region).
    goal : array_like, shape (d,)
    graph : tuple, optional
        :func:`planner_graph` of the planner: the join is then minimised over all its
        vertices; without it, the solution's earliest vertex that sees the goal is joined.

    Returns
    -------
    ndarray or None
        None when no vertex has a free segment to the goal.

    Examples
    --------
    >>> ws = Workspace((0, 0), (10, 10))
    >>> join_to_goal(ws, [[0, 0], [6.39, 9.77]], [6, 10]).tolist()  # issue 11's kink
    [[0.0, 0.0], [6.0, 10.0]]
    """
    ws = workspace
    sol = np.asarray(solution, dtype=float)
    g = np.asarray(goal, dtype=float)
    raw = _tail_join(ws, sol, g)
    if graph is not None:
        best = _graph_join(ws, *graph, g)
        if (
            best is not None
            and np.array_equal(best[0], sol[0])
            and (raw is None or polyline_length(best) < polyline_length(raw))
        ):
            raw = best
    return raw


def _graph_join(ws: Workspace, verts, edges, starts, goal: NDArray[np.float64]):
    """Shortest start -> v path in the planner's graph plus the free segment v -> goal,
    minimised over every vertex v (None when no vertex sees the goal)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    n = len(verts)
    if n == 0 or not starts:
        return None
    w = np.linalg.norm(verts[edges[:, 0]] - verts[edges[:, 1]], axis=1) if len(edges) else []
    # Tiny positive weights keep zero-length edges (duplicate states) in the sparse graph.
    g = coo_matrix((np.maximum(w, 1e-300), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    dist, pred, _src = dijkstra(
        g, directed=False, indices=starts, return_predecessors=True, min_only=True
    )
    total = dist + np.linalg.norm(verts - goal[None, :], axis=1)
    cand = np.flatnonzero(np.isfinite(total))
    cand = cand[np.argsort(total[cand], kind="stable")]
    free = ws.segments_free(verts[cand], np.broadcast_to(goal, verts[cand].shape))
    if not free.any():
        return None
    v = int(cand[np.argmax(free)])
    chain = [v]
    while pred[chain[-1]] >= 0:
        chain.append(int(pred[chain[-1]]))
    pts = verts[chain[::-1]]
    return pts if np.array_equal(pts[-1], goal) else np.vstack([pts, goal])


def join_goal(ws: Workspace, pts: NDArray[np.float64], goal: NDArray[np.float64]):
    """End a path exactly at the goal through a checked segment, as :func:`plan` does.

    OMPL's solution ends within ``goal_tolerance`` of the goal. The last state from which a
    collision-free segment reaches ``goal`` is joined to it (later states are dropped).

    Parameters
    ----------
    ws : Workspace
    pts : ndarray, shape (n, d)
        The solution's states, start first.
    goal : ndarray, shape (d,)

    Returns
    -------
    ndarray of shape (m, d), or None
        The path ending at ``goal``; None when no state sees the goal.

    Examples
    --------
    >>> from leadfollow.planner.geometry import Workspace
    >>> ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1])
    >>> join_goal(ws, np.array([[1.0, 1.0], [8.8, 9.0]]), np.array([9.0, 9.0])).tolist()
    [[1.0, 1.0], [8.8, 9.0], [9.0, 9.0]]
    """
    if np.array_equal(pts[-1], goal):
        return pts
    for k in range(len(pts) - 1, -1, -1):
        if ws.segment_free(pts[k], goal):
            return np.vstack([pts[: k + 1], goal])
    return None


def plan(problem: PlanningProblem, config: PlannerConfig | None = None) -> PlanResult:
    """Plan the leader's path with OMPL.

    Parameters
    ----------
    problem : PlanningProblem
    config : PlannerConfig, optional
        Defaults to the paper's RRT* settings (epsilon 1, 5000 iterations).

    Returns
    -------
    PlanResult

    Raises
    ------
    PlanningError
        No solution within the budget, or no checked segment joins it to the goal.
    """
    config = config or PlannerConfig()
    out = _solve(problem, config)
    if isinstance(out, str):  # raised here, from a frame that holds no OMPL object
        raise PlanningError(out)
    raw, waypoints, simplified, tree, n_vertices, iterations, seconds = out
    ws = problem.workspace
    length = polyline_length(waypoints)
    opt = optimum(problem, length)
    optimal, gap, exact, note = opt.length, opt.gap, opt.exact, opt.note
    clearance = float(ws.path_clearance(waypoints).min()) if ws.n_obstacles else math.inf
    return PlanResult(
        planner=config.algorithm,
        seed=config.seed,
        iterations=iterations,
        seconds=seconds,
        waypoints=waypoints,
        length=length,
        raw_length=polyline_length(raw),
        simplified=simplified,
        n_vertices=n_vertices,
        tree=tree,
        clearance=clearance,
        optimal_length=optimal,
        gap=gap,
        optimal_exact=exact,
        optimum_note=note,
        optimal_path=opt.path,
    )


def _simplify(simplifier, path, *, full: bool = True) -> None:
    """OMPL's ``simplifyMax``, then three rounds of densify / partial shortcut / vertex reduction
    / B-spline smoothing, then a last vertex reduction. ``simplifyMax`` alone leaves polyline
    corners standing off the obstacles (about 1-1.5 % longer than the taut path on the paper
    map); densifying lets the shortcuts pull the path onto the arcs. Every step uses our exact
    motion validator, and :func:`plan` re-validates the result exactly. The result is then
    thinned by :func:`leadfollow.planner.shortcut.shortcut` (exact, never longer).

    ``full=False`` skips ``simplifyMax``: on a path that is already nearly taut (a hybrid of
    simplified paths) its loop "until nothing improves" keeps finding rounding-size
    improvements and does not end."""
    if full:
        simplifier.simplifyMax(path)
    for _ in range(3):
        path.interpolate(int(max(50, path.length() / 0.2)))
        simplifier.partialShortcutPath(path)
        simplifier.reduceVertices(path)
        simplifier.smoothBSpline(path, 5)
    simplifier.reduceVertices(path)


def _simplified(space, si, ws: Workspace, raw, goal_pt, *, full: bool = True):
    """``raw`` simplified by :func:`_simplify`, re-joined to the goal and re-validated exactly;
    None when the result is not a free path from the same start that is no longer."""
    from ompl import geometric as og

    d = ws.dim
    geo = og.PathGeometric(si)
    for p in raw:
        st = space.allocState()
        for i in range(d):
            st[i] = float(p[i])
        geo.append(st)
    _simplify(og.PathSimplifier(si), geo, full=full)
    cand = _tail_join(ws, path_states(geo, d), goal_pt)
    if cand is not None and ws.path_free(cand):
        cand = shortcut(ws, cand)
    if (
        cand is not None
        and np.array_equal(cand[0], raw[0])
        and ws.path_free(cand)
        and polyline_length(cand) <= polyline_length(raw)
    ):
        return cand
    return None


def simplify_path(
    workspace: Workspace, waypoints: ArrayLike, *, seed: int = 1, full: bool = True
) -> NDArray[np.float64]:
    """OMPL's ``PathSimplifier`` (the steps :func:`plan` uses with ``simplify``) on a given
    free path from its first to its last point, through our exact validators.

    Returns the simplified path when it is free (checked exactly), starts and ends where the
    input does and is no longer; otherwise the input unchanged. OMPL is reseeded with ``seed``
    first (the shortcuts are random). ``full=False`` skips ``simplifyMax`` (for nearly taut
    paths, see :func:`_simplify`).

    Examples
    --------
    >>> ws = Workspace((0, 0), (10, 10), centers=[(5, 5)], radii=[1])
    >>> p = simplify_path(ws, [[1, 1], [1, 9], [9, 9]])
    >>> bool(polyline_length(p) < 16 and ws.path_free(p)), p[-1].tolist()
    (True, [9.0, 9.0])
    """
    pts = np.asarray(waypoints, dtype=float)
    reseed(seed)
    space, si, keep = build_space_information(workspace)
    try:
        cand = _simplified(space, si, workspace, pts, pts[-1].copy(), full=full)
    finally:
        del keep
    return pts.copy() if cand is None else cand


def _solve_roadmap(planner, pdef, ptc, config: PlannerConfig, started: float):
    """PRM*'s solve without Python in its worker thread.

    ``PRM::solve`` checks for solutions in a second C++ thread that evaluates the termination
    condition, then joins it. The bindings keep the GIL during ``solve``, so a Python condition
    there deadlocks (the worker waits for the GIL, the main thread waits for the worker). So the
    roadmap is grown first with ``growRoadmapPtc`` on this thread under the Python budget
    (``n`` milestones, deterministic), and ``solve`` then only connects start and goal under a
    pure C++ 50 ms timer (the roadmap may grow a little in that window, so PRM* paths are not
    bit-for-bit reproducible). With a time limit only, ``solve`` runs under a C++ timer.
    """
    from ompl import base as ob

    if config.iterations:
        planner.growRoadmapPtc(ptc)
        window = 0.05  # connect start and goal to the grown roadmap
    else:
        window = config.time_limit
    if config.time_limit:
        window = min(window, max(config.time_limit - (time.perf_counter() - started), 0.01))
    native = ob.timedPlannerTerminationCondition(window)
    return planner.solve(native)


def build_planner(problem: PlanningProblem, config: PlannerConfig, *, exact: bool = True):
    """Reseed OMPL, then build the space, the problem definition (path length objective) and
    the configured, set-up planner: everything :func:`plan` solves with.

    Parameters
    ----------
    exact : bool
        Passed to :func:`build_space_information` (False: the accept-all baseline).

    Returns
    -------
    (space, si, pdef, planner, keepalive)
        Call ``planner.clear()`` and drop ``keepalive`` when done (see the module docstring).
    """
    from ompl import base as ob

    reseed(config.seed)
    space, si, keep = build_space_information(problem.workspace, exact=exact)
    start = space.allocState()
    goal = space.allocState()
    for i in range(problem.workspace.dim):
        start[i] = problem.start[i]
        goal[i] = problem.goal[i]
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal, config.goal_tolerance)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = configure_planner(si, config)
    planner.setProblemDefinition(pdef)
    planner.setup()
    return space, si, pdef, planner, keep


def _solve(problem: PlanningProblem, config: PlannerConfig):
    """Run OMPL; return the raw data, or an error message (never raise with OMPL objects in
    scope: a traceback would keep them alive until interpreter exit)."""
    info = planner_info(config.algorithm)
    ws = problem.workspace
    d = ws.dim
    goal_pt = np.asarray(problem.goal, dtype=float)
    space, si, pdef, planner, keep = build_planner(problem, config)
    try:
        clock = [time.perf_counter()]
        ptc, used = termination_condition(planner, info, config, clock)
        clock[0] = time.perf_counter()
        if info.budget == "milestones":
            status = _solve_roadmap(planner, pdef, ptc, config, clock[0])
        else:
            status = planner.solve(ptc)
        seconds = time.perf_counter() - clock[0]
        iterations = used()
        if not pdef.hasExactSolution():
            budget = (f"{iterations} {info.budget}" if config.iterations else "") + (
                f" / {config.time_limit:g} s" if config.time_limit else ""
            )
            return (
                f"{config.algorithm} found no path to within {config.goal_tolerance:g} of the "
                f"goal in {budget.strip(' /')} (status: {status}); raise planner.iterations "
                "or planner.time_limit"
            )
        solution = path_states(pdef.getSolutionPath(), d)
        tree, n_vertices, graph = np.zeros((0, 2, d)), None, None
        if info.planner_data:
            graph = planner_graph(si, planner, d)
            verts, edges, _starts = graph
            n_vertices = len(verts)
            if config.record_tree and len(edges):
                tree = np.stack([verts[edges[:, 0]], verts[edges[:, 1]]], axis=1)
        raw = join_to_goal(ws, solution, goal_pt, graph)
        if raw is None:
            return (
                f"{config.algorithm}: no collision-free segment joins the solution to the goal;"
                " lower planner.goal_tolerance"
            )
        waypoints, simplified = raw, False
        if config.simplify:
            cand = _simplified(space, si, ws, raw, goal_pt)
            if cand is not None:
                waypoints, simplified = cand, True
        waypoints = resample(waypoints, config.range)
        if not ws.path_free(waypoints):  # the exact validator makes this unreachable
            return f"{config.algorithm} returned a path that hits an obstacle"
        return raw, waypoints, simplified, tree, n_vertices, iterations, seconds
    finally:
        # Some planners (BIT*) keep shared pointers back to the SpaceInformation until
        # cleared; clearing breaks the C++ <-> Python cycle so nanobind frees our checkers.
        planner.clear()
        del keep


@dataclass(frozen=True)
class Optimum:
    """What :func:`optimum` found for a path.

    Attributes
    ----------
    length : float or None
        The optimum (2-D, exact) or the straight-line lower bound (3-D); None when unknown.
    gap : float or None
        ``(path length - length) / length``: exact, or an upper bound when ``exact`` is False.
    exact : bool or None
        Whether ``length`` is the exact optimum.
    note : str or None
        Why there is no exact figure (3-D bound, size caps, start = goal, no path); None when
        ``exact``.
    path : ndarray, shape (K, d), or None
        The optimum's polyline (the straight line in 3-D); None when ``length`` is.
    """

    length: float | None
    gap: float | None
    exact: bool | None
    note: str | None
    path: NDArray[np.float64] | None = None


def optimum(problem: PlanningProblem, length: float) -> Optimum:
    """The optimum of ``problem`` and the gap of a path of ``length`` to it.

    2-D: the exact optimum of :func:`leadfollow.planner.optimal.shortest_path`, unless the
    problem is above its documented size caps (then skipped, with the reason in ``note``).
    3-D: the straight-line distance, a lower bound (``exact`` False unless the straight line is
    free), so the gap is an upper bound.

    Examples
    --------
    >>> ws = Workspace((0, 0, 0), (10, 10, 10), centers=[(5, 5, 5)], radii=[2])
    >>> o = optimum(PlanningProblem(ws, (1, 1, 1), (9, 9, 9)), 15.0)
    >>> round(o.length, 4), round(o.gap, 4), o.exact
    (13.8564, 0.0825, False)
    """
    from leadfollow.planner.optimal import OptimumSkipped, optimality_gap, shortest_path

    try:
        opt = problem.shortest or shortest_path(problem.workspace, problem.start, problem.goal)
    except OptimumSkipped as exc:
        return Optimum(None, None, None, str(exc))
    except (NotImplementedError, PlanningError) as exc:
        return Optimum(None, None, None, f"no exact optimum: {exc}")
    if not opt.length > 0:
        return Optimum(None, None, None, "no optimum: start and goal coincide")
    exact = bool(opt.exact)
    note = None if exact else "3-D: the straight-line distance, a lower bound"
    return Optimum(opt.length, optimality_gap(length, opt.length), exact, note, opt.waypoints)
