"""Sizes checked before anything is allocated: steps, memory, counts, against documented caps
and the memory this machine has available.

A run's cost follows from its inputs alone: ``N = followers.count``, the dimension ``d``, the
order ``nc`` of C(s), ``steps = ceil(sim.duration / sim.dt)`` and ``record_every``.
:func:`estimate_run` turns them into bytes (the recorded time series, the integrator's working
state, the dense gain analysis of the initial graph) without allocating, and :func:`check_run`
refuses with one line (:class:`leadfollow.sim.errors.ScenarioError`) naming the field, what the
run would need and what is available. ``simulate``, ``scenario check``, ``sweep`` (every run,
before dispatch) and ``gain`` call these; a streaming writer can call :func:`estimate_run` with
``record_rows`` to size its buffer.

Caps (documented in docs/scenarios.md and the README):

* :data:`MAX_STEPS` integration steps per run,
* :data:`MAX_FOLLOWERS` followers,
* :data:`MAX_SWEEP_RUNS` runs per sweep (grid x seeds),
* :data:`MAX_ITERATIONS` planner iterations, :data:`MAX_TIME_LIMIT` planner seconds,
* and whatever memory :func:`available_memory` reports (free RAM, the cgroup's limit and the
  address-space limit ``ulimit -v``, whichever is smallest).

Examples
--------
>>> e = estimate_run(n_followers=4, dim=2, order=2, dt=0.01, duration=60.0)
>>> e.steps, e.record_rows
(6000.0, 6002.0)
>>> e.total_bytes < 10 * 2**20
True
>>> check_steps(1e-12, 60.0)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
leadfollow.sim.errors.ScenarioError: sim.dt: got 1e-12; expected at most 100000000 integration...
>>> format_bytes(3 * 2**30)
'3.0 GiB'
"""

from __future__ import annotations

import math
import os
import resource
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from leadfollow.consensus.graph import DENSE_LIMIT
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.history import history_bytes
from leadfollow.sim.limits import (
    MAX_FOLLOWERS,
    MAX_ITERATIONS,
    MAX_STEPS,
    MAX_SWEEP_RUNS,
    MAX_TIME_LIMIT,
)

if TYPE_CHECKING:
    from leadfollow.sim.scenario import Scenario

__all__ = [
    "MAX_FOLLOWERS",
    "MAX_ITERATIONS",
    "MAX_STEPS",
    "MAX_SWEEP_RUNS",
    "MAX_TIME_LIMIT",
    "STREAM_BUFFER_BYTES",
    "RunEstimate",
    "available_memory",
    "check_gain_size",
    "check_memory",
    "check_run",
    "check_steps",
    "check_sweep_size",
    "estimate_run",
    "format_bytes",
    "gain_bytes",
    "run_steps",
]

# The caps live in leadfollow.sim.limits (the scenario validation reads them too).

_F8 = 8  # bytes per float64 / intp

#: Memory a streamed recording holds at once: the recorder's two chunks (one being written in
#: the background) and the step loop's buffer.
STREAM_BUFFER_BYTES = 128 << 20


