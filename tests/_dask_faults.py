"""Fault injection for sweeps on a real Dask cluster (tests/test_sweep_faults.py and
benchmarks/sweep_faults.py).

A :class:`Cluster` is a ``distributed.LocalCluster`` of single-threaded worker processes hosted
by a child process of its own session (so the scheduler can be closed, or the whole cluster
SIGKILLed, without touching the test process). A sweep is the ``leadfollow sweep ... --json``
command in another child session. Each scenario function injects one fault and returns an
:class:`Outcome`: ``ok`` when every promise of issue 22 held, else the first broken one in
``what``.

Examples
--------
>>> SWEEP_ARGS[:3]
['paper', '--set', 'control.k=1,1.5']
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "FAULTS",
    "SWEEP_ARGS",
    "Cluster",
    "Outcome",
    "cleanup",
    "client_kill",
    "local_rows",
    "none_journal",
    "scheduler_close",
    "scheduler_kill",
    "worker_kill",
]

#: The sweep every scenario runs: 2 values of k x 4 seeds of the paper scenario, 10 s each
#: (~0.2 s of work per run on an idle core), one shared path (1500 RRT* iterations).
SEEDS = 4
SWEEP_ARGS = ["paper", "--set", "control.k=1,1.5", "--set", "sim.duration=10"]
SWEEP_ARGS += ["--set", "planner.iterations=1500"]
SWEEP_ARGS += ["--seeds", str(SEEDS), "--no-figure", "--json"]
N_RUNS = 2 * SEEDS
#: Seconds any one step (a cluster start, a sweep, an exit after a fault) may take: far
#: beyond the ~10-40 s a step takes on a loaded 2-core machine, so only a hang reaches it.
BOUND = 180.0

_HOST = r"""
import asyncio, json, logging, sys
from distributed import LocalCluster

async def main(n):
    async with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                            asynchronous=True, dashboard_address=None,
                            scheduler_kwargs={"dashboard_address": ":0"},
                            silence_logs=logging.CRITICAL) as cluster:
        print(cluster.scheduler_address, flush=True)
        loop = asyncio.get_running_loop()
        while True:
            line = await loop.run_in_executor(None, sys.stdin.readline)
            if not line:
                break
            if line.strip() == "pids":
                pids = [w.process.pid for w in cluster.workers.values() if w.process]
                print(json.dumps(pids), flush=True)
            elif line.strip() == "close":
                await cluster.scheduler.close()
                print("closed", flush=True)

asyncio.run(main(int(sys.argv[1])))
"""


#: Process groups (sessions) started here: :func:`cleanup` ends those still alive.
_STARTED: list[int] = []


def cleanup() -> None:
    """SIGKILL every session this module started (after a test, or an interrupted loop)."""
    while _STARTED:
        with _suppress():
            os.killpg(_STARTED.pop(), signal.SIGKILL)


def _env() -> dict[str, str]:
    return dict(os.environ, MPLBACKEND="Agg", PYTHONWARNINGS="ignore")


def _readline(proc: subprocess.Popen, bound: float) -> str:
    """One line of ``proc``'s stdout within ``bound`` seconds ("" when none)."""
    import selectors

    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)  # type: ignore[arg-type]
    try:
        if not sel.select(bound):
            return ""
        return proc.stdout.readline().strip()  # type: ignore[union-attr]
    finally:
        sel.close()


class Cluster:
    """A LocalCluster of ``workers`` process workers in a child session (see module docstring)."""

    def __init__(self, workers: int = 2) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _HOST, str(workers)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=_env(),
            start_new_session=True,
        )
        _STARTED.append(self.proc.pid)
        self.address = _readline(self.proc, BOUND)
        if not self.address.startswith("tcp://"):
            self.kill()
            raise RuntimeError(f"the cluster did not start within {BOUND:g} s")

    def _ask(self, command: str) -> str:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return _readline(self.proc, BOUND)

    def worker_pids(self) -> list[int]:
        return list(json.loads(self._ask("pids") or "[]"))

    def close_scheduler(self) -> None:
        """``Scheduler.close()`` inside the host (the workers stay, without a scheduler)."""
        self._ask("close")

    def kill(self) -> None:
        """SIGKILL the host's whole session: scheduler, nannies and workers."""
        with _suppress():
            os.killpg(self.proc.pid, signal.SIGKILL)
        with _suppress():
            self.proc.wait(BOUND)
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe is not None:
                with _suppress():
                    pipe.close()

    def __enter__(self) -> Cluster:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.kill()


