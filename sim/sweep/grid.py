"""A sweep's grid: the cartesian product of the swept values times the seeds, one
:class:`RunSpec` per run, every combination validated before any run (:func:`build_sweep`).

Seeds
    ``seeds=n`` runs seeds ``0 .. n-1``; seed ``s`` sets ``followers.seed = s`` (the random
    spawn). The leader's path is planned once per distinct planning input (workspace, start,
    goal, ``[planner]``) and shared by every run with that input (:attr:`RunSpec.plan_key`);
    ``plan="per-seed"`` also sets ``planner.seed = s``.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> sw = build_sweep(load_scenario("paper"), ["control.k=0.5:2:4", "followers.count=4,8"], seeds=3)
>>> [ax.values for ax in sw.axes], sw.n_runs, sw.n_plans
([(0.5, 1.0, 1.5, 2.0), (4, 8)], 24, 1)
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from leadfollow.sim.admission import NO_RECORDING, LeaderCheck, admit
from leadfollow.sim.budget import check_sweep_size
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.scenario import Scenario, with_overrides
from leadfollow.sim.sweep.tasks import METRIC_COLUMNS
from leadfollow.sim.sweep.values import Axis, parse_set

__all__ = ["RunSpec", "Sweep", "build_sweep"]

_PLAN_KEYS = ("workspace", "planner")


@dataclass(frozen=True)
class RunSpec:
    """One run of the grid.

    Attributes
    ----------
    index : int
        Position in the grid (the order of the output table).
    run_id : str
        Canonical JSON of the swept values and the seed: the journal's key.
    values : tuple
        The swept values, in :attr:`Sweep.axes` order.
    seed : int
        ``followers.seed`` of this run.
    plan_key : str
        Runs with equal plan keys share one leader path.
    """

    index: int
    run_id: str
    values: tuple[Any, ...]
    seed: int
    plan_key: str

    def overrides(self, sweep: Sweep) -> dict[str, Any]:
        """The dotted-key overrides that turn the base scenario into this run's."""
        out = {ax.key: v for ax, v in zip(sweep.axes, self.values, strict=True)}
        if sweep.seeded:
            out["followers.seed"] = self.seed
            if sweep.plan == "per-seed":
                out["planner.seed"] = self.seed
        return out


@dataclass(frozen=True, eq=False)
class Sweep:
    """A validated sweep: the base scenario, the axes, the seeds and every run.

    Attributes
    ----------
    base : Scenario
    axes : tuple of Axis
    seeds : tuple of int
    seeded : bool
        Whether seeds were given (else every run uses the scenario's ``followers.seed``).
    plan : str
        ``"shared"`` or ``"per-seed"`` (see the module docstring).
    runs : tuple of RunSpec
    plan_keys : dict
        Plan key -> the overrides of one run with that key (what is planned).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> sw = build_sweep(load_scenario("paper"), ["control.k=1,1.5"], seeds=2)
    >>> sw.n_runs, sw.seeds, sw.plan, sw.runs[1].overrides(sw)
    (4, (0, 1), 'shared', {'control.k': 1.0, 'followers.seed': 1})
    """

    base: Scenario
    axes: tuple[Axis, ...]
    seeds: tuple[int, ...]
    seeded: bool
    plan: str
    runs: tuple[RunSpec, ...]
    plan_keys: dict[str, dict[str, Any]] = field(repr=False)

    @property
    def keys(self) -> tuple[str, ...]:
        """The swept keys (the table's first columns)."""
        return tuple(ax.key for ax in self.axes)

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def n_plans(self) -> int:
        return len(self.plan_keys)

    def columns(self) -> tuple[str, ...]:
        """Every column of the output table."""
        return self.keys + METRIC_COLUMNS

    def fingerprint(self) -> str:
        """Identifies the study: base scenario, swept keys, seeding and plan mode (not the
        values or the number of seeds, so a grid can be extended)."""
        data = {
            "scenario": self.base.to_dict(),
            "keys": list(self.keys),
            "seeded": self.seeded,
            "plan": self.plan,
        }
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]

    def describe_plans(self) -> str:
        """One line: how many leader paths, shared by how many runs, and why."""
        n, runs = self.n_plans, self.n_runs
        varying = [a.key for a in self.axes if _affects_plan(a.key) and len(a.values) > 1]
        if self.plan == "per-seed" and self.seeded:
            varying.append("planner.seed = seed")
        if n == 1:
            return (
                f"plans: 1 leader path (planner.seed = {self.base.planner.seed}) shared by all "
                f"{runs} runs (no swept key changes planning)"
            )
        why = ", ".join(varying) if varying else "planning inputs"
        return (
            f"plans: {n} leader paths, one per distinct planning input ({why}), each shared by "
            f"the runs with that input ({runs} runs)"
        )


def _affects_plan(key: str) -> bool:
    section = key.split(".")[0]
    return section in _PLAN_KEYS or key in ("leader.start", "leader.goal")


def _plan_key(scenario: Scenario) -> str:
    d = scenario.to_dict()
    data = {
        "workspace": d["workspace"],
        "start": d["leader"]["start"],
        "goal": d["leader"]["goal"],
        "planner": d["planner"],
    }
    return json.dumps(data, sort_keys=True)


