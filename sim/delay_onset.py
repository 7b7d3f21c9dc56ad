"""The simulated onset of instability under communication delay, found through the product loop.

:func:`delay_onset` checks the predicted delay margin ``tau*`` of the "all" delay model
(:func:`leadfollow.consensus.delay.delay_margin`, exact from the crossover polynomial) in the
time domain, with the same code a user's run goes through: :func:`leadfollow.sim.simulate.simulate`
(admission, the compiled step loop with its position history and RK4, ``control.delay``).

**The experiment** (:func:`onset_scenario`). A fixed graph with the leader at rest, no
repulsion and no switching, so that the analysis applies exactly:

* the followers hold a formation around their start: ``followers.offsets`` are the slots
  relative to the leader, so the equilibrium *is* the start and the rho-disk graph stays the
  one the followers start on;
* they start ``perturbation`` off their slots (seeded normal draws, every mode excited);
* ``mu_b = mu_c = 0``, no leader repulsion, no obstacles, a leader gain of ``1e-12`` (at rest),
  ``control.delay_model = "all"``.

**Stable or not** (:func:`onset_growth`). The slot error of a run is the largest
``|x_i - x_0 - delta_i|`` over the followers and axes at each step; the run is *unstable* when
its largest value over the last tenth of the run exceeds the largest over the tenth after the
middle (by then the fast modes' transient is over). This needs each tenth of the run to hold
a period ``2 pi / w_c`` of the binding crossover (the default horizon, :func:`onset_duration`:
20 s or 12 periods), and the slowest mode (``k lambda_min``) to have decayed by the middle
(for a very slow loop, lengthen ``duration``).

**The onset** (:func:`delay_onset`). Both ends of ``bracket`` (fractions of ``tau*``) are run
first and must come out stable and unstable; then ``iterations`` bisection steps over tau.
The result is the final bracket, ``(tau_lo, tau_hi]``: its half-width relative to ``tau*`` is
``(bracket[1] - bracket[0]) / 2 ** (iterations + 1)``. Runs at or above ``tau*`` pass
``allow_unstable_gain`` (the admission refuses them otherwise) with the guard's warning
silenced: they are unstable on purpose.

Layouts: :func:`paper_layout` (the paper's 4 followers and their initial disk graph) and
:func:`grid_layout` (followers on a lattice with 4-neighbour links, the leader beside a corner:
one pin); any :class:`FollowerLayout` (2-D or 3-D) works. ``benchmarks/delay_margin.py``
prints the onsets of both, the notebook ``notebooks/sni_gain_analysis.ipynb`` (section 6) and
panel (d) of ``leadfollow figure gain`` draw them over the predicted curve.

Examples
--------
The static gain C(s) = 1 on the paper's graph, where ``tau* = pi / (2 k lambda_max)``:

>>> r = delay_onset(([1.0], [1.0]), 1.5, "paper", iterations=3)
>>> r.runs, round(r.tau_star, 6), round(math.pi / (2 * 1.5 * r.lambda_max), 6)
(5, 0.20944, 0.20944)
>>> r.tau_lo < r.tau_hi, abs(r.relative_error) < 0.05
(True, True)
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.consensus.closed_loop import as_controller
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.delay import delay_margin, mode_delay_margin
from leadfollow.consensus.graph import grounded_laplacian, grounded_laplacian_sparse
from leadfollow.consensus.sni import sni_test
from leadfollow.planner.ompl_backend import PlanResult
from leadfollow.sim.analysis import scenario_graph
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.planning import plan_scenario
from leadfollow.sim.scenario import (
    Scenario,
    initial_positions,
    load_scenario,
    scenario_from_dict,
    with_overrides,
)
from leadfollow.sim.simulate import simulate
from numpy.typing import NDArray
from scipy import sparse

__all__ = [
    "DelayOnset",
    "FollowerLayout",
    "delay_onset",
    "grid_layout",
    "onset_duration",
    "onset_growth",
    "onset_scenario",
    "onset_step",
    "paper_layout",
]


@dataclass(frozen=True, eq=False)
class FollowerLayout:
    """Where the leader stands and the followers' slots around it (fixed: the leader is at rest).

    Attributes
    ----------
    name : str
    leader : ndarray, shape (d,)
        The leader's position, ``d`` 2 or 3.
    slots : ndarray, shape (N, d)
        The followers' slots relative to the leader (their ``followers.offsets``).

    Examples
    --------
    >>> FollowerLayout("pair", np.zeros(2), np.array([[3.0, 0.0], [6.0, 0.0]])).slots.shape
    (2, 2)
    >>> FollowerLayout("bad", np.zeros(2), np.zeros((2, 3)))
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: layout.slots: got 'shape (2, 3)'; expected \
an (N, 2) array of finite numbers, N >= 1 (one row per follower, the leader's dimension)
    """

    name: str
    leader: NDArray[np.float64]
    slots: NDArray[np.float64]

    def __post_init__(self) -> None:
        leader = np.array(self.leader, dtype=float)
        if leader.ndim != 1 or leader.shape[0] not in (2, 3) or not np.isfinite(leader).all():
            raise ScenarioError(
                "layout.leader", f"shape {leader.shape}", "a 2-D or 3-D point of finite numbers"
            )
        slots = np.array(self.slots, dtype=float)
        d = leader.shape[0]
        if slots.ndim != 2 or slots.shape[1] != d or len(slots) < 1 or not np.isfinite(slots).all():
            raise ScenarioError(
                "layout.slots",
                f"shape {slots.shape}",
                f"an (N, {d}) array of finite numbers, N >= 1 (one row per follower, the "
                "leader's dimension)",
            )
        leader.flags.writeable = False
        slots.flags.writeable = False
        object.__setattr__(self, "leader", leader)
        object.__setattr__(self, "slots", slots)


def paper_layout() -> FollowerLayout:
    """The paper's leader start and 4 followers at their start positions (its initial graph).

    Examples
    --------
    >>> paper_layout().slots.shape
    (4, 2)
    """
    sc = load_scenario("paper")
    leader = np.asarray(sc.leader.start, dtype=float)
    return FollowerLayout("paper", leader, initial_positions(sc) - leader)


def grid_layout(nx: int = 40, ny: int = 25, spacing: float = 5.0) -> FollowerLayout:
    """``nx * ny`` followers on a lattice of ``spacing``, the leader at the origin, the lattice
    from ``(3, 3)``: with the default ``rho`` of 6 and spacing 5 each follower links to its 4
    lattice neighbours and only the corner one (4.24 away) to the leader.

    Examples
    --------
    >>> g = grid_layout(3, 2)
    >>> g.slots.shape, g.slots[0].tolist()
    ((6, 2), [3.0, 3.0])
    """
    for field, v in (("nx", nx), ("ny", ny)):
        if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 1:
            raise ScenarioError(f"grid_layout.{field}", v, "an integer >= 1")
    if not _positive(spacing):
        raise ScenarioError("grid_layout.spacing", spacing, "a positive finite number")
    gx, gy = np.meshgrid(np.arange(nx) * spacing, np.arange(ny) * spacing, indexing="ij")
    slots = np.stack([gx.ravel(), gy.ravel()], axis=1) + np.array([3.0, 3.0])
    return FollowerLayout(f"grid {nx} x {ny}", np.zeros(2), slots)


def _positive(v: Any) -> bool:
    return (
        isinstance(v, numbers.Real)
        and not isinstance(v, bool)
        and math.isfinite(float(v))
        and float(v) > 0
    )


def _control_table(c: Controller, k: float, rho: float | None) -> dict[str, Any]:
    """The ``[control]`` table: no repulsion, the "all" delay model (delay 0 until run)."""
    control: dict[str, Any] = {
        "k": k,
        "controller": {"num": list(c.num), "den": list(c.den)},
        "mu_b": 0.0,
        "mu_c": 0.0,
        "leader_repulsion": False,
        "delay_model": "all",
    }
    if rho is not None:
        control["rho"] = rho
    return control


def onset_scenario(
    controller: Any,
    k: float,
    layout: FollowerLayout,
    *,
    dt: float = 0.01,
    duration: float = 20.0,
    perturbation: float = 0.01,
    seed: int = 7,
    rho: float | None = None,
) -> Scenario:
    """The fixed-graph delay experiment as a scenario (module docstring), ``control.delay = 0``.

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)
        C(s).
    k : float
        The consensus gain.
    layout : FollowerLayout
    dt, duration : float
        ``sim.dt`` and ``sim.duration`` (s).
    perturbation : float
        Standard deviation of the followers' start off their slots.
    seed : int
        Seed of those draws.
    rho : float, optional
        ``control.rho`` (the scenario default when None).

    Examples
    --------
    >>> sc = onset_scenario(([1.0], [1.0, 1.0]), 1.0, grid_layout(2, 2))
    >>> sc.followers.count, sc.control.delay_model, sc.control.mu_b
    (4, 'all', 0.0)
    """
    c = as_controller(controller)
    if not isinstance(layout, FollowerLayout):
        raise ScenarioError("layout", layout, "a FollowerLayout (paper_layout(), grid_layout())")
    if not _positive(perturbation):
        raise ScenarioError("perturbation", perturbation, "a positive finite number")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ScenarioError("seed", seed, "an integer >= 0")
    leader, slots = layout.leader, layout.slots
    rng = np.random.default_rng(seed)
    pos = leader + slots + rng.normal(scale=float(perturbation), size=slots.shape)
    lo = np.minimum(pos.min(axis=0), leader) - 20.0
    hi = np.maximum(pos.max(axis=0), leader) + 20.0
    goal = leader.copy()
    goal[1] += 10.0  # never reached: the leader's gain is 1e-12
    data = {
        "name": "delay-onset",
        "workspace": {"bounds": [lo.tolist(), hi.tolist()]},
        "leader": {"start": leader.tolist(), "goal": goal.tolist(), "gain": 1e-12},
        "planner": {"algorithm": "exact"},
        "followers": {"count": len(slots), "positions": pos.tolist(), "offsets": slots.tolist()},
        "control": _control_table(c, k, rho),
        "sim": {"dt": dt, "duration": duration},
    }
    return scenario_from_dict(data, source="delay_onset")


def onset_growth(scenario: Scenario, tau: float, *, plan: PlanResult | None = None) -> float:
    """Late over mid-run largest slot error of one run of ``scenario`` with delay ``tau``.

    Above 1: unstable (module docstring). ``plan``: the leader's path when already planned
    (the same for every tau).

    Examples
    --------
    >>> sc = onset_scenario(([1.0], [1.0]), 1.5, paper_layout(), duration=5.0)  # tau* 0.209
    >>> onset_growth(sc, 0.15) < 1.0 < onset_growth(sc, 0.3)
    True
    """
    sc = with_overrides(scenario, {"control.delay": tau})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the guard's: unstable on purpose
        res = simulate(sc, plan=plan, allow_unstable_gain=True)
    slots = np.asarray(sc.followers.offsets_array(sc.dim))
    dev = np.abs(res.positions[:, 1:] - res.positions[:, :1] - slots).max(axis=(1, 2))
    m = max(1, len(dev) // 10)
    return float(dev[-m:].max() / dev[5 * m : 6 * m].max())


@dataclass(frozen=True)
class DelayOnset:
    """The simulated onset of instability over tau next to the predicted ``tau*``.

    Attributes
    ----------
    tau_lo : float
        The largest delay found stable (s).
    tau_hi : float
        The smallest delay found unstable (s): the onset is in ``(tau_lo, tau_hi]``.
    onset : float
        ``(tau_lo + tau_hi) / 2``.
    tau_star : float
        The predicted delay margin of the layout's graph ("all" model, exact unless
        ``exact`` is False).
    relative_error : float
        ``onset / tau_star - 1``.
    bracket_error : float
        The half-width of the final bracket relative to ``tau_star``,
        ``(tau_hi - tau_lo) / (2 tau_star) = (bracket[1] - bracket[0]) / 2 ** (iterations + 1)``.
    exact : bool
        ``tau_star`` is exact (else a guaranteed lower bound).
    lambda_max : float
        The largest eigenvalue of the graph's grounded Laplacian H.
    frequency : float or None
        The crossover frequency (rad/s) at which the binding mode loses stability.
    growth_lo, growth_hi : float
        ``onset_growth()`` at ``tau_lo`` (< 1) and ``tau_hi`` (> 1).
    runs : int
        Simulations run: the two ends of the bracket and one per bisection step.
    n_followers : int
    k : float
        The gain.

    Examples
    --------
    >>> r = delay_onset(([1.0], [1.0]), 1.5, iterations=0)
    >>> r.runs, round(r.bracket_error, 12), r.tau_lo < r.tau_star < r.tau_hi
    (2, 0.2, True)
    """

    tau_lo: float
    tau_hi: float
    onset: float
    tau_star: float
    relative_error: float
    bracket_error: float
    exact: bool
    lambda_max: float
    frequency: float | None
    growth_lo: float
    growth_hi: float
    runs: int
    n_followers: int
    k: float


def _predicted(scenario: Scenario, c: Controller, k: float) -> tuple[float, bool, float, Any]:
    """``(tau*, exact, lambda_max, w_c)`` of the scenario's initial graph ("all" model)."""
    _, A = scenario_graph(scenario)
    if sparse.issparse(A):
        H = grounded_laplacian_sparse(A)
    else:
        H = grounded_laplacian(np.asarray(A, dtype=float))
    if sni_test(c).is_sni:
        dm = delay_margin(c, k, H)
        return dm.tau, dm.exact, dm.lambda_max, dm.frequency
    # not SNI (C(s) = 1, a static gain, is the limit case): every mode, exactly
    dense = H.toarray() if sparse.issparse(H) else H
    lams = np.linalg.eigvalsh(dense)
    if lams[0] <= 1e-12 * lams[-1]:
        raise ScenarioError("layout", "H singular", "a graph pinned to the leader (connected)")
    modes = [mode_delay_margin(c, k * float(lam)) for lam in np.unique(lams)[::-1]]
    best = min(modes, key=lambda m: m.tau)
    return best.tau, True, float(lams[-1]), best.frequency


