"""One compilation of each cached numba kernel at a time, across the processes of a test run.

numba caches a compiled kernel beside its source (``cache=True``), but it does not coordinate
processes: when both xdist workers (or a worker and :mod:`_warmup`) need the same kernel on a
cold cache, both compile it (up to ~40 s of CPU each for the step loop). :func:`install` wraps
``Dispatcher.compile`` so that a process takes an exclusive file lock per kernel first; the one
that waited then finds the other's machine code in the cache and loads it (``compile`` looks in
the cache before compiling). Kernels without a cache (``cache=False``, inlined helpers) and
nested compilations of a kernel this thread already holds are not locked. A lock is released
when its holder ends, however it ends; a waiter gives up after :data:`PATIENCE` seconds and
compiles on its own.

Examples
--------
>>> lock_name("/src/kernels.py", "edge_sums") == lock_name("/src/kernels.py", "edge_sums")
True
>>> lock_name("/src/kernels.py", "edge_sums") == lock_name("/other/kernels.py", "edge_sums")
False
"""

from __future__ import annotations

import fcntl
import hashlib
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["LOCK_DIR", "PATIENCE", "install", "lock_name"]

#: Where the lock files live (one empty file per kernel; names hash the source path).
LOCK_DIR = Path(tempfile.gettempdir()) / "leadfollow-numba-compile-locks"
#: Seconds a process waits for another's compilation before compiling on its own.
PATIENCE = 900.0

_held = threading.local()


def lock_name(source: str, qualname: str) -> str:
    """The lock file name of kernel ``qualname`` defined in file ``source``."""
    return hashlib.sha1(f"{source}\0{qualname}".encode()).hexdigest()


def _acquire(fh: Any) -> None:
    deadline = time.monotonic() + PATIENCE
    while True:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if time.monotonic() > deadline:
                return  # compile unlocked: slower, never stuck
            time.sleep(0.05)


def install() -> None:
    """Wrap ``numba``'s ``Dispatcher.compile`` in this process (idempotent)."""
    from numba.core import dispatcher
    from numba.core.caching import NullCache

    cls = dispatcher.Dispatcher
    if getattr(cls.compile, "_leadfollow_locked", False):
        return
    original = cls.compile

    def compile(self: Any, sig: Any) -> Any:
        if isinstance(self._cache, NullCache):
            return original(self, sig)
        code = self.py_func.__code__
        name = lock_name(code.co_filename, f"{self.py_func.__qualname__}:{code.co_firstlineno}")
        held = _held.__dict__.setdefault("names", set())
        if name in held:
            return original(self, sig)
        LOCK_DIR.mkdir(exist_ok=True)
        with open(LOCK_DIR / name, "a") as fh:
            _acquire(fh)
            held.add(name)
            try:
                return original(self, sig)
            finally:
                held.discard(name)

    compile._leadfollow_locked = True  # type: ignore[attr-defined]
    cls.compile = compile  # type: ignore[method-assign]
