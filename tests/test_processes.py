"""Children die with their parent: after SIGKILL, SIGTERM or SIGINT of the main process of
``leadfollow bench`` or ``leadfollow sweep`` (the main pid only, not its process group) while
a worker is busy, no child or descendant is alive within a few seconds, and SIGINT exits 130
promptly.

Each case starts the real command in its own session, waits until a worker has spent CPU time
in its run, signals the main pid and watches the descendants it had (by pid and start time, so
a reused pid is not mistaken for a survivor; a zombie counts as dead)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from _foreground import FOREGROUND

LEADFOLLOW = str(Path(sys.executable).with_name("leadfollow"))
#: Seconds the descendants get to die after the main process is signalled (they take 0.1 s
#: for bench and about 2 s for sweep on an idle machine; up to 4.3 s were seen at load 11 on
#: two cores).
GRACE = 10.0


def _command(kind: str, out: Path) -> list[str]:
    if kind == "bench":  # one 60 s run: the worker is busy for the whole test
        args = ["--planners", "rrtstar", "--runs", "1", "--time-limit", "60"]
        return [LEADFOLLOW, "bench", "paper", *args, "--out", str(out)]
    # one long simulation; a small planning budget gets the worker to it sooner
    sets = ["--set", "sim.duration=300", "--set", "planner.iterations=1000"]
    args = [*sets, "--seeds", "2", "--workers", "1", "--no-figure"]
    return [LEADFOLLOW, "sweep", "paper", *args, "--out", str(out)]


def _is_worker(kind: str, proc: psutil.Process, main: psutil.Process) -> bool:
    if kind == "bench":
        return "leadfollow.planner.benchmark.worker" in " ".join(proc.cmdline())
    return proc.ppid() != main.pid  # a pool worker: a child of the fork server


def _busy_descendants(main: psutil.Process, kind: str, timeout: float = 60.0):
    """Wait until a worker has used 0.5 s of CPU on its task; return every descendant."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert main.is_running(), "the command ended before it was signalled"
        kids = main.children(recursive=True)
        for kid in kids:
            try:
                if _is_worker(kind, kid, main) and kid.cpu_times().user >= 0.5:
                    return kids
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.1)
    pytest.fail(f"no busy {kind} worker within {timeout:g} s")


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    alive = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                alive.append(p)
        except psutil.NoSuchProcess:
            pass
    return alive


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT], ids=str)
@pytest.mark.parametrize("kind", ["bench", "sweep"])
def test_children_die_with_the_main_process(kind, sig, tmp_path):
    proc = subprocess.Popen(
        _command(kind, tmp_path / "out"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, MPLBACKEND="Agg"),
        start_new_session=True,
        **FOREGROUND,  # SIGINT at its default even when the suite runs as a background job
    )
    main = psutil.Process(proc.pid)
    kids: list[psutil.Process] = []
    try:
        kids = _busy_descendants(main, kind)
        assert kids
        t0 = time.monotonic()
        os.kill(proc.pid, sig)  # the main pid only, not its group
        if sig == signal.SIGINT:
            _, err = proc.communicate(timeout=GRACE)
            assert proc.returncode == 130, err
            assert "interrupted" in err and "Traceback" not in err, err
        else:
            proc.wait(timeout=GRACE)
        while _alive(kids) and time.monotonic() - t0 < GRACE:
            time.sleep(0.05)
        survivors = [(p.pid, " ".join(p.cmdline())[:80]) for p in _alive(kids)]
        assert not survivors, f"alive {GRACE:g} s after {sig!s}: {survivors}"
    finally:
        for p in [main, *kids]:  # never leave a process behind, whatever failed
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        proc.wait()
        if proc.stderr is not None:
            proc.stderr.close()


# ----------------------------------------------------------------------------- the helpers


def test_is_alive_sees_zombies_and_reused_pids():
    from leadfollow.planner.benchmark.lifetime import is_alive, start_time

    me = os.getpid()
    assert is_alive(me) and is_alive(me, start_time(me))
    assert not is_alive(me, (start_time(me) or 0) + 1)  # same pid, another start: not ours
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    deadline = time.monotonic() + 30
    while psutil.Process(child.pid).status() != psutil.STATUS_ZOMBIE:  # exited, not reaped
        assert time.monotonic() < deadline
        time.sleep(0.02)
    assert not is_alive(child.pid)
    child.wait()
    assert not is_alive(child.pid)


def test_die_with_a_process_that_is_already_gone():
    """A child told to live with a pid that no longer runs exits at once."""
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    code = (
        "import time\n"
        "from leadfollow.planner.benchmark.lifetime import die_with\n"
        f"die_with({gone.pid})\n"
        "time.sleep(30)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], timeout=60, check=False)
    assert proc.returncode == 1
