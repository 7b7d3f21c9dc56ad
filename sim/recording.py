"""Recording a run's time series: in memory, or streamed to ``.npy`` files in chunks.

A run records, every ``record_every`` steps, the positions ``(N + 1, d)`` (index 0 the leader),
the controller states ``(N, d, nc)`` and a few scalars. For a large group the two per-agent
series dominate: 10 000 followers recorded every step for 6 000 steps are 0.96 GB of positions
and, with a second-order C(s), 1.9 GB of controller states. :class:`Recorder` keeps the scalars
in memory (a few numbers per row) and either

* preallocates the per-agent series in memory (``directory=None``, what a library call or a
  sweep does), or
* **streams** them to NumPy ``.npy`` files (the standard NumPy format: a header with the full
  shape, then the rows in C order) through a buffer of ``chunk_rows`` rows, so memory stays at
  two chunks whatever the length of the run: a full chunk is written by one background thread
  while the run fills the other (a write error, e.g. a full disk, is raised in the run at the
  next chunk or at :meth:`Recorder.finish`). The files are hidden temporaries in ``directory``
  until :meth:`Recorder.finish`; after it the result's arrays are read-only memory maps of them,
  and ``leadfollow simulate`` renames them into place as ``positions.npy`` and
  ``controller_states.npy`` (:func:`leadfollow.sim.results.load_results` reads them back the same
  way for every run size). An interrupted run removes its temporaries (:meth:`Recorder.abort`),
  so the directory keeps the last complete run or nothing.

Examples
--------
>>> import tempfile
>>> from types import SimpleNamespace
>>> rec = Recorder(rows=3, n=2, d=2, nc=1, directory=tempfile.mkdtemp(), chunk_rows=2)
>>> for r in range(3):
...     s = SimpleNamespace(x0=np.zeros(2), x=np.full((2, 2), r), z=np.zeros((2, 2, 1)))
...     rec.add(0.1 * r, s, 0, (1, 2, 2), 1.0, 2.0)
>>> out = rec.finish()
>>> out.arrays["positions"][:, 1, 0].tolist(), sorted(out.files)
([0.0, 1.0, 2.0], ['controller_states', 'positions'])
"""

from __future__ import annotations

import math
import os
import tempfile
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "AUTO_RECORD_BYTES",
    "STREAMED",
    "NpyStream",
    "Recorder",
    "auto_record_every",
    "recorded_rows",
    "row_bytes",
]

#: The per-agent series that are streamed to ``<name>.npy`` (the others stay in results.npz).
STREAMED = ("positions", "controller_states", "headings")

#: ``record_every="auto"`` (the default) records every step while the per-agent series stay
#: within this many bytes, and otherwise the smallest stride that keeps them within it.
AUTO_RECORD_BYTES = 256 << 20


def recorded_rows(steps: int, record_every: int) -> int:
    """Rows a run of ``steps`` steps records: t = 0, every ``record_every``-th step, the last.

    Examples
    --------
    >>> recorded_rows(6000, 1), recorded_rows(6000, 7), recorded_rows(10, 10), recorded_rows(10, 20)
    (6001, 859, 2, 2)
    """
    return 1 + steps // record_every + (1 if steps % record_every else 0)


def row_bytes(n: int, d: int, nc: int, nh: int = 0) -> int:
    """Bytes of one recorded row of the per-agent series: positions ``(n + 1, d)``,
    controller states ``(n, d, nc)`` and, for unicycles (``nh = 1``), headings ``(n,)``, float64.

    Examples
    --------
    >>> row_bytes(4, 2, 2)  # the paper: 10 + 16 numbers
    208
    >>> row_bytes(4, 2, 2, nh=1)  # and 4 headings
    240
    """
    return 8 * ((n + 1) * d + n * d * nc + n * nh)


