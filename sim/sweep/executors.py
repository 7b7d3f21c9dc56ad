"""Where a sweep's tasks run: a local process pool, or Dask (a running scheduler or a
``LocalCluster``), behind one small interface (``warm``, ``drive``, ``close``).

Local pool
    ``concurrent.futures`` with the ``forkserver`` start method where available, else
    ``spawn`` (forking a process that has run OMPL's threads is unsafe); the fork server
    preloads the simulation stack, so each worker starts in milliseconds rather than the ~2 s
    import.
Workers die with the sweep
    Every pool worker watches the sweep's main process and a stop event
    (:func:`leadfollow.planner.benchmark.lifetime.die_with`): when the main process dies
    (SIGKILL, SIGTERM) the workers exit within a fraction of a second, and with them the fork
    server and the resource tracker; on Ctrl-C (or any exception in the driver) ``close(cancel=
    True)`` sets the event, so a busy worker stops at once instead of finishing its run, and
    the sweep exits promptly.
Dask
    ``scheduler="tcp://host:port"`` submits the same tasks to a running scheduler (its workers
    need this package installed); ``"local"`` starts a ``LocalCluster`` of single-threaded
    worker processes. Waits are bounded: without a result for a second the connection is
    checked, and every heartbeat (``distributed.client.heartbeat``, 5 s) the scheduler is
    pinged; a cancelled future, a closed client or no answer within two heartbeats raises
    :class:`SchedulerLost` (not a run result), and nothing more is submitted to a client that
    is not running.

Examples
--------
>>> default_workers() >= 1
True
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import CancelledError
from typing import Any

from leadfollow.planner.benchmark.lifetime import die_with
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.sweep.tasks import warm

__all__ = [
    "DASK_HINT",
    "DaskBackend",
    "LocalBackend",
    "SchedulerLost",
    "default_workers",
    "drive",
    "have_dask",
    "make_backend",
]

#: The one line that says how to install Dask.
DASK_HINT = "dask installed: pip install 'leadfollow[dask]'"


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


def _init_worker(main_pid: int, stop: Any, threads: int = 1) -> None:
    """Pool worker initialiser: die with the sweep's main process, or when ``stop`` is set;
    ``threads`` numba threads (one by default: W workers use W CPUs)."""
    die_with(main_pid, stop=stop)
    import numba

    numba.set_num_threads(threads)


class LocalBackend:
    """A process pool (forkserver or spawn) whose workers die with this process (see the
    module docstring)."""

    def __init__(self, workers: int, threads: int = 1) -> None:
        from concurrent.futures import ProcessPoolExecutor

        methods = multiprocessing.get_all_start_methods()
        self.method = "forkserver" if "forkserver" in methods else "spawn"
        ctx = multiprocessing.get_context(self.method)
        if self.method == "forkserver":
            ctx.set_forkserver_preload(
                [
                    "leadfollow.sim.sweep.executors",
                    "leadfollow.sim.sweep.tasks",
                    "leadfollow.sim.simulate",
                    "leadfollow.consensus.switching",
                    "ompl.geometric",
                ]
            )
        self.workers = workers
        self.slots = workers
        self.stop = ctx.Event()
        self.pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(os.getpid(), self.stop, threads),
        )
        self.name = f"local process pool, {workers} worker{'s' * (workers != 1)} ({self.method})"

    def warm(self) -> None:
        futures = [self.pool.submit(warm) for _ in range(self.workers)]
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
        drive(self, items, on_done, window)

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
        """Shut the pool down; with ``cancel``, drop the queued tasks and end the workers at
        once (a busy worker does not finish its run)."""
        if cancel:
            self.stop.set()
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)


class SchedulerLost(Exception):
    """The connection to the Dask scheduler is gone (a cancelled future, a closed client, a
    scheduler that stopped answering): not a run result. ``why`` says what was seen."""

    def __init__(self, why: str) -> None:
        super().__init__(why)
        self.why = why


def _heartbeat() -> float:
    """Seconds between a Dask client's heartbeats (``distributed.client.heartbeat``, 5 s)."""
    try:
        import dask.config
        from dask.utils import parse_timedelta

        return float(parse_timedelta(dask.config.get("distributed.client.heartbeat")) or 5.0)
    except Exception:  # pragma: no cover - an odd config
        return 5.0


