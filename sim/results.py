"""A run's results: :class:`SimulationResult` (what :func:`leadfollow.simulate` returns and
:func:`load_results` reads back), its typed :class:`Summary` and the :class:`GainCheck` it was
admitted with.

A run directory holds ``positions.npy`` ``(T, N + 1, d)`` (index 0 the leader) and
``controller_states.npy`` ``(T, N, d, nc)`` (streamed to disk during the run, see
:mod:`leadfollow.sim.recording`), ``results.npz`` (the recorded times, the leader's waypoints,
the optimum's polyline and the per-step graph and distance series), ``summary.json``
(:meth:`Summary.to_dict`) and ``scenario.toml`` (the effective scenario). :func:`load_results`
is the one documented way to read it, whatever the size of the run: the two per-agent series
are memory-mapped (read-only), so opening a run of 10 000 followers costs nothing until its
frames are read. Directories written before the ``.npy`` files existed (everything in
``results.npz``) load the same way.

Examples
--------
>>> import tempfile
>>> from leadfollow.sim.scenario import load_scenario, with_overrides
>>> from leadfollow.sim.simulate import simulate
>>> from leadfollow.sim.commands.simulate import write_outputs
>>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.2, "planner.iterations": 1500})
>>> out = tempfile.mkdtemp()
>>> res = simulate(sc)
>>> _ = write_outputs(sc, res, __import__("pathlib").Path(out), figures=False)
>>> run = load_results(out)
>>> type(run).__name__, run.positions.shape, run.summary.n_followers, run.scenario.name
('SimulationResult', (21, 5, 2), 4, 'paper')
>>> run.summary.to_dict() == res.summary.to_dict(), run.plan is None
(True, True)
"""

from __future__ import annotations

import json
import math
import os
import typing
import zipfile
from collections.abc import Mapping
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.consensus.gain import GainReport
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.recording import STREAMED
from leadfollow.sim.scenario import ReferenceSpec, Scenario, load_scenario
from numpy.typing import NDArray

from leadfollow.jsonsafe import json_safe

__all__ = ["LEADER_SERIES", "SERIES", "GainCheck", "SimulationResult", "Summary", "load_results"]


