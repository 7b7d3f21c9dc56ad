"""Figures of a simulation run: the paper's Fig. 2 (snapshots) and Fig. 3 (tracking error),
the switching graph over time, and an animation.

Examples
--------
>>> import leadfollow as lf
>>> sc = lf.with_overrides(lf.load_scenario("paper"), {"sim.duration": 0.5,
...                                                    "planner.iterations": 1500})
>>> res = lf.simulate(sc)
>>> fig = snapshots_figure(sc, res)
>>> len(fig.axes)
4
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from leadfollow.sim.figures.common import as_xy, draw_workspace, new_figure
from leadfollow.sim.outputs import atomic_path
from leadfollow.sim.results import SimulationResult, Summary
from leadfollow.sim.scenario import Scenario
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle

__all__ = [
    "animation_frames",
    "graph_figure",
    "save_animation",
    "snapshots_figure",
    "tracking_error_figure",
]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink")


def _snapshot_rows(res: SimulationResult, times: Sequence[float] | None, n: int) -> list[int]:
    if times is None:
        end = res.summary.arrival_time or float(res.t[-1])
        times = np.linspace(0.0, min(float(res.t[-1]), end + 2.0), n).tolist()
    return [int(np.argmin(np.abs(res.t - t))) for t in times]


def snapshots_figure(
    scenario: Scenario,
    res: SimulationResult,
    times: Sequence[float] | None = None,
    panels: int = 4,
) -> Figure:
    """Fig. 2: the group at several times over the obstacles and the leader's path.

    Each panel shows the trails so far (thin), the followers (dots), the leader (star) and its
    communication disk of radius rho; with a formation also the slots ``x_0 + delta_i``
    (hollow grey circles) the followers converge to. Unicycles (``res.headings``) are drawn
    as their bodies with an arrow along the heading to the look-ahead point (the dot).
    """
    rows = _snapshot_rows(res, times, panels)
    s = res.summary
    planner = res.plan.planner if res.plan is not None else scenario.planner.algorithm
    name = {"rrtstar": "RRT*"}.get(planner, planner)
    path_label = f"{name} path {s.path_length:.2f}"
    offsets = scenario.followers.offsets_array(scenario.dim)
    fig, axes = new_figure(ncols=len(rows), size=(3.6, 3.8))
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, rows, strict=True):
        _draw_snapshot(ax, scenario, res, r, offsets, path_label)
    axes[0].legend(loc="upper left", fontsize=7)
    fig.suptitle(_snapshots_title(scenario.name, s, res.positions.shape[1] - 1))
    return fig


def _draw_snapshot(
    ax: Axes,
    scenario: Scenario,
    res: SimulationResult,
    r: int,
    offsets: np.ndarray | None,
    path_label: str,
) -> None:
    """One panel of Fig. 2: the map, the path, the trails up to row ``r`` and the group."""
    n = res.positions.shape[1] - 1
    many = n > len(_COLORS)
    draw_workspace(ax, scenario.workspace)
    ax.plot(*as_xy(res.waypoints), "-", color="tab:red", lw=1, alpha=0.6, label=path_label)
    trail = res.positions[: r + 1]
    if not many:
        for i in range(1, n + 1):
            ax.plot(*as_xy(trail[:, i]), "-", lw=0.6, color=_COLORS[(i - 1) % len(_COLORS)])
    ax.plot(*as_xy(trail[:, 0]), "-", lw=0.8, color="k")
    x = res.positions[r]
    if res.headings is not None and res.summary.lookahead is not None:
        _draw_headings(ax, x[1:], np.asarray(res.headings[r]), res.summary.lookahead)
    ax.scatter(
        *as_xy(x[1:]),
        s=8 if many else 18,
        zorder=5,
        c="tab:blue" if many else list(_COLORS[:n]),
    )
    if offsets is not None:
        ax.scatter(
            *as_xy(x[0] + offsets),
            s=10 if many else 40,
            facecolors="none",
            edgecolors="0.55",
            lw=0.6,
            zorder=4,
            label="slots",
        )
    ax.plot(x[0, 0], x[0, 1], "*", color="k", ms=10, zorder=6, label="leader")
    ax.add_patch(Circle((x[0, 0], x[0, 1]), scenario.control.rho, fill=False, ls=":", color="0.3"))
    ax.set_title(f"t = {res.t[r]:.1f} s", fontsize=10)


def _draw_headings(ax: Axes, p: np.ndarray, theta: np.ndarray, d: float) -> None:
    """The unicycles' bodies ``p - d [cos, sin](theta)`` and arrows to their look-ahead points."""
    dx, dy = d * np.cos(theta), d * np.sin(theta)
    ax.quiver(
        p[:, 0] - dx, p[:, 1] - dy, dx, dy, angles="xy", scale_units="xy", scale=1.0,
        width=0.004, color="0.25", zorder=5, label="heading",
    )  # fmt: skip


