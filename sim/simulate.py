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
import numbers
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.consensus.backend import compiled_kernels
from leadfollow.consensus.graph import (
    gershgorin_bound,
)
from leadfollow.consensus.neighbors import (
    CandidatePairs,
    graph_stats,
    refresh_candidates,
)
from leadfollow.consensus.params import ProtocolParams
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.sim.analysis import analyse_scenario, check_magnitudes
from leadfollow.sim.budget import check_run, run_steps
from leadfollow.sim.dynamics import State, advance_waypoint, make_params, rhs
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.guard import EXACT_GUARD_N, GainGuard
from leadfollow.sim.integrator import check_dt, check_finite, euler_step, rk4_step
from leadfollow.sim.metrics import box_excursion, leader_distance, tracking_errors
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.recording import Recorder, auto_record_every, recorded_rows
from leadfollow.sim.results import GainCheck, SimulationResult, Summary
from leadfollow.sim.scenario import Scenario, check_spawn_room, initial_positions
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "check_gain",
    "guarded_lambda",
    "make_params",
    "resolve_record_every",
    "simulate",
    "spawn_margins",
    "tty_progress",
]

#: Verlet skin of the neighbour list (reach rho + skin); rebuilt when agents moved skin/4.
_SKIN = 1.0


def _num(v: float | None) -> float:
    return math.nan if v is None else float(v)


def check_gain(scenario: Scenario, *, switching: bool = True) -> GainCheck:
    """Analyse the scenario's C(s) and k; the bound enforced is k* of the initial graph.

    GM/(N+1) (the k* of the densest graph on N followers: below it every frozen graph is
    stable) and the switching certificate are reported alongside; the graphs the run actually
    visits are checked during the run (module docstring). Sparse for many followers
    (:func:`leadfollow.sim.analysis.analyse_scenario`).
    """
    t0 = time.perf_counter()
    analysis = analyse_scenario(scenario, switching=switching)
    rep = analysis.report
    k = scenario.control.k
    bound = _num(rep.k_star)
    ok = bool(rep.sni and 0 < k < bound)
    return GainCheck(
        k=k,
        k_star=bound,
        k_star_all_graphs=_num(rep.k_star_all_graphs),
        k_certified_switching=_num(rep.k_certified_switching),
        bound=bound,
        ok=ok,
        sni=bool(rep.sni),
        report=rep,
        gain_margin=float(rep.gain_margin),
        seconds=time.perf_counter() - t0,
    )


def guarded_lambda(gain: GainCheck, allow_unstable_gain: bool = False) -> float | None:
    """The largest ``lambda_max(H(t))`` a run can reach with the runtime gain guard on: ``GM / k``
    (the guard stops the run on a graph at or beyond it), or None when nothing bounds it (the
    guard off, a non-SNI or unbounded gain margin). The dt check takes it
    (:func:`leadfollow.sim.integrator.max_stable_dt_hint`'s ``max_lambda``).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> round(guarded_lambda(check_gain(load_scenario("paper"), switching=False)), 3)
    26.667
    """
    gm = gain.gain_margin
    if allow_unstable_gain or not (gain.sni and gain.k > 0 and math.isfinite(gm) and gm > 0):
        return None
    return gm / gain.k


def _refusal(gain: GainCheck, scenario: Scenario) -> tuple[str, str, object]:
    """``(field, why, value)`` of a refused gain check, one line."""
    rep = gain.report
    if not gain.sni:
        return "control.controller", f"C(s) is not SNI ({rep.sni_reason})", gain.k
    if rep.unpinned:
        who = ", ".join(str(i) for i in rep.unpinned[:8])
        more = f", ... ({len(rep.unpinned)} in all)" if len(rep.unpinned) > 8 else ""
        return (
            "followers",
            f"followers {who}{more} have no path to the leader in the initial graph "
            f"(rho = {scenario.control.rho:g}), so k* = 0 and consensus to the leader is "
            "impossible for every k: spawn them closer to the leader or to each other",
            scenario.followers.count,
        )
    return (
        "control.k",
        f"k = {gain.k:g} is not below k* = {gain.k_star:.4g} = GM/lambda_max(H) of the initial "
        f"graph (GM/(N+1) = {gain.k_star_all_graphs:.4g} for every graph on "
        f"{scenario.followers.count} followers)",
        gain.k,
    )


