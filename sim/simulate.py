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
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from leadfollow.consensus.backend import compiled_kernels
from leadfollow.consensus.graph import (
    gershgorin_bound,
)
from leadfollow.consensus.leader_info import (
    RelaySent,
    RelayState,
    relay_round,
    relay_round_delayed,
    relay_sent_round,
)
from leadfollow.consensus.neighbors import (
    CandidatePairs,
    graph_stats,
    leader_links,
    radius_pairs,
    refresh_candidates,
)
from leadfollow.consensus.params import ProtocolParams
from leadfollow.consensus.protocol import FilterHold, RelayInput, leader_law
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.sim.admission import (
    Admission,
    admit,
    check_gain,
    guarded_lambda,
    resolve_record_every,
    spawn_margins,
    unstable_gain_failure,
)
from leadfollow.sim.dynamics import State, advance_waypoint, make_params, rhs
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.guard import EXACT_GUARD_N, GainGuard
from leadfollow.sim.integrator import check_finite, euler_step, rk4_step
from leadfollow.sim.metrics import box_excursion, leader_distance, tracking_errors
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.recording import Recorder, recorded_rows
from leadfollow.sim.results import SimulationResult, Summary
from leadfollow.sim.scenario import Scenario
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
        plan = plan_scenario(scenario, problem=adm.leader.problem)
    params, gain, steps = adm.params, adm.gain, adm.steps
    n, d = scenario.followers.count, scenario.dim
    start = np.asarray(scenario.leader.start, dtype=float)
    state = State.pack(start, adm.positions, nc=params.nc, nl=params.nl, heading=adm.headings)
    rows = recorded_rows(steps, adm.record_every)
    rec = Recorder(
        rows, n, d, params.nc, directory=record_dir, leader_info=params.leader_info,
        headings=params.unicycle,
    )  # fmt: skip
    _recorders.append(rec)
    guard = _gain_guard(adm, allow_unstable_gain)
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
    summary = _summary(adm, plan, state, m, guard, (wall0, loop0), recording.arrays)
    return SimulationResult(
        **recording.arrays,
        waypoints=np.asarray(plan.waypoints, dtype=float),
        summary=summary,
        plan=plan,
        gain=gain,
        scenario=scenario,
        files=recording.files,
    )


def _gain_guard(adm: Admission, allow_unstable_gain: bool) -> GainGuard:
    """The run's :class:`GainGuard`, with the delay's margin too ("all" model)."""
    params, n = adm.params, adm.scenario.followers.count
    guard = GainGuard(n, params.k, adm.gain.gain_margin, params.rho, allow_unstable_gain)
    if adm.delay is not None and adm.delay.model == "all":
        from leadfollow.consensus.controller import Controller

        c = adm.scenario.control
        guard.set_delay(
            adm.delay.delay, adm.delay.k_tau, Controller.from_coefficients(c.num, c.den)
        )
        if params.leader_info == "observer":  # its error's margin too, on the same bound
            guard.set_observer_delay(adm.delay.delay, params.observer_gain)
    return guard


def _summary(
    adm: Admission,
    plan: PlanResult,
    state: State,
    m: _LoopMetrics,
    guard: GainGuard,
    clock: tuple[float, float],
    series: dict[str, Any],
) -> Summary:
    """The run's :class:`Summary` from its admission, plan, final state, loop metrics and
    recorded series (the leader-information figures)."""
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
        **_leader_summary(adm, series),
        **_delay_summary(adm),
        **_safety_summary(adm, m),
        **_body_summary(adm, m, steps),
    )


def _body_summary(adm: Admission, m: _LoopMetrics, steps: int) -> dict[str, Any]:
    """The Summary's body-model fields (only ``model`` for point followers)."""
    p = adm.params
    if not p.unicycle:
        return {"model": p.model}
    return {
        "model": p.model,
        "lookahead": p.lookahead,
        "saturated_steps": m.saturated_steps,
        "saturated_fraction": m.saturated_steps / steps if steps else 0.0,
    }


def _leader_summary(adm: Admission, series: dict[str, Any]) -> dict[str, Any]:
    """The Summary's leader-information fields from the recorded series."""

    def peak(name: str) -> float | None:
        a = np.asarray(series[name], dtype=float)
        return float(np.nanmax(a)) if np.isfinite(a).any() else None

    def last(name: str) -> float | None:
        v = float(series[name][-1])
        return v if math.isfinite(v) else None

    info = adm.leader_info
    out: dict[str, Any] = {
        "leader_info": adm.params.leader_info,
        "leader_info_guarantee": info.text if info is not None else "",
        "max_leader_lag": peak("leader_lag"),
        "final_leader_lag": last("leader_lag"),
    }
    if "estimate_error" in series:
        out["max_estimate_error"] = peak("estimate_error")
        out["final_estimate_error"] = last("estimate_error")
    if "relay_age" in series:
        out["max_relay_age"] = peak("relay_age")
        out["final_relay_pinned"] = int(series["relay_pinned"][-1])
    return out