@dataclass(frozen=True)
class GainCheck:
    """The gain analysis the run was admitted with.

    Attributes
    ----------
    k, k_star, k_star_all_graphs, k_certified_switching : float
        The scenario's gain, k* on the initial graph, GM/(N+1) (every graph on N followers) and
        the largest k certified for arbitrary switching (NaN when not computed, 0 when nothing
        could be certified).
    bound : float
        The bound enforced before the run: ``k_star`` of the initial graph (0 when some
        follower has no path to the leader at t = 0). The graphs the run visits are checked
        as it goes (module docstring); GM/(N+1) and the certificate are reported only.
    ok : bool
        ``0 < k < bound`` and C(s) SNI.
    sni : bool
    report : GainReport
    gain_margin : float
        GM of C(s)/s: the runtime guard stops at ``k lambda_max(H(t)) >= GM``.
    seconds : float
        Wall time of the analysis.
    """

    k: float
    k_star: float
    k_star_all_graphs: float
    k_certified_switching: float
    bound: float
    ok: bool
    sni: bool
    report: GainReport
    gain_margin: float = math.inf
    seconds: float = 0.0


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
    leader_info, leader_info_guarantee : str
        ``control.leader_info`` and what it guarantees on the initial graph (one line; ""
        for "direct").
    max_leader_lag, final_leader_lag : float or None
        The group's lag ``|mean(x_i - delta_i) - x_0|`` (the formation's centre behind the
        leader): its largest value over the recorded steps and its value at the end.
    max_estimate_error, final_estimate_error : float or None
        The observer's ``max_i |v_hat_i - u_0|`` over the recorded steps and at the end
        (None outside the observer mode).
    max_relay_age : float or None
        The relay's oldest held packet over the recorded steps (None outside the relay).
    final_relay_pinned : int or None
        Followers holding a relayed packet at the end (None outside the relay).
    min_leader_distance : float
        Closest follower-leader approach over every step.
    excursions : int
        Steps with a follower outside the workspace box.
    max_excursion : float
        Largest Euclidean distance of a follower outside the box (0 when none left it).
    delay, delay_model : float, str
        ``control.delay`` and ``control.delay_model``.
    tau_star : float or None
        The delay margin of the initial graph at k (``leadfollow.sim.delay_check``; "all":
        exact unless ``tau_star_exact`` is False, "neighbors": a bound), None without a delay.
    tau_star_exact : bool or None
    delay_k_max : float or None
        The largest k for which the delay is stable on the initial graph ("all" model).
    observer_tau_star : float or None
        The observer's delay margin on the initial graph (``leader_info = "observer"`` with a
        delay; ``inf``: stable for every delay), None otherwise.
    safety : str
        ``control.safety``: ``"apf"`` (the paper), ``"cbf"`` or ``"apf+cbf"``.
    safety_distance : float or None
        ``D_s`` of the CBF filter (None under ``"apf"``).
    unsafe_steps : int or None
        Steps with two followers, or a follower and the leader, closer than ``D_s`` (unicycles:
        two look-ahead points closer than ``D_s + 2 lookahead``, where the bodies' ``D_s`` is not
        assured; the same threshold for a point and the leader, conservative by ``lookahead``).
    infeasible_steps : int or None
        Steps in which some follower's QP was relaxed (its constraints conflicted) at some
        RK4 stage: on those steps the barrier guarantee does not hold.
    max_cbf_violation : float or None
        The largest violation of a relaxed QP (a velocity, on the normalised rows; 0: none).
    cbf_separation_bound : float or None
        The distance between followers the filter guarantees over the run with this
        integrator, ``sqrt(D_s^2 - C dt / alpha)`` (``leadfollow.consensus.cbf.separation_bound``
        with ``V = 2 sqrt(d) max_speed``; ``D_s`` itself for Euler and for ``control.cbf_update =
        "step"``, the filter held over each step), when no step was infeasible;
        None without ``control.max_speed`` (no speed bound, no integration bound). Unicycles:
        the bodies' bound, the points' (for ``D_s + 2 lookahead``) less ``2 lookahead``.
    cbf_update : str or None
        ``control.cbf_update``: ``"stage"`` (the filter at every RK4 stage) or ``"step"`` (held
        over each step); None under ``"apf"``.
    model : str
        ``followers.model``: ``"single"`` (the paper's points) or ``"unicycle"``.
    lookahead : float or None
        The unicycles' look-ahead distance ``d`` (None for points). The distances above are
        those of the look-ahead points; each body is within ``d`` of its point, so two bodies
        are at least ``min_agent_distance - 2 d`` apart.
    saturated_steps, saturated_fraction : int, float, or None
        Steps in which some unicycle's inputs were scaled down to its limits at some RK4
        stage, and their fraction of the steps (None for points).

    Examples
    --------
    >>> import leadfollow as lf
    >>> sc = lf.with_overrides(lf.load_scenario("paper"), {"sim.duration": 0.2,
    ...                                                    "planner.iterations": 1500})
    >>> s = lf.simulate(sc).summary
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
    leader_info: str = "direct"
    leader_info_guarantee: str = ""
    max_leader_lag: float | None = None
    final_leader_lag: float | None = None
    max_estimate_error: float | None = None
    final_estimate_error: float | None = None
    max_relay_age: float | None = None
    final_relay_pinned: int | None = None
    delay: float = 0.0
    delay_model: str = "all"
    tau_star: float | None = None
    tau_star_exact: bool | None = None
    delay_k_max: float | None = None
    observer_tau_star: float | None = None
    safety: str = "apf"
    safety_distance: float | None = None
    unsafe_steps: int | None = None
    infeasible_steps: int | None = None
    max_cbf_violation: float | None = None
    cbf_separation_bound: float | None = None
    cbf_update: str | None = None
    model: str = "single"
    lookahead: float | None = None
    saturated_steps: int | None = None
    saturated_fraction: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (infinities and NaN become ``None``; ``reference`` only when there is one).

        :meth:`from_dict` reads it back.
        """
        out: dict[str, Any] = json_safe(asdict(self))
        if out["reference"] is None:
            del out["reference"]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Summary:
        """The summary :meth:`to_dict` wrote (``summary.json``).

        A ``null`` in a field typed ``float`` (not ``float or None``) reads back as ``inf``:
        what the run writes for "nothing to measure" (e.g. the obstacle clearance of a map
        without obstacles). Keys this version does not know are ignored.

        Raises
        ------
        ValueError
            A field is missing (a summary older than its run's reader), or has the wrong type.

        Examples
        --------
        >>> import leadfollow as lf
        >>> sc = lf.with_overrides(lf.load_scenario("paper"), {"sim.duration": 0.2,
        ...                                                    "planner.iterations": 1500})
        >>> d = lf.simulate(sc).summary.to_dict()
        >>> s = Summary.from_dict({**d, "min_obstacle_clearance": None})
        >>> s.min_obstacle_clearance, s.arrival_time, s.reference.label
        (inf, None, 'paper')
        >>> Summary.from_dict(d).to_dict() == d
        True
        >>> Summary.from_dict({"scenario": "paper"})
        Traceback (most recent call last):
        ...
        ValueError: summary.json has no arrived, arrival_time, ...
        """
        hints = typing.get_type_hints(cls)
        values: dict[str, Any] = {}
        missing = []
        for f in fields(cls):
            if f.name not in data:
                if f.default is MISSING:
                    missing.append(f.name)
                continue
            values[f.name] = _summary_value(f.name, hints[f.name], data[f.name])
        if missing:
            raise ValueError("summary.json has no " + ", ".join(missing))
        return cls(**values)


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """One run: its time series (recorded every ``record_every`` steps) and its summary.

    :func:`leadfollow.simulate` returns it, and :func:`load_results` reads it back from the
    directory ``leadfollow simulate`` wrote (then ``plan`` and ``gain`` are None: the planner's
    tree and the gain report are not written, their figures are in ``summary``).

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
    leader_lag : ndarray, shape (T,), or None
        ``|mean(x_i - delta_i) - x_0|`` (None when read back from an older run).
    estimate_error, relay_age, relay_pinned : ndarray, shape (T,), or None
        The observer's ``max_i |v_hat_i - u_0|``; the relay's oldest held packet and its
        pinned followers (None outside those modes).
    headings : ndarray, shape (T, N), or None
        The unicycles' headings (``followers.model = "unicycle"``: ``positions`` are then the
        look-ahead points; the bodies are ``leadfollow.consensus.unicycle.body_position`` of
        them); None for point followers.
    waypoints : ndarray, shape (M, d)
    summary : Summary
    plan : PlanResult or None
        The leader's plan (None when read back from disk).
    gain : GainCheck or None
        The gain analysis the run was admitted with (None when read back from disk).
    scenario : Scenario
        The effective scenario.
    files : dict of str to Path
        The temporary ``.npy`` files behind the streamed arrays (``record_dir``), which
        ``leadfollow simulate`` renames into the run directory; empty in memory and when read
        back.
    optimal_path : ndarray, shape (K, d), or None
        The polyline of the optimum the gap is measured against (``plan.optimal_path``; read
        back from ``results.npz``); None where there is none.

    Examples
    --------
    >>> import leadfollow as lf
    >>> sc = lf.with_overrides(lf.load_scenario("paper"), {"sim.duration": 0.5,
    ...                                                    "planner.iterations": 1500})
    >>> res = lf.simulate(sc, record_every=10)
    >>> res.t.tolist(), res.positions.shape, res.edges.dtype.kind
    ([0.0, 0.1, 0.2, 0.3, 0.4, 0.5], (6, 5, 2), 'i')
    >>> sorted(res.arrays)[:3], res.optimal_path.shape[1], res.scenario.name
    (['controller_states', 'edges', 'leader_lag'], 2, 'paper')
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
    plan: PlanResult | None
    gain: GainCheck | None
    scenario: Scenario
    files: dict[str, Path] = field(default_factory=dict)
    optimal_path: NDArray[np.float64] | None = None
    leader_lag: NDArray[np.float64] | None = None
    estimate_error: NDArray[np.float64] | None = None
    relay_age: NDArray[np.float64] | None = None
    relay_pinned: NDArray[np.intp] | None = None
    headings: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.optimal_path is None and self.plan is not None:
            object.__setattr__(self, "optimal_path", self.plan.optimal_path)

    @property
    def arrays(self) -> dict[str, NDArray[Any]]:
        """Every array of the run by name: the streamed series (``positions.npy``,
        ``controller_states.npy``) and those of ``results.npz`` (``optimal_path`` when there
        is one)."""
        out = {name: getattr(self, name) for name in SERIES}
        for name in ("optimal_path", "headings", *LEADER_SERIES):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out


#: The arrays every run has (:attr:`SimulationResult.arrays`, besides ``optimal_path``).
SERIES = (
    "t",
    "positions",
    "controller_states",
    "targets",
    "edges",
    "leader_links",
    "reachable",
    "min_distance",
    "min_clearance",
    "waypoints",
)


#: The leader-information series a run may have (:attr:`SimulationResult.arrays` when present).
LEADER_SERIES = ("leader_lag", "estimate_error", "relay_age", "relay_pinned")


def _summary_value(name: str, hint: Any, value: Any) -> Any:
    """One ``summary.json`` value as the :class:`Summary` field ``name`` (typed ``hint``)."""
    args = typing.get_args(hint)
    optional = type(None) in args
    base = next((a for a in args if a is not type(None)), hint) if args else hint
    if value is None:
        if optional:
            return None
        if base is float:
            return math.inf
        raise ValueError(f"summary.json {name}: got null; expected {base.__name__}")
    if base is ReferenceSpec:
        if not isinstance(value, dict):
            raise ValueError(f"summary.json {name}: got {value!r}; expected a table")
        return ReferenceSpec(**value)
    if base is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, base) or (base is int and isinstance(value, bool)):
        raise ValueError(f"summary.json {name}: got {value!r}; expected {base.__name__}")
    return value


