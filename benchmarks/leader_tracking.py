"""Following a moving leader with the three ``control.leader_info`` modes (issue 18), end to end.

Every run is ``leadfollow.simulate`` (the compiled step loop, repulsion, obstacles, the guard)
on a built-in scenario with ``control.leader_info`` set to ``direct``, ``observer`` and
``relay``, all at the same leader speed (the scenario's ``leader.gain``). Cases:

* ``straight``: ``swarm`` at 1 000 followers with no obstacles and the exact (straight) leader
  path sampled every ``--range`` units, at a low speed (``--straight-gain``, default 0.3, about
  0.1 units/s) so that the direct mode's trail stays within ``rho``. The direct mode's steady
  slot lag ``max_i |x_i - delta_i - x_0|`` (mean over the last ``--window`` seconds) is
  checked against ``v max(H^-1 1) / (k C(0))`` of the run's own graph at the window's end
  (:func:`leadfollow.consensus.leader_info.direct_lag`, ``v`` the leader's mean speed over the
  window; the leader's repulsion off: the linear loop the formula describes): within 5 %;
  the observer's and the relay's steady lags at most 1 % of the direct's;
* ``swarm``: the ``swarm`` scenario (1 000 followers, obstacles; its planned path is a straight
  line: the disks sit between the grid's rows, off the leader's line);
* ``corner``: ``swarm`` with one more disk on the leader's line (:data:`CORNER_OBSTACLE`), so
  that the path bends around it: the case for the peak lag after a bend;
* ``swarm10k``: the ``swarm10k`` scenario (10 000 followers; about 10-15 min of wall time per
  mode here: pass ``--cases swarm10k --modes relay`` for one).

Printed per run, from the recorded group lag ``|mean(x_i - delta_i) - x_0|``
(``SimulationResult.leader_lag``): the steady lag on straight stretches (median over recorded
rows whose leader heading changed by less than 2 degrees over the surrounding second, at
least 5 s after a bend), the peak lag in the path's bends and the 10 s after them (a bend: a
heading change of 2 degrees or more within a second; the exact shortest paths of ``swarm`` and
``swarm10k`` turn on arcs around the obstacles, a few degrees per second at the leader's
speed, rather than at sharp corners), the overshoot at the goal (how far the formation's centre
passes the goal along the last approach direction once the leader has reached it), the
arrival time, collision steps and wall time.

Usage::

    python benchmarks/leader_tracking.py [--cases straight,swarm,corner,swarm10k]
        [--modes direct,observer,relay] [--duration-straight 300] [--window 60]
        [--from-output DIR ...]

``--from-output DIR`` prints the same row for a finished ``leadfollow simulate --out DIR`` run
(``--cases ""`` to print only those), so a 10-minute ``simulate swarm10k`` need not be rerun.

Measured here (``--cases straight --modes direct,observer`` and the relay from an earlier run;
1 000 followers, 300 s, leader at 0.0958 units/s, window the last 60 s, shared 2-core machine):
direct slot lag 4.0794 against ``v max(H^-1 1) / (k C(0))`` = 4.0883 on the run's graph
(-0.22 %, within 5 %), centroid 3.8773 against 3.8857; observer 0.0066234 (0.162 % of the
direct's), relay 0.00022 (0.0054 %); wall 56 s and 105 s (direct, observer).

``--cases swarm,corner,swarm10k --duration 320`` (leader.gain = 3, about 1.5 units/s; the
swarm10k relay row by ``--from-output`` of a ``leadfollow simulate swarm10k`` run), as
steady lag / peak lag / overshoot / arrival / collisions:

* swarm: direct 56.6 / - / 0 / none (the group lost the leader) / 0; observer 13.69 / - / 13.2 /
  83.86 s / 0; relay 0.0168 / - / 0 / 81.52 s / 0;
* corner: direct failed at t = 42.96 s (a follower jumped 3.88 > d_b in one step); observer
  13.44 / 17.27 / 11.02 / 104.8 s / 0; relay 0.0441 / 0.2455 / 0 / 95.67 s / 0;
* swarm10k: direct failed at t = 144.8 s (a jump of 2.49 > d_b); observer 163.6 / - / - / none in
  320 s / 0 (1 487 s of wall at load 7); relay 0.0596 / - / 0 / 286.64 s / 0 (620 s of wall on a
  quiet machine, 10 min 24 s end to end with ``time leadfollow simulate swarm10k``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.leader_info import direct_lag
from leadfollow.consensus.neighbors import leader_links, radius_pairs
from leadfollow.sim.errors import SimulationError
from leadfollow.sim.scenario import load_scenario, with_overrides
from leadfollow.sim.simulate import simulate

#: the ``corner`` case's extra disk (x, y, r): between two grid rows like swarm's own disks,
#: on the leader's straight line, so that the planned path (clearance 5) bends around it
CORNER_OBSTACLE = (137.0, 101.75, 1.5)


def _heading(x0: np.ndarray) -> np.ndarray:
    step = np.diff(x0[:, :2], axis=0)
    h = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    return np.concatenate([h[:1], h])


def tracking_figures(res) -> dict[str, float]:
    """Steady lag on straight stretches, peak lag after corners, overshoot at the goal."""
    t = np.asarray(res.t)
    lag = np.asarray(res.leader_lag)
    x0 = np.asarray(res.positions[:, 0])
    dt_row = float(t[1] - t[0]) if len(t) > 1 else 1.0
    w = max(1, round(0.5 / dt_row))  # half a second each side
    moving = np.r_[np.linalg.norm(np.diff(x0, axis=0), axis=1) > 1e-6 * dt_row, False]
    head = _heading(x0)
    turn = np.abs(np.r_[head[w:] - head[:-w], np.zeros(w)])  # heading change over a second
    bend = moving & (turn >= math.radians(2))  # a corner or an arc around an obstacle
    since = np.full(len(t), np.inf)
    last = -np.inf
    for r in range(len(t)):
        if bend[r]:
            last = t[r]
        since[r] = t[r] - last
    straight = moving & ~bend & (since >= 5.0)
    steady = float(np.median(lag[straight])) if straight.any() else math.nan
    after = since <= 10.0  # in a bend, or within 10 s after one
    peak = float(lag[after].max()) if after.any() else math.nan
    goal = np.asarray(res.waypoints[-1])
    at_goal = np.linalg.norm(x0 - goal, axis=1) <= res.scenario.leader.waypoint_tolerance
    over = math.nan
    if at_goal.any():
        seg = goal - np.asarray(res.waypoints[-2] if len(res.waypoints) > 1 else x0[0])
        u = seg / max(np.linalg.norm(seg), 1e-12)
        offs = res.scenario.followers.offsets_array(res.scenario.dim)
        first = int(np.argmax(at_goal))
        centre = np.asarray(res.positions[first:, 1:]).mean(axis=1)
        if offs is not None:
            centre = centre - np.asarray(offs).mean(axis=0)
        over = max(0.0, float(((centre - goal) @ u).max()))
    return {"steady": steady, "peak": peak, "overshoot": over}


_HEADER = (
    f"{'mode':<9} {'steady lag':>10} {'peak lag':>9} {'overshoot':>9} {'arrival':>8} "
    f"{'collisions':>10} {'wall s':>7}"
)


def _fmt(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.4g}"


def run_case(case: str, mode: str, args: argparse.Namespace):
    over: dict = {"control.leader_info": mode}
    if case == "straight":
        over.update(
            {
                "workspace.obstacles": [],
                "planner.algorithm": "exact",
                "planner.range": args.range,
                "leader.gain": args.straight_gain,
                "sim.duration": args.duration_straight,
                "control.leader_repulsion": False,  # the linear loop the formula is about
            }
        )
        name = "swarm"
    elif case == "corner":  # swarm with one more disk on the leader's line: its path bends
        base = load_scenario("swarm")
        extra = {"center": list(CORNER_OBSTACLE[:2]), "radius": CORNER_OBSTACLE[2]}
        ws = base.workspace
        over["workspace.obstacles"] = [
            {"center": [float(v) for v in c], "radius": float(r)}
            for c, r in zip(ws.centers, ws.radii, strict=True)
        ] + [extra]
        name = "swarm"
    else:
        name = case
    if args.duration is not None and case != "straight":
        over["sim.duration"] = args.duration
    sc = with_overrides(load_scenario(name), over)
    t0 = time.perf_counter()
    res = simulate(sc)
    wall = time.perf_counter() - t0
    return sc, res, wall


def straight_checks(sc, res, args) -> dict[str, float]:
    """The direct mode's slot lag against v max(H^-1 1) / (k C(0)) over the last window."""
    t = np.asarray(res.t)
    keep = t >= t[-1] - args.window
    pos = np.asarray(res.positions)
    offs = np.asarray(sc.followers.offsets_array(sc.dim))
    slot = np.linalg.norm(pos[keep, 1:] - offs[None] - pos[keep, :1], axis=2).max(axis=1)
    x0 = pos[keep, 0]
    speed = float(np.linalg.norm(x0[-1] - x0[0]) / (t[keep][-1] - t[keep][0]))
    # the run's own graph at the end of the window (the leader's links move with it)
    x = pos[keep][-1, 1:]
    pairs = radius_pairs(x, sc.control.rho)
    mask = leader_links(x, pos[keep][-1, 0], sc.control.rho)
    c = sc.control
    pred = direct_lag(
        Controller.from_coefficients(c.num, c.den), c.k, speed, len(x), (pairs.i, pairs.j), mask
    )
    return {
        "slot_lag": float(slot.mean()),
        "slot_drift": float(slot[-1] - slot[0]),
        "centroid_lag": float(np.asarray(res.leader_lag)[keep].mean()),
        "speed": speed,
        "pred_slot": pred.lag_max,
        "pred_centroid": pred.lag_centroid,
    }