class _LeadFigures:
    """The leader-information figures of a recorded row (both loops): the group's lag
    ``|mean(x_i - delta_i) - x_0|`` and the observer's ``max_i |v_hat_i - u_0|``."""

    def __init__(self, params: ProtocolParams, waypoints: NDArray[np.float64]) -> None:
        self.params, self.waypoints = params, waypoints
        #: the offsets axis-major, as the state's ``xt`` (the mean runs along contiguous rows)
        o = params.offsets
        self._offsets_t = None if o is None else params.offsets_t(*o.shape)

    def of(
        self, s: State, target: int, age: float = math.nan, pinned: int = 0
    ) -> tuple[float, float, float, int]:
        p = self.params
        slots_t = s.xt if self._offsets_t is None else s.xt - self._offsets_t
        lag = float(np.linalg.norm(slots_t.mean(axis=1) - s.x0)) if s.n else math.nan
        err = math.nan
        if p.leader_info == "observer" and s.n:
            u0 = leader_law(s.x0, self.waypoints[target], p, backend="numpy")
            err = float(np.sqrt(np.max(np.sum((s.w[:, :, 0] - u0) ** 2, axis=1))))
        return lag, err, age, pinned


def _delay_summary(adm: Admission) -> dict[str, Any]:
    """The Summary's delay fields (issue 20)."""
    c, r = adm.scenario.control, adm.delay
    out: dict[str, Any] = {"delay": c.delay, "delay_model": c.delay_model}
    if r is not None:
        out.update(tau_star=r.tau_star, tau_star_exact=r.exact, delay_k_max=r.k_max)
        out.update(observer_tau_star=r.observer_tau)
    return out


def _safety_summary(adm: Admission, m: _LoopMetrics) -> dict[str, Any]:
    """The Summary's CBF filter fields (issue 19; only ``safety`` under ``"apf"``)."""
    c, sim = adm.scenario.control, adm.scenario.sim
    if c.safety == "apf":
        return {"safety": "apf"}
    bound = None
    margin = adm.params.body_margin  # unicycles: the points are kept D_s + 2 d apart
    if c.max_speed is not None:
        from leadfollow.consensus.cbf import separation_bound

        held = sim.integrator == "euler" or c.cbf_update == "step"  # one filter per step
        method: Literal["euler", "rk4"] = "euler" if held else "rk4"
        speed = 2.0 * c.max_speed * math.sqrt(adm.scenario.dim)  # |u|_2 <= sqrt(d) |u|_inf
        b = separation_bound(c.safety_distance + margin, c.cbf_alpha, sim.dt, speed, method)
        bound = max(0.0, b.min_distance - margin)  # the bodies', each within d of its point
    return {
        "safety": c.safety,
        "safety_distance": c.safety_distance,
        "unsafe_steps": m.unsafe_steps,
        "infeasible_steps": m.infeasible_steps,
        "max_cbf_violation": m.max_violation,
        "cbf_separation_bound": bound,
        "cbf_update": c.cbf_update,
    }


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
    infeasible_steps: int = 0  #: steps with a relaxed CBF QP at some stage
    unsafe_steps: int = 0  #: steps with two agents closer than D_s (filtered runs)
    max_violation: float = 0.0  #: the largest relaxation violation
    saturated_steps: int = 0  #: steps with a saturated unicycle at some stage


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

    def __init__(self, scenario: Scenario, params: ProtocolParams) -> None:
        self.sc, self.offsets = scenario, params.offsets
        self.coll = scenario.sim.collision_distance
        self.box = (np.asarray(scenario.workspace.lower), np.asarray(scenario.workspace.upper))
        self.goal = np.asarray(scenario.leader.goal, dtype=float)
        self.min_dist = self.clear = self.leader_clear = self.lead_dist = math.inf
        self.exc = 0.0
        self.collisions = self.leader_collisions = self.excursions = 0
        self.arrival: float | None = None
        self.step_dist, self.step_clear = math.inf, math.inf
        self.safe = params.safety_distance + params.body_margin if params.filtered else 0.0
        self.unsafe = self.infeasible = self.saturated = 0
        self.violation = 0.0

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
        self.unsafe += int(md < self.safe or lead < self.safe)

    def add_filter(self, stats: NDArray[np.float64]) -> None:
        """A step's CBF figures (``closed_loop``'s ``safety_stats`` over its stages)."""
        self.infeasible += int(stats[0] > 0)
        self.violation = max(self.violation, float(stats[1]))

    def add_saturation(self, stats: NDArray[np.float64]) -> None:
        """A step's unicycle figure (``closed_loop``'s ``saturation_stats`` over its stages)."""
        self.saturated += int(stats[0] > 0)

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
            self.infeasible,
            self.unsafe,
            self.violation,
            self.saturated,
        )