class _suppress:
    def __enter__(self) -> None:
        return None

    def __exit__(self, typ: Any, exc: Any, tb: Any) -> bool:
        return typ is not None and issubclass(typ, OSError | subprocess.TimeoutExpired)


@dataclass
class Outcome:
    """What a scenario saw: ``ok``, or the first promise that broke (``what``)."""

    ok: bool
    what: str = "ok"
    details: dict[str, Any] = field(default_factory=dict)


class _Broken(Exception):
    pass


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise _Broken(what)


@dataclass
class Result:
    """A finished sweep command: exit code, stdout, stderr."""

    code: int | None
    out: str
    err: str


def start_sweep(out: Path, address: str | None) -> subprocess.Popen:
    """``leadfollow sweep`` on ``address`` (None: the local pool, 2 workers) into ``out``."""
    where = ["--scheduler", address] if address else ["--workers", "2"]
    argv = [sys.executable, "-m", "leadfollow.sim.cli", "sweep", *SWEEP_ARGS]
    proc = subprocess.Popen(
        [*argv, "--out", str(out), *where],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        start_new_session=True,
    )
    _STARTED.append(proc.pid)
    return proc


def finish(proc: subprocess.Popen, bound: float = BOUND) -> Result:
    """Wait for the sweep at most ``bound`` s; a sweep still running is killed (code None)."""
    try:
        out, err = proc.communicate(timeout=bound)
        return Result(proc.returncode, out, err)
    except subprocess.TimeoutExpired:
        with _suppress():
            os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        return Result(None, out, err)


def run_sweep_cmd(out: Path, address: str | None) -> Result:
    return finish(start_sweep(out, address))


def journal_lines(out: Path) -> list[dict[str, Any]]:
    path = out / "runs.jsonl"
    if not path.exists():
        return []
    rows = []
    for line in path.read_text("utf-8").splitlines():
        with _suppress_json():
            rows.append(json.loads(line))
    return rows


class _suppress_json:
    def __enter__(self) -> None:
        return None

    def __exit__(self, typ: Any, exc: Any, tb: Any) -> bool:
        return typ is not None and issubclass(typ, json.JSONDecodeError)


def wait_rows(proc: subprocess.Popen, out: Path, n: int) -> bool:
    """Wait until the journal holds ``n`` rows; False when the sweep ended first."""
    deadline = time.monotonic() + BOUND
    while time.monotonic() < deadline:
        if len(journal_lines(out)) >= n:
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.02)
    return False


def table(out: Path) -> list[dict[str, Any]]:
    """The journal's rows without ``wall_seconds``, sorted by run id."""
    rows = [{k: v for k, v in r.items() if k != "wall_seconds"} for r in journal_lines(out)]
    return sorted(rows, key=lambda r: r["run_id"])


def local_rows(out: Path) -> list[dict[str, Any]]:
    """The reference: the same sweep on the local pool."""
    res = run_sweep_cmd(out, None)
    if res.code != 0:
        raise RuntimeError(f"the local reference sweep failed: {res.err.strip()}")
    return table(out)


def _complete(out: Path, reference: list[dict[str, Any]], what: str) -> None:
    lines = journal_lines(out)
    ids = [r["run_id"] for r in lines]
    _check(len(ids) == len(set(ids)), f"{what}: a run journaled twice")
    _check(len(ids) == N_RUNS, f"{what}: {len(ids)} of {N_RUNS} runs journaled")
    _check(table(out) == reference, f"{what}: the table differs from a local sweep's")