def onset_duration(frequency: float | None) -> float:
    """The default horizon of :func:`delay_onset`: 20 s, or 12 periods ``2 pi / w_c`` of the
    crossover when longer (whole seconds), so that each tenth of a run holds a period.

    Examples
    --------
    >>> onset_duration(6.7), onset_duration(1.49), onset_duration(None)
    (20.0, 51.0, 20.0)
    """
    if frequency is None or not frequency > 0:
        return 20.0
    return float(max(20, math.ceil(12 * 2 * math.pi / frequency)))


def onset_step(controller: Any, tau_lo: float) -> float:
    """The default time step of :func:`delay_onset`: 0.01 s, or less so that the smallest delay
    run (``tau_lo``) spans two steps and RK4 resolves the fastest pole ``p`` of C(s)
    (``dt |p| <= 0.5``).

    Examples
    --------
    >>> onset_step(([1.0], [0.0025, 0.1, 1.0]), 0.11), onset_step(([1.0], [1.0]), 0.01)
    (0.01, 0.005)
    """
    c = as_controller(controller)
    poles = np.abs(np.roots(c.den)) if c.order > 0 else np.zeros(1)
    fastest = float(poles.max())
    limits = [0.01, 0.5 * tau_lo] + ([0.5 / fastest] if fastest > 0 else [])
    return min(limits)


