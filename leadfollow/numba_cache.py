"""Can numba cache compiled kernels beside their source? One probe, for each package that
compiles kernels (``planner.kernels``, and ``consensus.jit`` for the consensus kernels).

numba caches a compiled function beside its source file (``__pycache__``) when it can write
there, or in ``NUMBA_CACHE_DIR``, and raises at decoration when it finds no writable cache
directory at all. :func:`cache_works` decorates a probe function of the caller's folder with
``cache=True``: True when that works, and otherwise a ``RuntimeWarning`` says the caller's
kernels are compiled in every process.

It lives outside the three sub-packages so that each of them may import it (``planner`` and
``consensus`` never import each other).

Examples
--------
A function defined in a doctest has no file to cache beside, so numba refuses it:

>>> import warnings
>>> def probe() -> None:
...     pass
>>> with warnings.catch_warnings(record=True) as caught:
...     warnings.simplefilter("always")
...     cache_works(probe, "the example")
False
>>> [w.category.__name__ for w in caught], "the kernels of the example" in str(caught[0].message)
(['RuntimeWarning'], True)
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numba

__all__ = ["cache_works"]


def cache_works(probe: Callable[[], None], kernels: str) -> bool:
    """Whether numba can cache ``probe`` (a function of the folder whose kernels it stands for).

    Parameters
    ----------
    probe : callable
        A function without arguments, defined in a module of that folder.
    kernels : str
        What is compiled in every process when caching is impossible (the warning names it).

    Returns
    -------
    bool
        True when ``numba.njit(cache=True)`` accepts ``probe``; False (after a
        ``RuntimeWarning``) when numba finds no writable cache directory.
    """
    try:
        numba.njit(cache=True)(probe)
    except RuntimeError:
        warnings.warn(
            "numba finds no writable cache directory (set NUMBA_CACHE_DIR): the kernels of "
            f"{kernels} are compiled in every process",
            RuntimeWarning,
            stacklevel=3,
        )
        return False
    return True
