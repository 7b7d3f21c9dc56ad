"""Child processes that die with their parent.

A worker process that outlives the process it works for burns a CPU for nothing (an OMPL run
with a huge budget, a simulation in a sweep). :func:`die_with` ties the calling process's life
to another process's:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills this process when its
  parent (the thread that forked it) exits, however it exits (SIGKILL included);
* a daemon watchdog thread that polls the watched process every ``interval`` seconds (by
  ``/proc/<pid>/stat``: gone, a zombie, or a different process with the same pid) and an
  optional ``stop`` event, and ends this process with ``os._exit`` when either fires. It covers
  a watched process that is not the direct parent (a ``forkserver`` sits between a sweep's
  main process and its pool workers) and systems without ``prctl``.

Examples
--------
>>> import os
>>> is_alive(os.getpid(), start_time(os.getpid()))
True
>>> is_alive(os.getpid(), -1)  # same pid, another process's start time: not ours
False
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = [
    "die_with",
    "is_alive",
    "parent_death_signal_setter",
    "set_parent_death_signal",
    "start_time",
]

_PR_SET_PDEATHSIG = 1


def _prctl() -> Callable[..., int] | None:
    """libc's ``prctl`` (Linux), else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):  # pragma: no cover - no libc / no prctl
        return None


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent exits (Linux only).

    Returns
    -------
    bool
        Whether it was set (False on other systems or without libc).
    """
    prctl = _prctl()
    return prctl is not None and prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0


def parent_death_signal_setter(sig: int = signal.SIGKILL) -> Callable[[], None] | None:
    """A ``preexec_fn`` for :class:`subprocess.Popen` that sets the parent-death signal in the
    child between fork and exec (the signal survives ``exec``), so the child dies with us from
    its first instruction on. libc is loaded here, in the parent; the child only calls
    ``prctl``. None where there is no ``prctl``.
    """
    prctl = _prctl()
    if prctl is None:
        return None
    signum = int(sig)

    def setter() -> None:
        prctl(_PR_SET_PDEATHSIG, signum, 0, 0, 0)

    return setter


def start_time(pid: int) -> int | None:
    """The process's start time in clock ticks since boot (``/proc/<pid>/stat`` field 22), or
    None when it cannot be read (no such process, no ``/proc``)."""
    try:
        with open(f"/proc/{int(pid)}/stat", "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    # The command name (field 2) is in parentheses and may hold spaces: split after it.
    fields = data[data.rfind(b")") + 2 :].split()
    return int(fields[19]) if len(fields) > 19 else None


def is_alive(pid: int, started: int | None = None) -> bool:
    """Whether process ``pid`` runs and is not a zombie; with ``started`` (its
    :func:`start_time`), also that it is the same process (pids are reused)."""
    try:
        with open(f"/proc/{int(pid)}/stat", "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        return False
    except OSError:  # no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    fields = data[data.rfind(b")") + 2 :].split()
    if not fields or fields[0] in (b"Z", b"X"):
        return False
    return started is None or (len(fields) > 19 and int(fields[19]) == started)


def die_with(pid: int | None = None, *, stop: Any = None, interval: float = 0.2) -> None:
    """End this process when process ``pid`` (default: the parent) dies, or ``stop`` is set.

    Sets the parent-death signal (the direct parent; see the module docstring), then starts a
    daemon watchdog thread on ``pid`` and ``stop``. When ``pid`` is already gone it ends this
    process at once.

    Parameters
    ----------
    pid : int, optional
        The process to live and die with (default ``os.getppid()``).
    stop : object with ``is_set()``, optional
        E.g. a ``multiprocessing`` Event: set it to end the process (a pool shut down at once).
    interval : float
        Seconds between checks.
    """
    watched = os.getppid() if pid is None else int(pid)
    set_parent_death_signal()
    started = start_time(watched)
    if not is_alive(watched, started):
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(interval)
            if not is_alive(watched, started) or (stop is not None and stop.is_set()):
                os._exit(1)

    threading.Thread(target=watch, name="leadfollow-die-with", daemon=True).start()