def _snapshots_title(name: str, s: Summary, n: int) -> str:
    """Fig. 2's title: the arrival (beside the reference) and the leader path's gap."""
    arrival = f"arrived at {s.arrival_time:.1f} s" if s.arrived else "did not arrive"
    gap = (
        ""
        if s.gap is None
        else f"; leader path {s.path_length:.2f}, gap {100 * s.gap:+.2f} % to the optimum"
        if s.gap_exact
        else f"; leader path {s.path_length:.2f}, gap at most {100 * s.gap:+.2f} % (lower bound)"
    )
    if s.reference is not None:
        arrival += f" ({s.reference.label}: {s.reference.arrival_time:g} s)"
    return f"{name}: {n} followers, {arrival}{gap}"


def tracking_error_figure(
    res: SimulationResult,
    offsets: np.ndarray | None = None,
    collision_distance: float | None = None,
) -> Figure:
    """Fig. 3: tracking error, follower-leader distance, the leader's distance to its target,
    and the group's lag behind the leader.

    The tracking error is ``|x_i - delta_i - x_0|`` (``offsets`` ``delta``, shape ``(N, d)``;
    None: the paper's ``|x_i - x_0|``). The second panel is the closest follower-leader
    distance (per follower when there are few), with ``collision_distance`` as a red line. The
    last panel (runs that recorded it) is the lag ``|mean(x_i - delta_i) - x_0|`` with the
    mode's own figure on a second axis: the observer's ``max_i |v_hat_i - u_0|`` or the relay's
    oldest packet.
    """
    lag = res.leader_lag is not None
    fig, axes = new_figure(ncols=4 if lag else 3, size=(4.6, 3.6))
    ax1, ax3, ax2 = axes[:3]
    if lag:
        _lag_panel(axes[3], res)
    rel = res.positions[:, 1:] - res.positions[:, :1]
    near = np.linalg.norm(rel, axis=2)
    if offsets is not None:
        rel = rel - np.asarray(offsets)[None]
    _tracking_panel(ax1, res.t, np.linalg.norm(rel, axis=2), offsets is not None)
    _leader_distance_panel(ax3, res, near, collision_distance)
    targets = res.waypoints[res.targets]
    ax2.plot(res.t, np.linalg.norm(res.positions[:, 0] - targets, axis=1), color="k", lw=1)
    goal = res.waypoints[-1]
    ax2.plot(
        res.t,
        np.linalg.norm(res.positions[:, 0] - goal, axis=1),
        color="tab:red",
        lw=1,
        label="leader to goal",
    )
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("distance")
    ax2.set_title("leader to current waypoint (black)")
    ax2.legend(fontsize=7)
    if res.summary.arrived:
        for ax in axes:
            ax.axvline(res.summary.arrival_time, color="0.5", ls="--", lw=0.8)
    return fig


