"""One admission path: every check a run must pass before its first step, in one order.

:func:`admit` is called by :func:`leadfollow.sim.simulate.simulate`, by ``leadfollow scenario
check`` (which prints one line per stage from the :class:`Admission` it returns) and by
:func:`leadfollow.sim.sweep.grid.build_sweep` for every run of a sweep, so the three accept and
refuse the same inputs with the same field and message. The stages, in order:

1. sizes: the spawn region's room, the step cap ``MAX_STEPS`` and the memory of the state and
   the gain analysis (:func:`leadfollow.sim.budget.check_run`); with a recording stride (a run),
   the recorded series' memory or disk;
2. magnitudes: k and C(s) (:func:`leadfollow.sim.analysis.check_magnitudes`) and the repulsion
   gains ``control.mu_b`` and ``control.mu_c`` (at most ``MAX_MAGNITUDE``; 0 switches a
   repulsion off);
3. the leader: start and goal outside ``planner.clearance`` of every obstacle, and in 2-D the
   goal reachable in the exact tangent graph (refused as ``leader.goal``: obstacles sealing
   the start or the goal off);
4. the followers' spawn, drawn once;
5. the gain on the initial graph of that spawn (spectrum once): C(s) not SNI
   (``control.controller``), some follower unable to hear the leader (``followers``) or k not
   below k* (``control.k``) are refused unless ``allow_unstable_gain`` (a sweep, or
   ``--allow-unstable-gain``: then they are reported in :attr:`Admission.waived`);
   With ``control.delay > 0`` and the ``"all"`` model, a delay at or above ``tau*`` of the
   initial graph (:func:`leadfollow.sim.delay_check.delay_report`; on ``H_relay`` with the
   relay) is refused the same way, as ``control.delay`` (waivable); with the observer and
   the ``"all"`` model also a delay at or above the observer's
   ``pi / (2 gamma_v lambda_max(H))``;
6. the dynamics parameters (:func:`leadfollow.sim.dynamics.make_params`);
7. the time step against the stiffest repulsion at the spawn (pair, leader when
   ``control.leader_repulsion``, obstacles and walls) and the consensus modes the run can reach
   (:func:`leadfollow.sim.integrator.max_stable_dt_hint`), refused as ``sim.dt``; with
   ``control.leader_info = "observer"`` also the observer's stiffest mode,
   ``dt gamma_v lambda_max <= RK4_REAL_LIMIT`` (2 for Euler) with ``lambda_max`` at most
   ``GM / k`` with the guard on (what it lets through) and ``N + 1`` (every graph).

With ``control.leader_info`` other than ``"direct"``, stage 5 also analyses the mode on the
initial graph (:class:`LeaderInfoCheck`: what the mode guarantees, printed by ``scenario
check``, ``gain`` and ``simulate``); a relay's ``H_relay = L + diag(pinned)`` has its own
``k*_relay = GM / lambda_max(H_relay)``, and ``k`` at or above it is refused as ``control.k``
(waivable like the other gain refusals).

Errors are :class:`leadfollow.sim.errors.ScenarioError` (field, value, expected); nothing here
reads an error's text.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> a = admit(load_scenario("paper"), switching=False)
>>> a.steps, a.gain.ok, a.dt_hint.limiting, a.positions.shape
(6000, True, 'pair repulsion', (4, 2))
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import time
from dataclasses import dataclass

import numpy as np
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.graph import ExtremeEigenvalues
from leadfollow.consensus.leader_info import (
    RK4_REAL_LIMIT,
    ObserverReport,
    RelayReport,
    observer_analysis,
    relay_analysis,
    relay_sent_round,
)
from leadfollow.consensus.neighbors import leader_links, radius_pairs
from leadfollow.consensus.params import ProtocolParams
from leadfollow.planner.errors import PlannerInputError, PlanningError
from leadfollow.planner.exact_path import EXACT_PLANNER, check_waypoint_count
from leadfollow.planner.ompl_backend import PlanningProblem
from leadfollow.sim.analysis import MAX_MAGNITUDE, analyse_scenario, check_magnitudes
from leadfollow.sim.budget import RunEstimate, check_run, run_steps
from leadfollow.sim.delay_check import DelayReport, delay_report
from leadfollow.sim.dynamics import make_params
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.integrator import DtHint, dt_refusal, max_stable_dt_hint
from leadfollow.sim.metrics import leader_distance
from leadfollow.sim.planning import planning_problem
from leadfollow.sim.recording import auto_record_every
from leadfollow.sim.results import GainCheck
from leadfollow.sim.scenario import (
    Scenario,
    check_spawn_room,
    initial_headings,
    initial_positions,
)
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "NO_RECORDING",
    "Admission",
    "GainCheck",
    "GainRefusal",
    "LeaderCheck",
    "LeaderInfoCheck",
    "SpawnMargins",
    "admit",
    "check_gain",
    "check_leader_info",
    "delay_refusal",
    "gain_refusal",
    "guarded_lambda",
    "resolve_record_every",
    "scenario_delay",
    "spawn_margins",
    "unstable_gain_failure",
]

#: The stride used to check the sizes a scenario needs whatever it records (no recorded series).
NO_RECORDING = 10**9


# ---------------------------------------------------------------------------------------
# The gain
# ---------------------------------------------------------------------------------------
def _num(v: float | None) -> float:
    return math.nan if v is None else float(v)


def check_gain(
    scenario: Scenario,
    *,
    switching: bool = True,
    positions: NDArray[np.float64] | None = None,
) -> GainCheck:
    """Analyse the scenario's C(s) and k; the bound enforced is k* of the initial graph.

    GM/(N+1) (the k* of the densest graph on N followers: below it every frozen graph is
    stable) and the switching certificate are reported alongside; the graphs the run actually
    visits are checked during the run. Sparse for many followers
    (:func:`leadfollow.sim.analysis.analyse_scenario`). ``positions``: the followers' spawn,
    when the caller has drawn it (then the magnitudes are taken as checked: :func:`admit`).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> g = check_gain(load_scenario("paper"), switching=False)
    >>> g.ok, round(g.k_star, 2)
    (True, 8.0)
    """
    t0 = time.perf_counter()
    analysis = analyse_scenario(scenario, switching=switching, positions=positions)
    rep = analysis.report
    k = scenario.control.k
    bound = _num(rep.k_star)
    return GainCheck(
        k=k,
        k_star=bound,
        k_star_all_graphs=_num(rep.k_star_all_graphs),
        k_certified_switching=_num(rep.k_certified_switching),
        bound=bound,
        ok=bool(rep.sni and 0 < k < bound),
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


@dataclass(frozen=True)
class GainRefusal:
    """Why the gain check failed: the field to change, its value and the reason (one line)."""

    field: str
    value: object
    why: str

    def error(self) -> ScenarioError:
        """The refusal without ``allow_unstable_gain``."""
        return ScenarioError(
            self.field,
            self.value,
            f"a stable gain: {self.why}; pass --allow-unstable-gain to run anyway",
        )


def gain_refusal(gain: GainCheck, scenario: Scenario) -> GainRefusal | None:
    """What a failed gain check is refused with (None when it passed).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
    >>> sc = with_overrides(load_scenario("paper"), {"control.k": 20.0})
    >>> gain_refusal(check_gain(sc, switching=False), sc).field
    'control.k'
    """
    if gain.ok:
        return None
    rep = gain.report
    c = scenario.control
    if not gain.sni:
        return GainRefusal(
            "control.controller",
            [list(c.num), list(c.den)],
            f"C(s) is not SNI ({rep.sni_reason})",
        )
    if rep.unpinned:
        who = ", ".join(str(i) for i in rep.unpinned[:8])
        more = f", ... ({len(rep.unpinned)} in all)" if len(rep.unpinned) > 8 else ""
        return GainRefusal(
            "followers",
            scenario.followers.count,
            f"followers {who}{more} have no path to the leader in the initial graph "
            f"(rho = {c.rho:g}), so k* = 0 and consensus to the leader is impossible for "
            "every k: spawn them closer to the leader or to each other",
        )
    return GainRefusal(
        "control.k",
        gain.k,
        f"k = {gain.k:g} is not below k* = {gain.k_star:.4g} = GM/lambda_max(H) of the initial "
        f"graph (GM/(N+1) = {gain.k_star_all_graphs:.4g} for every graph on "
        f"{scenario.followers.count} followers)",
    )


def unstable_gain_failure(what: str, gain: GainCheck) -> str:
    """A failed run's message (``what`` failed, without the integrator's advice), blamed on the
    gain when the run was admitted with k outside the bound (not on the dt)."""
    why = (
        "C(s) is not SNI"
        if not gain.sni
        else f"k = {gain.k:g} is outside 0 < k < k* = {gain.bound:.4g} of the initial graph"
    )
    return f"{what}: {why}, so the closed loop may diverge; lower control.k (not sim.dt)"


@dataclass(frozen=True)
class LeaderInfoCheck:
    """What ``control.leader_info`` guarantees on the initial graph (``leadfollow.consensus.
    leader_info``'s docstring has the derivations).

    Attributes
    ----------
    mode : {"direct", "observer", "relay"}
    observer : ObserverReport or None
        The observer's rates (``"observer"``).
    relay : RelayReport or None
        ``H_relay`` and its k* (``"relay"``).
    text : str
        One line: the guarantee, saying which figure is exact and which a bound ("" for
        ``"direct"``, whose k* is the gain line's).
    """

    mode: str
    observer: ObserverReport | None
    relay: RelayReport | None
    text: str

    @property
    def k_star(self) -> float:
        """The k* the mode enforces beyond the direct one (``inf`` but for the relay)."""
        return self.relay.k_star if self.relay is not None else math.inf


def check_leader_info(
    scenario: Scenario,
    positions: NDArray[np.float64],
    *,
    spectrum: ExtremeEigenvalues | None = None,
) -> LeaderInfoCheck:
    """The leader-information mode's analysis on the graph of ``positions`` (the spawn).

    ``spectrum``: the extreme eigenvalues of that graph's H when the caller has them (the gain
    analysis's, :attr:`GainCheck.report`), so that the observer's rates need no second solve.

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides, initial_positions
    >>> sc = with_overrides(load_scenario("paper"), {"control.leader_info": "relay"})
    >>> r = check_leader_info(sc, initial_positions(sc))
    >>> r.relay.n_pinned, round(r.k_star, 3)
    (4, 8.0)
    """
    c = scenario.control
    if c.leader_info == "direct":
        return LeaderInfoCheck("direct", None, None, "")
    n = scenario.followers.count
    pairs = radius_pairs(positions, c.rho)
    mask = leader_links(positions, np.asarray(scenario.leader.start, dtype=float), c.rho)
    if c.leader_info == "observer":
        o = observer_analysis(n, (pairs.i, pairs.j), mask, c.observer_gain, spectrum=spectrum)
        how = "exact" if o.rate_exact else "a lower bound"
        stiff = "exact" if o.stiffness_exact else "an upper bound"
        text = (
            f"observer: |v_hat - u_0| decays at gamma_v lambda_min(H) = {o.rate:.4g}/s on the "
            f"initial graph ({how}; {o.n_unreachable} followers unreachable), at least "
            f"{o.rate_switching_bound:.3g}/s on every connected pinned graph of {n} (a bound) "
            f"and never grows under switching; stiffest mode gamma_v lambda_max = "
            f"{o.stiffness:.4g}/s ({stiff}); H, k* and the SNI test unchanged"
        )
        return LeaderInfoCheck("observer", o, None, text)
    period = c.relay_period * scenario.sim.dt
    r = relay_analysis(
        Controller.from_coefficients(c.num, c.den),
        n,
        (pairs.i, pairs.j),
        mask,
        relay_period=period,
    )
    kind = "exact" if r.k_star_exact else "a lower bound (Gershgorin lambda_max)"
    text = (
        f"relay: {r.n_pinned} of {n} followers pinned ({r.n_direct} directly), the farthest "
        f"{r.max_hops} hops away, pinned {r.max_delay:.3g} s after the first round (exact on "
        f"the initial graph; bound hops x period = {r.arrival_bound:.3g} s); "
        f"k*_relay = GM/lambda_max(L + D_pinned) = {r.gain_margin:.4g}/{r.lambda_max:.4g} = "
        f"{r.k_star:.4g} ({kind}); the relayed estimate is an exogenous input"
    )
    if c.delay > 0:  # packets delayed per hop: hop h is heard h x shift rounds on
        shift = relay_sent_round(period, c.delay)
        text += (
            f"; with tau = {c.delay:g} s a hop takes {shift} rounds: the farthest is pinned at "
            f"{r.max_hops * shift * period:.3g} s (fixed graph)"
        )
    return LeaderInfoCheck("relay", None, r, text)


def _relay_refusal(gain: GainCheck, info: LeaderInfoCheck) -> GainRefusal | None:
    """``k`` at or above the relay's ``k*_relay`` (None when below, or not a relay)."""
    if info.relay is None or gain.k < info.k_star:
        return None
    r = info.relay
    return GainRefusal(
        "control.k",
        gain.k,
        f"k = {gain.k:g} is not below the relay's k*_relay = {r.k_star:.4g} = "
        f"GM/lambda_max(L + D_pinned) of the initial graph (lambda_max = {r.lambda_max:.4g}, "
        f"{r.n_pinned} pinned)",
    )


# ---------------------------------------------------------------------------------------
# Sizes, the leader, the spawn margins
# ---------------------------------------------------------------------------------------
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
    (1, 3, 3)
    """
    if isinstance(record_every, str) and record_every == "auto":
        steps = run_steps(scenario.sim.dt, scenario.sim.duration)
        if not math.isfinite(steps):
            return 1  # the step cap refuses it (check_run)
        nc = max(len(scenario.control.den) - 1, 0)
        n, d = scenario.followers.count, scenario.dim
        return auto_record_every(int(steps), n, d, nc, nh=scenario.followers.nh)
    if (
        isinstance(record_every, bool)
        or not isinstance(record_every, numbers.Integral)
        or int(record_every) < 1
    ):
        raise ScenarioError("record_every", record_every, "an integer >= 1 or 'auto'")
    return int(record_every)


def _check_repulsion(scenario: Scenario) -> None:
    """``control.mu_b`` and ``control.mu_c`` at most :data:`MAX_MAGNITUDE` (0 is allowed)."""
    c = scenario.control
    for name, value in (("mu_b", c.mu_b), ("mu_c", c.mu_c)):
        if not value <= MAX_MAGNITUDE:
            raise ScenarioError(
                f"control.{name}",
                value,
                f"a repulsion gain at most {MAX_MAGNITUDE:g} (larger gains overflow the "
                "repulsion and its time-step check; 0 switches it off)",
            )


@dataclass(frozen=True)
class LeaderCheck:
    """The leader's planning problem, and in 2-D the exact shortest path's length.

    Attributes
    ----------
    problem : PlanningProblem
        Start and goal in the workspace the planner sees (radii grown by
        ``planner.clearance``).
    optimal_length : float or None
        The exact shortest path (2-D), None in 3-D or when the problem is above the exact
        solver's caps (``note`` says which).
    note : str
    """

    problem: PlanningProblem
    optimal_length: float | None
    note: str


def _check_leader(scenario: Scenario) -> LeaderCheck:
    from leadfollow.planner.optimal import OptimumSkipped, shortest_path

    problem = planning_problem(scenario)
    margin = f" around radii + {scenario.planner.clearance:g}" if scenario.planner.clearance else ""
    if scenario.dim != 2:
        return LeaderCheck(problem, None, "start and goal free (no exact reachability test in 3-D)")
    try:
        opt = shortest_path(problem.workspace, problem.start, problem.goal)
    except OptimumSkipped as exc:
        return LeaderCheck(problem, None, f"reachability not tested ({exc})")
    except PlanningError as exc:
        raise ScenarioError(
            "leader.goal",
            list(scenario.leader.goal),
            f"a goal reachable from leader.start{margin} ({exc}: obstacles seal the start "
            "or the goal off)",
        ) from None
    if scenario.planner.algorithm == EXACT_PLANNER:
        try:
            check_waypoint_count(opt.length, scenario.planner.range)
        except PlannerInputError as exc:
            raise ScenarioError(exc.field, exc.value, exc.expected) from None
    return LeaderCheck(
        dataclasses.replace(problem, shortest=opt),
        float(opt.length),
        f"goal reachable, exact shortest path {opt.length:.2f}{margin}",
    )


@dataclass(frozen=True)
class SpawnMargins:
    """The closest approaches the time-step check assumes at the spawn.

    Attributes
    ----------
    separation : float or None
        Follower-follower (and follower-leader with ``control.leader_repulsion``), at most
        ``d_b / 2``; None: ``d_b / 2``.
    clearance : float or None
        Follower-obstacle (and follower-wall with ``workspace.walls``), at most ``d_c / 2``;
        None: ``d_c / 2``.
    """

    separation: float | None
    clearance: float | None


def _min_distance(x: NDArray[np.float64]) -> float:
    if len(x) < 2:
        return math.inf
    dist, _ = cKDTree(x).query(x, k=2)
    return float(dist[:, 1].min())


def spawn_margins(scenario: Scenario, x: NDArray[np.float64]) -> SpawnMargins:
    """The separation and clearance the time-step check assumes for start positions ``x``.

    The repulsion is stiffest at the closest approach: the step must be stable at d_b / 2
    (d_c / 2 from a surface), or closer if the followers start closer than that: to each other,
    to the leader (it repels with ``control.leader_repulsion``), to an obstacle or to a wall
    (``workspace.walls``).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> sc = load_scenario("paper")
    >>> spawn_margins(sc, initial_positions(sc)).clearance
    1.0
    """
    c = scenario.control
    ws = scenario.workspace
    sep = min(c.d_b / 2, _min_distance(x))
    if c.leader_repulsion:
        sep = min(sep, leader_distance(x, np.asarray(scenario.leader.start, dtype=float)))
    clear = min(c.d_c / 2, float(ws.clearance(x).min()) if ws.n_obstacles else math.inf)
    if scenario.walls:
        clear = min(clear, float(np.min(np.minimum(x - ws.lower, ws.upper - x))))
    return SpawnMargins(sep if sep > 0 else None, clear if clear > 0 else None)


# ---------------------------------------------------------------------------------------
# admit
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Admission:
    """What :func:`admit` checked and computed: everything a run needs before its first step.

    Attributes
    ----------
    scenario : Scenario
    steps : int
        Integration steps.
    record_every : int
        The recording stride: the run's (resolved), or ``--record-every auto``'s when admitted
        without one (``scenario check``).
    estimate : RunEstimate
        The run's memory estimate (:func:`leadfollow.sim.budget.check_run`).
    leader : LeaderCheck
    positions : ndarray, shape (N, d)
        The followers' spawn.
    spawn_seconds : float
        Wall time of the spawn.
    gain : GainCheck
    waived : GainRefusal or None
        The gain refusal ``allow_unstable_gain`` let through (None: the gain check passed).
    params : ProtocolParams
    margins : SpawnMargins
    dt_hint : DtHint
        The step bound with every margin; ``scenario.sim.dt`` is within it.
    allow_unstable_gain : bool
    leader_info : LeaderInfoCheck or None
        What ``control.leader_info`` guarantees on the initial graph.
    delay : DelayReport or None
        The delay analysis on the initial graph (``control.delay > 0`` and C(s) SNI; None
        otherwise).
    headings : ndarray, shape (N,), or None
        The unicycles' initial headings (``followers.model = "unicycle"``;
        ``leadfollow.sim.scenario.initial_headings``), None for points.
    """

    scenario: Scenario
    steps: int
    record_every: int
    estimate: RunEstimate
    leader: LeaderCheck
    positions: NDArray[np.float64]
    spawn_seconds: float
    gain: GainCheck
    waived: GainRefusal | None
    params: ProtocolParams
    margins: SpawnMargins
    dt_hint: DtHint
    allow_unstable_gain: bool
    leader_info: LeaderInfoCheck | None = None
    delay: DelayReport | None = None
    headings: NDArray[np.float64] | None = None


def _check_sizes(
    scenario: Scenario,
    record_every: int | str | None,
    record_dir: str | os.PathLike[str] | None,
) -> tuple[int, RunEstimate]:
    """Stage 1: ``(stride, estimate)``; the scenario's own sizes, then the recording's."""
    stride = resolve_record_every("auto" if record_every is None else record_every, scenario)
    check_spawn_room(scenario)  # an impossible spawn is the first thing to say
    est = check_run(scenario, NO_RECORDING)  # steps and the memory of the state
    if record_every is not None:
        est = check_run(scenario, stride, stream_dir=record_dir)
    return stride, est


def _check_dt(
    scenario: Scenario,
    params: ProtocolParams,
    margins: SpawnMargins,
    gain: GainCheck,
    allow_unstable_gain: bool,
) -> DtHint:
    """Stage 7: the time step, against every margin and the consensus modes the run reaches."""
    sc = scenario.sim
    hint = max_stable_dt_hint(
        params,
        scenario.followers.count,
        method=sc.integrator,  # type: ignore[arg-type]
        min_separation=margins.separation,
        min_clearance=margins.clearance,
        max_lambda=guarded_lambda(gain, allow_unstable_gain),
    )
    why = dt_refusal(sc.dt, hint, margins.separation, margins.clearance)
    if why is not None:
        if allow_unstable_gain and hint.limiting == "consensus/controller":
            why += " (the guard is off: every graph on N followers is covered)"
        raise ScenarioError("sim.dt", sc.dt, why)
    if params.leader_info == "observer":
        lam = guarded_lambda(gain, allow_unstable_gain)
        what = "GM/k, what the gain guard lets through"
        if lam is None or lam >= scenario.followers.count + 1.0:
            lam, what = scenario.followers.count + 1.0, "N + 1, every graph on N followers"
        stiff = params.observer_gain * lam
        limit = RK4_REAL_LIMIT if sc.integrator == "rk4" else 2.0
        if sc.dt * stiff > limit:
            raise ScenarioError(
                "sim.dt",
                sc.dt,
                f"a step at most {limit / stiff:.3g} s: the observer's stiffest mode "
                f"gamma_v lambda_max = {params.observer_gain:g} x {lam:.4g} ({what}) = "
                f"{stiff:.4g}/s needs dt gamma_v lambda_max <= {limit:.4g} ({sc.integrator}); "
                "or lower control.observer_gain",
            )
    return hint


def admit(
    scenario: Scenario,
    *,
    allow_unstable_gain: bool = False,
    record_every: int | str | None = None,
    record_dir: str | os.PathLike[str] | None = None,
    switching: bool = True,
    leader: LeaderCheck | None = None,
) -> Admission:
    """Run every check before a run (module docstring) and return what the run needs.

    Parameters
    ----------
    scenario : Scenario
    allow_unstable_gain : bool
        Let a failed gain check through (:attr:`Admission.waived`); the dt check then covers
        every graph on N followers (the runtime guard is off).
    record_every : int, "auto" or None
        The run's recording stride (its memory, or with ``record_dir`` its disk, is checked);
        None: no recording is checked (``scenario check``, and a sweep's runs record nothing).
    record_dir : path, optional
        Where the run streams its recording.
    switching : bool
        Compute the switching certificate (reported only).
    leader : LeaderCheck, optional
        The leader stage of an admission with the same planning input (a sweep shares it).

    Raises
    ------
    ScenarioError
        The first check that fails, naming its field.
    """
    stride, est = _check_sizes(scenario, record_every, record_dir)
    check_magnitudes(scenario)
    _check_repulsion(scenario)
    lead = leader if leader is not None else _check_leader(scenario)
    t0 = time.perf_counter()
    x = initial_positions(scenario)
    t_spawn = time.perf_counter()
    gain = check_gain(scenario, switching=switching, positions=x)
    refusal = gain_refusal(gain, scenario)
    info = check_leader_info(scenario, x, spectrum=gain.report.spectrum) if gain.sni else None
    if info is not None and info.relay is not None:
        refusal = refusal or _relay_refusal(gain, info)
        bound = min(gain.bound, info.k_star)
        gain = dataclasses.replace(gain, bound=bound, ok=gain.ok and gain.k < bound)
    if refusal is not None and not allow_unstable_gain:
        raise refusal.error()
    delay = scenario_delay(scenario, x) if scenario.control.delay > 0 and gain.sni else None
    if refusal is None and delay is not None:
        refusal = delay_refusal(delay)
        if refusal is not None and not allow_unstable_gain:
            raise refusal.error()
    params, margins = make_params(scenario), spawn_margins(scenario, x)
    hint = _check_dt(scenario, params, margins, gain, allow_unstable_gain)
    return Admission(
        scenario=scenario,
        steps=int(est.steps),
        record_every=stride,
        estimate=est,
        leader=lead,
        positions=x,
        spawn_seconds=t_spawn - t0,
        gain=gain,
        waived=refusal,
        params=params,
        margins=margins,
        dt_hint=hint,
        allow_unstable_gain=allow_unstable_gain,
        leader_info=info,
        delay=delay,
        headings=initial_headings(scenario),
    )


def scenario_delay(
    scenario: Scenario, positions: NDArray[np.float64] | None = None
) -> DelayReport | None:
    """The scenario's :class:`~leadfollow.sim.delay_check.DelayReport` on its initial graph
    (``positions``: the followers' spawn, drawn if not given)."""
    from leadfollow.consensus.controller import Controller
    from leadfollow.sim.analysis import scenario_graph

    c = scenario.control
    _, A = scenario_graph(scenario, positions)
    ctrl = Controller.from_coefficients(c.num, c.den)
    return delay_report(
        ctrl, c.k, A, c.delay, c.delay_model, leader_info=c.leader_info,
        observer_gain=c.observer_gain,
    )  # fmt: skip


def delay_refusal(delay: DelayReport) -> GainRefusal | None:
    """A delay at or above the initial graph's tau* ("all" model; None when below, or for the
    "neighbors" model, whose figure is a bound that certifies nothing when it fails); with the
    observer also one at or above its ``pi / (2 gamma_v lambda_max)`` ("all").

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
    >>> sc = with_overrides(load_scenario("paper"), {"control.delay": 0.3})
    >>> delay_refusal(scenario_delay(sc)).field
    'control.delay'
    """
    if delay.model != "all":
        return None
    if not delay.ok:
        kind = "" if delay.exact else " (a guaranteed lower bound)"
        on = " of H_relay" if delay.leader_info == "relay" else ""
        return GainRefusal(
            "control.delay",
            delay.delay,
            f"tau = {delay.delay:g} s is not below the delay margin tau* = "
            f"{delay.tau_star:.4g} s{kind} of the initial graph{on} at k = {delay.k:g} (this "
            f"delay is stable for k < {delay.k_max:.4g})",
        )
    if not delay.observer_ok and delay.observer_tau is not None:
        return GainRefusal(
            "control.delay",
            delay.delay,
            f"tau = {delay.delay:g} s is not below the observer's delay margin "
            f"pi/(2 gamma_v lambda_max(H)) = {delay.observer_tau:.4g} s of the initial graph "
            "(lower control.observer_gain or control.delay)",
        )
    return None
