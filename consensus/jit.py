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

__all__ = ["CACHE", "inline", "jit"]


def _cache_probe() -> None:  # a function of this folder: can numba cache beside it?
    pass


CACHE = cache_works(_cache_probe, "leadfollow.consensus")


def jit(fn: Callable[..., Any]) -> Any:
    """``njit(cache=True)`` (uncached when caching is impossible), single-threaded, no GIL."""
    return numba.njit(cache=CACHE, nogil=True)(fn)


def inline(fn: Callable[..., Any]) -> Any:
    """A helper inlined into its compiled callers (no per-call array passing; not cached)."""
    return numba.njit(inline="always", cache=False, nogil=True)(fn)