def auto_record_every(
    steps: int, n: int, d: int, nc: int, budget: int = AUTO_RECORD_BYTES, nh: int = 0
) -> int:
    """The stride ``record_every="auto"`` picks: 1 when every step fits in ``budget`` bytes of
    per-agent series (``row_bytes(n, d, nc, nh)`` per row), else the smallest stride that fits.

    Examples
    --------
    >>> auto_record_every(6000, 4, 2, 2)  # the paper run: every step (1.2 MB)
    1
    >>> auto_record_every(42000, 1000, 2, 2)  # swarm: 2 GB every step, 256 MiB every 8th
    8
    >>> k = auto_record_every(1000, 10000, 2, 2)  # 10 000 followers, 10 s
    >>> k, recorded_rows(1000, k) * row_bytes(10000, 2, 2) <= AUTO_RECORD_BYTES
    (2, True)
    """
    row = row_bytes(n, d, nc, nh)
    if steps < 1 or recorded_rows(steps, 1) * row <= budget:
        return 1
    fits = budget // row  # rows that fit; a stride that fits has steps / k < rows(k) <= fits
    k = max(1, steps // max(fits, 1))  # a lower bound: the first stride up from it that fits
    while k < steps and recorded_rows(steps, k) * row > budget:
        k += 1
    return k


def _copy_transposed(dst: NDArray[np.float64], view: Any, block: Any) -> None:
    """``dst[...] = view``, where ``view`` is the transpose of the C-contiguous ``block`` (a
    state's ``x`` of ``xt``, ``z`` of ``zt``; None: no such block, a plain copy). The copy runs
    along the block's contiguous rows, one per leading index: numpy's copy of the transposed
    view as a whole reads across rows (6x slower at 10 000 followers). The same values.

    Examples
    --------
    >>> zt = np.arange(12.0).reshape(2, 3, 2)  # (nc, d, N)
    >>> dst = np.empty((2, 3, 2))
    >>> _copy_transposed(dst, zt.T, zt)
    >>> bool(np.array_equal(dst, zt.T))
    True
    """
    if block is None or block.ndim < 2 or not block.flags.c_contiguous:
        dst[...] = view
        return
    lead = block.shape[:-1]
    for idx in np.ndindex(*lead):
        dst[(slice(None), *idx[::-1])] = block[idx]


class NpyStream:
    """Write an ``.npy`` file of a known shape row block by row block.

    The header is written first for the full ``(rows, *row_shape)`` shape; :meth:`write` appends
    rows in order; :meth:`close` checks that exactly ``rows`` rows came and fsyncs. The file is
    an ordinary ``.npy`` (``numpy.load`` reads it, ``mmap_mode="r"`` maps it).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "a.npy")
    >>> s = NpyStream(p, rows=2, row_shape=(3,))
    >>> s.write(np.arange(6.0).reshape(2, 3)); s.close()
    >>> np.load(p).sum()
    np.float64(15.0)
    """

    def __init__(self, path: str | os.PathLike[str], rows: int, row_shape: tuple[int, ...]) -> None:
        self.path = Path(path)
        self.rows = rows
        self.row_shape = tuple(row_shape)
        self.written = 0
        self._fh: BinaryIO = open(self.path, "wb")
        header = {"descr": "<f8", "fortran_order": False, "shape": (rows, *self.row_shape)}
        np.lib.format.write_array_header_1_0(self._fh, header)

    def write(self, block: NDArray[np.float64]) -> None:
        """Append ``block`` of shape ``(k, *row_shape)``."""
        block = np.ascontiguousarray(block, dtype="<f8")
        if block.shape[1:] != self.row_shape or self.written + len(block) > self.rows:
            raise ValueError(f"{self.path.name}: block {block.shape} does not fit")
        self._fh.write(block.data)  # no copy: the file takes the array's buffer
        self.written += len(block)

    def close(self) -> None:
        """Flush and fsync; raise if fewer rows than announced were written."""
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self.path, 0o666 & ~umask)  # mkstemp creates 0600; give the usual mode
        if self.written != self.rows:
            raise ValueError(f"{self.path.name}: {self.written} rows written of {self.rows}")

    def abort(self) -> None:
        """Close and delete the file."""
        if not self._fh.closed:
            self._fh.close()
        self.path.unlink(missing_ok=True)


