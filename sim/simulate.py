"""The leader-follower run: plan the leader's path, check the gain, integrate, measure.

:func:`simulate` composes the packages: the leader's path from :mod:`planner` (OMPL RRT*),
the gain analysis from :mod:`consensus` (refusing a ``k`` at or above k* of the initial graph,
unless explicitly allowed), and a fixed-step RK4 or Euler loop over the closed loop of
:func:`leadfollow.sim.dynamics.rhs`, whose ρ-disk graph is rebuilt from the positions at every
evaluation.

Step loop
    ``loop="compiled"`` (the default when numba is installed) runs many steps per Python call
    with every per-step metric fused in (:mod:`leadfollow.sim.stepper`); ``loop="python"`` is
    the reference, one Python iteration per step over :func:`leadfollow.sim.integrator.rk4_step`
    / ``euler_step``. They agree bit for bit where both use the compiled kernel (from
    ``leadfollow.consensus.numerics.COMPILED_MIN_AGENTS`` followers on), to rounding below (the
    paper run: same arrival, collisions and minima, positions within 1e-12).

Gain guard
    Before the run: ``k < k* = GM / lambda_max(H(0))`` on the initial graph (an initial graph
    with unpinned followers has k* = 0 and is refused too); GM/(N+1) (every graph on N
    followers) and the switching certificate are computed and reported, not enforced: the
    first shrinks like 1/N, the second is often empty for large N. During the run, after every
    step, the graph H(t) the run has reached is checked: ``lambda_max(H(t))`` is bounded by
    Gershgorin, ``max_i (2 deg_i + a_i0)`` from the neighbour pairs the step already has
    (:func:`leadfollow.consensus.graph.gershgorin_bound`), or by the last exactly computed
    graph plus the norm of the edge changes since (Weyl,
    :func:`leadfollow.consensus.graph.graph_change_bound`); only when both bounds reach
    ``GM / k`` is lambda_max computed exactly (dense, or sparse Lanczos for many followers).
    A graph with ``k lambda_max >= GM`` stops the run (:class:`SimulationError`, naming the
    time and that graph's k*) unless ``allow_unstable_gain``, which records it and goes on.
    ``summary.worst_gain_ratio`` is the largest ``k lambda_max(H(t)) / GM`` over the checked
    graphs (exact up to 64 followers; above, an upper bound where a bound sufficed, first
    Gershgorin on the Verlet candidate pairs within ``rho + skin``, and exact where it was
    computed), at ``summary.worst_gain_time``.

    What it guarantees: below 1, every graph the run visited (at the step times) would have
    been asymptotically stable had it been frozen; at or above 1, the reported graph is
    unstable when frozen. What it does not: the graph *switches*, and stability of every
    frozen graph does not imply stability of the switched system
    (:mod:`leadfollow.consensus.switching`); graphs between steps (RK4 stages) are not
    checked; an unpinned graph (consensus to the leader lost for a while) is not an unstable
    one and is not refused (``reachable`` in the results shows it).

Leader
    Its target is the current waypoint of the path; it moves on to the next one when within
    ``leader.waypoint_tolerance`` (checked after every step) and keeps the goal as its last
    target, where it stops.
Arrival
    The first time at which the leader has reached its last waypoint and every follower is
    within ``sim.arrival_radius`` of the goal. With a formation this is measured on
    ``x_i - delta_i`` (where the follower's slot would put the leader): a follower holding its
    slot around the leader at the goal has arrived, however wide the formation.
Tracking error
    ``|x_i - delta_i - x_0|``, the distance to the follower's slot (``delta = 0`` without a
    formation: the distance to the leader).
Timing
    ``setup_seconds`` is the wall time before the first step (gain analysis, dt check, planning,
    spawn, neighbour lists, the metrics of t = 0, and on the compiled loop loading its machine
    code from numba's cache); ``step_seconds`` the mean wall time of one step of the loop,
    metrics and recording included.
Reference
    A scenario's optional ``[reference]`` table (e.g. the paper's arrival time, 35 s) is copied
    to the summary, which has no ``reference`` otherwise.
Collisions
    Agents are points; a step counts as a collision when a follower is inside an obstacle, two
    followers are closer than ``sim.collision_distance``, or a follower is that close to the
    leader (the leader is a robot too). The follower-leader steps are also counted on their own
    (``leader_collisions``), and the closest approach is ``min_leader_distance``.
Excursions
    Steps with a follower outside the workspace box (``excursions``) and the largest distance
    outside (``max_excursion``); with ``workspace.walls`` the box faces repel the followers.
Gap
    ``gap`` is the leader path's excess length over the optimum ``optimal_length``;
    ``gap_exact`` is True when that optimum is exact (2-D) and False when it is the straight-line
    lower bound (3-D), which makes ``gap`` an upper bound.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario, with_overrides
>>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 1.0, "planner.iterations": 1500})
>>> res = simulate(sc)
>>> res.positions.shape[1:], res.summary.steps
((5, 2), 100)
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.consensus.backend import compiled_kernels
from leadfollow.consensus.graph import (
    extreme_eigenvalues,
    gershgorin_bound,
    graph_change_bound,
    grounded_from_pairs,
)
from leadfollow.consensus.neighbors import (
    CandidatePairs,
    GraphStats,
    graph_stats,
    leader_links,
    radius_pairs,
    refresh_candidates,
)
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.sim.admission import (
    Admission,
    GainCheck,
    admit,
    check_gain,
    guarded_lambda,
    resolve_record_every,
    spawn_margins,
    unstable_gain_failure,
)
from leadfollow.sim.dynamics import Params, State, advance_waypoint, make_params, rhs
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.integrator import check_finite, euler_step, rk4_step
from leadfollow.sim.metrics import box_excursion, leader_distance, tracking_errors
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.recording import Recorder, recorded_rows
from leadfollow.sim.scenario import ReferenceSpec, Scenario
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "GainCheck",
    "SimulationResult",
    "Summary",
    "check_gain",
    "guarded_lambda",
    "make_params",
    "resolve_record_every",
    "simulate",
    "spawn_margins",
    "tty_progress",
]

#: Up to this many followers the runtime gain guard computes lambda_max(H(t)) exactly each step.
_EXACT_GUARD_N = 64

#: Verlet skin of the neighbour list (reach rho + skin); rebuilt when agents moved skin/4.
_SKIN = 1.0


@dataclass(frozen=True)
class Summary:
    """What ``summary.json`` holds (see the module docstring for the definitions).

    Attributes
    ----------
    scenario : str
        Scenario name.
    arrived : bool
        The leader reached the goal and every follower came within ``sim.arrival_radius``.
    arrival_time : float or None
        When that first happened (None: not within the run).
    min_agent_distance, min_obstacle_clearance : float
        Smallest follower-follower distance and follower-obstacle clearance over every step.
    leader_min_clearance : float
        Smallest leader-obstacle clearance.
    collisions : int
        Steps with a follower inside an obstacle, or closer than ``sim.collision_distance`` to
        another follower or to the leader.
    min_leader_distance : float
        Smallest follower-leader distance over every step.
    leader_collisions : int
        Steps with a follower closer than ``sim.collision_distance`` to the leader (also
        counted in ``collisions``).
    excursions : int
        Steps with a follower outside the workspace box.
    max_excursion : float
        Largest distance of a follower outside the box (0: never left it).
    final_tracking_error : float
        ``max_i |x_i - delta_i - x_0|`` at the end (``delta``: formation offsets, 0 without).
    final_goal_distance : float
        Largest follower distance to the goal at the end.
    k : float
        The consensus gain.
    k_star, k_star_all_graphs, k_certified_switching : float or None
        k* of the initial graph, GM/(N+1) (every graph) and the certified switching bound.
    gain_ok : bool
        ``k`` is inside the bound the run enforces.
    n_followers, dim, steps : int
        N, the dimension and the integration steps taken.
    dt, duration : float
        Step and simulated time (s).
    integrator : str
        ``"rk4"`` or ``"euler"``.
    seed, planner_seed : int
        The followers' spawn seed and the planner's seed.
    path_length : float
        Length of the leader's path.
    optimal_length, gap : float or None
        Exact optimum (2-D) and the relative gap to it.
    waypoints : int
        Waypoints of the leader's path.
    wall_seconds, plan_seconds : float
        Wall time of the whole run and of the planning.
    record_every : int
        The recording stride used (``simulate``'s ``record_every``, "auto" resolved).
    setup_seconds, step_seconds : float
        Wall time before the first step, and the mean wall time of one step.
    worst_gain_ratio, worst_gain_time : float
        Largest k lambda_max(H(t))/GM over the visited graphs and when (below 1: every visited
        frozen graph stable).
    analysis_seconds : float
        Wall time of the gain analysis before the run.
    reference : ReferenceSpec or None
        The scenario's ``[reference]`` table, or None (then ``summary.json`` has no
        ``reference`` key).
    min_leader_distance : float
        Closest follower-leader approach over every step.
    excursions : int
        Steps with a follower outside the workspace box.
    max_excursion : float
        Largest Euclidean distance of a follower outside the box (0 when none left it).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
    >>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.2,
    ...                                               "planner.iterations": 1500})
    >>> s = simulate(sc).summary
    >>> s.steps, s.n_followers, s.arrived, s.collisions, s.to_dict()["arrival_time"]
    (20, 4, False, 0, None)
    """

    scenario: str
    arrived: bool
    arrival_time: float | None
    min_agent_distance: float
    min_obstacle_clearance: float
    leader_min_clearance: float
    collisions: int
    min_leader_distance: float
    leader_collisions: int
    excursions: int
    max_excursion: float
    final_tracking_error: float
    final_goal_distance: float
    k: float
    k_star: float | None
    k_star_all_graphs: float | None
    k_certified_switching: float | None
    gain_ok: bool
    worst_gain_ratio: float
    worst_gain_time: float
    analysis_seconds: float
    n_followers: int
    dim: int
    steps: int
    dt: float
    duration: float
    integrator: str
    seed: int
    planner_seed: int
    path_length: float
    optimal_length: float | None
    gap: float | None
    gap_exact: bool | None
    waypoints: int
    wall_seconds: float
    plan_seconds: float
    setup_seconds: float
    step_seconds: float
    record_every: int = 1
    reference: ReferenceSpec | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (infinities become ``None``; ``reference`` only when there is one)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None
        if out["reference"] is None:
            del out["reference"]
        return out


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """Time series of a run (recorded every ``record_every`` steps) and its summary.

    Attributes
    ----------
    t : ndarray, shape (T,)
    positions : ndarray, shape (T, N + 1, d)
        Index 0 is the leader.
    controller_states : ndarray, shape (T, N, d, nc)
    targets : ndarray of int, shape (T,)
        Index of the leader's current waypoint.
    edges, leader_links, reachable : ndarray of int, shape (T,)
        Follower-follower edges of the ρ-graph, followers within ρ of the leader, followers
        with a path to the leader.
    min_distance, min_clearance : ndarray, shape (T,)
        Smallest follower-follower distance and follower-obstacle clearance.
    waypoints : ndarray, shape (M, d)
    summary : Summary
    plan : PlanResult
    gain : GainCheck
    files : dict of str to Path
        The ``.npy`` files behind the streamed arrays (``record_dir``; empty in memory).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
    >>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.5,
    ...                                               "planner.iterations": 1500})
    >>> res = simulate(sc, record_every=10)
    >>> res.t.tolist(), res.positions.shape, res.edges.dtype.kind
    ([0.0, 0.1, 0.2, 0.3, 0.4, 0.5], (6, 5, 2), 'i')
    >>> sorted(res.arrays())[:3]
    ['controller_states', 'edges', 'leader_links']
    """

    t: NDArray[np.float64]
    positions: NDArray[np.float64]
    controller_states: NDArray[np.float64]
    targets: NDArray[np.intp]
    edges: NDArray[np.intp]
    leader_links: NDArray[np.intp]
    reachable: NDArray[np.intp]
    min_distance: NDArray[np.float64]
    min_clearance: NDArray[np.float64]
    waypoints: NDArray[np.float64]
    summary: Summary
    plan: PlanResult
    gain: GainCheck
    files: dict[str, Path] = field(default_factory=dict)

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The arrays written to ``results.npz``."""
        return {
            "t": self.t,
            "positions": self.positions,
            "controller_states": self.controller_states,
            "targets": self.targets,
            "edges": self.edges,
            "leader_links": self.leader_links,
            "reachable": self.reachable,
            "min_distance": self.min_distance,
            "min_clearance": self.min_clearance,
            "waypoints": self.waypoints,
        }