def format_bytes(n: float) -> str:
    """``n`` bytes in B, KiB, MiB, GiB, TiB or PiB (one decimal above bytes)."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def _cgroup_limit() -> float:
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(path).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            usage = math.inf
            for used in ("/sys/fs/cgroup/memory.current", "/sys/fs/cgroup/memory/memory.usage"):
                try:
                    usage = float(Path(used).read_text().strip())
                    break
                except (OSError, ValueError):
                    continue
            return float(text) - (0.0 if usage == math.inf else usage)
    return math.inf


def _address_space_left() -> float:
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY:
        return math.inf
    try:
        vm_pages = int(Path("/proc/self/statm").read_text().split()[0])
        used = vm_pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        used = 0
    return float(soft - used)


def available_memory() -> int:
    """Bytes this process can still allocate: the smallest of the free RAM
    (``os.sysconf``: available pages), the cgroup's remaining limit and ``ulimit -v``'s
    remaining address space.

    Examples
    --------
    >>> available_memory() > 0
    True
    """
    try:
        free = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not Linux
        free = math.inf
    try:
        text = Path("/proc/meminfo").read_text()
        for line in text.splitlines():
            if line.startswith("MemAvailable:"):
                free = max(free, float(line.split()[1]) * 1024)  # page cache is reclaimable
                break
    except (OSError, ValueError, IndexError):
        pass
    left = min(free, _cgroup_limit(), _address_space_left())
    return int(max(0.0, left)) if math.isfinite(left) else 2**62


def run_steps(dt: float, duration: float) -> float:
    """Integration steps of a run, as :func:`leadfollow.sim.simulate.simulate` counts them
    (a float: ``inf`` for absurd inputs, never an overflow).

    Examples
    --------
    >>> run_steps(0.01, 60.0), run_steps(1e-300, 1e300)
    (6000.0, inf)
    """
    ratio = duration / dt
    if not math.isfinite(ratio) or ratio > 2**62:
        return math.inf
    steps = round(ratio)
    if abs(steps * dt - duration) > 1e-9 * max(1.0, duration):
        steps = math.ceil(ratio)
    return float(steps)


def check_steps(dt: float, duration: float, cap: int = MAX_STEPS) -> int:
    """The number of steps, or a one-line :class:`ScenarioError` above ``cap``; it names
    ``sim.dt`` or ``sim.duration``, whichever is further from the usual 0.01 s / 60 s."""
    steps = run_steps(dt, duration)
    if steps <= cap:
        return int(steps)
    field, value = ("sim.dt", dt) if 0.01 / dt >= duration / 60.0 else ("sim.duration", duration)
    need = "inf" if steps == math.inf else f"{steps:.3g}"
    raise ScenarioError(
        field,
        value,
        f"at most {cap} integration steps per run (sim.duration / sim.dt = {need} steps; "
        "the documented cap MAX_STEPS)",
    )


def gain_bytes(n_followers: int, order: int, *, dense: bool | None = None) -> int:
    """Peak bytes of the gain analysis of one graph on ``n_followers``.

    Dense (up to :data:`~leadfollow.consensus.graph.DENSE_LIMIT` followers, or ``dense=True``
    for an edge list, which is read into a dense adjacency): the ``(N+1)^2`` adjacency,
    Laplacian and distance matrices and the ``N(nc+1)``-square closed-loop matrix with its
    eigenvalue workspace. Sparse above that (a scenario's graph): a generous 512 stored
    entries a node for the neighbour pairs, the sparse H and the Lanczos workspace; the poles
    are computed mode by mode.

    Examples
    --------
    >>> gain_bytes(4, 2)
    4656
    >>> gain_bytes(10_000, 2) < 50e6 < gain_bytes(10_000, 2, dense=True)
    True
    """
    nodes = n_followers + 1
    if dense is None:
        dense = n_followers <= DENSE_LIMIT
    if not dense:
        return _F8 * 512 * nodes
    m = n_followers * (order + 1)
    return _F8 * (6 * nodes * nodes + 3 * m * m)


@dataclass(frozen=True)
class RunEstimate:
    """What a run will allocate, from its inputs alone.

    Attributes
    ----------
    steps : float
        Integration steps (``inf`` for absurd inputs).
    record_rows : float
        Rows of the recorded time series (t = 0, every ``record_every``-th step, the end).
    n_followers, dim, order : int
    record_bytes : float
        The recorded series, twice (the recorder and the result's copies).
    working_bytes : float
        Integrator stages, neighbour candidates, per-step temporaries.
    gain_bytes : float
        The gain analysis of the initial graph (:func:`gain_bytes`).
    history_bytes : float
        The delay's history buffer (``control.delay > 0``,
        :func:`leadfollow.sim.history.history_bytes`), part of the working state.
    """

    steps: float
    record_rows: float
    n_followers: int
    dim: int
    order: int
    record_bytes: float
    working_bytes: float
    gain_bytes: float
    history_bytes: float = 0.0
    headings: int = 0  #: 1: the unicycles' headings, one number per follower in a row

    @property
    def total_bytes(self) -> float:
        """Peak estimate: recorded series, working state (with the delay's history) and the
        gain analysis."""
        return self.record_bytes + max(self.working_bytes + self.history_bytes, self.gain_bytes)

    @property
    def row_bytes(self) -> int:
        """Bytes of one recorded row (for a streaming writer's buffer)."""
        n, d, nc = self.n_followers, self.dim, self.order
        return _F8 * ((n + 1) * d + n * d * nc + n * self.headings + 6)


def estimate_run(
    *,
    n_followers: int,
    dim: int,
    order: int,
    dt: float,
    duration: float,
    record_every: int = 1,
    record_rows: float | None = None,
    delay: float = 0.0,
    leader_blocks: int = 0,
    relay_period: int = 0,
    headings: int = 0,
) -> RunEstimate:
    """Bytes a run will need, computed from its sizes (nothing is allocated).

    Parameters
    ----------
    n_followers, dim, order : int
        ``followers.count``, the dimension, the order of C(s) (states per axis).
    dt, duration : float
    record_every : int
        Recording stride (``--record-every``).
    record_rows : float, optional
        Rows held in memory at once instead (a streaming writer's buffer).
    delay : float
        ``control.delay``: its history buffer is counted (``history_bytes``).
    leader_blocks, relay_period, headings : int
        The leader-information blocks (1 for the observer and the relay) in the state and
        the history, the relay's period in steps (its ring of delayed packets; 0: no relay),
        and 1 for unicycles (a heading per follower in the state and in every row).

    Examples
    --------
    >>> e = estimate_run(n_followers=10**9, dim=2, order=2, dt=0.01, duration=60.0)
    >>> format_bytes(e.total_bytes)  # doctest: +ELLIPSIS
    '...'
    >>> e.total_bytes > 2**40
    True
    """
    steps = run_steps(dt, duration)
    rows = record_rows if record_rows is not None else (steps // record_every + 2)
    n, d, nc = n_followers, dim, order
    row = _F8 * ((n + 1) * d + n * d * nc + n * headings + 6)
    state = _F8 * ((n + 1) * d + n * d * (nc + leader_blocks) + n * headings)
    working = 12 * state + _F8 * n * (4 + 3 * d) + 40 * _F8 * n  # RK4 stages, temporaries, pairs
    return RunEstimate(
        steps=steps,
        record_rows=float(rows),
        n_followers=n,
        dim=d,
        order=nc,
        record_bytes=2.0 * rows * row,
        working_bytes=float(working),
        gain_bytes=float(gain_bytes(n, nc)),
        history_bytes=history_bytes(
            delay, dt, steps, n, d, leader_blocks=leader_blocks, relay_period=relay_period
        ),
        headings=headings,
    )


def check_memory(field: str, value: object, need: float, what: str) -> None:
    """Raise a one-line :class:`ScenarioError` when ``need`` bytes exceed
    :func:`available_memory`."""
    have = available_memory()
    if need > have:
        raise ScenarioError(
            field,
            value,
            f"a size that fits in memory: {what} needs {format_bytes(need)}, "
            f"{format_bytes(have)} available",
        )


def check_gain_size(
    n_followers: int, order: int, field: str = "followers", *, dense: bool | None = None
) -> None:
    """Refuse a gain analysis (graph on ``n_followers``) that does not fit in memory.

    Examples
    --------
    >>> check_gain_size(10**6, 2, dense=True)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: followers: got 1000000; expected a size that fits in...
    """
    if n_followers > MAX_FOLLOWERS:
        raise ScenarioError(
            field, n_followers, f"at most {MAX_FOLLOWERS} followers (MAX_FOLLOWERS)"
        )
    check_memory(
        field,
        n_followers,
        gain_bytes(n_followers, order, dense=dense),
        f"the gain analysis of a graph on {n_followers} followers",
    )


def check_run(
    scenario: Scenario,
    record_every: int = 1,
    *,
    stream_dir: str | os.PathLike[str] | None = None,
) -> RunEstimate:
    """Refuse, before anything is allocated, a run whose steps exceed :data:`MAX_STEPS` or
    whose memory exceeds :func:`available_memory`; return the estimate.

    The field named is the one to change: ``sim.dt``/``sim.duration`` for the step count,
    ``followers.count`` when the per-agent arrays or the gain analysis do not fit, and
    ``record_every`` when only the recorded series does not. With ``stream_dir`` (the
    per-agent series stream to ``.npy`` files there, :mod:`leadfollow.sim.recording`) only
    their write buffers are in memory, and the files must fit in the free space of that
    file system instead.
    """
    sim = scenario.sim
    n = scenario.followers.count
    if n > MAX_FOLLOWERS:
        raise ScenarioError(
            "followers.count", n, f"at most {MAX_FOLLOWERS} followers (MAX_FOLLOWERS)"
        )
    check_steps(sim.dt, sim.duration)
    order = max(len(scenario.control.den) - 1, 0)  # states of C(s) per axis
    mode = scenario.control.leader_info
    est = estimate_run(
        n_followers=n,
        dim=scenario.dim,
        order=order,
        dt=sim.dt,
        duration=sim.duration,
        record_every=record_every,
        delay=scenario.control.delay,
        leader_blocks=0 if mode == "direct" else 1,
        relay_period=scenario.control.relay_period if mode == "relay" else 0,
        headings=scenario.followers.nh,
    )
    have = available_memory()
    _check_history(est, scenario, have)
    fixed = max(est.working_bytes + est.history_bytes, est.gain_bytes)
    need, buffers = fixed, ""
    if stream_dir is not None:  # the recording's write buffers and its scalars are in memory
        need += min(STREAM_BUFFER_BYTES, est.record_bytes) + _F8 * 8 * est.record_rows
        buffers = " and the recording buffers"
    if need > have:
        what = "the gain analysis" if est.gain_bytes >= est.working_bytes else "the state"
        raise ScenarioError(
            "followers.count",
            n,
            f"a size that fits in memory: {what} of {n} followers{buffers} needs "
            f"{format_bytes(need)}, {format_bytes(have)} available",
        )
    if stream_dir is not None:
        return _check_disk(est, n, record_every, Path(stream_dir))
    if est.total_bytes > have:
        fits = max(1, have - fixed) / (2.0 * est.row_bytes)
        stride = math.ceil(est.steps / max(fits - 2, 1)) if math.isfinite(est.steps) else math.inf
        raise ScenarioError(
            "record_every",
            record_every,
            f"a size that fits in memory: {est.steps:.0f} steps of {n} followers recorded "
            f"every {record_every} need {format_bytes(est.total_bytes)}, "
            f"{format_bytes(have)} available (try --record-every {stride:.0f})",
        )
    return est


def _check_history(est: RunEstimate, scenario: Scenario, have: float) -> None:
    """Refuse a delay whose history buffer is what does not fit (named ``control.delay``)."""
    if not est.history_bytes:
        return
    rest = max(est.working_bytes, est.gain_bytes)
    if rest <= have < est.working_bytes + est.history_bytes:
        tau, dt = scenario.control.delay, scenario.sim.dt
        raise ScenarioError(
            "control.delay",
            tau,
            f"a delay whose history fits in memory: tau / dt = {tau / dt:.4g} steps of the "
            f"positions and velocities of {est.n_followers} followers and the leader need "
            f"{format_bytes(est.history_bytes)}, {format_bytes(max(have - rest, 0.0))} "
            "available (a shorter control.delay or a larger sim.dt)",
        )


def _check_disk(est: RunEstimate, n: int, record_every: int, where: Path) -> RunEstimate:
    disk = est.record_rows * est.row_bytes
    try:
        free = float(shutil.disk_usage(where).free)
    except OSError:  # the directory's own errors are reported where it is written
        return est
    if disk > free:
        stride = math.ceil(record_every * disk / max(free, 1.0))
        raise ScenarioError(
            "record_every",
            record_every,
            f"a recording that fits on disk: {est.steps:.0f} steps of {n} followers recorded "
            f"every {record_every} are {format_bytes(disk)}, {format_bytes(free)} free in "
            f"{where} (try --record-every {stride})",
        )
    return est


def check_sweep_size(n_grid: float, n_seeds: float, cap: int = MAX_SWEEP_RUNS) -> None:
    """Refuse a sweep of more than ``cap`` runs (grid combinations x seeds) before any is built.

    Examples
    --------
    >>> check_sweep_size(10, 10**9)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: --seeds: got 1000000000; expected at most 1000000 runs...
    """
    total = n_grid * n_seeds
    if total > cap:
        field, value = ("--seeds", n_seeds) if n_seeds >= n_grid else ("--set", n_grid)
        raise ScenarioError(
            field,
            int(value),
            f"at most {cap} runs per sweep (MAX_SWEEP_RUNS); this sweep has "
            f"{int(n_grid)} combinations x {int(n_seeds)} seeds = {total:.3g} runs",
        )