def from_output(out: str) -> tuple[str, SimpleNamespace, float]:
    """The figures' inputs from a ``leadfollow simulate --out DIR`` directory (its
    ``scenario.toml``, ``results.npz``, ``positions.npy`` and ``summary.json``): the mode, a
    result with the fields :func:`tracking_figures` reads, and the run's ``wall_seconds``."""
    d = Path(out)
    sc = load_scenario(d / "scenario.toml")
    rec = np.load(d / "results.npz")
    summary = json.loads((d / "summary.json").read_text())
    res = SimpleNamespace(
        t=rec["t"],
        leader_lag=rec["leader_lag"],
        positions=np.load(d / "positions.npy", mmap_mode="r"),
        waypoints=rec["waypoints"],
        scenario=sc,
        summary=SimpleNamespace(
            arrival_time=summary["arrival_time"], collisions=summary["collisions"]
        ),
    )
    return sc.control.leader_info, res, float(summary["wall_seconds"])


def _row(mode: str, res, wall: float) -> None:
    f = tracking_figures(res)
    s = res.summary
    arrival = math.nan if s.arrival_time is None else s.arrival_time
    print(
        f"{mode:<9} {_fmt(f['steady']):>10} {_fmt(f['peak']):>9} "
        f"{_fmt(f['overshoot']):>9} {_fmt(arrival):>8} {s.collisions:>10} "
        f"{wall:>7.1f}",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="straight,swarm")
    ap.add_argument("--modes", default="direct,observer,relay")
    ap.add_argument("--duration-straight", type=float, default=300.0)
    ap.add_argument("--duration", type=float, default=None, help="swarm cases (default: file)")
    ap.add_argument("--straight-gain", type=float, default=0.3)
    ap.add_argument("--range", type=float, default=0.2)
    ap.add_argument("--window", type=float, default=60.0)
    ap.add_argument(
        "--from-output",
        action="append",
        default=[],
        metavar="DIR",
        help="also print the row of a finished `leadfollow simulate --out DIR` run (repeatable)",
    )
    args = ap.parse_args()
    modes = args.modes.split(",")
    if args.from_output:
        print("== from output directories (wall: the run's wall_seconds)")
        print(_HEADER)
        for out in args.from_output:
            mode, res, wall = from_output(out)
            _row(mode, res, wall)
    for case in args.cases.split(",") if args.cases else ():
        print(f"== {case}")
        print(_HEADER)
        checks: dict[str, dict[str, float]] = {}
        for mode in modes:
            t0 = time.perf_counter()
            try:
                sc, res, wall = run_case(case, mode, args)
            except SimulationError as err:  # the run failed: a row saying how, then go on
                print(f"{mode:<9} failed after {time.perf_counter() - t0:.1f} s: {err}", flush=True)
                continue
            _row(mode, res, wall)
            if case == "straight":
                checks[mode] = straight_checks(sc, res, args)
        if case == "straight" and checks:
            for mode, c in checks.items():
                print(
                    f"  {mode:<9} slot lag {c['slot_lag']:.5g} (drift {c['slot_drift']:+.2g} over "
                    f"the window), centroid {c['centroid_lag']:.5g}; speed {c['speed']:.4g}"
                )
            if "direct" in checks:
                d = checks["direct"]
                err = d["slot_lag"] / d["pred_slot"] - 1
                print(
                    f"  direct: v max(H^-1 1)/(k C(0)) = {d['pred_slot']:.5g}, measured "
                    f"{d['slot_lag']:.5g} ({100 * err:+.2f} %; within 5 %: {abs(err) <= 0.05}); "
                    f"centroid predicted {d['pred_centroid']:.5g}"
                )
                for mode in ("observer", "relay"):
                    if mode in checks:
                        r = checks[mode]["slot_lag"] / d["slot_lag"]
                        print(
                            f"  {mode}: slot lag {100 * r:.3g} % of the direct's "
                            f"(at most 1 %: {r <= 0.01})"
                        )


if __name__ == "__main__":
    main()
