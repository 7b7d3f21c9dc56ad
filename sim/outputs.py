"""Atomic output files: every file is written to a temporary sibling and renamed into place,
so an interrupted run never leaves a half-written result (and never clobbers a finished one).

Examples
--------
>>> import tempfile, pathlib, json
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> write_json(d / "a.json", {"x": 1.0, "y": float("inf")})
>>> json.loads((d / "a.json").read_text())
{'x': 1.0, 'y': None}
"""

from __future__ import annotations

import glob
import json
import os
import re
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import numpy as np
from leadfollow.sim.errors import ScenarioError

from leadfollow.jsonsafe import json_safe

__all__ = [
    "FIGURE_FORMATS",
    "atomic_path",
    "check_output_file",
    "clean_stale_temporaries",
    "ensure_output_dir",
    "jsonable",
    "replace_run_files",
    "safe_label",
    "save_figure",
    "save_npy",
    "save_npz",
    "write_json",
    "write_text",
]


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    On an exception (including ``KeyboardInterrupt``) the temporary file is removed and
    ``path`` is left as it was.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.", suffix=suffix or target.suffix, dir=target.parent
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp creates 0600; give the usual mode
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _write(path: str | os.PathLike[str], mode: str, writer: Callable[[IO[Any]], object]) -> None:
    with atomic_path(path) as tmp, open(tmp, mode) as fh:
        writer(fh)
        fh.flush()
        os.fsync(fh.fileno())


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write text atomically."""
    _write(path, "w", lambda fh: fh.write(text))


#: The package's one JSON conversion (:func:`leadfollow.jsonsafe.json_safe`), by its old name.
jsonable = json_safe


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write JSON atomically (NaN/inf become ``null``)."""
    write_text(path, json.dumps(json_safe(data), indent=2) + "\n")


def save_npz(path: str | os.PathLike[str], **arrays: Any) -> None:
    """``numpy.savez_compressed`` atomically."""
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(tmp, **arrays)


def save_npy(path: str | os.PathLike[str], array: Any) -> None:
    """``numpy.save`` atomically."""
    with atomic_path(path, suffix=".npy") as tmp:
        with open(tmp, "wb") as fh:
            np.save(fh, np.asarray(array))
            fh.flush()
            os.fsync(fh.fileno())


def save_figure(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> None:
    """``fig.savefig`` atomically (the format comes from ``path``'s extension)."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, **kwargs)


def ensure_output_dir(path: str | os.PathLike[str], field: str = "--out") -> Path:
    """Create an output directory, or raise a one-line :class:`ScenarioError` if impossible."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".probe.", delete=True)
        probe.close()
    except OSError as exc:
        raise ScenarioError(field, str(path), f"a writable directory ({exc.strerror})") from None
    return out


#: Extensions :func:`save_figure` writes (Matplotlib's Agg, PDF, PS, SVG and PGF backends).
FIGURE_FORMATS = (
    ".png",
    ".jpg",
    ".jpeg",
    ".tif",
    ".tiff",
    ".webp",
    ".pdf",
    ".ps",
    ".eps",
    ".svg",
    ".svgz",
    ".pgf",
    ".raw",
    ".rgba",
)


def check_output_file(
    path: str | os.PathLike[str], field: str, suffixes: tuple[str, ...] | None = None
) -> Path:
    """Check, before any work, that ``path`` can be written as a file; create its folder.

    Raises a one-line :class:`ScenarioError` naming ``field`` when ``path`` is a directory,
    its extension is not one of ``suffixes`` (case-insensitive; None: any), or its folder
    cannot be created or written.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> check_output_file(d / "f.png", "--out", FIGURE_FORMATS).name
    'f.png'
    >>> check_output_file(d / "f.xyz", "--out", FIGURE_FORMATS)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: --out: got '...f.xyz'; expected a file ending in .png, ...
    >>> check_output_file(d, "--out")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: --out: got '...'; expected a file path (this is a ...)
    """
    target = Path(path)
    if target.is_dir():
        raise ScenarioError(field, str(path), "a file path (this is a directory)")
    if suffixes is not None and target.suffix.lower() not in suffixes:
        raise ScenarioError(field, str(path), "a file ending in " + ", ".join(suffixes))
    ensure_output_dir(target.parent, field)
    return target


_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_label(name: str) -> str:
    """A scenario name made safe as one path component (a label, never a path).

    Examples
    --------
    >>> safe_label("../../escape_dir"), safe_label("paper"), safe_label("..")
    ('escape_dir', 'paper', 'scenario')
    >>> safe_label("my run / 2")
    'my_run_2'
    """
    label = _UNSAFE.sub("_", name).strip("._ ")
    return label or "scenario"


def clean_stale_temporaries(out: str | os.PathLike[str], names: tuple[str, ...]) -> list[Path]:
    """Remove the temporary siblings :func:`atomic_path` left for ``names`` (a killed run)."""
    removed = []
    folder = Path(out)
    for name in names:
        for tmp in folder.glob(f".{glob.escape(name)}.*"):
            if tmp.is_file():
                tmp.unlink(missing_ok=True)
                removed.append(tmp)
    return removed


def replace_run_files(
    out: str | os.PathLike[str], known: tuple[str, ...], keep: tuple[str, ...]
) -> list[Path]:
    """Make ``out`` hold one run: delete the ``known`` output files not in ``keep`` (a previous
    run's), and every temporary file a killed run left for ``known``. Returns what was removed.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> for n in ("a.png", "b.json", ".a.png.x1.png", "mine.txt"):
    ...     _ = (d / n).write_text("x")
    >>> sorted(p.name for p in replace_run_files(d, ("a.png", "b.json"), keep=("b.json",)))
    ['.a.png.x1.png', 'a.png']
    >>> sorted(p.name for p in d.iterdir())
    ['b.json', 'mine.txt']
    """
    folder = Path(out)
    removed = clean_stale_temporaries(folder, known)
    for name in known:
        if name not in keep and (folder / name).is_file():
            (folder / name).unlink()
            removed.append(folder / name)
    return removed
