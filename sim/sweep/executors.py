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
    worker processes.

Examples
--------
>>> default_workers() >= 1
True
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from leadfollow.planner.benchmark.lifetime import die_with
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.sweep.tasks import warm

__all__ = [
    "DASK_HINT",
    "DaskBackend",
    "LocalBackend",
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


def _init_worker(main_pid: int, stop: Any) -> None:
    """Pool worker initialiser: die with the sweep's main process, or when ``stop`` is set."""
    die_with(main_pid, stop=stop)


class LocalBackend:
    """A process pool (forkserver or spawn) whose workers die with this process (see the
    module docstring)."""

    def __init__(self, workers: int) -> None:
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
            initargs=(os.getpid(), self.stop),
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


class DaskBackend:
    """A Dask distributed client: a running scheduler, or a LocalCluster started here."""

    def __init__(self, address: str, workers: int, timeout: float) -> None:
        try:
            import logging

            from distributed import Client, LocalCluster
        except ImportError:
            raise ScenarioError("--scheduler", address, DASK_HINT) from None
        self.cluster = None
        if address == "local":
            self.cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # the scheduler's HTTP server (metrics, health) on a free port, not 8787: with
                # 8787 taken (another cluster) distributed warns and leaks a socket
                scheduler_kwargs={"dashboard_address": ":0"},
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
        self.client.run(warm)

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self.client.submit(fn, *args, pure=False)

    def drive(
        self,
        items: Iterable[tuple[Any, tuple[Any, ...]]],
        on_done: Callable[[Any, bool, Any], None],
        window: int,
    ) -> None:
        """Like :func:`drive`, with ``distributed.as_completed`` (one event per result)."""
        from distributed import as_completed

        it = iter(items)
        tags: dict[Any, Any] = {}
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


def make_backend(scheduler: str | None, workers: int, timeout: float) -> Any:
    """The backend for ``scheduler``: None -> :class:`LocalBackend`, ``"local"`` or an address
    -> :class:`DaskBackend`.

    Raises
    ------
    ScenarioError
        An address that is not ``"local"`` nor ``host:port``; Dask missing; the scheduler
        unreachable.
    """
    if scheduler is None:
        return LocalBackend(workers)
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