def spawn_margins(scenario: Scenario, x: NDArray[np.float64]) -> tuple[float | None, float | None]:
    """The separation and clearance the time-step check assumes for start positions ``x``.

    The repulsion is stiffest at the closest approach: the step must be stable at d_b / 2
    (d_c / 2 from a surface), or closer if the followers start closer than that (None: the
    default).
    """
    c = scenario.control
    sep = min(c.d_b / 2, _min_distance(x))
    clear = min(c.d_c / 2, _clearance(x, scenario))
    return (sep if sep > 0 else None), (clear if clear > 0 else None)


def _unstable_gain_failure(message: str, gain: GainCheck) -> str:
    """The integrator's failure, blamed on the gain when k is outside the bound (not the dt)."""
    head = message.split(";")[0]
    why = (
        "C(s) is not SNI"
        if not gain.sni
        else f"k = {gain.k:g} is outside 0 < k < k* = {gain.bound:.4g} of the initial graph"
    )
    return f"{head}: {why}, so the closed loop may diverge; lower control.k (not sim.dt)"


def resolve_record_every(record_every: int | str, scenario: Scenario) -> int:
    """The recording stride of a run: an integer >= 1 as given, or for ``"auto"`` the one of
    :func:`leadfollow.sim.recording.auto_record_every` (every step while the per-agent series
    stay within ``AUTO_RECORD_BYTES`` = 256 MiB, else the smallest stride that keeps them
    there). Anything else is a ``ScenarioError`` (one line) naming
    ``record_every``.

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> resolve_record_every("auto", load_scenario("paper")), resolve_record_every(
    ...     "auto", load_scenario("swarm")), resolve_record_every(3, load_scenario("swarm"))
    (1, 8, 3)
    """
    if isinstance(record_every, str) and record_every == "auto":
        steps = run_steps(scenario.sim.dt, scenario.sim.duration)
        if not math.isfinite(steps):
            return 1  # the step cap refuses it (check_run)
        nc = max(len(scenario.control.den) - 1, 0)
        n, d = scenario.followers.count, scenario.dim
        return auto_record_every(int(steps), n, d, nc)
    if (
        isinstance(record_every, bool)
        or not isinstance(record_every, numbers.Integral)
        or int(record_every) < 1
    ):
        raise ScenarioError("record_every", record_every, "an integer >= 1 or 'auto'")
    return int(record_every)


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
        Run even when k is at or above k* of the initial graph, and go on through visited
        graphs that are unstable when frozen (a warning is issued, ``worst_gain_ratio >= 1``
        records it): how a user demonstrates instability.
    record_every : int or "auto"
        Record every n-th step (the summary metrics use every step); ``"auto"`` (default):
        every step while the positions and controller states stay within 256 MiB, else the
        smallest stride that keeps them there
        (:func:`leadfollow.sim.simulate.resolve_record_every`;
        ``summary.record_every`` is the stride used).
    record_dir : path, optional
        Stream the recorded positions and controller states to ``.npy`` files in this
        directory (:mod:`leadfollow.sim.recording`) instead of keeping them in memory; the
        result's arrays are then read-only memory maps and ``SimulationResult.files``
        names the files. ``leadfollow simulate`` streams into its ``--out``.
    progress : callable, optional
        Called as ``progress(step, total)`` after each step (on the compiled loop, for the
        steps of a chunk when it returns).
    loop : {"auto", "compiled", "python"}
        ``compiled``: many steps per call of ``leadfollow.sim.stepper.advance`` (numba),
        metrics fused in; ``python``: one Python iteration per step (the reference the
        compiled loop is tested against); ``auto``: compiled when numba is installed. Both
        give the same run up to rounding (see ``leadfollow.sim.stepper``).

    Returns
    -------
    SimulationResult

    Raises
    ------
    ScenarioError
        k at or above k* of the initial graph, or followers unpinned at t = 0 (without
        ``allow_unstable_gain``), C(s) not SNI, or a time step too large for the repulsion
        gains.
    leadfollow.planner.errors.PlanningError
        No leader path.
    SimulationError
        The state became non-finite or exploded, or (without ``allow_unstable_gain``) the run
        reached a graph with ``k lambda_max(H(t)) >= GM``.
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
    record_every = resolve_record_every(record_every, scenario)
    if loop not in ("auto", "compiled", "python"):
        raise ScenarioError("loop", loop, "'auto', 'compiled' or 'python'")
    if loop == "auto":
        loop = "python" if compiled_kernels() is None else "compiled"
    wall0 = time.perf_counter()
    check_spawn_room(scenario)  # an impossible spawn is the first thing to say
    check_run(scenario, record_every, stream_dir=record_dir)  # sizes first: nothing below
    # allocates beyond this
    check_magnitudes(scenario)
    gain = check_gain(scenario)
    if not gain.ok:
        field, why, value = _refusal(gain, scenario)
        if not allow_unstable_gain:
            raise ScenarioError(
                field, value, f"a stable gain: {why}; pass --allow-unstable-gain to run anyway"
            )
        warnings.warn(f"running with an unstable gain: {why}", RuntimeWarning, stacklevel=2)
    params = make_params(scenario)
    n, d = scenario.followers.count, scenario.dim
    dt, duration = scenario.sim.dt, scenario.sim.duration
    x = initial_positions(scenario)
    sep, clear = spawn_margins(scenario, x)
    if params.leader_repulsion:  # the leader repels within d_b too
        lead = leader_distance(x, np.asarray(scenario.leader.start, dtype=float))
        sep = lead if sep is None else min(sep, lead)
    if scenario.walls:
        ws = scenario.workspace
        wall = float(np.min(np.minimum(x - ws.lower, ws.upper - x)))
        clear = wall if clear is None else min(clear, wall)
    try:
        check_dt(
            dt,
            params,
            n,
            method=scenario.sim.integrator,
            min_separation=sep,
            min_clearance=clear,
            max_lambda=guarded_lambda(gain, allow_unstable_gain),
        )
    except ScenarioError as exc:
        unguarded = " (the guard is off: every graph on N followers is covered)"
        more = unguarded if allow_unstable_gain and "consensus" in exc.expected else ""
        raise ScenarioError("sim.dt", dt, exc.expected + more) from None
    if plan is None:
        plan = plan_scenario(scenario)
    waypoints = plan.waypoints
    state = State.pack(np.asarray(scenario.leader.start, dtype=float), x, nc=params.nc)

    steps = round(duration / dt)
    if abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        steps = math.ceil(duration / dt)
    rec = Recorder(recorded_rows(steps, record_every), n, d, params.nc, directory=record_dir)
    _recorders.append(rec)
    goal = np.asarray(scenario.leader.goal, dtype=float)
    guard = GainGuard(n, params.k, gain.gain_margin, params.rho, allow_unstable_gain)
    run = _compiled_loop if loop == "compiled" else _python_loop
    try:
        state, m, loop0 = run(
            scenario, params, state, waypoints, steps, record_every, rec, guard, progress
        )
    except SimulationError as exc:
        if gain.ok:
            raise
        raise SimulationError(_unstable_gain_failure(str(exc), gain)) from None
    global_min_dist, global_clear, leader_clear = m.min_distance, m.clearance, m.leader_clearance
    collisions, arrival = m.collisions, m.arrival
    recording = rec.finish()
    tracking = tracking_errors(state.x, state.x0, params.offsets)
    summary = Summary(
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
    return SimulationResult(
        **recording.arrays,
        waypoints=np.asarray(waypoints, dtype=float),
        summary=summary,
        plan=plan,
        gain=gain,
        scenario=scenario,
        files=recording.files,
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


def _min_distance(x: NDArray[np.float64]) -> float:
    if len(x) < 2:
        return math.inf
    dist, _ = cKDTree(x).query(x, k=2)
    return float(dist[:, 1].min())


def _clearance(x: NDArray[np.float64], scenario: Scenario) -> float:
    ws = scenario.workspace
    return float(ws.clearance(x).min()) if ws.n_obstacles else math.inf


class _Tally:
    """The reference loop's per-step figures and their running minima, maxima and counts (the
    compiled loop's ``_count_collisions`` and ``_arrived`` of ``leadfollow.sim.stepper``)."""

    def __init__(self, scenario: Scenario, offsets: NDArray[np.float64] | None) -> None:
        self.sc, self.offsets = scenario, offsets
        self.coll = scenario.sim.collision_distance
        self.box = (np.asarray(scenario.workspace.lower), np.asarray(scenario.workspace.upper))
        self.goal = np.asarray(scenario.leader.goal, dtype=float)
        self.min_dist = self.clear = self.leader_clear = self.lead_dist = math.inf
        self.exc = 0.0
        self.collisions = self.leader_collisions = self.excursions = 0
        self.arrival: float | None = None
        self.step_dist, self.step_clear = math.inf, math.inf

    def add(self, state: State) -> None:
        """Measure ``state`` and fold it in."""
        self.step_dist = md = _min_distance(state.x)
        self.step_clear = cl = _clearance(state.x, self.sc)
        lead = leader_distance(state.x, state.x0)
        exc = box_excursion(state.x, *self.box)
        self.min_dist, self.clear = min(self.min_dist, md), min(self.clear, cl)
        self.leader_clear = min(self.leader_clear, _clearance(state.x0[None, :], self.sc))
        self.lead_dist, self.exc = min(self.lead_dist, lead), max(self.exc, exc)
        self.collisions += int(cl <= 0 or md < self.coll or lead < self.coll)
        self.leader_collisions += int(lead < self.coll)
        self.excursions += int(exc > 0)

    def check_arrival(self, t: float, state: State, at_last: bool) -> None:
        """Arrival: the leader at its last waypoint and every ``x_i - delta_i`` near the goal."""
        if self.arrival is not None or not at_last:
            return
        tol, radius = self.sc.leader.waypoint_tolerance, self.sc.sim.arrival_radius
        if np.linalg.norm(state.x0 - self.goal) <= tol:
            if np.max(tracking_errors(state.x, self.goal, self.offsets)) <= radius:
                self.arrival = t

    def metrics(self) -> _LoopMetrics:
        return _LoopMetrics(
            self.min_dist,
            self.clear,
            self.leader_clear,
            self.collisions,
            self.arrival,
            self.lead_dist,
            self.excursions,
            self.exc,
            self.leader_collisions,
        )


def _python_loop(
    scenario: Scenario,
    params: ProtocolParams,
    state: State,
    waypoints: NDArray[np.float64],
    steps: int,
    record_every: int,
    rec: Recorder,
    guard: GainGuard,
    progress: Callable[[int, int], None] | None,
) -> tuple[State, _LoopMetrics, float]:
    """The reference loop: one Python iteration per step (:func:`simulate` ``loop="python"``)."""
    dt = scenario.sim.dt
    step_fn = rk4_step if scenario.sim.integrator == "rk4" else euler_step
    tol = scenario.leader.waypoint_tolerance
    last = len(waypoints) - 1
    target = advance_waypoint(state.x0, waypoints, 0, tol)
    cand = refresh_candidates(None, state.x, params.rho, _SKIN)
    tally = _Tally(scenario, params.offsets)

    def record(t: float, s: State) -> None:
        stats = graph_stats(s.x, s.x0, params.rho)
        rec.add(t, s, target, stats, tally.step_dist, tally.step_clear)

    tally.add(state)
    guard.check(0.0, state.x, state.x0, cand)
    record(0.0, state)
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
        tally.add(state)
        tally.check_arrival(t, state, target == last)
        if step % record_every == 0:
            record(t, state)
        if progress is not None:
            progress(step, steps)
    if step % record_every:  # always keep the final state
        record(t, state)
    return state, tally.metrics(), loop0


class _Candidates:
    """The compiled loop's neighbour candidates: every pair up to ``ALL_PAIRS_N`` followers,
    else a Verlet list of reach ``rho + skin`` rebuilt by the caller's request."""

    def __init__(self, n: int, d: int, params: ProtocolParams, guard: GainGuard) -> None:
        from leadfollow.sim import stepper as st

        self.st, self.n, self.d, self.rho, self.guard = st, n, d, float(params.rho), guard
        self.verlet = n > st.ALL_PAIRS_N
        self.cand: CandidatePairs | None = None
        self.skin = _SKIN  # doubled while a step moves agents too far for the list (rare)
        self.stage_step = -1

    def lists(self, x: NDArray[np.float64]) -> Any:
        """The stepper's ``Lists`` for positions ``x`` (a fresh Verlet list, or every pair)."""
        st, n, g = self.st, self.n, self.guard
        if not self.verlet:
            i, j = st.all_pairs(n)
            bounds = st.GuardBounds(g.limit, g.k, g.gm, math.inf)
            return st.Lists(i, j, np.zeros((self.d, n)), math.inf, float(self.skin), bounds)
        self.cand = c = refresh_candidates(self.cand, x, self.rho, self.skin)
        cb = gershgorin_bound(n, c.i, c.j, np.ones(n)) if n > EXACT_GUARD_N else 0.0
        return st.Lists(
            np.ascontiguousarray(c.i, dtype=np.intp),
            np.ascontiguousarray(c.j, dtype=np.intp),
            np.ascontiguousarray(c.reference.T),
            float(c.reach),
            float(self.skin),
            st.GuardBounds(g.limit, g.k, g.gm, cb),
        )

    def rebuild(self, x: NDArray[np.float64], status: int, step: int) -> Any:
        """New lists after a REBUILD (the usual skin) or a STAGE (a fresh list at the step's
        start; twice at the same step: a wider one)."""
        if status == self.st.Status.STAGE:
            self.skin = 2.0 * self.skin if step == self.stage_step else _SKIN
            self.stage_step, self.cand = step, None
        else:
            self.skin = _SKIN
        return self.lists(x)


def _setup(
    scenario: Scenario,
    params: ProtocolParams,
    state: State,
    waypoints: NDArray[np.float64],
    steps: int,
    record_every: int,
    verlet: bool,
) -> Any:
    """The stepper's ``Setup``: the run's fixed arguments of the compiled loop."""
    from leadfollow.consensus.kernels import rate_constants
    from leadfollow.sim import stepper as st

    n, d = state.n, state.dim
    ws = scenario.workspace
    geo = st.Geometry(
        np.ascontiguousarray(ws.centers, dtype=float).reshape(-1, d),
        np.ascontiguousarray(ws.radii, dtype=float),
        np.asarray(ws.lower, dtype=float),
        np.asarray(ws.upper, dtype=float),
        verlet,
        float(params.d_b),
    )
    return st.Setup(
        n=n,
        total=steps,
        rk4=scenario.sim.integrator == "rk4",
        dt=float(scenario.sim.dt),
        offs=np.ascontiguousarray(params.offsets_t(n, d)),
        consts=rate_constants(params, d),
        geo=geo,
        rho=float(params.rho),
        waypoints=np.ascontiguousarray(waypoints, dtype=float),
        tol=float(scenario.leader.waypoint_tolerance),
        goal=np.asarray(scenario.leader.goal, dtype=float),
        arrival_radius=float(scenario.sim.arrival_radius),
        collision_dist=float(scenario.sim.collision_distance),
        record_every=int(record_every),
        deg=np.zeros(n, dtype=np.int64),
        parent=np.zeros(n + 1, dtype=np.int64),
    )


def _hand_rows(chunk: Any, state: State, rec: Recorder) -> None:
    """Hand the chunk's buffered rows to the recorder and empty the buffer."""
    from leadfollow.sim.stepper import IACC, REC_F, REC_I

    for r in range(int(chunk.iacc[IACC.ROWS])):
        f, i = chunk.rec_f[r], chunk.rec_i[r]
        stats = (int(i[REC_I.EDGES]), int(i[REC_I.LINKS]), int(i[REC_I.REACHABLE]))
        row = state.like(chunk.rec_y[r])
        t, md, cl = float(f[REC_F.T]), float(f[REC_F.MIN_DISTANCE]), float(f[REC_F.CLEARANCE])
        rec.add(t, row, int(i[REC_I.TARGET]), stats, md, cl)
    chunk.iacc[IACC.ROWS] = 0


def _chunk_metrics(chunk: Any, dt: float) -> _LoopMetrics:
    """The compiled loop's accumulators as the Summary's per-step figures."""
    from leadfollow.sim.stepper import ACC, IACC

    acc, iacc = chunk.acc, chunk.iacc
    return _LoopMetrics(
        min_distance=float(acc[ACC.MIN_DISTANCE]),
        clearance=float(acc[ACC.CLEARANCE]),
        leader_clearance=float(acc[ACC.LEADER_CLEARANCE]),
        collisions=int(iacc[IACC.COLLISIONS]),
        arrival=float(iacc[IACC.ARRIVAL_STEP] * dt) if iacc[IACC.ARRIVED] else None,
        min_leader_distance=float(acc[ACC.MIN_LEADER_DISTANCE]),
        excursions=int(iacc[IACC.EXCURSIONS]),
        max_excursion=float(acc[ACC.MAX_EXCURSION]),
        leader_collisions=int(iacc[IACC.LEADER_COLLISIONS]),
    )


def _compiled_loop(
    scenario: Scenario,
    params: ProtocolParams,
    state: State,
    waypoints: NDArray[np.float64],
    steps: int,
    record_every: int,
    rec: Recorder,
    guard: GainGuard,
    progress: Callable[[int, int], None] | None,
) -> tuple[State, _LoopMetrics, float]:
    """Many steps per call of :func:`leadfollow.sim.stepper.advance` (``loop="compiled"``).

    Python runs only at chunk boundaries: the recorder (rows buffered by the chunk), progress,
    the Verlet list rebuild, the exact gain guard when the fused bound reaches GM / k, and the
    error message of a failed state (:func:`leadfollow.sim.integrator.check_finite` on it).
    """
    from leadfollow.sim import stepper as st

    n, d, dt, size = state.n, state.dim, scenario.sim.dt, state.size
    cands = _Candidates(n, d, params, guard)
    setup = _setup(scenario, params, state, waypoints, steps, record_every, cands.verlet)
    rows = max(1, min(recorded_rows(steps, record_every), 256, (64 << 20) // (8 * size)))
    chunk = st.Chunk.new(size, n, d, rows, state.flat, guard.worst, guard.worst_t)
    acc, iacc, ACC, IACC = chunk.acc, chunk.iacc, st.ACC, st.IACC
    lists = cands.lists(state.x)
    reported, span = 0, max(record_every, 1) * rows  # steps per call: one record buffer
    loop0 = math.nan  # after the first call: step 0's metrics (and loading the compiled code)
    while True:
        end = 0 if math.isnan(loop0) else min(steps, int(iacc[IACC.STEP]) + span)
        status = st.advance(chunk, end=end, setup=setup, lists=lists)
        step = int(iacc[IACC.STEP])
        guard.worst, guard.worst_t = float(acc[ACC.WORST_RATIO]), float(acc[ACC.WORST_TIME])
        _hand_rows(chunk, state, rec)
        if status == st.Status.ERROR:
            t = float(acc[ACC.FAILED_TIME])
            check_finite(state.like(chunk.failed), t, previous=state, max_step=params.d_b, dt=dt)
            raise SimulationError(f"state failed the finite/jump test at t = {t:.6g}")
        if status == st.Status.GUARD:
            guard.check(step * dt, state.x, state.x0, cands.cand if cands.verlet else None)
            acc[ACC.WORST_RATIO], acc[ACC.WORST_TIME] = guard.worst, guard.worst_t
        if progress is not None:
            for s_ in range(max(reported, 1), step + 1):
                progress(s_, steps)
            reported = step + 1
        if status in (st.Status.REBUILD, st.Status.STAGE):
            lists = cands.rebuild(state.x, status, step)
            iacc[IACC.RATE_VALID] = 0  # a rate computed with the old list is stale
        elif status == st.Status.DONE and step >= steps:
            break
        if math.isnan(loop0) and status == st.Status.DONE:
            loop0 = time.perf_counter()
    return state, _chunk_metrics(chunk, dt), loop0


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