class _GainGuard:
    """Checks ``k lambda_max(H(t)) < GM`` for each graph the run reaches (module docstring).

    Cheap bounds first (Gershgorin, then the last exact graph plus Weyl's bound on the edge
    changes); an exact lambda_max only when both reach GM / k. Above ``_EXACT_GUARD_N``
    followers the first test is Gershgorin on the Verlet candidate graph (every pair within
    ``rho + skin``, a superset of the rho-graph while the list is exact, with ``a_i0 <= 1``),
    computed once per list rebuild: while it stays below GM / k a step costs nothing.
    """

    def __init__(self, n: int, k: float, gm: float, rho: float, allow: bool) -> None:
        self.n, self.k, self.gm, self.rho, self.allow = n, k, gm, rho, allow
        self.limit = gm / k if math.isfinite(gm) else math.inf  # lambda_max must stay below
        self.ref: tuple[Any, Any, Any] | None = None
        self.ref_lam = math.inf
        self.worst, self.worst_t = 0.0, 0.0
        self.exact_solves = 0
        self.first_unstable: float | None = None
        self._cand_id: int | None = None
        self._cand_bound = math.inf

    def _candidate_bound(self, cand: CandidatePairs) -> float:
        if id(cand) != self._cand_id:
            self._cand_id = id(cand)
            self._cand_bound = gershgorin_bound(self.n, cand.i, cand.j, np.ones(self.n))
        return self._cand_bound

    def _record(self, ratio: float, t: float) -> None:
        if ratio > self.worst:
            self.worst, self.worst_t = ratio, t

    def check(self, t: float, x: NDArray[np.float64], x0: NDArray[np.float64], cand: Any) -> None:
        if self.limit == math.inf:
            return
        verlet = isinstance(cand, CandidatePairs) and cand.exact_for(x, self.rho)
        if self.n > _EXACT_GUARD_N and verlet:
            lam = self._candidate_bound(cand)
            if lam < self.limit:
                self._record(self.k * lam / self.gm, t)
                return
        pairs = cand.pairs_within(x, self.rho) if verlet else None
        if pairs is None:
            pairs = radius_pairs(x, self.rho)
        graph = (pairs.i, pairs.j, leader_links(x, x0, self.rho))
        lam = gershgorin_bound(self.n, *graph)
        if self.n <= _EXACT_GUARD_N:  # a tiny dense eigvalsh: report the exact ratio
            lam = float(np.linalg.eigvalsh(grounded_from_pairs(self.n, *graph, dense=True))[-1])
        if lam >= self.limit and self.ref is not None:
            lam = min(lam, self.ref_lam + graph_change_bound(self.n, self.ref, graph))
        if lam >= self.limit:
            h = grounded_from_pairs(self.n, *graph)
            lam = extreme_eigenvalues(h, smallest=False).lambda_max
            self.ref, self.ref_lam = graph, lam
            self.exact_solves += 1
        ratio = self.k * lam / self.gm
        self._record(ratio, t)
        if ratio < 1:
            return
        why = (
            f"t = {t:.4g} s: the graph the run reached has lambda_max(H) = {lam:.4g}, so its "
            f"k* = GM/lambda_max = {self.gm / lam:.4g} <= k = {self.k:g}: that graph is "
            "unstable when frozen"
        )
        if not self.allow:
            raise SimulationError(
                why + "; lower control.k or pass --allow-unstable-gain to record it and go on"
            )
        if self.first_unstable is None:
            self.first_unstable = t
            warnings.warn(f"running on: {why}", RuntimeWarning, stacklevel=2)