def _lag_panel(ax: Axes, res: SimulationResult) -> None:
    """The group's lag behind the leader, and the leader-information mode's own figure."""
    ax.plot(res.t, np.asarray(res.leader_lag), color="k", lw=1.2, label="lag")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|mean(x_i - delta_i) - x_0|")
    ax.set_title(f"group lag ({res.summary.leader_info})")
    other, label = None, ""
    if res.estimate_error is not None:
        other, label = res.estimate_error, "max |v_hat_i - u_0|"
    elif res.relay_age is not None:
        other, label = res.relay_age, "oldest relayed packet (s)"
    if other is not None:
        tw = ax.twinx()
        tw.plot(res.t, np.asarray(other), color="tab:blue", lw=0.9, label=label)
        tw.set_ylabel(label, color="tab:blue")
    ax.legend(fontsize=7, loc="upper right")


def _tracking_panel(ax: Axes, t: np.ndarray, d: np.ndarray, formation: bool) -> None:
    """Each follower's tracking error (few followers), or its 10/50/90 % quantiles."""
    n = d.shape[1]
    if n <= 12:
        for i in range(n):
            ax.plot(t, d[:, i], lw=1, label=f"follower {i + 1}", color=_COLORS[i % len(_COLORS)])
        ax.legend(fontsize=7)
    else:
        q = np.percentile(d, [10, 50, 90], axis=1)
        ax.fill_between(t, q[0], q[2], alpha=0.3, label="10-90 %")
        ax.plot(t, q[1], lw=1.2, label="median")
        ax.legend(fontsize=7)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|x_i - delta_i - x_0|" if formation else "|x_i - x_0|")
    ax.set_title("follower tracking error")