def _check_bracket(bracket: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in bracket)
    except (TypeError, ValueError):
        lo = hi = math.nan
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ScenarioError(
            "bracket", bracket, "two fractions of tau*, 0 < lo < hi (lo stable, hi unstable)"
        )
    return lo, hi


def _checked(
    controller: Any, k: Any, layout: Any, bracket: Any, iterations: Any, dt: Any, duration: Any
) -> tuple[Controller, FollowerLayout, float, float]:
    """The arguments of :func:`delay_onset` checked: ``(C, layout, bracket[0], bracket[1])``."""
    c = as_controller(controller)
    if not _positive(k):
        raise ScenarioError("k", k, "a positive finite gain")
    if isinstance(layout, str):
        makers = {"paper": paper_layout, "grid": grid_layout}
        if layout not in makers:
            raise ScenarioError("layout", layout, "'paper', 'grid' or a FollowerLayout")
        layout = makers[layout]()
    f_lo, f_hi = _check_bracket(bracket)
    integral = isinstance(iterations, numbers.Integral) and not isinstance(iterations, bool)
    if not integral or iterations < 0:
        raise ScenarioError("iterations", iterations, "an integer >= 0")
    for field, v in (("dt", dt), ("duration", duration)):
        if v is not None and not _positive(v):
            raise ScenarioError(field, v, "a positive finite number of seconds")
    return c, layout, f_lo, f_hi