def _admit(scenario: Scenario, where: str, leaders: dict[str, LeaderCheck]) -> None:
    """What :func:`leadfollow.sim.simulate.simulate` would refuse for this run, as a sweep runs
    it (:func:`leadfollow.sim.admission.admit` with ``allow_unstable_gain``, nothing
    recorded), named at ``where``. ``leaders`` caches the leader stage per planning input."""
    key = _plan_key(scenario)
    try:
        adm = admit(
            scenario,
            allow_unstable_gain=True,
            record_every=NO_RECORDING,
            switching=False,
            leader=leaders.get(key),
        )
    except ScenarioError as exc:
        raise ScenarioError(exc.field, exc.value, f"{exc.expected} (at {where})") from None
    leaders[key] = adm.leader


def _runs_of(
    sc: Scenario, over: dict[str, Any], seeds: tuple[int, ...], seeded: bool, plan: str
) -> list[tuple[int, dict[str, Any], Scenario]]:
    """``(seed, overrides, scenario)`` of each run of one combination."""
    out = []
    for seed in seeds:
        run_over = dict(over)
        if seeded:
            run_over["followers.seed"] = seed
            if plan == "per-seed":
                run_over["planner.seed"] = seed
        out.append((seed, run_over, with_overrides(sc, run_over) if seeded else sc))
    return out


def _axes(
    base: Scenario, sets: Sequence[str | Axis], seeds: int | None, plan: str
) -> tuple[Axis, ...]:
    """The parsed axes, with the plan mode, the seeds and the sweep's size checked."""
    if plan not in ("shared", "per-seed"):
        raise ScenarioError("--plan", plan, "'shared' or 'per-seed'")
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1):
        raise ScenarioError("--seeds", seeds, "an integer >= 1")
    axes = tuple(a if isinstance(a, Axis) else parse_set(a, base) for a in sets)
    keys = [a.key for a in axes]
    for k in keys:
        if keys.count(k) > 1:
            raise ScenarioError("--set", k, "each key at most once")
    if plan == "per-seed" and "planner.seed" in keys:
        raise ScenarioError("--set", "planner.seed", "no planner.seed axis with --plan per-seed")
    check_sweep_size(math.prod(len(a.values) for a in axes), seeds or 1)
    return axes


def _grid(
    base: Scenario,
    axes: tuple[Axis, ...],
    seed_list: tuple[int, ...],
    seeded: bool,
    plan: str,
) -> tuple[list[RunSpec], dict[str, dict[str, Any]]]:
    """Every run of the grid, each admitted, and one run's overrides per plan key."""
    keys = [a.key for a in axes]
    runs: list[RunSpec] = []
    plan_keys: dict[str, dict[str, Any]] = {}
    leaders: dict[str, LeaderCheck] = {}
    for combo in itertools.product(*(a.values for a in axes)):
        over = dict(zip(keys, combo, strict=True))
        where = ", ".join(f"{k}={v!r}" for k, v in over.items()) or "the base scenario"
        try:
            sc = with_overrides(base, over)
        except ScenarioError as exc:
            raise ScenarioError(exc.field, exc.value, f"{exc.expected} (at {where})") from None
        for seed, run_over, run_sc in _runs_of(sc, over, seed_list, seeded, plan):
            _admit(run_sc, f"{where}, seed {seed}" if seeded else where, leaders)
            pk = _plan_key(run_sc if seeded and plan == "per-seed" else sc)
            plan_keys.setdefault(pk, run_over)
            run_id = json.dumps([[k, v] for k, v in over.items()] + [["seed", seed]])
            runs.append(RunSpec(len(runs), run_id, tuple(combo), seed, pk))
    return runs, plan_keys


def build_sweep(
    base: Scenario,
    sets: Sequence[str | Axis] = (),
    *,
    seeds: int | None = None,
    plan: str = "shared",
) -> Sweep:
    """Parse the ``--set`` specs, build every run and validate every combination.

    Parameters
    ----------
    base : Scenario
        The scenario every run starts from.
    sets : sequence of str or Axis
        ``"key=values"`` specs (see :func:`~leadfollow.sim.sweep.values.parse_values`) or ready
        axes.
    seeds : int, optional
        Run seeds ``0 .. seeds-1`` (``followers.seed``); default: the scenario's seed only.
    plan : {"shared", "per-seed"}
        ``"per-seed"`` also sets ``planner.seed`` to the seed.

    Returns
    -------
    Sweep
        The cartesian product of the axes' values times the seeds, each combination validated.

    Raises
    ------
    ScenarioError
        Any bad spec, a repeated key, or the first combination the scenario rejects (its
        message names the combination).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> sw = build_sweep(load_scenario("paper"), ["control.k=0.5:2:4", "followers.count=4,8"])
    >>> [ax.values for ax in sw.axes], sw.n_runs
    ([(0.5, 1.0, 1.5, 2.0), (4, 8)], 8)
    >>> build_sweep(load_scenario("paper"), ["control.q=1,2"])
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: control.q: got 1; expected a known key of [control] ...
    """
    axes = _axes(base, sets, seeds, plan)
    seeded = seeds is not None
    seed_list = tuple(range(seeds)) if seeds is not None else (base.followers.seed,)
    runs, plan_keys = _grid(base, axes, seed_list, seeded, plan)
    return Sweep(
        base=base,
        axes=axes,
        seeds=seed_list,
        seeded=seeded,
        plan=plan,
        runs=tuple(runs),
        plan_keys=plan_keys,
    )
