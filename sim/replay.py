"""An interactive, self-contained HTML replay of a finished run (``leadfollow view DIR``).

:func:`write_replay` takes a run in memory (what :func:`leadfollow.simulate` returns) or reads
a run directory with :func:`leadfollow.load_results`, and writes ``replay.html``: one file with
a small canvas player (plain JavaScript, no library, no network request) and the run's data
embedded in it, so it can be mailed or attached to a supplement. The page shows the obstacles
with the planning clearance (dotted), the leader's path and the exact optimum (2-D), the
agents, the active ρ-graph edges and the ρ disk of the selected agent, a time slider with
play/pause and speed, a tooltip per agent (id, distance to the leader, nearest neighbour,
obstacle clearance) and the run's summary in a side panel.

Data
    Positions are quantised to 16 bits per coordinate over the box that holds every recorded
    position (the step is ``extent / 65535`` per axis, stored in the page as
    ``replay.meta.quantum``; 0.0008 for the 50 m paper map, far below a pixel), then base64
    encoded. Runs whose positions (and the unicycles' float32 headings) would exceed ``max_bytes``
    are decimated in time (every
    ``stride``-th recorded frame, the last one always kept) and the page says so.
3-D
    Drawn as the orthographic projection onto the x–y plane (top view; a sphere's outline is
    then a circle of its radius); the tooltip and all distances use the full 3-D positions.
Page API
    ``window.replay`` exposes ``meta``, ``times``, ``seek(t)``, ``frame()``, ``positionsAt(t)``
    (the positions drawn at the frame shown for time ``t``), ``toCanvas(p)`` / ``fromCanvas(px)``
    (the current world-to-canvas transform) and ``drawn()`` (the canvas coordinates of the
    agents in the last drawn frame); the browser test uses them.

Examples
--------
>>> import tempfile, pathlib
>>> from leadfollow.sim.scenario import load_scenario, with_overrides
>>> from leadfollow.sim.simulate import simulate
>>> from leadfollow.sim.commands.simulate import write_outputs
>>> sc = with_overrides(load_scenario("paper"), {"sim.duration": 0.2, "planner.iterations": 1500})
>>> out = pathlib.Path(tempfile.mkdtemp())
>>> _ = write_outputs(sc, simulate(sc), out, figures=False)
>>> rep = write_replay(out)
>>> rep.path.name, rep.frames, rep.stride, rep.bytes < 200_000
('replay.html', 21, 1, True)
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.outputs import atomic_path
from leadfollow.sim.results import SimulationResult, load_results
from numpy.typing import NDArray

from leadfollow.jsonsafe import json_safe

__all__ = ["DEFAULT_MAX_BYTES", "Replay", "replay_html", "replay_payload", "write_replay"]

#: Budget for the embedded positions (bytes before base64); beyond it frames are decimated.
DEFAULT_MAX_BYTES = 1_200_000

_LEVELS = 65535


@dataclass(frozen=True)
class Replay:
    """The replay page written by :func:`write_replay`.

    Attributes
    ----------
    path : Path
        The HTML file.
    bytes : int
        Its size.
    frames : int
        Frames embedded.
    recorded : int
        Frames the run recorded (``positions.npy``).
    stride : int
        Every ``stride``-th recorded frame is embedded (1: no decimation).
    projection : str
        ``"x-y"`` (2-D runs are drawn as they are; 3-D runs are projected onto x–y).

    Examples
    --------
    >>> import dataclasses
    >>> [f.name for f in dataclasses.fields(Replay)]
    ['path', 'bytes', 'frames', 'recorded', 'stride', 'projection']
    """

    path: Path
    bytes: int
    frames: int
    recorded: int
    stride: int
    projection: str


def _b64(a: NDArray[Any]) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _frame_indices(
    n_frames: int, n_agents: int, dim: int, max_bytes: int, headings: bool = False
) -> NDArray[np.intp]:
    per_frame = n_agents * dim * 2 + (4 * (n_agents - 1) if headings else 0)  # f4 headings
    cap = max(2, max_bytes // per_frame)
    stride = max(1, math.ceil(n_frames / cap))
    idx = np.arange(0, n_frames, stride)
    if idx[-1] != n_frames - 1:
        idx = np.append(idx, n_frames - 1)
    return idx


def _optimum(run: SimulationResult) -> list[list[float]] | None:
    """The exact optimum's polyline (2-D), as the run carries it; ``None`` when not exact.

    A run directory written before ``results.npz`` kept the optimum has none: then it is
    computed here, around the grown obstacles the leader planned in.
    """
    s = run.summary
    if not s.gap_exact:
        return None
    path = run.optimal_path
    if path is None:
        from leadfollow.planner.optimal import shortest_path
        from leadfollow.sim.planning import planning_workspace

        sc = run.scenario
        try:
            opt = shortest_path(planning_workspace(sc), sc.leader.start, sc.leader.goal)
        except (NotImplementedError, ValueError):
            return None
        path = opt.waypoints
    return np.round(np.asarray(path, dtype=float), 4).tolist()


def _quantised(xs: NDArray[np.float64]) -> tuple[NDArray[Any], NDArray[Any], NDArray[Any]]:
    """Positions as 16-bit steps over the box of every finite frame: ``(q, origin, span)``."""
    dim = xs.shape[2]
    finite = np.isfinite(xs).all(axis=(1, 2))
    lo = np.nanmin(xs[finite], axis=(0, 1)) if finite.any() else np.zeros(dim)
    hi = np.nanmax(xs[finite], axis=(0, 1)) if finite.any() else np.ones(dim)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    q = np.rint((np.nan_to_num(xs, nan=lo[0]) - lo) / span * _LEVELS)
    return np.clip(q, 0, _LEVELS).astype("<u2"), lo, span


def _series(run: SimulationResult, idx: NDArray[np.intp], q: NDArray[Any]) -> dict[str, str]:
    """The embedded time series (base64): times, quantised positions, per-step graph figures."""
    t = np.asarray(run.t, dtype=float)
    series = {"t": _b64(t[idx].astype("<f8")), "positions": _b64(q)}
    for name in ("min_distance", "min_clearance", "edges", "leader_links", "reachable"):
        values = getattr(run, name)
        if len(values) == len(t):
            series[name] = _b64(np.asarray(values, dtype=float)[idx].astype("<f4"))
    if run.headings is not None:  # unicycles: (frames, N) radians, drawn as body-to-point strokes
        series["headings"] = _b64(np.asarray(run.headings[idx], dtype=float).astype("<f4"))
    return series


def _meta(
    run: SimulationResult, idx: NDArray[np.intp], lo: NDArray[Any], span: NDArray[Any]
) -> dict[str, Any]:
    """Sizes, quantisation, decimation and the radii the page draws."""
    sc = run.scenario
    n_t, n_agents, dim = run.positions.shape
    return {
        "name": sc.name,
        "description": sc.description,
        "dim": dim,
        "agents": n_agents,
        "frames": len(idx),
        "recorded": n_t,
        "stride": int(idx[1] - idx[0]) if len(idx) > 1 else 1,
        "origin": lo.tolist(),
        "quantum": (span / _LEVELS).tolist(),
        "projection": "x-y",
        "rho": sc.control.rho,
        "d_b": sc.control.d_b,
        "d_c": sc.control.d_c,
        "arrival_radius": sc.sim.arrival_radius,
        "distance": sc.control.obstacle_distance,
        "lookahead": run.summary.lookahead,
    }


def _scene(run: SimulationResult, optimum: bool) -> dict[str, Any]:
    """The map: box, obstacles, planning clearance, start, goal, the path and the optimum."""
    sc = run.scenario
    ws = sc.workspace
    return {
        "lower": list(ws.lower),
        "upper": list(ws.upper),
        "centers": ws.centers.tolist(),
        "radii": ws.radii.tolist(),
        "clearance": sc.planner.clearance,
        "start": list(sc.leader.start),
        "goal": list(sc.leader.goal),
        "path": np.round(np.asarray(run.waypoints, dtype=float), 4).tolist(),
        "optimum": _optimum(run) if optimum and sc.dim == 2 else None,
    }


def replay_payload(
    run: SimulationResult, *, max_bytes: int = DEFAULT_MAX_BYTES, optimum: bool = True
) -> dict[str, Any]:
    """The data embedded in the page (JSON-ready).

    Parameters
    ----------
    run : SimulationResult
        A run, from :func:`leadfollow.simulate` or read by :func:`leadfollow.load_results`.
    max_bytes : int
        Budget for the quantised positions; longer runs are decimated in time.
    optimum : bool
        Include the exact optimum (2-D; the one the run's plan computed).

    Returns
    -------
    dict
        ``meta`` (sizes, quantisation, decimation, projection), ``scene`` (bounds, obstacles,
        clearance, paths), ``series`` (base64 arrays) and ``summary``.

    Examples
    --------
    >>> import leadfollow as lf
    >>> sc = lf.with_overrides(lf.load_scenario("paper"), {"sim.duration": 0.2,
    ...                                                    "planner.iterations": 1500})
    >>> p = replay_payload(lf.simulate(sc))
    >>> p["meta"]["frames"], p["meta"]["stride"], p["meta"]["agents"], len(p["scene"]["optimum"])
    (21, 1, 5, 8)
    """
    n_t, n_agents, dim = run.positions.shape
    idx = _frame_indices(n_t, n_agents, dim, max_bytes, run.headings is not None)
    xs = np.asarray(run.positions[idx], dtype=float)  # reads only these frames of a memmap
    q, lo, span = _quantised(xs)
    return json_safe(
        {
            "meta": _meta(run, idx, lo, span),
            "scene": _scene(run, optimum),
            "series": _series(run, idx, q),
            "summary": run.summary.to_dict(),
        }
    )


def _template() -> str:
    return (resources.files("leadfollow.sim") / "replay_template.html").read_text("utf-8")


def replay_html(
    run: SimulationResult, *, max_bytes: int = DEFAULT_MAX_BYTES, optimum: bool = True
) -> str:
    """The complete replay page for a run: the template with the data embedded.

    Parameters
    ----------
    run : SimulationResult
        A run, in memory or read by :func:`leadfollow.load_results`.
    max_bytes, optimum
        See :func:`replay_payload`.

    Returns
    -------
    str
        One HTML document; every script and style is inline.
    """
    payload = replay_payload(run, max_bytes=max_bytes, optimum=optimum)
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False)
    data = data.replace("</", "<\\/")  # never close the <script> element early
    title = html.escape(f"leadfollow replay: {run.scenario.name}")
    return _template().replace("{{TITLE}}", title).replace("{{DATA}}", data)


def write_replay(
    run: SimulationResult | str | os.PathLike[str],
    out: str | os.PathLike[str] | None = None,
    *,
    max_bytes: int = DEFAULT_MAX_BYTES,
) -> Replay:
    """Write the replay page of a run (atomically).

    Parameters
    ----------
    run : SimulationResult or path
        A run in memory (what :func:`leadfollow.simulate` returned: nothing is read from disk,
        its plan's optimum is reused), or a directory written by ``leadfollow simulate``, read
        with :func:`leadfollow.load_results` (memory-mapped: only the embedded frames are read).
    out : path, optional
        The HTML file; default ``replay.html`` in the run directory (required for a run in
        memory).
    max_bytes : int
        Budget for the embedded positions; see :func:`~leadfollow.sim.replay.replay_payload`.

    Returns
    -------
    Replay
        The page's path and size, and how many of the recorded frames it embeds.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        ``run`` is not a readable run directory, or a run in memory is given no ``out``.

    Examples
    --------
    >>> import tempfile
    >>> import leadfollow as lf
    >>> from leadfollow.sim.commands.simulate import write_outputs
    >>> sc = lf.with_overrides(lf.load_scenario("paper"), {"sim.duration": 0.2})
    >>> out = tempfile.mkdtemp()
    >>> _ = write_outputs(sc, lf.simulate(sc), __import__("pathlib").Path(out), figures=False)
    >>> rep = lf.write_replay(out)
    >>> rep.path.name, rep.frames, rep.recorded, rep.stride, rep.projection
    ('replay.html', 21, 21, 1, 'x-y')
    >>> rep.bytes < 2_000_000
    True
    >>> lf.write_replay(out, max_bytes=10 * 5 * 2 * 2).stride  # 10 frames' worth: decimated
    3
    >>> lf.write_replay(lf.simulate(sc), __import__("os").path.join(out, "mem.html")).frames
    21
    """
    if isinstance(run, SimulationResult):
        if out is None:
            raise ScenarioError("out", None, "the replay's file (a run in memory has no folder)")
        path = Path(out)
    else:
        path = Path(out) if out is not None else Path(run) / "replay.html"
        run = load_results(run)
    page = replay_html(run, max_bytes=max_bytes)
    with atomic_path(path) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return _written(path, run.positions.shape, max_bytes, run.headings is not None)


def _written(path: Path, shape: tuple[int, ...], max_bytes: int, headings: bool = False) -> Replay:
    """What a written page holds: its size and the frames (of a ``(T, N + 1, d)`` run)."""
    n_t, n_agents, dim = shape
    idx = _frame_indices(n_t, n_agents, dim, max_bytes, headings)
    return Replay(
        path=path,
        bytes=path.stat().st_size,
        frames=len(idx),
        recorded=n_t,
        stride=int(idx[1] - idx[0]) if len(idx) > 1 else 1,
        projection="x-y" if dim == 2 else "x-y (orthographic projection of 3-D)",
    )
