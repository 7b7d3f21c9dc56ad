"""Backend selection: NumPy or the compiled (numba) kernels, for a given number of agents.

The compiled kernels (``leadfollow.consensus.kernels``) are imported on first use only: importing
numba and loading the machine code costs about 0.5 s, which small groups need not pay (see
:data:`leadfollow.consensus.numerics.COMPILED_MIN_AGENTS`). This module sits above the kernels
and below everything that dispatches to them (``neighbors``, ``protocol``), so the choice has one
home and the imports form no cycle.

Examples
--------
>>> kernels_for(10, "auto") is None, kernels_for(10**6, "numpy") is None
(True, True)
"""

from __future__ import annotations

import functools
from types import ModuleType
from typing import cast

from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.numerics import COMPILED_MIN_AGENTS, Backend

__all__ = ["check_backend", "compiled_kernels", "kernels_for"]

_BACKENDS = ("auto", "numpy", "numba")


@functools.cache
def compiled_kernels() -> ModuleType | None:
    """The ``leadfollow.consensus.kernels`` module (imported on first use), or ``None`` without
    numba.

    Examples
    --------
    >>> k = compiled_kernels()
    >>> k is None or hasattr(k, "cell_pairs")
    True
    """
    try:
        from leadfollow.consensus import kernels
    except ImportError:
        return None
    return kernels


def check_backend(backend: object) -> Backend:
    """``backend`` if it is ``"auto"``, ``"numpy"`` or ``"numba"``, else ``ConsensusInputError``.

    Examples
    --------
    >>> check_backend("numpy")
    'numpy'
    >>> check_backend("gpu")
    Traceback (most recent call last):
    ...
    leadfollow.consensus.errors.ConsensusInputError: backend: got 'gpu'; expected 'auto', 'numpy' or 'numba'
    """  # noqa: E501
    if backend not in _BACKENDS:
        raise ConsensusInputError("backend", backend, "'auto', 'numpy' or 'numba'")
    return cast(Backend, backend)


def kernels_for(n: int, backend: str = "auto") -> ModuleType | None:
    """The compiled kernels if ``backend`` selects them for ``n`` agents, else ``None`` (NumPy).

    ``"numpy"`` never, ``"numba"`` always (``ImportError`` without numba), ``"auto"`` from
    :data:`~leadfollow.consensus.numerics.COMPILED_MIN_AGENTS` agents on when numba is
    importable. The choice depends on ``n`` and the installation only, so a run takes the same
    path at every step.

    Examples
    --------
    >>> kernels_for(10, "auto") is None, kernels_for(10**6, "numpy") is None
    (True, True)
    """
    if backend == "numpy":
        return None
    if backend == "numba":
        from leadfollow.consensus import kernels

        return kernels
    check_backend(backend)
    return compiled_kernels() if n >= COMPILED_MIN_AGENTS else None