def _json_only(res: Result, what: str) -> dict[str, Any]:
    """stdout is one JSON object, stderr at most one line."""
    try:
        data = json.loads(res.out)
    except json.JSONDecodeError:
        raise _Broken(f"{what}: stdout is not one JSON object: {res.out[:200]!r}") from None
    _check(isinstance(data, dict), f"{what}: stdout is not a JSON object")
    lines = [ln for ln in res.err.splitlines() if ln.strip()]
    _check(len(lines) <= 1, f"{what}: {len(lines)} lines on stderr: {res.err[:300]!r}")
    return data


def _hung(out: Path) -> str:
    """What a hung sweep had done: its rows and the last line of its Dask log."""
    log = out / "sweep.log"
    lines = log.read_text("utf-8", "replace").splitlines() if log.exists() else []
    last = next((ln for ln in reversed(lines) if ln.strip()), "")
    return f"hung (killed after {BOUND:g} s; {len(journal_lines(out))} rows; log: {last[:160]!r})"


def _finished_ok(res: Result, out: Path, reference: list[dict[str, Any]], what: str) -> None:
    _check(res.code is not None, f"{what}: {_hung(out)}")
    _check(res.code == 0, f"{what}: exit {res.code}: {res.err.strip()[:300]}")
    data = _json_only(res, what)
    _check("error" not in data and data.get("rows") == N_RUNS, f"{what}: {res.out[:200]!r}")
    _check(not res.err.strip(), f"{what}: stderr not empty: {res.err[:300]!r}")
    _complete(out, reference, what)


def _scenario(fn: Any) -> Any:
    def wrapped(*args: Any, **kw: Any) -> Outcome:
        try:
            details = fn(*args, **kw) or {}
        except _Broken as exc:
            return Outcome(False, str(exc))
        return Outcome(True, "ok", details)

    wrapped.__name__ = fn.__name__
    wrapped.__doc__ = fn.__doc__
    return wrapped


@_scenario
def worker_kill(tmp: Path, reference: list[dict[str, Any]], after: int = 2) -> dict[str, Any]:
    """SIGKILL one worker process after ``after`` rows: the sweep still records every run
    exactly once, equal to a local sweep, quietly."""
    out = tmp / "worker-kill"
    with Cluster() as cluster:
        proc = start_sweep(out, cluster.address)
        if wait_rows(proc, out, after):
            os.kill(cluster.worker_pids()[0], signal.SIGKILL)
        _finished_ok(finish(proc), out, reference, "worker killed")
    return {}


def _lost(tmp: Path, reference: list[dict[str, Any]], after: int, kill: bool) -> dict[str, Any]:
    how = "scheduler killed" if kill else "scheduler closed"
    out = tmp / ("scheduler-kill" if kill else "scheduler-close")
    with Cluster() as cluster:
        proc = start_sweep(out, cluster.address)
        before_end = wait_rows(proc, out, after)
        if kill:
            cluster.kill()
        else:
            cluster.close_scheduler()
        res = finish(proc)
    seen = len(journal_lines(out))
    _check(res.code is not None, f"{how}: {_hung(out)}")
    if res.code == 0:  # the sweep was done before the fault hit
        _check(not before_end or seen == N_RUNS, f"{how}: exit 0 with {seen} rows")
        _finished_ok(res, out, reference, f"{how} (after the end)")
    elif res.code == 2 and not journal_lines(out):  # gone before the client connected
        _check("a reachable Dask scheduler" in res.err, f"{how}: exit 2: {res.err[:300]!r}")
        _json_only(res, how)
    else:
        _check(res.code == 1, f"{how}: exit {res.code}: {res.err.strip()[:300]}")
        data = _json_only(res, how)
        err = data.get("error") or {}
        _check(err.get("kind") == "run", f"{how}: error object {data!r}")
        msg = str(err.get("message", ""))
        _check(f"went away after {seen} of {N_RUNS} runs" in msg, f"{how}: message {msg!r}")
        _check("rerun the same command to resume" in msg, f"{how}: message {msg!r}")
        lines = journal_lines(out)
        _check(all(r.get("error") is None for r in lines), f"{how}: a fake failed row")
        ids = [r["run_id"] for r in lines]
        _check(len(ids) == len(set(ids)), f"{how}: a run journaled twice")
    with Cluster() as cluster:
        again = run_sweep_cmd(out, cluster.address)
    _finished_ok(again, out, reference, f"{how}, rerun")
    return {"rows_before": seen, "aborted": res.code == 1, "exit": res.code}