def load_results(path: str | os.PathLike[str]) -> SimulationResult:
    """Read the run directory written by ``leadfollow simulate`` (or ``simulate`` + outputs).

    Parameters
    ----------
    path : path
        The run directory (``--out``).

    Returns
    -------
    SimulationResult
        The class :func:`leadfollow.simulate` returns, with ``plan`` and ``gain`` None; the
        per-agent series are read-only memory maps.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        The directory or one of its files is missing or unreadable.

    Examples
    --------
    The module's example writes a run and reads it back; a directory that is not a run:

    >>> load_results("/nonexistent/run")
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: results: got '/nonexistent/run'; expected a run ...
    """
    run = Path(path)
    if not run.is_dir():
        raise ScenarioError("results", str(path), "a run directory written by leadfollow simulate")
    try:
        with np.load(run / "results.npz") as data:
            arrays = {name: data[name] for name in data.files}
        for name in STREAMED:
            if (run / f"{name}.npy").exists():
                arrays[name] = np.load(run / f"{name}.npy", mmap_mode="r")
        missing = [name for name in SERIES if name not in arrays]
        if missing:
            raise ValueError(f"no {', '.join(missing)}")
        summary = Summary.from_dict(json.loads((run / "summary.json").read_text("utf-8")))
    except (OSError, ValueError, TypeError, zipfile.BadZipFile) as exc:
        raise ScenarioError("results", str(path), f"a complete run directory ({exc})") from None
    scenario = load_scenario(run / "scenario.toml")
    return SimulationResult(
        **{name: arrays[name] for name in SERIES},
        summary=summary,
        plan=None,
        gain=None,
        scenario=scenario,
        optimal_path=arrays.get("optimal_path"),
        leader_lag=arrays.get("leader_lag"),
        estimate_error=arrays.get("estimate_error"),
        relay_age=arrays.get("relay_age"),
        relay_pinned=arrays.get("relay_pinned"),
        headings=arrays.get("headings"),
    )