@dataclass(frozen=True, eq=False)
class _Recording:
    """What :meth:`Recorder.finish` returns (internal: the run wraps it in its
    :class:`~leadfollow.sim.results.SimulationResult`).

    Attributes
    ----------
    arrays : dict of str to ndarray
        ``t``, ``positions``, ``controller_states``, ``targets``, ``edges``, ``leader_links``,
        ``reachable``, ``min_distance``, ``min_clearance``, ``leader_lag`` and the mode's
        (``estimate_error``; ``relay_age``, ``relay_pinned``) (streamed ones are read-only
        memory maps).
    files : dict of str to Path
        The temporary ``.npy`` file of each streamed array (empty when recorded in memory).
    """

    arrays: dict[str, NDArray[Any]]
    files: dict[str, Path]


class Recorder:
    """The time series of a run, one row per recorded step (see the module docstring).

    Parameters
    ----------
    rows : int
        Exactly the rows that will be added (:func:`recorded_rows`).
    n, d, nc : int
        Followers, dimension, controller order.
    directory : path, optional
        Stream the per-agent series to hidden ``.npy`` files here; in memory when None.
    chunk_rows : int, optional
        Rows buffered before a write (default: about 32 MB of buffer, at least 1 row).
    leader_info : {"direct", "observer", "relay"}
        Which leader-information series to keep besides ``leader_lag`` (the group's lag
        ``|mean(x_i - delta_i) - x_0|``): ``estimate_error`` (observer, ``max_i |v_hat_i -
        u_0|``), ``relay_age`` and ``relay_pinned`` (relay: the oldest held packet's age and
        the pinned followers).
    headings : bool
        Keep the unicycles' headings ``(T, N)`` too (``followers.model = "unicycle"``), streamed
        beside the positions.
    """

    def __init__(
        self,
        rows: int,
        n: int,
        d: int,
        nc: int,
        *,
        directory: str | os.PathLike[str] | None = None,
        chunk_rows: int | None = None,
        leader_info: str = "direct",
        headings: bool = False,
    ) -> None:
        self.rows = rows
        self.count = 0
        shapes: dict[str, tuple[int, ...]] = {
            "positions": (n + 1, d),
            "controller_states": (n, d, nc),
        }
        if headings:
            shapes["headings"] = (n,)
        self.scalars = {
            "t": np.empty(rows),
            "targets": np.empty(rows, dtype=np.intp),
            "edges": np.empty(rows, dtype=np.intp),
            "leader_links": np.empty(rows, dtype=np.intp),
            "reachable": np.empty(rows, dtype=np.intp),
            "min_distance": np.empty(rows),
            "min_clearance": np.empty(rows),
            "leader_lag": np.empty(rows),
        }
        if leader_info == "observer":
            self.scalars["estimate_error"] = np.empty(rows)
        if leader_info == "relay":
            self.scalars["relay_age"] = np.empty(rows)
            self.scalars["relay_pinned"] = np.empty(rows, dtype=np.intp)
        self.streams: dict[str, NpyStream] = {}
        if directory is None:
            self.chunk = rows
        else:
            row_bytes = 8 * sum(int(np.prod(s)) for s in shapes.values())
            self.chunk = chunk_rows or max(1, min(rows, (32 << 20) // row_bytes))
            try:
                for name, shape in shapes.items():
                    fd, tmp = tempfile.mkstemp(prefix=f".{name}.npy.", suffix=".npy", dir=directory)
                    os.close(fd)
                    self.streams[name] = NpyStream(tmp, rows, shape)
            except BaseException:
                self.abort()
                raise
        self.buffers = {name: np.empty((self.chunk, *s)) for name, s in shapes.items()}
        self._in_buffer = 0
        # streamed: a second set of buffers, written by one background thread while the run
        # fills the first (the write releases the GIL, the compiled loop runs without it)
        self._spare = (
            {name: np.empty_like(b) for name, b in self.buffers.items()} if self.streams else {}
        )
        self._writer: ThreadPoolExecutor | None = None
        self._pending: Future[None] | None = None

    def add(
        self,
        t: float,
        state: Any,
        target: int,
        stats: Any,
        min_dist: float,
        clear: float,
        lead: tuple[float, float, float, int] = (math.nan, math.nan, math.nan, 0),
    ) -> None:
        """Record one row.

        ``state`` has the leader ``x0 (d,)``, the followers ``x (N, d)`` and the controller
        states ``z`` (``(N, d, nc)``, as :class:`leadfollow.sim.dynamics.State`); ``stats`` is
        ``(n_edges, n_leader_links, n_reachable)`` or has those attributes
        (:func:`leadfollow.consensus.neighbors.graph_stats`); ``lead`` is ``(leader_lag,
        estimate_error, relay_age, relay_pinned)`` (those the recorder keeps are stored).
        """
        r = self.count
        if r >= self.rows:
            raise ValueError(f"recorder holds {self.rows} rows")
        if isinstance(stats, tuple):
            edges, links, reach = stats
        else:
            edges, links, reach = stats.n_edges, stats.n_leader_links, stats.n_reachable
        s = self.scalars
        s["t"][r], s["targets"][r], s["edges"][r] = t, target, edges
        s["leader_links"][r], s["reachable"][r] = links, reach
        s["min_distance"][r], s["min_clearance"][r] = min_dist, clear
        s["leader_lag"][r] = lead[0]
        if "estimate_error" in s:
            s["estimate_error"][r] = lead[1]
        if "relay_age" in s:
            s["relay_age"][r], s["relay_pinned"][r] = lead[2], lead[3]
        b = self._in_buffer
        pos = self.buffers["positions"]
        pos[b, 0] = state.x0
        _copy_transposed(pos[b, 1:], state.x, getattr(state, "xt", None))
        _copy_transposed(self.buffers["controller_states"][b], state.z, getattr(state, "zt", None))
        if "headings" in self.buffers:
            self.buffers["headings"][b] = state.heading
        self._in_buffer += 1
        self.count += 1
        if self.streams and self._in_buffer == self.chunk:
            self._flush()

    def _wait(self) -> None:
        """Wait for the background write in flight (its error, e.g. a full disk, is raised)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def _write_blocks(self, blocks: dict[str, NDArray[np.float64]]) -> None:
        for name, stream in self.streams.items():
            stream.write(blocks[name])

    def _flush(self, *, background: bool = True) -> None:
        """Hand the filled rows to the writer thread (at most one write in flight) and go on
        in the spare buffers; ``background=False`` writes them here."""
        self._wait()
        blocks = {name: buf[: self._in_buffer] for name, buf in self.buffers.items()}
        if background:
            if self._writer is None:
                self._writer = ThreadPoolExecutor(1, thread_name_prefix="leadfollow-recorder")
            self._pending = self._writer.submit(self._write_blocks, blocks)
            self.buffers, self._spare = self._spare, self.buffers
        else:
            self._write_blocks(blocks)
        self._in_buffer = 0

    def _stop_writer(self) -> None:
        if self._writer is not None:
            self._writer.shutdown(wait=True)
            self._writer = None

    def finish(self) -> _Recording:
        """Close the recording (exactly ``rows`` rows must have been added)."""
        if self.count != self.rows:
            self.abort()
            raise ValueError(f"recorded {self.count} rows of {self.rows}")
        arrays: dict[str, NDArray[Any]] = dict(self.scalars)
        files: dict[str, Path] = {}
        if self.streams:
            try:
                self._flush(background=False)  # after the write in flight, the rest here
            except BaseException:
                self.abort()
                raise
            finally:
                self._stop_writer()
            for name, stream in self.streams.items():
                stream.close()
                arrays[name] = np.load(stream.path, mmap_mode="r")
                files[name] = stream.path
        else:
            arrays.update(self.buffers)
        return _Recording(arrays=arrays, files=files)

    def abort(self) -> None:
        """Delete the streamed temporaries (after a failed or interrupted run)."""
        try:
            self._wait()
        except Exception:  # the run has failed already; its files are deleted below
            pass
        finally:
            self._stop_writer()
            for stream in self.streams.values():
                stream.abort()