def _min_distance(x: NDArray[np.float64]) -> float:
    if len(x) < 2:
        return math.inf
    dist, _ = cKDTree(x).query(x, k=2)
    return float(dist[:, 1].min())


def _clearance(x: NDArray[np.float64], scenario: Scenario) -> float:
    ws = scenario.workspace
    return float(ws.clearance(x).min()) if ws.n_obstacles else math.inf


def simulate(
    scenario: Scenario,
    *,
    plan: PlanResult | None = None,
    allow_unstable_gain: bool = False,
    record_every: int | str = "auto",
    record_dir: str | os.PathLike[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    loop: str = "auto",
) -> SimulationResult:
    """Run the scenario end to end.

    Parameters
    ----------
    scenario : Scenario
    plan : PlanResult, optional
        A leader path already planned for this scenario (sweeps share one); planned otherwise.
    allow_unstable_gain : bool
        Run even when k is at or above k* of the initial graph, and through visited graphs
        unstable when frozen (a warning; ``worst_gain_ratio >= 1``): to show instability.
    record_every : int or "auto"
        Record every n-th step (metrics use every step); ``"auto"``: every step within 256 MiB,
        else the smallest stride that fits (:func:`leadfollow.sim.simulate.resolve_record_every`).
    record_dir : path, optional
        Stream the recording to ``.npy`` files here (the result maps them read-only).
    progress : callable, optional
        ``progress(step, total)`` after each step (compiled loop: after each chunk).
    loop : {"auto", "compiled", "python"}
        The step loop (module docstring); ``auto``: compiled when numba is installed.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ScenarioError
        Whatever ``leadfollow.sim.admission.admit`` refuses (the gain without
        ``allow_unstable_gain``, a time step too large for the repulsion, sizes, ...).
    leadfollow.planner.errors.PlanningError
        No leader path.
    SimulationError
        Non-finite or exploded state, or (guard on) a graph with ``k lambda_max(H(t)) >= GM``.
    """
    recorders: list[Recorder] = []
    try:
        return _simulate(
            scenario,
            plan=plan,
            allow_unstable_gain=allow_unstable_gain,
            record_every=record_every,
            record_dir=record_dir,
            progress=progress,
            loop=loop,
            _recorders=recorders,
        )
    except BaseException:
        for rec in recorders:  # a failed or interrupted run leaves no streamed temporaries
            rec.abort()
        raise


def _simulate(
    scenario: Scenario,
    *,
    plan: PlanResult | None,
    allow_unstable_gain: bool,
    record_every: int | str,
    record_dir: str | os.PathLike[str] | None,
    progress: Callable[[int, int], None] | None,
    loop: str,
    _recorders: list[Recorder],
) -> SimulationResult:
    if loop not in ("auto", "compiled", "python"):
        raise ScenarioError("loop", loop, "'auto', 'compiled' or 'python'")
    if loop == "auto":
        loop = "python" if compiled_kernels() is None else "compiled"
    wall0 = time.perf_counter()
    adm = admit(
        scenario,
        allow_unstable_gain=allow_unstable_gain,
        record_every=record_every,
        record_dir=record_dir,
    )
    if adm.waived is not None:
        why = adm.waived.why
        warnings.warn(f"running with an unstable gain: {why}", RuntimeWarning, stacklevel=3)
    if plan is None:
        plan = plan_scenario(scenario)
    params, gain, steps = adm.params, adm.gain, adm.steps
    n, d = scenario.followers.count, scenario.dim
    start = np.asarray(scenario.leader.start, dtype=float)
    state = State.pack(start, adm.positions, nc=params.nc)
    rec = Recorder(recorded_rows(steps, adm.record_every), n, d, params.nc, directory=record_dir)
    _recorders.append(rec)
    guard = _GainGuard(n, params.k, gain.gain_margin, params.rho, allow_unstable_gain)
    run = _compiled_loop if loop == "compiled" else _python_loop
    try:
        state, m, loop0 = run(
            scenario, params, state, plan.waypoints, steps, adm.record_every, rec, guard, progress
        )
    except SimulationError as exc:
        if gain.ok:
            raise
        raise SimulationError(unstable_gain_failure(exc.what, gain)) from None
    recording = rec.finish()
    summary = _summary(adm, plan, state, m, guard, (wall0, loop0))
    return SimulationResult(
        **recording.arrays,
        waypoints=np.asarray(plan.waypoints, dtype=float),
        summary=summary,
        plan=plan,
        gain=gain,
        files=recording.files,
    )


def _summary(
    adm: Admission,
    plan: PlanResult,
    state: State,
    m: _LoopMetrics,
    guard: _GainGuard,
    clock: tuple[float, float],
) -> Summary:
    """The run's :class:`Summary` from its admission, plan, final state and loop metrics."""
    scenario, gain, params, steps = adm.scenario, adm.gain, adm.params, adm.steps
    n, d, dt = scenario.followers.count, scenario.dim, scenario.sim.dt
    wall0, loop0 = clock
    goal = np.asarray(scenario.leader.goal, dtype=float)
    tracking = tracking_errors(state.x, state.x0, params.offsets)
    global_min_dist, global_clear, leader_clear = m.min_distance, m.clearance, m.leader_clearance
    collisions, arrival = m.collisions, m.arrival
    waypoints = plan.waypoints
    record_every = adm.record_every
    return Summary(
        scenario=scenario.name,
        arrived=arrival is not None,
        arrival_time=arrival,
        min_agent_distance=global_min_dist,
        min_obstacle_clearance=global_clear,
        leader_min_clearance=leader_clear,
        collisions=collisions,
        min_leader_distance=m.min_leader_distance,
        leader_collisions=m.leader_collisions,
        excursions=m.excursions,
        max_excursion=m.max_excursion,
        final_tracking_error=float(tracking.max()),
        final_goal_distance=float(np.max(np.linalg.norm(state.x - goal, axis=1))),
        k=gain.k,
        k_star=gain.k_star,
        k_star_all_graphs=gain.k_star_all_graphs,
        k_certified_switching=gain.k_certified_switching,
        gain_ok=gain.ok,
        worst_gain_ratio=guard.worst,
        worst_gain_time=guard.worst_t,
        analysis_seconds=gain.seconds,
        n_followers=n,
        dim=d,
        steps=steps,
        dt=dt,
        duration=steps * dt,
        integrator=scenario.sim.integrator,
        seed=scenario.followers.seed,
        planner_seed=plan.seed,
        path_length=plan.length,
        optimal_length=plan.optimal_length,
        gap=plan.gap,
        gap_exact=plan.optimal_exact,
        waypoints=len(waypoints),
        wall_seconds=time.perf_counter() - wall0,
        plan_seconds=plan.seconds,
        setup_seconds=loop0 - wall0,
        step_seconds=(time.perf_counter() - loop0) / steps,
        record_every=record_every,
        reference=scenario.reference,
    )


@dataclass(frozen=True)
class _LoopMetrics:
    """What a step loop measured over every step (the Summary's per-step figures)."""

    min_distance: float
    clearance: float
    leader_clearance: float
    collisions: int
    arrival: float | None
    min_leader_distance: float
    excursions: int
    max_excursion: float
    leader_collisions: int


def _python_loop(
    scenario: Scenario,
    params: Params,
    state: State,
    waypoints: NDArray[np.float64],
    steps: int,
    record_every: int,
    rec: Recorder,
    guard: _GainGuard,
    progress: Callable[[int, int], None] | None,
) -> tuple[State, _LoopMetrics, float]:
    """The reference loop: one Python iteration per step (:func:`simulate` ``loop="python"``)."""
    dt = scenario.sim.dt
    step_fn = rk4_step if scenario.sim.integrator == "rk4" else euler_step
    tol = scenario.leader.waypoint_tolerance
    goal = np.asarray(scenario.leader.goal, dtype=float)
    last = len(waypoints) - 1
    target = advance_waypoint(state.x0, waypoints, 0, tol)
    cand = refresh_candidates(None, state.x, params.rho, _SKIN)

    def stats_of(s: State) -> GraphStats:
        return graph_stats(s.x, s.x0, params.rho)

    min_dist = _min_distance(state.x)
    clear = _clearance(state.x, scenario)
    global_min_dist, global_clear = min_dist, clear
    leader_clear = _clearance(state.x0[None, :], scenario)
    coll = scenario.sim.collision_distance
    offsets = params.offsets
    lower, upper = np.asarray(scenario.workspace.lower), np.asarray(scenario.workspace.upper)
    lead_dist = leader_distance(state.x, state.x0)
    exc = box_excursion(state.x, lower, upper)
    excursions = int(exc > 0)
    leader_collisions = int(lead_dist < coll)
    collisions = int(clear <= 0 or min_dist < coll or lead_dist < coll)
    guard.check(0.0, state.x, state.x0, cand)
    rec.add(0.0, state, target, stats_of(state), min_dist, clear)
    arrival: float | None = None
    t = 0.0
    loop0 = time.perf_counter()
    for step in range(1, steps + 1):
        wp = waypoints[target]

        def f(
            tt: float, s: State, _wp: NDArray[np.float64] = wp, _nb: CandidatePairs = cand
        ) -> State:
            return rhs(tt, s, params, _wp, neighbors=_nb)

        new = step_fn(f, t, state, dt)
        t = step * dt
        check_finite(new, t, previous=state, max_step=params.d_b, dt=dt)
        state = new
        cand = refresh_candidates(cand, state.x, params.rho, _SKIN)
        guard.check(t, state.x, state.x0, cand)
        target = advance_waypoint(state.x0, waypoints, target, tol)
        min_dist = _min_distance(state.x)
        clear = _clearance(state.x, scenario)
        global_min_dist = min(global_min_dist, min_dist)
        global_clear = min(global_clear, clear)
        leader_clear = min(leader_clear, _clearance(state.x0[None, :], scenario))
        step_lead = leader_distance(state.x, state.x0)
        if clear <= 0 or min_dist < coll or step_lead < coll:
            collisions += 1
        leader_collisions += step_lead < coll
        lead_dist = min(lead_dist, step_lead)
        step_exc = box_excursion(state.x, lower, upper)
        excursions += step_exc > 0
        exc = max(exc, step_exc)
        if (
            arrival is None
            and target == last
            and np.linalg.norm(state.x0 - goal) <= tol
            and np.max(tracking_errors(state.x, goal, offsets)) <= scenario.sim.arrival_radius
        ):
            arrival = t
        if step % record_every == 0:
            rec.add(t, state, target, stats_of(state), min_dist, clear)
        if progress is not None:
            progress(step, steps)
    if step % record_every:  # always keep the final state
        rec.add(t, state, target, stats_of(state), min_dist, clear)
    metrics = _LoopMetrics(
        global_min_dist,
        global_clear,
        leader_clear,
        collisions,
        arrival,
        lead_dist,
        excursions,
        exc,
        int(leader_collisions),
    )
    return state, metrics, loop0


def _compiled_loop(
    scenario: Scenario,
    params: Params,
    state: State,
    waypoints: NDArray[np.float64],
    steps: int,
    record_every: int,
    rec: Recorder,
    guard: _GainGuard,
    progress: Callable[[int, int], None] | None,
) -> tuple[State, _LoopMetrics, float]:
    """Many steps per call of :func:`leadfollow.sim.stepper.advance` (``loop="compiled"``).

    Python runs only at chunk boundaries: the recorder (rows buffered by the chunk), progress,
    the Verlet list rebuild, the exact gain guard when the fused bound reaches GM / k, and the
    error message of a failed state (:func:`leadfollow.sim.integrator.check_finite` on it).
    """
    from leadfollow.sim import stepper as st

    n, d = state.n, state.dim
    dt = scenario.sim.dt
    ws = scenario.workspace
    consts = params.rate_constants(d)
    centers = np.ascontiguousarray(ws.centers, dtype=float).reshape(-1, d)
    radii = np.ascontiguousarray(ws.radii, dtype=float)
    verlet = n > st.ALL_PAIRS_N
    geo = (
        centers,
        radii,
        np.asarray(ws.lower, dtype=float),
        np.asarray(ws.upper, dtype=float),
        verlet,
        st.EXACT_GUARD_N,
        float(params.d_b),
    )
    cand: CandidatePairs | None = None
    skin = _SKIN  # doubled while a step moves agents too far for the list (STAGE, rare)

    def lists() -> dict[str, Any]:
        nonlocal cand
        if not verlet:
            i, j = st.all_pairs(n)
            return {"ci": i, "cj": j, "ref": np.zeros((d, n)), "reach": math.inf, "cb": math.inf}
        cand = refresh_candidates(cand, state.x, params.rho, skin)
        return {
            "ci": np.ascontiguousarray(cand.i, dtype=np.intp),
            "cj": np.ascontiguousarray(cand.j, dtype=np.intp),
            "ref": np.ascontiguousarray(cand.reference.T),
            "reach": float(cand.reach),
            "cb": gershgorin_bound(n, cand.i, cand.j, np.ones(n)) if n > st.EXACT_GUARD_N else 0.0,
        }

    row_bytes = 8 * state.size
    rows = max(1, min(recorded_rows(steps, record_every), 256, (64 << 20) // row_bytes))
    size = state.size
    chunk = st.Chunk(
        y=state.flat,
        work=np.zeros((6, max(size, d * n))),
        failed=np.zeros(size),
        rec_y=np.zeros((rows, size)),
        rec_f=np.zeros((rows, 3)),
        rec_i=np.zeros((rows, 4), dtype=np.int64),
        acc=np.array([math.inf] * 4 + [0.0, guard.worst, guard.worst_t, 0.0, 0.0, 0.0]),
        iacc=np.array([0, 0, 0, 0, -1, 1, 0, 0, 0, 0, 0], dtype=np.int64),
    )
    fixed: dict[str, Any] = {
        "n": n,
        "total": steps,
        "rk4": scenario.sim.integrator == "rk4",
        "dt": float(dt),
        "offs": np.ascontiguousarray(
            np.zeros((d, n)) if params.offsets is None else np.asarray(params.offsets).T
        ),
        "consts": consts,
        "geo": geo,
        "rho": float(params.rho),
        "waypoints": np.ascontiguousarray(waypoints, dtype=float),
        "tol": float(scenario.leader.waypoint_tolerance),
        "goal": np.asarray(scenario.leader.goal, dtype=float),
        "arrival_radius": float(scenario.sim.arrival_radius),
        "collision_dist": float(scenario.sim.collision_distance),
        "record_every": int(record_every),
        "deg": np.zeros(n, dtype=np.int64),
        "parent": np.zeros(n + 1, dtype=np.int64),
    }
    nb = lists()
    reported, stage_step = 0, -1
    span = max(record_every, 1) * rows  # steps per call: one record buffer
    loop0 = math.nan  # after the first call: step 0's metrics (and loading the compiled code)
    while True:
        start = int(chunk.iacc[0])
        status = st.advance(
            chunk,
            end=0 if math.isnan(loop0) else min(steps, start + span),
            ci=nb["ci"],
            cj=nb["cj"],
            ref=nb["ref"],
            reach=nb["reach"],
            guard=(guard.limit, guard.k, guard.gm, nb["cb"]),
            skin=float(skin),
            **fixed,
        )
        step = int(chunk.iacc[0])
        guard.worst, guard.worst_t = float(chunk.acc[5]), float(chunk.acc[6])
        for r in range(int(chunk.iacc[7])):  # hand the buffered rows to the recorder
            row = state.like(chunk.rec_y[r])
            t_r, md, cl = chunk.rec_f[r]
            tg, edges, links, reach_r = (int(v) for v in chunk.rec_i[r])
            rec.add(float(t_r), row, tg, (edges, links, reach_r), float(md), float(cl))
        chunk.iacc[7] = 0
        if status == st.Status.ERROR:
            t = float(chunk.acc[9])
            check_finite(state.like(chunk.failed), t, previous=state, max_step=params.d_b, dt=dt)
            raise SimulationError(f"state failed the finite/jump test at t = {t:.6g}")
        if status == st.Status.GUARD:
            guard.check(step * dt, state.x, state.x0, cand if verlet else None)
            chunk.acc[5], chunk.acc[6] = guard.worst, guard.worst_t
        if progress is not None:
            for s_ in range(max(reported, 1), step + 1):
                progress(s_, steps)
            reported = step + 1
        if status == st.Status.REBUILD:
            skin = _SKIN
            nb = lists()
            chunk.iacc[10] = 0  # a rate computed with the old list is stale
        elif status == st.Status.STAGE:  # a fresh list at the step's start; the step repeats
            skin = 2.0 * skin if step == stage_step else _SKIN  # no progress: a wider list
            stage_step, cand = step, None
            nb = lists()
            chunk.iacc[10] = 0
        elif status == st.Status.DONE and step >= steps:
            break
        if math.isnan(loop0) and status == st.Status.DONE:
            loop0 = time.perf_counter()
    acc, iacc = chunk.acc, chunk.iacc
    return (
        state,
        _LoopMetrics(
            min_distance=float(acc[0]),
            clearance=float(acc[1]),
            leader_clearance=float(acc[2]),
            collisions=int(iacc[2]),
            arrival=float(iacc[4] * dt) if iacc[8] else None,
            min_leader_distance=float(acc[3]),
            excursions=int(iacc[3]),
            max_excursion=float(acc[4]),
            leader_collisions=int(iacc[9]),
        ),
        loop0,
    )


def tty_progress(total_label: str = "simulate") -> Callable[[int, int], None] | None:
    """A tqdm progress callback on a terminal (stderr), else None."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    bar: dict[str, Any] = {}

    def update(step: int, total: int) -> None:
        if "bar" not in bar:
            bar["bar"] = tqdm(total=total, desc=total_label, unit="step", leave=False)
        bar["bar"].update(1)
        if step == total:
            bar["bar"].close()

    return update