class _Relay:
    """The reference loop's relay packets (``control.leader_info = "relay"``): a round every
    ``control.relay_period`` steps, on the state at the step's start (``leadfollow.sim.stepper``
    does the same in compiled code). The estimates ``x0_hat`` are the state's ``w`` block.
    With ``control.delay`` a round hears what was sent ``shift`` rounds before
    (``leadfollow.consensus.leader_info.relay_round_delayed``), kept in ``ring``."""

    def __init__(self, scenario: Scenario, params: ProtocolParams, n: int, d: int) -> None:
        self.params, self.period = params, int(scenario.control.relay_period)
        self.u0, self.stamp = np.zeros((n, d)), np.full(n, -np.inf)
        self.since = np.full(n, np.inf)  # the step of each follower's first packet
        self.shift = relay_sent_round(self.period * scenario.sim.dt, params.delay)
        self.ring: dict[int, RelaySent] = {}

    def round(self, step: int, t: float, state: State, target: NDArray[np.float64]) -> None:
        """A round at ``step`` (every ``period``-th): the freshest packet over one hop."""
        if step % self.period:
            return
        p, r = self.params, step // self.period
        pairs = radius_pairs(state.x, p.rho)
        mask = leader_links(state.x, state.x0, p.rho)
        u0 = leader_law(state.x0, target, p, backend="numpy")
        held = RelayState(state.w[:, :, 0].copy(), self.u0, self.stamp)
        if self.shift:
            sent = self.ring.pop(r - self.shift, None)
            new = relay_round_delayed(held, sent, t, (pairs.i, pairs.j), mask)
            packets = RelayState(new.x0.copy(), new.u0.copy(), new.stamp.copy())
            self.ring[r] = RelaySent(packets, state.x0.copy(), u0, t)
        else:
            new = relay_round(held, state.x0, u0, t, (pairs.i, pairs.j), mask)
        state.w[:, :, 0] = new.x0
        self.u0, self.stamp = new.u0, new.stamp
        self.since[np.isfinite(new.stamp) & np.isinf(self.since)] = step

    def figures(self, t: float) -> tuple[float, int]:
        """The oldest held packet's age at ``t`` (NaN: none held) and the pinned count."""
        pinned = np.isfinite(self.stamp)
        n = int(np.count_nonzero(pinned))
        return (float(np.max(t - self.stamp[pinned])) if n else math.nan), n

    def input(self) -> RelayInput:
        """The packets as the follower law reads them."""
        pinned = np.isfinite(self.stamp)
        return RelayInput(np.where(pinned[:, None], self.u0, 0.0), pinned)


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
    tally = _Tally(scenario, params)
    relay = _Relay(scenario, params, state.n, state.dim) if params.leader_info == "relay" else None
    if relay is not None:
        relay.round(0, 0.0, state, waypoints[target])

    def pins() -> NDArray[np.bool_] | None:
        return None if relay is None else relay.input().pinned

    lead = _LeadFigures(params, waypoints)
    line = _history(params, state, dt, steps)
    hold = FilterHold.new(state.n, state.dim) if params.filter_held else None

    def record(t: float, s: State) -> None:
        stats = graph_stats(s.x, s.x0, params.rho)
        age, pinned = relay.figures(t) if relay is not None else (math.nan, 0)
        figures = lead.of(s, target, age, pinned)
        rec.add(t, s, target, stats, tally.step_dist, tally.step_clear, figures)

    tally.add(state)
    guard.check(0.0, state.x, state.x0, cand, pins())
    record(0.0, state)
    t = 0.0
    loop0 = time.perf_counter()
    for step in range(1, steps + 1):
        wp = waypoints[target]

        r_in = relay.input() if relay is not None else None
        stats = np.zeros(2) if params.filtered else None
        sat = np.zeros(1) if params.unicycle else None

        def f(
            tt: float,
            s: State,
            _wp: NDArray[np.float64] = wp,
            _nb: CandidatePairs = cand,
            _r: RelayInput | None = r_in,
            _st: NDArray[np.float64] | None = stats,
            _sa: NDArray[np.float64] | None = sat,
            _t0: float = t,
        ) -> State:
            return rhs(
                tt, s, params, _wp, neighbors=_nb, relay=_r, safety_stats=_st,
                saturation_stats=_sa, filter_hold=None if hold is None else hold.at(tt == _t0),
            )  # fmt: skip

        since = relay.since if relay is not None else None
        fn = (
            f
            if line is None
            else _delayed_rhs(line, params, wp, cand, t, step - 1, r_in, since, stats, sat, hold)
        )
        new = step_fn(fn, t, state, dt)
        if stats is not None:
            tally.add_filter(stats)
        if sat is not None:
            tally.add_saturation(sat)
        t = step * dt
        check_finite(new, t, previous=state, max_step=params.d_b, dt=dt)
        state = new
        cand = refresh_candidates(cand, state.x, params.rho, _SKIN)
        target = advance_waypoint(state.x0, waypoints, target, tol)
        if relay is not None:  # the next step's round, on this state (the guard sees it)
            relay.round(step, t, state, waypoints[target])
        guard.check(t, state.x, state.x0, cand, pins())
        tally.add(state)
        tally.check_arrival(t, state, target == last)
        if step % record_every == 0:
            record(t, state)
        if progress is not None:
            progress(step, steps)
    if step % record_every:  # always keep the final state
        record(t, state)
    return state, tally.metrics(), loop0


