"""Parameter sweeps and Monte Carlo studies: many full simulations, one row each.

A sweep is the cartesian product of the values given for some scenario keys (``--set
control.k=0.1:1.0:10``), times a list of follower seeds. Every run is a full
:func:`leadfollow.sim.simulate.simulate`; its summary becomes one row of ``DIR/runs.parquet`` (or
``DIR/runs.csv`` without pyarrow).

Values
    ``start:stop:count`` is ``count`` evenly spaced values from ``start`` to ``stop``
    inclusive (like ``numpy.linspace``, rounded to 12 significant digits); ``a,b,c`` is a list
    (each item a TOML value: ``4``, ``0.5``, ``true``, ``"rk4"`` or a bare word,
    ``[[0, 0], [8, 8]]``). Keys whose scenario value is an integer take integers only.
Seeds
    ``seeds=n`` runs seeds ``0 .. n-1``; seed ``s`` sets ``followers.seed = s`` (the random
    spawn). The leader's path is planned once per distinct planning input (workspace, start,
    goal, ``[planner]``) and shared by every run with that input: with only control, follower
    and sim keys swept, one plan serves the whole sweep. ``plan="per-seed"`` also sets
    ``planner.seed = s``, so every seed has its own path too (OMPL runs are deterministic given
    the planner seed, so a shared plan is exactly the plan each run would have made).
Gains
    Runs use ``allow_unstable_gain=True``: a sweep over k is how one studies where the bound
    matters, so a k outside ``0 < k < GM/(N+1)`` is simulated, not refused; every row records
    ``k_over_k_star = k / k_star_all_graphs``.
Failures
    A run that raises (no path, an unstable integration, a spawn box too small for the seed)
    is a row whose ``error`` column is ``"ExceptionType: message"``; the sweep goes on.
    Bad input is reported before any run starts: an unknown key, an unparsable value, a
    combination the scenario validation rejects (every combination is validated, including
    the time-step check and the planning problem), an unreachable scheduler.
Execution
    By default a local pool of processes (``concurrent.futures`` with the ``forkserver`` start
    method where available, else ``spawn``: forking a process that has run OMPL's threads is
    unsafe; the fork server preloads this module so each worker starts in milliseconds rather
    than the ~2 s import). ``scheduler="tcp://host:port"`` submits the same tasks to a running
    Dask scheduler (its workers need this package installed; planning is serialised inside a
    worker process by a lock, since OMPL's seed generator is process-wide), ``"local"``
    starts a ``dask.distributed.LocalCluster`` of single-threaded worker processes.
Output
    ``DIR/runs.jsonl`` is the journal: one JSON line per finished run, appended by the driver
    with flush and fsync, so a killed sweep loses at most the runs in flight. Rerunning the
    same sweep into the same directory skips recorded runs (a grid extended with more values
    or seeds runs only the new ones). ``DIR/runs.parquet`` / ``runs.csv`` is rebuilt from the
    journal atomically at the end (and on interruption). ``DIR/sweep.json`` records the base
    scenario and the swept keys; another sweep into the same directory is refused.

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> sw = build_sweep(load_scenario("paper"), ["control.k=0.5:2:4", "followers.count=4,8"], seeds=3)
>>> [ax.values for ax in sw.axes], sw.n_runs, sw.n_plans
([(0.5, 1.0, 1.5, 2.0), (4, 8)], 24, 1)
>>> parse_values("followers.count", "4:16:4", 4)
(4, 8, 12, 16)
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import threading
import time
import tomllib
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.sim.budget import MAX_SWEEP_RUNS, check_sweep_size
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.outputs import atomic_path, ensure_output_dir, jsonable, write_json
from leadfollow.sim.scenario import Scenario, scenario_from_dict, with_overrides

__all__ = [
    "METRIC_COLUMNS",
    "Axis",
    "RunSpec",
    "Sweep",
    "SweepReport",
    "build_sweep",
    "default_workers",
    "have_dask",
    "have_pyarrow",
    "parse_set",
    "parse_values",
    "read_journal",
    "run_sweep",
    "table_rows",
    "write_table",
]

#: Columns after the swept keys, in this order.
METRIC_COLUMNS = (
    "seed",
    "arrived",
    "arrival_time",
    "min_agent_distance",
    "min_obstacle_clearance",
    "collisions",
    "k_over_k_star",
    "wall_seconds",
    "error",
)

_METRIC_TYPES = {
    "seed": "int",
    "arrived": "bool",
    "arrival_time": "float",
    "min_agent_distance": "float",
    "min_obstacle_clearance": "float",
    "collisions": "int",
    "k_over_k_star": "float",
    "wall_seconds": "float",
    "error": "str",
}

JOURNAL = "runs.jsonl"
MANIFEST = "sweep.json"
_LOCK = ".sweep.lock"
_PLAN_KEYS = ("workspace", "planner")
_DASK_HINT = "dask installed: pip install 'leadfollow[dask]'"


# --------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class Axis:
    """One swept key and its values (in the order given)."""

    key: str
    values: tuple[Any, ...]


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


def _bad_set(spec: str, expected: str) -> ScenarioError:
    return ScenarioError("--set", spec, expected)


def _split_items(text: str) -> list[str]:
    """Split on commas outside brackets, braces and quotes."""
    items, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    items.append("".join(cur).strip())
    return items


def _toml_item(item: str) -> Any:
    try:
        return tomllib.loads(f"v = {item}")["v"]
    except tomllib.TOMLDecodeError:
        return item  # a bare word: a string


def _round(v: float) -> float:
    return float(f"{v:.12g}")


def parse_values(key: str, text: str, current: Any = None) -> tuple[Any, ...]:
    """The values of ``--set key=text``.

    Parameters
    ----------
    key : str
        Dotted scenario key (only used in messages).
    text : str
        ``start:stop:count`` or a comma-separated list.
    current : object, optional
        The base scenario's value: an ``int`` makes the key integer-valued (floats with an
        integral value are accepted and converted, others rejected), a ``float`` turns integer
        items into floats.

    Raises
    ------
    ScenarioError
        Unparsable range or list, non-integers for an integer key, duplicate values.

    Examples
    --------
    >>> parse_values("control.k", "0.1:1.0:10")[:3]
    (0.1, 0.2, 0.3)
    >>> parse_values("leadfollow.sim.integrator", "rk4,euler")
    ('rk4', 'euler')
    """
    spec = f"{key}={text}"
    if not text.strip():
        raise _bad_set(spec, "a value, start:stop:count or a comma-separated list")
    kind = (
        "bool"
        if isinstance(current, bool)
        else "int"
        if isinstance(current, int)
        else "float"
        if isinstance(current, float)
        else None
    )
    is_range = ":" in text and not text.lstrip().startswith(("[", "{", '"', "'"))
    if is_range:
        parts = text.split(":")
        expected = "start:stop:count with finite numbers start, stop and an integer count >= 1"
        if len(parts) != 3:
            raise _bad_set(spec, expected)
        try:
            start, stop = float(parts[0]), float(parts[1])
            count = int(parts[2])
        except ValueError:
            raise _bad_set(spec, expected) from None
        if not (math.isfinite(start) and math.isfinite(stop)) or count < 1:
            raise _bad_set(spec, expected)
        if count > MAX_SWEEP_RUNS:
            raise _bad_set(spec, f"a count of at most {MAX_SWEEP_RUNS} (MAX_SWEEP_RUNS)")
        raw: list[Any] = [_round(v) for v in np.linspace(start, stop, count)]
    else:
        raw = [_toml_item(item) for item in _split_items(text)]
        if any(isinstance(v, str) and v == "" for v in raw):
            raise _bad_set(spec, "a comma-separated list without empty items")
    values: list[Any] = []
    for v in raw:
        if kind == "int" and not isinstance(v, bool) and isinstance(v, int | float):
            if not float(v).is_integer():
                raise _bad_set(spec, f"integers ({key} is an integer key; got {v!r})")
            v = int(v)
        elif kind == "float" and not isinstance(v, bool) and isinstance(v, int):
            v = float(v)
        values.append(v)
    seen = set()
    for v in values:
        token = json.dumps(v, sort_keys=True)
        if token in seen:
            raise _bad_set(spec, f"distinct values ({v!r} is repeated)")
        seen.add(token)
    return tuple(values)


def parse_set(spec: str, base: Scenario) -> Axis:
    """Parse one ``key=values`` and check that the key exists.

    Raises
    ------
    ScenarioError
        No ``=``, an unknown key (the scenario's own message), an unparsable value, or a key
        that :func:`build_sweep` sets itself (``followers.seed``).
    """
    key, sep, text = spec.partition("=")
    key = key.strip()
    if not sep or not key:
        raise _bad_set(spec, "KEY=VALUES, e.g. control.k=0.1:1.0:10 or followers.count=4,8,16")
    if key == "followers.seed":
        raise _bad_set(spec, "a key other than followers.seed (use --seeds N: seed s sets it)")
    current: Any = base.to_dict()
    for part in key.split("."):
        current = current.get(part) if isinstance(current, dict) else None
    values = parse_values(key, text, current)
    with_overrides(base, {key: values[0]})  # unknown key: the scenario's one-line message
    return Axis(key, values)


def _plan_key(scenario: Scenario) -> str:
    d = scenario.to_dict()
    data = {
        "workspace": d["workspace"],
        "start": d["leader"]["start"],
        "goal": d["leader"]["goal"],
        "planner": d["planner"],
    }
    return json.dumps(data, sort_keys=True)


def _validate(scenario: Scenario, where: str) -> None:
    """What simulate() would reject before running: sizes, magnitudes, the time step and the
    planning problem."""
    from leadfollow.sim.analysis import check_magnitudes
    from leadfollow.sim.budget import check_run
    from leadfollow.sim.integrator import check_dt
    from leadfollow.sim.planning import planning_problem
    from leadfollow.sim.simulate import make_params

    try:
        check_run(scenario, record_every=10**9)  # the stride _run_task uses
        check_magnitudes(scenario)
    except ValueError as exc:
        field, value, expected = exc.field, exc.value, exc.expected  # type: ignore[attr-defined]
        raise ScenarioError(field, value, f"{expected} (at {where})") from None
    try:
        check_dt(
            scenario.sim.dt,
            make_params(scenario),
            scenario.followers.count,
            method=scenario.sim.integrator,
        )
    except ScenarioError as exc:
        raise ScenarioError("sim.dt", scenario.sim.dt, f"{exc.expected} (at {where})") from None
    try:
        planning_problem(scenario)
    except ScenarioError as exc:
        raise ScenarioError(exc.field, exc.value, f"{exc.expected} (at {where})") from None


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
    sets : sequence of str or Axis
        ``"key=values"`` specs (see :func:`parse_values`) or ready axes.
    seeds : int, optional
        Run seeds ``0 .. seeds-1`` (``followers.seed``); default: the scenario's seed only.
    plan : {"shared", "per-seed"}
        ``"per-seed"`` also sets ``planner.seed`` to the seed.

    Raises
    ------
    ScenarioError
        Any bad spec, a repeated key, or the first combination the scenario rejects (its
        message names the combination).
    """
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
    seeded = seeds is not None
    seed_list = tuple(range(seeds)) if seeds is not None else (base.followers.seed,)

    runs: list[RunSpec] = []
    plan_keys: dict[str, dict[str, Any]] = {}
    index = 0
    for combo in itertools.product(*(a.values for a in axes)):
        over = dict(zip(keys, combo, strict=True))
        where = ", ".join(f"{k}={v!r}" for k, v in over.items()) or "the base scenario"
        try:
            sc = with_overrides(base, over)
        except ScenarioError as exc:
            raise ScenarioError(exc.field, exc.value, f"{exc.expected} (at {where})") from None
        _validate(sc, where)
        per_seed_key: dict[int, str] = {}
        for seed in seed_list:
            run_over = dict(over)
            if seeded:
                run_over["followers.seed"] = seed
                if plan == "per-seed":
                    run_over["planner.seed"] = seed
            if seed not in per_seed_key:
                pk_scenario = (
                    with_overrides(sc, {"planner.seed": seed})
                    if seeded and plan == "per-seed"
                    else sc
                )
                per_seed_key[seed] = _plan_key(pk_scenario)
            pk = per_seed_key[seed]
            plan_keys.setdefault(pk, run_over)
            run_id = json.dumps([[k, v] for k, v in over.items()] + [["seed", seed]])
            runs.append(RunSpec(index, run_id, tuple(combo), seed, pk))
            index += 1
    return Sweep(
        base=base,
        axes=axes,
        seeds=seed_list,
        seeded=seeded,
        plan=plan,
        runs=tuple(runs),
        plan_keys=plan_keys,
    )


# --------------------------------------------------------------------------- the tasks

_PLAN_LOCK = threading.Lock()


def _scenario_for(base: dict[str, Any], overrides: Mapping[str, Any]) -> Scenario:
    return with_overrides(scenario_from_dict(base, source="sweep"), overrides)


def _plan_task(base: dict[str, Any], overrides: dict[str, Any]) -> Any:
    """Plan one leader path; returns the PlanResult, or None when planning failed (the runs
    then plan themselves and record the error)."""
    from leadfollow.planner.errors import PlanningError
    from leadfollow.sim.planning import plan_scenario

    sc = _scenario_for(base, overrides)
    with _PLAN_LOCK:
        try:
            return plan_scenario(sc)
        except PlanningError:
            return None


def _error_row(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _run_task(base: dict[str, Any], overrides: dict[str, Any], plan: Any) -> dict[str, Any]:
    """One simulation -> the metric columns (never raises for a failed run)."""
    from leadfollow.sim.simulate import check_gain, simulate

    t0 = time.perf_counter()
    row: dict[str, Any] = {c: None for c in METRIC_COLUMNS if c != "seed"}
    sc = None
    try:
        sc = _scenario_for(base, overrides)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            if plan is None:
                with _PLAN_LOCK:
                    from leadfollow.sim.planning import plan_scenario

                    plan = plan_scenario(sc)
            res = simulate(sc, plan=plan, allow_unstable_gain=True, record_every=10**9)
        s = res.summary.to_dict()
        for col in ("arrived", "arrival_time", "min_agent_distance", "min_obstacle_clearance"):
            row[col] = s[col]
        row["collisions"] = int(s["collisions"])
        bound = s["k_star_all_graphs"]
        row["k_over_k_star"] = s["k"] / bound if bound else None
        row["wall_seconds"] = s["wall_seconds"]
    except Exception as exc:
        row["arrived"] = False
        row["error"] = _error_row(exc)
        row["wall_seconds"] = time.perf_counter() - t0
        if sc is not None:
            with contextlib.suppress(Exception), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                gain = check_gain(sc)
                if math.isfinite(gain.bound) and gain.bound > 0:
                    row["k_over_k_star"] = gain.k / gain.bound
    return row


def _warm() -> int:
    """Import the simulation stack in a worker (the pool's start-up, timed separately)."""
    import leadfollow.consensus.switching
    import leadfollow.sim.simulate  # noqa: F401
    import ompl.geometric  # noqa: F401

    return os.getpid()


# --------------------------------------------------------------------------- backends


def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def have_dask() -> bool:
    """Whether ``dask.distributed`` imports."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def have_pyarrow() -> bool:
    """Whether ``pyarrow`` imports (Parquet output; else CSV)."""
    try:
        import pyarrow.parquet  # noqa: F401
    except ImportError:
        return False
    return True


class _LocalBackend:
    """A process pool (forkserver or spawn)."""

    def __init__(self, workers: int) -> None:
        from concurrent.futures import ProcessPoolExecutor

        methods = multiprocessing.get_all_start_methods()
        self.method = "forkserver" if "forkserver" in methods else "spawn"
        ctx = multiprocessing.get_context(self.method)
        if self.method == "forkserver":
            ctx.set_forkserver_preload(
                [
                    "leadfollow.sim.sweep",
                    "leadfollow.sim.simulate",
                    "leadfollow.consensus.switching",
                    "ompl.geometric",
                ]
            )
        self.workers = workers
        self.slots = workers
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        self.name = f"local process pool, {workers} worker{'s' * (workers != 1)} ({self.method})"

    def warm(self) -> None:
        futures = [self.pool.submit(_warm) for _ in range(self.workers)]
        for f in futures:
            self.outcome(f)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.pool.submit(fn, *args)

    def wait(self, pending: set[Any]) -> set[Any]:
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        return done

    def drive(
        self,
        items: Iterable[tuple[Any, tuple[Any, ...]]],
        on_done: Callable[[Any, bool, Any], None],
        window: int,
    ) -> None:
        _drive(self, items, on_done, window)

    @staticmethod
    def outcome(future: Any) -> tuple[bool, Any]:
        from concurrent.futures.process import BrokenProcessPool

        exc = future.exception()
        if isinstance(exc, BrokenProcessPool):
            raise SimulationError(
                f"a worker process died ({exc}); rerun the same command to resume"
            )
        return (exc is None, future.result() if exc is None else exc)

    def close(self, cancel: bool = False) -> None:
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class _DaskBackend:
    """A Dask distributed client: a running scheduler, or a LocalCluster started here."""

    def __init__(self, address: str, workers: int, timeout: float) -> None:
        try:
            import logging

            from distributed import Client, LocalCluster
        except ImportError:
            raise ScenarioError("--scheduler", address, _DASK_HINT) from None
        self.cluster = None
        if address == "local":
            self.cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self.client = Client(self.cluster, timeout=timeout)
            self.name = f"Dask LocalCluster, {workers} worker process{'es' * (workers != 1)}"
        else:
            try:
                self.client = Client(address, timeout=timeout)
            except Exception as exc:
                first = (str(exc).strip().splitlines() or [""])[0][:200]
                why = (
                    f"not reached within {timeout:g} s"
                    if isinstance(exc, OSError | TimeoutError)
                    else "what answers there does not speak Dask's protocol"
                )
                raise ScenarioError(
                    "--scheduler",
                    address,
                    f"a reachable Dask scheduler ({why}: {type(exc).__name__}: {first})",
                ) from None
            try:
                self.client.wait_for_workers(1, timeout=timeout)
            except Exception:
                self.client.close()
                raise ScenarioError(
                    "--scheduler", address, f"a scheduler with workers (none within {timeout:g} s)"
                ) from None
            self.name = f"Dask scheduler {address}"
        threads = sum(self.client.nthreads().values())
        self.workers = len(self.client.nthreads())
        self.slots = max(1, threads)
        if address != "local":
            self.name += f" ({self.workers} workers, {threads} threads)"

    def warm(self) -> None:
        self.client.run(_warm)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False)

    def drive(
        self,
        items: Iterable[tuple[Any, tuple[Any, ...]]],
        on_done: Callable[[Any, bool, Any], None],
        window: int,
    ) -> None:
        """Like :func:`_drive`, with ``distributed.as_completed`` (one event per result)."""
        from distributed import as_completed

        it = iter(items)
        tags: dict[str, Any] = {}
        done = as_completed()

        def submit_next() -> bool:
            try:
                tag, (fn, *args) = next(it)
            except StopIteration:
                return False
            fut = self.client.submit(fn, *args, pure=False)
            tags[fut.key] = tag
            done.add(fut)
            return True

        for _ in range(window):
            if not submit_next():
                break
        for fut in done:
            ok, value = self.outcome(fut)
            on_done(tags.pop(fut.key), ok, value)
            submit_next()

    @staticmethod
    def outcome(future: Any) -> tuple[bool, Any]:
        if future.status == "finished":
            return True, future.result()
        try:
            exc = future.exception()
        except Exception as err:  # cancelled
            exc = err
        return False, exc

    def close(self, cancel: bool = False) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


def _make_backend(scheduler: str | None, workers: int, timeout: float) -> Any:
    if scheduler is None:
        return _LocalBackend(workers)
    if scheduler != "local" and "://" not in scheduler and ":" not in scheduler:
        raise ScenarioError(
            "--scheduler", scheduler, "'local' or a scheduler address such as tcp://host:8786"
        )
    return _DaskBackend(scheduler, workers, timeout)


def _drive(
    backend: Any,
    items: Iterable[tuple[Any, tuple[Any, ...]]],
    on_done: Callable[[Any, bool, Any], None],
    window: int,
) -> None:
    """Keep at most ``window`` tasks in flight; ``on_done(tag, ok, value)`` per result."""
    it: Iterator[tuple[Any, tuple[Any, ...]]] = iter(items)
    pending: dict[Any, Any] = {}

    def top_up() -> None:
        while len(pending) < window:
            try:
                tag, (fn, *args) = next(it)
            except StopIteration:
                return
            pending[backend.submit(fn, *args)] = tag

    top_up()
    while pending:
        for fut in backend.wait(set(pending)):
            tag = pending.pop(fut)
            ok, value = backend.outcome(fut)
            on_done(tag, ok, value)
        top_up()


# --------------------------------------------------------------------------- output


def _repair_journal(path: Path) -> None:
    """Drop a partial last line (a write cut by a kill) so appends start on a fresh line."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)
            fh.flush()
            os.fsync(fh.fileno())


def read_journal(out: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The recorded runs of ``out/runs.jsonl`` (first record of each run; a partial last line
    is ignored)."""
    path = Path(out) / JOURNAL
    if not path.exists():
        return []
    rows, seen = [], set()
    for line in path.read_text("utf-8").splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if rec.get("run_id") in seen:
            continue
        seen.add(rec.get("run_id"))
        rows.append(rec)
    return rows


def _cell(v: Any) -> Any:
    if isinstance(v, list | dict):
        return json.dumps(v)
    return v


def table_rows(
    records: Sequence[Mapping[str, Any]], keys: Sequence[str], order: Mapping[str, int]
) -> list[dict[str, Any]]:
    """Flatten journal records into table rows (swept keys first), in grid order."""
    pos = {id(r): i for i, r in enumerate(records)}
    ranked = sorted(
        records, key=lambda r: (order.get(r["run_id"], len(order) + pos[id(r)]), pos[id(r)])
    )
    rows = []
    for rec in ranked:
        row = {k: _cell(rec["values"].get(k)) for k in keys}
        row.update({c: rec.get(c) for c in METRIC_COLUMNS})
        rows.append(row)
    return rows


def _arrow_type(values: Sequence[Any]) -> Any:
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def write_table(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[str],
    out: str | os.PathLike[str],
    *,
    parquet: bool | None = None,
) -> Path:
    """Write ``out/runs.parquet`` (pyarrow present, or ``parquet=True``) else ``out/runs.csv``,
    atomically; returns the path written."""
    use_parquet = have_pyarrow() if parquet is None else parquet
    out = Path(out)
    if use_parquet:
        import pyarrow as pa
        import pyarrow.parquet as pq

        types = {
            "int": pa.int64(),
            "float": pa.float64(),
            "bool": pa.bool_(),
            "str": pa.string(),
        }
        arrays = {}
        for c in columns:
            col = [r.get(c) for r in rows]
            typ = types[_METRIC_TYPES[c]] if c in _METRIC_TYPES else _arrow_type(col)
            if typ == pa.string():
                col = [None if v is None else str(v) for v in col]
            arrays[c] = pa.array(col, type=typ)
        table = pa.table(arrays) if columns else pa.table({})
        path = out / "runs.parquet"
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path
    path = out / "runs.csv"
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in columns])
        fh.flush()
        os.fsync(fh.fileno())
    return path


@dataclass(frozen=True)
class SweepReport:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out : Path
    table : Path
        ``runs.parquet`` or ``runs.csv``.
    table_format : str
        ``"parquet"`` or ``"csv"``.
    rows : int
        Rows in the table (every run recorded in ``out``).
    n_runs : int
        Runs in this sweep's grid.
    skipped : int
        Of those, already recorded before this call.
    ran : int
        Runs finished by this call.
    failed : int
        Rows of this grid with an error.
    executor : str
    workers : int
    plans : str
        :meth:`Sweep.describe_plans`.
    n_plans_made : int
        Leader paths planned by this call.
    seconds : float
        Wall time of the call.
    startup_seconds : float
        Of which starting the pool or cluster and importing the stack in every worker.
    run_seconds : float
        Of which the runs (after planning).
    runs_per_second : float
        ``ran / run_seconds`` (NaN when nothing ran).
    """

    out: Path
    table: Path
    table_format: str
    rows: int
    n_runs: int
    skipped: int
    ran: int
    failed: int
    executor: str
    workers: int
    plans: str
    n_plans_made: int
    seconds: float
    startup_seconds: float
    run_seconds: float
    runs_per_second: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {
            k: (str(v) if isinstance(v, Path) else v)
            for k, v in self.__dict__.items()
            if not k.startswith("_")
        }


def _open_out(sweep: Sweep, out: Path, *, write: bool) -> None:
    """Check the manifest (refuse a directory holding another sweep); with ``write``, create
    it when missing."""
    manifest = out / MANIFEST
    fp = sweep.fingerprint()
    if manifest.exists():
        try:
            old = json.loads(manifest.read_text("utf-8"))
        except (OSError, json.JSONDecodeError):
            old = {}
        if old.get("fingerprint") != fp:
            raise ScenarioError(
                "--out",
                str(out),
                "an empty directory or one holding this same sweep (it holds a sweep of "
                f"{old.get('scenario_name', '?')!r} over {old.get('keys', '?')}, seeded="
                f"{old.get('seeded', '?')}, plan={old.get('plan', '?')}; "
                "use another --out)",
            )
        return
    if (out / JOURNAL).exists():
        raise ScenarioError("--out", str(out), f"a directory whose {JOURNAL} has a {MANIFEST}")
    if not write:
        return
    write_json(
        manifest,
        {
            "fingerprint": fp,
            "scenario_name": sweep.base.name,
            "keys": list(sweep.keys),
            "seeded": sweep.seeded,
            "plan": sweep.plan,
            "scenario": sweep.base.to_dict(),
        },
    )


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    import fcntl

    fh = open(out / _LOCK, "w")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ScenarioError(
                "--out", str(out), "a directory no other sweep is writing to"
            ) from None
        yield
    finally:
        fh.close()


def _rebuild(sweep: Sweep, out: Path, parquet: bool | None) -> tuple[Path, int, int]:
    records = read_journal(out)
    order = {r.run_id: r.index for r in sweep.runs}
    rows = table_rows(records, sweep.keys, order)
    path = write_table(rows, sweep.columns(), out, parquet=parquet)
    failed = sum(1 for r in records if r["run_id"] in order and r.get("error"))
    return path, len(rows), failed


def run_sweep(
    sweep: Sweep,
    out: str | os.PathLike[str],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float = 3.0,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    parquet: bool | None = None,
) -> SweepReport:
    """Run every run of ``sweep`` not yet recorded in ``out``; write the table.

    Parameters
    ----------
    sweep : Sweep
    out : path
        Output directory (created).
    workers : int, optional
        Local pool size, or the LocalCluster's worker count (default: the CPUs available).
        Ignored with a scheduler address (the cluster's threads are used).
    scheduler : str, optional
        None (local pool), ``"local"`` (a Dask LocalCluster) or a Dask scheduler address.
    connect_timeout : float
        Seconds to reach a scheduler (and to find a worker on it).
    progress : bool
        Show a tqdm bar on stderr.
    log : callable, optional
        Receives one-line status messages.
    parquet : bool, optional
        Force Parquet (True) or CSV (False); default Parquet when pyarrow imports.

    Raises
    ------
    ScenarioError
        Unusable ``out`` (not writable, holding another sweep, in use), Dask missing, the
        scheduler unreachable: all before any run.
    SimulationError
        A local worker process died (the journal keeps what finished; rerun to resume).
    """
    wall0 = time.perf_counter()
    say = log or (lambda _msg: None)
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ScenarioError("--workers", workers, "an integer >= 1")
    if scheduler is not None and not have_dask():
        raise ScenarioError("--scheduler", scheduler, _DASK_HINT)
    out_dir = ensure_output_dir(out)
    with _exclusive(out_dir):
        _open_out(sweep, out_dir, write=False)
        journal = out_dir / JOURNAL
        done_ids = {r["run_id"] for r in read_journal(out_dir)}
        todo = [r for r in sweep.runs if r.run_id not in done_ids]
        skipped = sweep.n_runs - len(todo)
        executor, n_workers = "none (nothing to run)", 0
        startup = run_seconds = 0.0
        ran = made = 0
        failed_now = 0
        t0 = time.perf_counter()
        backend = _make_backend(scheduler, workers, connect_timeout) if todo else None
        try:
            _open_out(sweep, out_dir, write=True)
            _repair_journal(journal)
        except BaseException:
            if backend is not None:
                backend.close(cancel=True)
            raise
        say(f"runs: {sweep.n_runs} ({skipped} already recorded in {out_dir}, {len(todo)} to run)")
        say(sweep.describe_plans())
        if backend is not None:
            executor, n_workers = backend.name, backend.workers
            say(f"executor: {executor}")
            interrupted = True
            bar = None
            try:
                backend.warm()
                startup = time.perf_counter() - t0
                base = sweep.base.to_dict()
                need = sorted({r.plan_key for r in todo}, key=list(sweep.plan_keys).index)
                plans: dict[str, Any] = {}

                def got_plan(pk: str, ok: bool, value: Any) -> None:
                    plans[pk] = value if ok else None

                backend.drive(
                    ((pk, (_plan_task, base, sweep.plan_keys[pk])) for pk in need),
                    got_plan,
                    window=2 * backend.slots,
                )
                made = sum(1 for v in plans.values() if v is not None)
                if made < len(need):
                    say(
                        f"plans: {len(need) - made} of {len(need)} failed; their runs plan "
                        "themselves and record the error"
                    )
                if progress:
                    from tqdm import tqdm

                    bar = tqdm(total=len(todo), unit="run", desc="sweep", dynamic_ncols=True)
                    bar.set_postfix(failed=0)
                by_id = {r.run_id: r for r in todo}
                t1 = time.perf_counter()
                with open(journal, "a", encoding="utf-8") as fh:

                    def got_run(run_id: str, ok: bool, value: Any) -> None:
                        nonlocal ran, failed_now
                        spec = by_id[run_id]
                        row = value if ok else _failed_row(value)
                        rec = {
                            "run_id": run_id,
                            "values": dict(zip(sweep.keys, spec.values, strict=True)),
                            "seed": spec.seed,
                            **{c: row.get(c) for c in METRIC_COLUMNS if c != "seed"},
                        }
                        fh.write(json.dumps(jsonable(rec), allow_nan=False) + "\n")
                        fh.flush()
                        os.fsync(fh.fileno())
                        ran += 1
                        failed_now += bool(rec["error"])
                        if bar is not None:
                            bar.update(1)
                            bar.set_postfix(failed=failed_now, refresh=False)

                    backend.drive(
                        (
                            (r.run_id, (_run_task, base, r.overrides(sweep), plans.get(r.plan_key)))
                            for r in todo
                        ),
                        got_run,
                        window=2 * backend.slots,
                    )
                run_seconds = time.perf_counter() - t1
                interrupted = False
            finally:
                if bar is not None:
                    bar.close()
                backend.close(cancel=interrupted)
                if interrupted:
                    with contextlib.suppress(Exception):
                        _rebuild(sweep, out_dir, parquet)
        path, n_rows, failed = _rebuild(sweep, out_dir, parquet)
    return SweepReport(
        out=out_dir,
        table=path,
        table_format=path.suffix.lstrip("."),
        rows=n_rows,
        n_runs=sweep.n_runs,
        skipped=skipped,
        ran=ran,
        failed=failed,
        executor=executor,
        workers=n_workers,
        plans=sweep.describe_plans(),
        n_plans_made=made,
        seconds=time.perf_counter() - wall0,
        startup_seconds=startup,
        run_seconds=run_seconds,
        runs_per_second=ran / run_seconds if ran and run_seconds > 0 else math.nan,
    )


def _failed_row(exc: Any) -> dict[str, Any]:
    """A task that raised outside the run itself (a killed Dask worker, a pickling error)."""
    row: dict[str, Any] = {c: None for c in METRIC_COLUMNS if c != "seed"}
    row["arrived"] = False
    row["error"] = _error_row(exc) if isinstance(exc, BaseException) else str(exc)
    return row
