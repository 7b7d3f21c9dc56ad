"""The numba decorators of the consensus package's compiled kernels, defined once.

numba caches a compiled function beside its source file (``__pycache__``) when it can write
there, or in ``NUMBA_CACHE_DIR``. Every kernel module of this package (``kernels``, ``cbf``,
``unicycle``) sits in the same folder, so one probe decides for all of them: :data:`CACHE` is
True when caching works, and otherwise a ``RuntimeWarning`` says the kernels are compiled in
every process.

Examples
--------
>>> from leadfollow.consensus.jit import CACHE, inline, jit
>>> isinstance(CACHE, bool), callable(jit), callable(inline)
(True, True, True)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

from leadfollow.numba_cache import cache_works

__all__ = ["CACHE", "check_threads", "inline", "jit", "kernel", "set_threads", "threaded"]


def _cache_probe() -> None:  # a function of this folder: can numba cache beside it?
    pass


CACHE = cache_works(_cache_probe, "leadfollow.consensus")


def jit(fn: Callable[..., Any]) -> Any:
    """``njit(cache=True)`` (uncached when caching is impossible), single-threaded, no GIL."""
    return numba.njit(cache=CACHE, nogil=True)(fn)


def inline(fn: Callable[..., Any]) -> Any:
    """A helper inlined into its compiled callers (no per-call array passing; not cached)."""
    return numba.njit(inline="always", cache=False, nogil=True)(fn)


def kernel(fn: Callable[..., Any]) -> Any:
    """``njit(cache=True)`` compiled without numba's reference counting (its ``_nrt=False``
    flag), for an allocation-free routine of a hot loop: every array an inlined helper binds
    costs an atomic increment and decrement per call under reference counting, which in the
    per-agent QP cost more than its arithmetic (4x on a small QP). Such a routine allocates
    nothing (numba refuses to compile an allocation in it); its callers own the arrays it
    reads and writes, so nothing needs counting. Its own helpers (:func:`inline`) are inlined
    into it, uncounted too."""
    options: dict[str, Any] = {"cache": CACHE, "nogil": True, "_nrt": False}  # private flag
    return numba.njit(**options)(fn)


def threaded(fn: Callable[..., Any]) -> Any:
    """``njit(cache=True, parallel=True)``: a per-follower pass whose ``prange`` loop numba
    splits over its threads (``numba.set_num_threads``, ``NUMBA_NUM_THREADS``). Every iteration
    writes only its own follower's entries, in an order that does not depend on the partition,
    so the results are the same bits with any thread count."""
    return numba.njit(cache=False, nogil=True, parallel=True)(fn)


def set_threads(n: int | None) -> int:
    """Use ``n`` threads in the threaded passes (``numba.set_num_threads``); ``None`` keeps
    numba's setting (``NUMBA_NUM_THREADS``, else every CPU). Returns the count in use.

    The results do not depend on it: the threaded passes give the same bits with any count.

    Raises
    ------
    ConsensusInputError
        ``n`` not an integer from 1 to ``NUMBA_NUM_THREADS``.

    Examples
    --------
    >>> set_threads(1)
    1
    """
    if n is None:
        return int(numba.get_num_threads())
    numba.set_num_threads(check_threads(n))
    return n


def check_threads(n: object) -> int:
    """``n`` if it is a thread count numba can use (1 to ``NUMBA_NUM_THREADS``).

    Raises
    ------
    ConsensusInputError
        Anything else, naming ``threads``, the value and the range.

    Examples
    --------
    >>> check_threads(1)
    1
    """
    from leadfollow.consensus.errors import ConsensusInputError

    top = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= top:
        raise ConsensusInputError("threads", n, f"an integer from 1 to {top} (NUMBA_NUM_THREADS)")
    return n