def _history(params: ProtocolParams, state: State, dt: float, steps: int) -> Any:
    """The reference loop's :class:`leadfollow.sim.history.DelayHistory` (None: no delay)."""
    if not params.delay:
        return None
    from leadfollow.sim.history import DelayHistory

    n, d = state.n, state.dim
    lead = d + d * n * (1 + state.nc)
    return DelayHistory(d, n, params.delay, dt, steps, lead=lead, nl=state.nl)


def _delayed_rhs(
    line: Any,
    params: ProtocolParams,
    wp: NDArray[np.float64],
    cand: CandidatePairs,
    t0: float,
    step: int,
    relay: RelayInput | None = None,
    since: NDArray[np.float64] | None = None,
    stats: NDArray[np.float64] | None = None,
    sat: NDArray[np.float64] | None = None,
    hold: FilterHold | None = None,
) -> Callable[[float, State], State]:
    """The right-hand side of step ``step`` (from ``t0``) with the delayed inputs: each
    stage reads the history at its step time (``step``, ``+ 1/2``, ``+ 1``, from the stage's
    time), and the first stage stores the step's slot and rate in it (as the compiled
    loop's ``_push_history``). ``since``: the relay's first-packet steps (its pins then);
    ``hold``: the CBF filter held over the step (filtered at its first stage)."""
    dt = line.dt

    def f(tt: float, s: State) -> State:
        frac = round(2.0 * (tt - t0) / dt) / 2.0
        late = line.delayed(step + frac, since)
        out = rhs(
            tt, s, params, wp, neighbors=cand, relay=relay, delayed=late, safety_stats=stats,
            saturation_stats=sat, filter_hold=None if hold is None else hold.at(frac == 0.0),
        )  # fmt: skip
        if frac == 0.0:
            line.push_state(step, s.flat, out.flat)
        return out

    return f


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
        #: the obstacles as the closed loop reads them (centres, radii, squared reach): the
        #: per-follower lists of the threaded passes (set by the loop from its constants)
        self.obstacles = (np.empty((0, d)), np.empty(0), np.empty(0))
        #: the CBF filter's pair reach, for its cut rows (``inf``: no filter; set likewise)
        self.filter_reach = math.inf

    def lists(self, x: NDArray[np.float64]) -> Any:
        """The stepper's ``Lists`` for positions ``x`` (a fresh Verlet list, or every pair)."""
        from leadfollow.consensus.adjacency import build_adjacency

        st, n, g = self.st, self.n, self.guard
        if not self.verlet:
            i, j = st.all_pairs(n)
            bounds = st.GuardBounds(g.limit, g.k, g.gm, math.inf)
            return st.Lists(i, j, np.zeros((self.d, n)), math.inf, float(self.skin), bounds)
        self.cand = c = refresh_candidates(self.cand, x, self.rho, self.skin)
        cb = gershgorin_bound(n, c.i, c.j, np.ones(n)) if n > EXACT_GUARD_N else 0.0
        ci = np.ascontiguousarray(c.i, dtype=np.intp)
        cj = np.ascontiguousarray(c.j, dtype=np.intp)
        ref = np.ascontiguousarray(c.reference.T)
        # the stage check keeps every follower within (reach - rho) / 2 of ref: the obstacle
        # lists' margin
        margin = 0.5 * (float(c.reach) - self.rho)
        adj = build_adjacency(ci, cj, ref, *self.obstacles, margin, self.filter_reach)
        bounds = st.GuardBounds(g.limit, g.k, g.gm, cb)
        return st.Lists(ci, cj, ref, float(c.reach), float(self.skin), bounds, adj)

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
    from leadfollow.sim.history import HistoryBuffers

    n, d = state.n, state.dim
    lead = d + d * n * (1 + params.nc)  # the leader-information block in the packed state
    hist = HistoryBuffers.new(params.delay, scenario.sim.dt, steps, n, d, lead=lead, nl=params.nl)
    late = hist.delayed_views(n, d) if params.delay else None
    period = scenario.control.relay_period if params.leader_info == "relay" else 0
    shift = relay_sent_round(period * scenario.sim.dt, params.delay) if period else 0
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
        consts=rate_constants(
            params, d, delayed=late, filter_hold=np.zeros((d, n)) if params.filter_held else None
        ),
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
        li=st.LeaderInfo.new(n, d, period, shift),
        hist=hist,
        safety_dist=float(params.safety_distance + params.body_margin) if params.filtered else 0.0,
    )


