"""Can numba cache compiled kernels beside their source? One probe, for each package that
compiles kernels (``planner.kernels``, and ``consensus.jit`` for the consensus kernels).

numba caches a compiled function beside its source file (``__pycache__``) when it can write
there, or in ``NUMBA_CACHE_DIR``, and raises at decoration when it finds no writable cache
directory at all. :func:`cache_works` decorates a probe function of the caller's folder with
``cache=True``: True when that works, and otherwise a ``RuntimeWarning`` says the caller's
kernels are compiled in every process.

It lives outside the three sub-packages so that each of them may import it (``planner`` and
``consensus`` never import each other).

numba checks a cached function against its own source file only: a kernel of
``sim/stepper.py`` compiled with the filter of ``consensus/cbf.py`` inlined would be loaded
unchanged after an edit of ``cbf.py`` alone, and run the old filter. So before the first probe
:func:`drop_stale_kernels` fingerprints every source file of the three sub-packages and, when
the fingerprint differs from the one recorded beside the cached kernels, deletes those kernels
(they are compiled again). A user who edits or pulls the source never runs stale kernels; a
release's fresh install never has any. With ``NUMBA_CACHE_DIR`` set, numba's own folder is left
alone: clear it after changing the source.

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

import hashlib
import importlib.util
import os
import warnings
from collections.abc import Callable
from pathlib import Path

import numba

__all__ = ["cache_works", "drop_stale_kernels"]

#: the sub-packages whose kernels are compiled and cached (and may inline each other's code)
_PACKAGES = ("leadfollow.planner", "leadfollow.consensus", "leadfollow.sim")
#: the fingerprint's file, in each sub-package's ``__pycache__``
_STAMP = "leadfollow-kernels.sha256"
_checked = False


def _folders() -> list[Path]:
    out = []
    for name in _PACKAGES:
        spec = importlib.util.find_spec(name)
        for loc in (spec.submodule_search_locations or []) if spec else []:
            out.append(Path(loc))
    return out


def drop_stale_kernels(folders: list[Path] | None = None) -> int:
    """Delete numba's cached kernels beside ``folders`` (default: the three sub-packages) when
    their sources changed since the kernels were cached; the number of files deleted.

    The fingerprint is a SHA-256 of every ``*.py`` file of ``folders`` (names and bytes), kept
    in each folder's ``__pycache__``. Unwritable folders are left as they are (numba then
    cannot cache there either). Checked once per process for the default folders.

    Examples
    --------
    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> _ = (root / "k.py").write_text("x = 1")
    >>> (root / "__pycache__").mkdir()
    >>> _ = (root / "__pycache__" / "k.f-1.py311.nbi").write_bytes(b"")
    >>> drop_stale_kernels([root]), drop_stale_kernels([root])  # no stamp yet: stale
    (1, 0)
    >>> _ = (root / "__pycache__" / "k.f-1.py311.nbi").write_bytes(b"")
    >>> _ = (root / "k.py").write_text("x = 2")
    >>> drop_stale_kernels([root])
    1
    """
    global _checked
    if folders is None:
        if _checked:
            return 0
        _checked = True
        folders = _folders()
    digest = hashlib.sha256()
    for folder in folders:
        for path in sorted(folder.glob("*.py")):
            digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    stamp = digest.hexdigest()
    dropped = 0
    for folder in folders:
        cache = folder / "__pycache__"
        mark = cache / _STAMP
        try:
            if mark.is_file() and mark.read_text() == stamp:
                continue
            for pattern in ("*.nbi", "*.nbc"):
                for f in cache.glob(pattern):
                    f.unlink(missing_ok=True)
                    dropped += 1
            cache.mkdir(exist_ok=True)  # (numba's folder: the stamp is there before any kernel)
            tmp = cache / f"{_STAMP}.{os.getpid()}.tmp"
            tmp.write_text(stamp)
            os.replace(tmp, mark)
        except OSError:  # unwritable: numba cannot cache here either
            continue
    return dropped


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
    drop_stale_kernels()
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