class DaskBackend:
    """A Dask distributed client: a running scheduler, or a LocalCluster started here.

    A lost scheduler is never a run result: :meth:`drive` and :meth:`outcome` raise
    :class:`SchedulerLost` for a cancelled future, a closed client or a scheduler that does not
    answer a ping within two heartbeats; the driver then aborts without journaling the runs in
    flight. Nothing is submitted once the client is not running.
    """

    def __init__(self, address: str, workers: int, timeout: float) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ScenarioError("--scheduler", address, DASK_HINT) from None
        self.cluster = None
        self.timeout = timeout
        #: Seconds between pings of the scheduler while no result comes in.
        self.heartbeat = _heartbeat()
        #: Wait this long for any result before checking the connection.
        self.tick = min(1.0, self.heartbeat)
        #: A scheduler that does not answer a ping within this is lost.
        self.ping_timeout = max(2 * self.heartbeat, timeout)
        if address == "local":
            self.cluster = _local_cluster(workers)
            self.client = Client(self.cluster, timeout=timeout)
            self.address = str(self.cluster.scheduler_address)
            self.name = f"Dask LocalCluster, {workers} worker process{'es' * (workers != 1)}"
        else:
            self.client = _connect(Client, address, timeout)
            self.address = address
            self.name = f"Dask scheduler {address}"
        threads = sum(self.client.nthreads().values())
        self.workers = len(self.client.nthreads())
        self.slots = max(1, threads)
        if address != "local":
            self.name += f" ({self.workers} workers, {threads} threads)"

    def warm(self) -> None:
        """Import the stack in every worker (a lost scheduler: :class:`SchedulerLost`; a
        worker that cannot import it: :class:`SimulationError`)."""
        try:
            self.client.run(warm)
        except Exception as exc:
            self.check_alive(ping=True)
            first = (str(exc).strip().splitlines() or [""])[0][:200]
            raise SimulationError(
                f"the Dask workers at {self.address} could not import the simulation stack "
                f"({type(exc).__name__}: {first}); they need this package installed"
            ) from None

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False)

    def check_alive(self, ping: bool = False) -> None:
        """Raise :class:`SchedulerLost` unless the client runs and its stream to the
        scheduler is open (with ``ping``: and the scheduler answers within
        :attr:`ping_timeout`)."""
        client = self.client
        if client.status != "running":
            raise SchedulerLost(f"client {client.status}")
        comm = getattr(client, "scheduler_comm", None)
        if comm is None or comm.comm is None or comm.comm.closed():
            raise SchedulerLost("stream to the scheduler closed")
        if ping:
            try:
                rpc: Any = client.scheduler
                client.sync(rpc.identity, n_workers=0, callback_timeout=self.ping_timeout)
            except Exception as exc:
                raise SchedulerLost(f"ping: {type(exc).__name__}: {exc}") from None

    def _wait_some(self, pending: dict[Any, Any]) -> set[Any]:
        from distributed import wait

        try:
            done, _ = wait(list(pending), timeout=self.tick, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return set()
        except Exception as exc:  # the client's loop gone: a closed client
            raise SchedulerLost(f"wait: {type(exc).__name__}: {exc}") from None
        return set(done)

    def drive(
        self,
        items: Iterable[tuple[Any, tuple[Any, ...]]],
        on_done: Callable[[Any, bool, Any], None],
        window: int,
    ) -> None:
        """Like :func:`drive`, with a bounded wait: every :attr:`tick` seconds without a
        result the connection is checked, every heartbeat the scheduler is pinged."""
        it = iter(items)
        pending: dict[Any, Any] = {}
        exhausted = False
        last = time.monotonic()
        while True:
            while not exhausted and len(pending) < window:
                self.check_alive()  # submit nothing to a closing client
                item = next(it, None)
                if item is None:
                    exhausted = True
                    break
                tag, (fn, *args) = item
                pending[self.submit(fn, *args)] = tag
            if not pending:
                return
            done = self._wait_some(pending)
            if not done:
                ping = time.monotonic() - last >= self.heartbeat
                self.check_alive(ping=ping)
                last = time.monotonic() if ping else last
                continue
            last = time.monotonic()
            for fut in done:
                got = self.outcome(fut)
                if got is not None:  # else recomputed: still pending
                    on_done(pending.pop(fut), *got)

    def outcome(self, future: Any) -> tuple[bool, Any] | None:
        """``(True, result)``, or ``(False, exception)`` for a task that raised; None for a
        result not fetched within :attr:`ping_timeout` from a live scheduler (a worker holding
        it died: Dask recomputes it, the future stays pending). Raises
        :class:`SchedulerLost` for a cancelled or lost future, :class:`SimulationError` for a
        task whose workers kept dying (``KilledWorker``)."""
        from distributed.scheduler import KilledWorker

        status = future.status
        if status not in ("finished", "error"):
            raise SchedulerLost(f"a future {status}")
        try:
            if status == "finished":
                return True, future.result(timeout=self.ping_timeout)
            exc = future.exception(timeout=self.ping_timeout)
        except TimeoutError:
            self.check_alive(ping=True)
            return None
        except Exception as err:  # cancelled meanwhile: the connection is gone
            raise SchedulerLost(f"result: {type(err).__name__}: {err}") from None
        if isinstance(exc, KilledWorker):
            raise SimulationError(
                f"Dask workers kept dying on one run ({exc}); rerun the same command to resume"
            )
        if isinstance(exc, CancelledError | OSError):
            raise SchedulerLost(f"result: {type(exc).__name__}: {exc}")
        return False, exc

    def close(self, cancel: bool = False) -> None:
        """Close the client (and the LocalCluster), each bounded by the connect timeout."""
        with contextlib.suppress(Exception):
            self.client.close(timeout=self.timeout)
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close(timeout=max(self.timeout, 5.0))


def _local_cluster(workers: int) -> Any:
    import logging

    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        # the scheduler's HTTP server (metrics, health) on a free port, not 8787: with
        # 8787 taken (another cluster) distributed warns and leaks a socket
        scheduler_kwargs={"dashboard_address": ":0"},
        silence_logs=logging.ERROR,
    )


def _connect(client_cls: Any, address: str, timeout: float) -> Any:
    """A client of the scheduler at ``address`` with at least one worker, or a ScenarioError."""
    try:
        client = client_cls(address, timeout=timeout)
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
        client.wait_for_workers(1, timeout=timeout)
    except Exception:
        client.close()
        raise ScenarioError(
            "--scheduler", address, f"a scheduler with workers (none within {timeout:g} s)"
        ) from None
    return client


def make_backend(scheduler: str | None, workers: int, timeout: float, threads: int = 1) -> Any:
    """The backend for ``scheduler``: None -> :class:`LocalBackend`, ``"local"`` or an address
    -> :class:`DaskBackend`. ``threads``: each local worker's numba threads.

    Raises
    ------
    ScenarioError
        An address that is not ``"local"`` nor ``host:port``; Dask missing; the scheduler
        unreachable.
    """
    if scheduler is None:
        return LocalBackend(workers, threads)
    if scheduler != "local" and "://" not in scheduler and ":" not in scheduler:
        raise ScenarioError(
            "--scheduler", scheduler, "'local' or a scheduler address such as tcp://host:8786"
        )
    return DaskBackend(scheduler, workers, timeout)


def drive(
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