def _hand_rows(chunk: Any, state: State, rec: Recorder, lead: _LeadFigures) -> None:
    """Hand the chunk's buffered rows to the recorder and empty the buffer."""
    from leadfollow.sim.stepper import IACC, REC_F, REC_I

    for r in range(int(chunk.iacc[IACC.ROWS])):
        f, i = chunk.rec_f[r], chunk.rec_i[r]
        stats = (int(i[REC_I.EDGES]), int(i[REC_I.LINKS]), int(i[REC_I.REACHABLE]))
        row = state.like(chunk.rec_y[r])
        t, md, cl = float(f[REC_F.T]), float(f[REC_F.MIN_DISTANCE]), float(f[REC_F.CLEARANCE])
        tgt = int(i[REC_I.TARGET])
        figures = lead.of(row, tgt, float(f[REC_F.RELAY_AGE]), int(i[REC_I.PINNED]))
        rec.add(t, row, tgt, stats, md, cl, figures)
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
        infeasible_steps=int(iacc[IACC.INFEASIBLE]),
        unsafe_steps=int(iacc[IACC.UNSAFE]),
        max_violation=float(acc[ACC.MAX_VIOLATION]),
        saturated_steps=int(iacc[IACC.SATURATED]),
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
    from leadfollow.consensus.kernels import filter_reach, obstacle_reach2
    from leadfollow.sim import stepper as st

    n, d, dt, size = state.n, state.dim, scenario.sim.dt, state.size
    cands = _Candidates(n, d, params, guard)
    setup = _setup(scenario, params, state, waypoints, steps, record_every, cands.verlet)
    c = setup.consts
    cands.obstacles = (c.centers, c.radii, obstacle_reach2(c))
    cands.filter_reach = filter_reach(c)
    rows = max(1, min(recorded_rows(steps, record_every), 256, (64 << 20) // (8 * size)))
    chunk = st.Chunk.new(size, n, d, rows, state.flat, guard.worst, guard.worst_t)
    acc, iacc, ACC, IACC = chunk.acc, chunk.iacc, st.ACC, st.IACC
    lists = cands.lists(state.x)
    lead = _LeadFigures(params, waypoints)
    reported, span = 0, max(record_every, 1) * rows  # steps per call: one record buffer
    loop0 = math.nan  # after the first call: step 0's metrics (and loading the compiled code)
    while True:
        end = 0 if math.isnan(loop0) else min(steps, int(iacc[IACC.STEP]) + span)
        status = st.advance(chunk, end=end, setup=setup, lists=lists)
        step = int(iacc[IACC.STEP])
        guard.worst, guard.worst_t = float(acc[ACC.WORST_RATIO]), float(acc[ACC.WORST_TIME])
        _hand_rows(chunk, state, rec, lead)
        if status == st.Status.ERROR:
            t = float(acc[ACC.FAILED_TIME])
            check_finite(state.like(chunk.failed), t, previous=state, max_step=params.d_b, dt=dt)
            raise SimulationError(f"state failed the finite/jump test at t = {t:.6g}")
        if status == st.Status.GUARD:
            pinned = setup.li.rpin > 0 if setup.li.period > 0 else None
            guard.check(step * dt, state.x, state.x0, cands.cand if cands.verlet else None, pinned)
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