def _timed(sc: Scenario, dt: float, run_for: float, duration: float | None) -> Scenario:
    """``sc`` with ``sim.dt = dt`` and ``sim.duration = run_for`` (20 steps at least)."""
    if run_for < 20 * dt:
        if duration is None:
            raise ScenarioError("dt", dt, f"<= duration / 20 = {run_for / 20:g} s (20 steps)")
        raise ScenarioError("duration", duration, f">= 20 dt = {20 * dt:g} s (20 steps)")
    if (dt, run_for) == (sc.sim.dt, sc.sim.duration):
        return sc
    return with_overrides(sc, {"sim.dt": dt, "sim.duration": run_for})


def _bisect(
    sc: Scenario, lo: float, hi: float, iterations: int, fractions: tuple[float, float]
) -> tuple[float, float, float, float]:
    """``(tau_lo, tau_hi, growth at tau_lo, growth at tau_hi)``: both ends, then bisection."""
    plan = plan_scenario(sc)  # the same leader path for every tau
    g_lo, g_hi = onset_growth(sc, lo, plan=plan), onset_growth(sc, hi, plan=plan)
    if not (g_lo < 1.0 < g_hi):
        raise SimulationError(
            f"the bracket failed: growth {g_lo:.3g} at {fractions[0]:g} tau* (expected < 1, "
            f"stable), {g_hi:.3g} at {fractions[1]:g} tau* (expected > 1, unstable); widen "
            "bracket or lengthen duration"
        )
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        g = onset_growth(sc, mid, plan=plan)
        if g > 1.0:
            hi, g_hi = mid, g
        else:
            lo, g_lo = mid, g
    return lo, hi, g_lo, g_hi