@_scenario
def scheduler_close(tmp: Path, reference: list[dict[str, Any]], after: int = 2) -> dict[str, Any]:
    """Close the scheduler after ``after`` rows: exit 1 with one line (the error object on
    stdout), no fake rows; the rerun on a new cluster completes every run exactly once."""
    return _lost(tmp, reference, after, kill=False)


@_scenario
def scheduler_kill(tmp: Path, reference: list[dict[str, Any]], after: int = 2) -> dict[str, Any]:
    """SIGKILL the whole cluster after ``after`` rows: as :func:`scheduler_close`."""
    return _lost(tmp, reference, after, kill=True)


def _session_alive(sid: int) -> list[int]:
    """Pids of the processes of session ``sid`` still alive (Linux /proc)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with _suppress():
                if os.getsid(int(d.name)) == sid:
                    pids.append(int(d.name))
    return pids


@_scenario
def client_kill(tmp: Path, reference: list[dict[str, Any]], after: int = 2) -> dict[str, Any]:
    """SIGKILL the sweep client after ``after`` rows: no process of its session survives; the
    rerun completes every run exactly once."""
    out = tmp / "client-kill"
    with Cluster() as cluster:
        proc = start_sweep(out, cluster.address)
        wait_rows(proc, out, after)
        with _suppress():
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        time.sleep(0.5)
        orphans = _session_alive(proc.pid)
        _check(not orphans, f"client killed: processes left {orphans}")
        seen = len(journal_lines(out))
        again = run_sweep_cmd(out, cluster.address)
    _finished_ok(again, out, reference, "client killed, rerun")
    return {"rows_before": seen}


#: How the older version journaled a run in flight when the scheduler went away.
OLD_LOST_ROW = {
    "arrived": False,
    "arrival_time": None,
    "min_agent_distance": None,
    "min_obstacle_clearance": None,
    "collisions": None,
    "k_over_k_star": None,
    "wall_seconds": None,
    "error": "None",
}


@_scenario
def none_journal(
    tmp: Path, reference: list[dict[str, Any]], reference_dir: Path, every: int = 3
) -> dict[str, Any]:
    """A journal written by the older version, with ``error: "None"`` rows: the rerun (local
    pool) reruns exactly those, drops them from the journal and ends equal to a local sweep."""
    import shutil

    out = tmp / "none-journal"
    shutil.copytree(reference_dir, out)
    lines = journal_lines(out)
    for i, rec in enumerate(lines):
        if i % every == 0:
            rec.update(OLD_LOST_ROW)
    (out / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    (out / "runs.parquet").unlink(missing_ok=True)
    (out / "runs.csv").unlink(missing_ok=True)
    n_fake = sum(1 for i in range(len(lines)) if i % every == 0)
    res = run_sweep_cmd(out, None)
    _finished_ok(res, out, reference, "journal with None rows, rerun")
    data = json.loads(res.out)
    _check(data["ran"] == n_fake, f"None rows: {data['ran']} reruns for {n_fake} fake rows")
    return {"fake_rows": n_fake}


#: The four faults of issue 22 (plus the kill of the whole cluster), by name.
FAULTS = {
    "worker_kill": worker_kill,
    "scheduler_close": scheduler_close,
    "scheduler_kill": scheduler_kill,
    "client_kill": client_kill,
}
