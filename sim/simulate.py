"""The leader-follower run: plan the leader's path, check the gain, integrate, measure.

:func:`simulate` composes the packages: the leader's path from :mod:`planner` (OMPL RRT*),
the gain analysis from :mod:`consensus` (refusing a ``k`` outside the bound for every graph the
run can see, unless explicitly allowed), and a fixed-step RK4 or Euler loop over
:func:`leadfollow.sim.dynamics.rhs`, whose ρ-disk graph is rebuilt from the positions at every
evaluation.

Leader
    Its target is the current waypoint of the path; it moves on to the next one when within
    ``leader.waypoint_tolerance`` (checked after every step) and keeps the goal as its last
    target, where it stops.
Arrival
    The first time at which the leader has reached its last waypoint and every follower is
    within ``sim.arrival_radius`` of the goal.
Collisions
    Agents are points; a step counts as a collision when a follower is inside an obstacle or
    two followers are closer than ``sim.collision_distance``.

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
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.gain import GainReport
from leadfollow.consensus.neighbors import graph_stats, refresh_candidates
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.sim.analysis import analyse_scenario, check_magnitudes
from leadfollow.sim.budget import check_run
from leadfollow.sim.dynamics import Params, State, advance_waypoint, rhs
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.integrator import check_dt, check_finite, euler_step, rk4_step
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.scenario import Scenario, initial_positions
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "PAPER_ARRIVAL_TIME",
    "GainCheck",
    "SimulationResult",
    "Summary",
    "check_gain",
    "make_params",
    "simulate",
    "spawn_margins",
    "tty_progress",
]

#: Section IV: "The algorithm takes 35 s to achieve this."
PAPER_ARRIVAL_TIME = 35.0

#: Verlet skin of the neighbour list (reach rho + skin); rebuilt when agents moved skin/4.
_SKIN = 1.0


@dataclass(frozen=True)
class GainCheck:
    """The gain analysis the run was admitted with.

    Attributes
    ----------
    k, k_star, k_star_all_graphs, k_certified_switching : float
        The scenario's gain, k* on the initial graph, GM/(N+1) (every graph on N followers) and
        the largest k certified for arbitrary switching (NaN when not computed).
    bound : float
        The bound enforced: ``k_star_all_graphs``, i.e. every graph the run can see is stable
        when frozen (``k_certified_switching`` is reported, not enforced: it is sufficient,
        not necessary).
    ok : bool
        ``0 < k < bound``.
    sni : bool
    report : GainReport
    """

    k: float
    k_star: float
    k_star_all_graphs: float
    k_certified_switching: float
    bound: float
    ok: bool
    sni: bool
    report: GainReport


@dataclass(frozen=True)
class Summary:
    """What ``summary.json`` holds (see the module docstring for the definitions)."""

    scenario: str
    arrived: bool
    arrival_time: float | None
    paper_arrival_time: float
    min_agent_distance: float
    min_obstacle_clearance: float
    leader_min_clearance: float
    collisions: int
    final_tracking_error: float
    final_goal_distance: float
    k: float
    k_star: float | None
    k_star_all_graphs: float | None
    k_certified_switching: float | None
    gain_ok: bool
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
    waypoints: int
    wall_seconds: float
    plan_seconds: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (infinities become ``None``)."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None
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


def make_params(scenario: Scenario) -> Params:
    """The dynamics parameters, with C(s) realised by the consensus package (``control``)."""
    c = scenario.control
    ctrl = Controller(c.num, c.den)
    return Params(
        A=ctrl.A,
        B=ctrl.B,
        C=ctrl.C,
        D=ctrl.D,
        k=c.k,
        rho=c.rho,
        d_b=c.d_b,
        d_c=c.d_c,
        mu_b=c.mu_b,
        mu_c=c.mu_c,
        gamma=c.gamma,
        leader_gain=scenario.leader.gain,
        centers=scenario.workspace.centers,
        radii=scenario.workspace.radii,
        measure=c.obstacle_distance,  # type: ignore[arg-type]
    )


def _num(v: float | None) -> float:
    return math.nan if v is None else float(v)


def check_gain(scenario: Scenario, *, switching: bool = True) -> GainCheck:
    """Analyse the scenario's C(s) and k; the bound enforced is GM/(N+1) (every graph).

    The run's graph switches, so k* of the initial graph alone is not enough; GM/(N+1) is the
    k* of the densest graph on N followers (everyone within ρ of everyone), hence k below it
    keeps every frozen graph stable. The switching certificate is reported alongside.
    """
    analysis = analyse_scenario(scenario, switching=switching)
    rep = analysis.report
    k = scenario.control.k
    bound = _num(rep.k_star_all_graphs)
    ok = bool(rep.sni and 0 < k < bound)
    return GainCheck(
        k=k,
        k_star=_num(rep.k_star),
        k_star_all_graphs=bound,
        k_certified_switching=_num(rep.k_certified_switching),
        bound=bound,
        ok=ok,
        sni=bool(rep.sni),
        report=rep,
    )


class _Recorder:
    """Preallocated time series; one row per recorded step."""

    def __init__(self, rows: int, n: int, d: int, nc: int) -> None:
        self.t = np.empty(rows)
        self.pos = np.empty((rows, n + 1, d))
        self.z = np.empty((rows, n, d, nc))
        self.target = np.empty(rows, dtype=np.intp)
        self.edges = np.empty(rows, dtype=np.intp)
        self.links = np.empty(rows, dtype=np.intp)
        self.reach = np.empty(rows, dtype=np.intp)
        self.min_dist = np.empty(rows)
        self.min_clear = np.empty(rows)
        self.rows = 0

    def add(self, t: float, s: State, target: int, stats, min_dist: float, clear: float) -> None:
        r = self.rows
        self.t[r] = t
        self.pos[r, 0] = s.x0
        self.pos[r, 1:] = s.x
        self.z[r] = s.z
        self.target[r] = target
        self.edges[r] = stats.n_edges
        self.links[r] = stats.n_leader_links
        self.reach[r] = stats.n_reachable
        self.min_dist[r] = min_dist
        self.min_clear[r] = clear
        self.rows += 1


def _min_distance(x: NDArray[np.float64]) -> float:
    if len(x) < 2:
        return math.inf
    dist, _ = cKDTree(x).query(x, k=2)
    return float(dist[:, 1].min())


def _clearance(x: NDArray[np.float64], scenario: Scenario) -> float:
    ws = scenario.workspace
    return float(ws.clearance(x).min()) if ws.n_obstacles else math.inf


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
        else f"k = {gain.k:g} is outside the gain bound 0 < k < {gain.bound:.4g} (GM/(N+1))"
    )
    return f"{head}: {why}, so the closed loop may diverge; lower control.k (not sim.dt)"


def simulate(
    scenario: Scenario,
    *,
    plan: PlanResult | None = None,
    allow_unstable_gain: bool = False,
    record_every: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run the scenario end to end.

    Parameters
    ----------
    scenario : Scenario
    plan : PlanResult, optional
        A leader path already planned for this scenario (sweeps share one); planned otherwise.
    allow_unstable_gain : bool
        Run even when k is outside the bound (a warning is issued): how a user demonstrates
        instability.
    record_every : int
        Record every n-th step (the summary metrics use every step).
    progress : callable, optional
        Called as ``progress(step, total)`` after each step.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ScenarioError
        k outside the bound (without ``allow_unstable_gain``), C(s) not SNI, or a time step
        too large for the repulsion gains.
    leadfollow.planner.errors.PlanningError
        No leader path.
    SimulationError
        The state became non-finite or exploded.
    """
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ScenarioError("record_every", record_every, "an integer >= 1")
    wall0 = time.perf_counter()
    check_run(scenario, record_every)  # sizes first: nothing below allocates beyond this
    check_magnitudes(scenario)
    gain = check_gain(scenario)
    if not gain.ok:
        why = (
            f"C(s) is not SNI ({gain.report.sni_reason})"
            if not gain.sni
            else f"k = {gain.k:g} is outside 0 < k < {gain.bound:.4g} = GM/(N+1), the bound "
            f"for every graph on {scenario.followers.count} followers (k* on the initial graph"
            f" = {gain.k_star:.4g})"
        )
        if not allow_unstable_gain:
            c = scenario.control
            raise ScenarioError(
                "control.k" if gain.sni else "control.controller",
                gain.k if gain.sni else {"num": list(c.num), "den": list(c.den)},
                f"a stable gain: {why}; pass --allow-unstable-gain to run anyway",
            )
        warnings.warn(f"running with an unstable gain: {why}", RuntimeWarning, stacklevel=2)
    params = make_params(scenario)
    n, d = scenario.followers.count, scenario.dim
    dt, duration = scenario.sim.dt, scenario.sim.duration
    x = initial_positions(scenario)
    sep, clear = spawn_margins(scenario, x)
    try:
        check_dt(
            dt,
            params,
            n,
            method=scenario.sim.integrator,  # type: ignore[arg-type]
            min_separation=sep,
            min_clearance=clear,
        )
    except ScenarioError as exc:
        raise ScenarioError("sim.dt", dt, exc.expected) from None
    if plan is None:
        plan = plan_scenario(scenario)
    waypoints = plan.waypoints
    state = State.pack(np.asarray(scenario.leader.start, dtype=float), x, nc=params.nc)

    steps = round(duration / dt)
    if abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        steps = math.ceil(duration / dt)
    rows = steps // record_every + 2  # t = 0, every record_every-th step, the final one
    rec = _Recorder(rows, n, d, params.nc)
    step_fn = rk4_step if scenario.sim.integrator == "rk4" else euler_step
    tol = scenario.leader.waypoint_tolerance
    goal = np.asarray(scenario.leader.goal, dtype=float)
    last = len(waypoints) - 1
    target = advance_waypoint(state.x0, waypoints, 0, tol)
    cand = refresh_candidates(None, state.x, params.rho, _SKIN)

    def stats_of(s: State):
        return graph_stats(s.x, s.x0, params.rho)

    min_dist = _min_distance(state.x)
    clear = _clearance(state.x, scenario)
    global_min_dist, global_clear = min_dist, clear
    leader_clear = _clearance(state.x0[None, :], scenario)
    collisions = int(clear <= 0 or min_dist < scenario.sim.collision_distance)
    rec.add(0.0, state, target, stats_of(state), min_dist, clear)
    arrival: float | None = None
    t = 0.0
    for step in range(1, steps + 1):
        wp = waypoints[target]

        def f(tt: float, s: State, _wp=wp, _nb=cand) -> State:
            return rhs(tt, s, params, _wp, neighbors=_nb)

        new = step_fn(f, t, state, dt)
        t = step * dt
        try:
            check_finite(new, t, previous=state, max_step=params.d_b, dt=dt)
        except SimulationError as exc:
            if gain.ok:
                raise
            raise SimulationError(_unstable_gain_failure(str(exc), gain)) from None
        state = new
        cand = refresh_candidates(cand, state.x, params.rho, _SKIN)
        target = advance_waypoint(state.x0, waypoints, target, tol)
        min_dist = _min_distance(state.x)
        clear = _clearance(state.x, scenario)
        global_min_dist = min(global_min_dist, min_dist)
        global_clear = min(global_clear, clear)
        leader_clear = min(leader_clear, _clearance(state.x0[None, :], scenario))
        if clear <= 0 or min_dist < scenario.sim.collision_distance:
            collisions += 1
        if (
            arrival is None
            and target == last
            and np.linalg.norm(state.x0 - goal) <= tol
            and np.max(np.linalg.norm(state.x - goal, axis=1)) <= scenario.sim.arrival_radius
        ):
            arrival = t
        if step % record_every == 0:
            rec.add(t, state, target, stats_of(state), min_dist, clear)
        if progress is not None:
            progress(step, steps)
    if rec.t[rec.rows - 1] != t:  # always keep the final state
        rec.add(t, state, target, stats_of(state), min_dist, clear)
    r = rec.rows
    tracking = np.linalg.norm(state.x - state.x0, axis=1)
    summary = Summary(
        scenario=scenario.name,
        arrived=arrival is not None,
        arrival_time=arrival,
        paper_arrival_time=PAPER_ARRIVAL_TIME,
        min_agent_distance=global_min_dist,
        min_obstacle_clearance=global_clear,
        leader_min_clearance=leader_clear,
        collisions=collisions,
        final_tracking_error=float(tracking.max()),
        final_goal_distance=float(np.max(np.linalg.norm(state.x - goal, axis=1))),
        k=gain.k,
        k_star=gain.k_star,
        k_star_all_graphs=gain.k_star_all_graphs,
        k_certified_switching=gain.k_certified_switching,
        gain_ok=gain.ok,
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
        waypoints=len(waypoints),
        wall_seconds=time.perf_counter() - wall0,
        plan_seconds=plan.seconds,
    )
    return SimulationResult(
        t=rec.t[:r].copy(),
        positions=rec.pos[:r].copy(),
        controller_states=rec.z[:r].copy(),
        targets=rec.target[:r].copy(),
        edges=rec.edges[:r].copy(),
        leader_links=rec.links[:r].copy(),
        reachable=rec.reach[:r].copy(),
        min_distance=rec.min_dist[:r].copy(),
        min_clearance=rec.min_clear[:r].copy(),
        waypoints=np.asarray(waypoints, dtype=float),
        summary=summary,
        plan=plan,
        gain=gain,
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