def _prepared(
    sc: Scenario, c: Controller, k: float, bracket: Any, dt: Any, duration: Any
) -> tuple[Scenario, tuple[float, bool, float, Any]]:
    """The scenario with its time step and horizon, and the prediction (:func:`_predicted`)."""
    pred = _predicted(sc, c, k)
    tau_star, w_c = pred[0], pred[3]
    if not (0 < tau_star < math.inf):
        why = "below k* (tau* = 0 there)" if tau_star == 0 else "with a finite delay margin"
        raise ScenarioError("k", k, f"a gain {why} on this graph")
    lo = float(bracket[0]) * tau_star
    step = onset_step(c, lo) if dt is None else float(dt)
    run_for = onset_duration(w_c) if duration is None else float(duration)
    sc = _timed(sc, step, run_for, duration)
    if lo < step:
        raise ScenarioError(
            "bracket",
            bracket,
            f"bracket[0] tau* = {lo:.4g} s >= dt = {step:g} s (a delay is 0 or at least dt)",
        )
    return sc, pred


def _result(
    k: float,
    n: int,
    pred: tuple[float, bool, float, Any],
    found: tuple[float, float, float, float],
    fractions: tuple[float, float],
    iterations: int,
) -> DelayOnset:
    tau_star, exact, lam, w_c = pred
    lo, hi, g_lo, g_hi = found
    return DelayOnset(
        tau_lo=lo,
        tau_hi=hi,
        onset=0.5 * (lo + hi),
        tau_star=float(tau_star),
        relative_error=0.5 * (lo + hi) / tau_star - 1.0,
        bracket_error=(fractions[1] - fractions[0]) / 2 ** (iterations + 1),
        exact=bool(exact),
        lambda_max=float(lam),
        frequency=None if w_c is None else float(w_c),
        growth_lo=g_lo,
        growth_hi=g_hi,
        runs=2 + iterations,
        n_followers=n,
        k=k,
    )


def delay_onset(
    controller: Any,
    k: float,
    layout: FollowerLayout | str = "paper",
    *,
    bracket: tuple[float, float] = (0.8, 1.2),
    iterations: int = 5,
    dt: float | None = None,
    duration: float | None = None,
    perturbation: float = 0.01,
    seed: int = 7,
    rho: float | None = None,
) -> DelayOnset:
    """Find the simulated onset of instability over tau by bisection through the product loop.

    Parameters
    ----------
    controller : Controller, control.TransferFunction or (num, den)
        C(s): SNI, or a static gain (``C(s) = 1``, the classical limit).
    k : float
        The gain, below the graph's k* (``tau* > 0``).
    layout : FollowerLayout, "paper" or "grid"
        ``paper_layout()``, ``grid_layout()`` (1 000 followers) or any.
    bracket : (float, float)
        The first bracket, fractions of ``tau*``: its lower end must come out stable, its
        upper unstable (both are run; else SimulationError); ``bracket[0] tau* >= dt``.
    iterations : int
        Bisection steps after the two ends.
    dt, duration : float, optional
        ``sim.dt``, ``sim.duration`` (default ``onset_step()``, ``onset_duration()``).
    perturbation, seed, rho
        See ``onset_scenario()``. Bad input raises ScenarioError naming the field.

    Returns
    -------
    DelayOnset

    Examples
    --------
    >>> r = delay_onset(([1.0], [1.0]), 1.5, iterations=4)  # C = 1: pi / (2 k lambda_max)
    >>> round(r.tau_star * 2 * 1.5 * r.lambda_max / math.pi, 12), abs(r.relative_error) < 0.05
    (1.0, True)
    """
    c, layout, f_lo, f_hi = _checked(controller, k, layout, bracket, iterations, dt, duration)
    sc = onset_scenario(c, k, layout, perturbation=perturbation, seed=seed, rho=rho)
    sc, pred = _prepared(sc, c, float(k), bracket, dt, duration)
    n = int(iterations)
    found = _bisect(sc, f_lo * pred[0], f_hi * pred[0], n, (f_lo, f_hi))
    return _result(float(k), len(layout.slots), pred, found, (f_lo, f_hi), n)