def _leader_distance_panel(
    ax: Axes, res: SimulationResult, near: np.ndarray, collision_distance: float | None
) -> None:
    """The follower-leader distances (per follower when few), the closest, the collision line."""
    if near.shape[1] <= 12:
        for i in range(near.shape[1]):
            ax.plot(res.t, near[:, i], lw=0.8, color=_COLORS[i % len(_COLORS)])
    ax.plot(res.t, near.min(axis=1), color="k", lw=1.2, label="closest follower")
    if collision_distance is not None:
        ax.axhline(collision_distance, color="tab:red", lw=0.8, label="collision distance")
    ax.set_yscale("symlog", linthresh=0.1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|x_i - x_0|")
    ax.set_title(f"follower-leader distance (min {res.summary.min_leader_distance:.3g})")
    ax.legend(fontsize=7)


def graph_figure(res: SimulationResult) -> Figure:
    """The switching graph: follower edges, leader links and followers reaching the leader."""
    fig, (ax1, ax2) = new_figure(ncols=2, size=(5.0, 3.4))
    n = res.positions.shape[1] - 1
    ax1.step(res.t, res.edges, where="post", lw=1, label="follower-follower edges")
    ax1.step(res.t, res.leader_links, where="post", lw=1, label="leader links")
    ax1.set_xlabel("t (s)")
    ax1.set_ylabel("count")
    ax1.legend(fontsize=7)
    ax1.set_title("edges of the rho-disk graph")
    ax2.step(res.t, res.reachable, where="post", lw=1.2, color="tab:green")
    ax2.axhline(n, color="0.5", ls="--", lw=0.8)
    ax2.set_ylim(-0.5, n + 0.5)
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("followers with a path to the leader")
    ax2.set_title(f"connectivity ({n} followers)")
    return fig


def animation_frames(n_rows: int, t: np.ndarray, fps: int, seconds_per_second: float) -> list[int]:
    """Rows of the recording shown by an animation: one frame per ``seconds_per_second / fps``
    simulated seconds, always ending on the last row.

    Examples
    --------
    >>> animation_frames(601, np.linspace(0.0, 6.0, 601), fps=20, seconds_per_second=4.0)[:4]
    [0, 20, 40, 60]
    >>> animation_frames(601, np.linspace(0.0, 6.0, 601), 20, 4.0)[-1]
    600
    """
    dt_rec = float(t[1] - t[0]) if n_rows > 1 else 1.0
    stride = max(1, round(seconds_per_second / (fps * dt_rec)))
    frames = list(range(0, n_rows, stride))
    if frames[-1] != n_rows - 1:
        frames.append(n_rows - 1)
    return frames


def save_animation(
    scenario: Scenario,
    res: SimulationResult,
    path: str | Path,
    *,
    fps: int = 20,
    seconds_per_second: float = 4.0,
    dpi: int = 72,
) -> list[Path]:
    """Write ``animation.gif`` and, when ffmpeg is on the PATH, ``animation.mp4``.

    Frames are sampled so that one second of animation shows ``seconds_per_second`` simulated
    seconds. The static part (obstacles, the leader's path, axes) is rendered once; each frame
    restores it and draws only the agents (blitting on the Agg canvas), and the frames are
    encoded directly (Pillow, one shared 64-colour palette; ffmpeg reads raw RGB frames), so the
    cost per frame is that of drawing the points: the paper run's 300 frames take about a
    second, 10 000 followers a few seconds.

    Returns
    -------
    list of Path
        The files written (each atomically).
    """
    frames = _animation_images(scenario, res, fps, seconds_per_second, dpi)
    out = Path(path)
    written = [_write_gif(frames, out.with_suffix(".gif"), fps)]
    mp4 = _write_mp4(frames, out.with_suffix(".mp4"), fps)
    if mp4 is not None:
        written.append(mp4)
    return written


def _animation_images(
    scenario: Scenario, res: SimulationResult, fps: int, seconds_per_second: float, dpi: int
) -> list[np.ndarray]:
    """The frames as RGB arrays: the static background drawn once, the agents blitted."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig, ax = new_figure(size=(5.0, 5.0))
    canvas = FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    draw_workspace(ax, scenario.workspace)
    ax.plot(*as_xy(res.waypoints), "-", color="tab:red", lw=1, alpha=0.6)
    n = res.positions.shape[1] - 1
    pts = ax.scatter(*as_xy(res.positions[0, 1:]), s=14 if n <= 200 else 2, zorder=5, animated=True)
    (lead,) = ax.plot(*as_xy(res.positions[0, :1]), "*", color="k", ms=10, zorder=6, animated=True)
    label = ax.text(
        0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9, zorder=7, animated=True
    )
    ax.set_title(f"{scenario.name}: {n} followers")
    canvas.draw()  # the layout and the static background, once
    fig.set_layout_engine("none")
    background = canvas.copy_from_bbox(fig.bbox)

    def frame(k: int) -> np.ndarray:
        canvas.restore_region(background)
        pts.set_offsets(res.positions[k, 1:, :2])
        lead.set_data([res.positions[k, 0, 0]], [res.positions[k, 0, 1]])
        label.set_text(f"t = {res.t[k]:.1f} s")
        for artist in (pts, lead, label):
            ax.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    return [frame(k) for k in animation_frames(len(res.t), res.t, fps, seconds_per_second)]


def _write_gif(frames: list[np.ndarray], gif: Path, fps: int) -> Path:
    """The GIF: one 64-colour palette from the first frame, shared by all (atomically)."""
    from PIL import Image

    first = Image.fromarray(frames[0]).quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    images = [first] + [
        Image.fromarray(f).quantize(palette=first, dither=Image.Dither.NONE) for f in frames[1:]
    ]
    with atomic_path(gif) as tmp:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / fps),
            loop=0,
        )
    return gif


def _write_mp4(frames: list[np.ndarray], mp4: Path, fps: int) -> Path | None:
    """The MP4, from raw RGB frames piped to ffmpeg (atomically); None without ffmpeg."""
    import shutil
    import subprocess

    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        return None
    h, w = frames[0].shape[:2]
    with atomic_path(mp4) as tmp:
        cmd = [ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24"]
        cmd += ["-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"]
        cmd += ["-pix_fmt", "yuv420p", "-f", "mp4", str(tmp)]
        subprocess.run(cmd, input=b"".join(f.tobytes() for f in frames), check=True)
    return mp4
