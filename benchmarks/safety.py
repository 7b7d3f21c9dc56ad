"""The three ``control.safety`` modes (issue 19) end to end: potential fields, the CBF filter,
both.

Every run is ``leadfollow.simulate`` (the compiled step loop with the guard, the obstacles and
the filter at every RK4 stage) on a built-in scenario with ``control.safety`` set to ``apf``,
``cbf`` and ``apf+cbf`` (``D_s = control.safety_distance``, default 1; ``max_speed``: the
scenario's, else ``--max-speed``). Cases:

* ``paper``: the paper's run (4 followers), and with ``--seeds N`` the same over N spawn seeds
  (``followers.seed`` 0 .. N-1): the largest deficit below ``D_s`` over the runs without an
  infeasible step must stay within the RK4 bound (``cbf_separation_bound``);
* ``crowd``: the built-in crowd (100 followers at one per 6.25 area in grid slots);
* ``crowd-paper-law``: the crowd's density with the paper's law (no formation: every follower
  driven onto the leader, spawned at density 0.16 around it, direct leader information): the
  potential fields' failure case of issue 19;
* ``swarm``: the ``swarm`` scenario (1 000 followers);
* ``swarm10k``: ``swarm10k`` for ``--duration-10k`` simulated seconds (default 10): the
  per-step cost of the filter at 10 000 followers against the potential fields', back to back
  in this process;
* ``--unicycle paper,swarm`` (the default): the same cases with ``followers.model =
  "unicycle"`` (look-ahead 0.5), without limits and with ``--unicycle-limits V,W``
  (``followers.max_speed``, ``max_turn_rate``; default 2,2), under each mode; the extra column
  is the fraction of saturated steps. The distances are the look-ahead points' (the bodies are
  at least ``min pair - 2 d`` apart).

With ``--rounds N`` each case's modes run N times back to back, the order reversed every other
round, and the end of the case prints each filtered run's per-step cost over the apf run's of
the same round, and their median (what the machine gives moves by up to 1.6x from one minute to
the next here, so one pair says little).

Printed per run: the nearest follower pair and the nearest follower-leader pair, the steps
with two agents closer than ``D_s`` (``unsafe``), the infeasible steps (a relaxed QP at some
stage), the guaranteed separation (``bound``), the arrival, the per-step cost
(``summary.step_seconds``) and the wall time; a failed run prints its one line. Per-step costs
are what the machine gives at the time: run it alone.

Usage::

    python benchmarks/safety.py [--cases paper,crowd,crowd-paper-law,swarm,swarm10k]
        [--modes apf,cbf,apf+cbf] [--seeds 20] [--duration-10k 10] [--max-speed 3]
        [--cbf-alpha A] [--unicycle paper,swarm] [--unicycle-limits 2,2]
        [--cbf-update stage,step] [--rounds N]

Measured here (2-core machine, nothing else running; docs/scenarios.md has the discussion), as
nearest pair / nearest follower-leader / unsafe steps / infeasible steps / arrival / ms per step:

* paper: apf 1.4131 / 1.3188 / - / - / 29.91 s / 0.031; cbf 0.8167 / 0.7088 / 135 / 156 / none /
  0.048; apf+cbf 1.4179 / 0.7576 / 75 / 133 / none / 0.039 (the leader drives through the
  followers: infeasible steps; with the paper's law the filtered group jams and loses the leader);
* crowd: apf 1.3292 / 1.4638 / - / - / 106.38 s / 0.097; cbf 1.0010 / 0.9874 / 1317 / 59 /
  106.38 s / 0.253; apf+cbf 1.5582 / 1.1320 / 0 / 0 / 106.38 s / 0.254;
* crowd-paper-law: apf failed at t = 1.44 s (a jump of 3.06 > d_b); cbf 0.7762 / 0.7863 / 13573 /
  335 / none / 0.854; apf+cbf 1.0000 / 0.8734 / 12896 / 405 / none / 0.884;
* swarm: apf 1.8009 / 3.2304 / - / - / 81.52 s / 0.53; cbf 2.1597 / 1.6786 / 0 / 0 / 81.52 s /
  0.75 (alpha = 2: the trailing followers are filtered at every stage); apf+cbf 1.8224 / 1.0887
  / 0 / 159 / 81.52 s / 0.91;
* swarm10k, 10 s (the filter threaded over the rows cut to its pair reach, the clipped velocity
  checked first, one-active-row QPs projected, the per-agent loop without reference counting):
  apf 4.8-6.9 ms per step, cbf 9.0-12.1 at alpha = 2 (1.5-2.1x over 8 back-to-back pairs,
  median 1.7; the commit before: 11.7-13.2, alternating; 16.5 and 2.2-2.6x before that),
  0.93-1.13x at ``--cbf-alpha 20``, 0 infeasible steps, nearest pair 2.1184;
* unicycles (look-ahead 0.5; the filter keeps the points D_s + 2 d = 2 apart), as above plus the
  saturated fraction: paper apf 1.4131 / 1.3188 / - / - / 29.91 s / 0.034, 0 % (the single
  integrator's run); cbf 1.4083 / 1.2695 / 4017 / 271 / none / 0.062; with limits 2, 2: apf 1.3814 /
  0.0551 / - / - / none / 0.035, 25.9 % saturated (the slowed followers cannot get out of the
  leader's way); cbf 1.5661 / 0.3349 / 3968 / 229 / none / 0.093, 6.6 %. swarm apf 1.8009 /
  3.2304 / 81.52 s / 0.806, 0 %; cbf 2.0582 / 1.9344 / 4362 / 1387 / 96.37 s / 2.01 (every
  point pair >= 2: the bodies >= 1.058; the unsafe steps are those with two points closer than
  D_s + 2 d, the follower-leader pairs among them); with limits 2, 2: apf 1.8626 / 2.3370 /
  81.52 s / 1.04, 55.4 %; cbf 2.0378 / 1.7144 / 4841 / 1714 / 96.44 s / 2.10, 34.7 %;
* ``--cases "" --seeds 20``: 16 of the paper's 20 spawn seeds are admitted (4 have no path to the
  leader); with cbf 15 of them have infeasible steps, and the one without keeps every pair (leader
  included) at 1.0000 >= D_s; with apf+cbf 13 of 16, the others at 1.1223.
* ``--cbf-update stage,step`` (``control.cbf_update = "step"``: the filter once per step, held
  over it; the bound is D_s itself), the filtered rows again: paper cbf 0.8140 / 0.7215 / 133 /
  158 / none / 0.051; crowd cbf 1.0012 / 0.9896 / 930 / 59 / 106.38 s / 0.120 (0.304 at every
  stage in the same run; the unsafe steps are follower-leader pairs), apf+cbf 1.5488 / 1.1257 /
  0 / 0 / 106.38 s / 0.135; swarm cbf 2.1597 / 1.6790 / 0 / 0 / 81.52 s / 0.620 (0.897), apf+cbf
  1.8214 / 1.0912 / 0 / 156 / 81.52 s / 0.639; unicycles swarm cbf 2.0590 / 1.9380 / 2942 / 1376 /
  96.37 s / 0.666, with limits 2, 2 2.0439 / 1.7071 / 3932 / 1700 / 96.44 s / 0.821; the 20 seeds
  (the last update given) as above: 1.0000 and 1.1223. swarm10k at alpha = 2, cbf over apf back to
  back: 0.95-1.52x over 16 pairs with the CLI and this script (median 1.16; ``--rounds 4``:
  1.02, 1.13, 1.02, 1.09), at every stage 1.25-2.58x (median 1.68) in the same rounds.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from typing import Any

from leadfollow.sim.errors import SimulationError
from leadfollow.sim.scenario import load_scenario, with_overrides
from leadfollow.sim.simulate import simulate

from leadfollow.errors import InputError

MODES = ("apf", "cbf", "apf+cbf")
CASES = ("paper", "crowd", "crowd-paper-law", "swarm", "swarm10k")


def _case(name: str, args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """The built-in scenario and the overrides of a case."""
    if name == "crowd-paper-law":
        return "crowd", {
            "followers.formation": "none",
            "followers.spawn_box": [[-12.5, -12.5], [12.5, 12.5]],
            "followers.spawn_density": 0.16,
            "control.leader_info": "direct",
        }
    if name == "swarm10k":
        return "swarm10k", {"sim.duration": args.duration_10k}
    return name, {}


def _row(label: str, s: Any, wall: float) -> str:
    arrival = f"{s.arrival_time:.2f} s" if s.arrived else "none"
    bound = "-" if s.cbf_separation_bound is None else f"{s.cbf_separation_bound:.4f}"
    unsafe = "-" if s.unsafe_steps is None else str(s.unsafe_steps)
    infeasible = "-" if s.infeasible_steps is None else str(s.infeasible_steps)
    sat = "-" if s.saturated_fraction is None else f"{100 * s.saturated_fraction:.1f} %"
    return (
        f"{label:<34} {s.min_agent_distance:>8.4f} {s.min_leader_distance:>8.4f} {unsafe:>7} "
        f"{infeasible:>7} {bound:>7} {arrival:>10} {1e3 * s.step_seconds:>9.3f} {wall:>7.1f} "
        f"{sat:>7}"
    )


def _run(
    name: str, mode: str, args: argparse.Namespace, update: str = "stage", **extra: Any
) -> Any:
    """One run's summary and wall time, or the one line of its failure (``update``:
    ``control.cbf_update`` of the filtered modes)."""
    builtin, changes = _case(name, args)
    sc = load_scenario(builtin)
    changes = {**changes, "control.safety": mode, **extra}
    if mode != "apf" and sc.control.max_speed is None:
        changes["control.max_speed"] = args.max_speed
    if mode != "apf" and args.cbf_alpha is not None:
        changes["control.cbf_alpha"] = args.cbf_alpha
    if mode != "apf" and update != "stage":
        changes["control.cbf_update"] = update
    t0 = time.perf_counter()
    try:
        s = simulate(with_overrides(sc, changes)).summary
    except (SimulationError, InputError) as e:
        return None, f"failed: {e}", time.perf_counter() - t0
    return s, "", time.perf_counter() - t0


def _runs(args: argparse.Namespace) -> list[tuple[str, str]]:
    """The ``(mode, cbf_update)`` pairs to run: apf once, each filtered mode with each update."""
    updates = args.cbf_update.split(",")
    return [(m, u) for m in args.modes.split(",") for u in (["stage"] if m == "apf" else updates)]


def _label(*parts: str, update: str) -> str:
    """A row's label: the case, the body and the mode, then the update unless ``"stage"``."""
    return " / ".join((*parts, update) if update != "stage" else parts)


def _seeds(args: argparse.Namespace) -> None:
    """The paper over ``args.seeds`` spawn seeds with the filter (the last ``--cbf-update``
    given): the deficit below D_s."""
    update = args.cbf_update.split(",")[-1]
    for mode in ("cbf", "apf+cbf"):
        worst, runs, relaxed, failed = math.inf, 0, 0, 0
        bound = None
        for seed in range(args.seeds):
            s, _, _ = _run("paper", mode, args, update, **{"followers.seed": seed})
            if s is None:
                failed += 1
                continue
            runs += 1
            if s.infeasible_steps:
                relaxed += 1
                continue
            bound = s.cbf_separation_bound
            worst = min(worst, s.min_agent_distance, s.min_leader_distance)
        print(
            f"paper x {args.seeds} seeds, {mode}: {runs} ran ({failed} refused or failed), "
            f"{relaxed} with "
            f"infeasible steps; over the others the nearest pair (leader included) {worst:.4f} "
            f"against D_s = 1 and the follower bound {bound}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default="paper,crowd,crowd-paper-law,swarm")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--seeds", type=int, default=0, help="paper over this many spawn seeds")
    ap.add_argument("--duration-10k", type=float, default=10.0)
    ap.add_argument("--max-speed", type=float, default=3.0)
    ap.add_argument("--cbf-alpha", type=float, default=None, help="default: the scenario's")
    ap.add_argument("--unicycle", default="paper,swarm", help="cases run as unicycles too")
    ap.add_argument("--unicycle-limits", default="2,2", help="max_speed,max_turn_rate")
    ap.add_argument(
        "--cbf-update", default="stage", help="control.cbf_update of the filtered modes: "
        "stage, step or stage,step (each filtered mode run with each)",
    )  # fmt: skip
    ap.add_argument(
        "--rounds", type=int, default=1, help="run each case's modes this many times, the order "
        "reversed every other round, and print each filtered run's cost over the apf run's",
    )  # fmt: skip
    args = ap.parse_args()
    runs = _runs(args)
    print(
        f"{'case / mode':<34} {'min pair':>8} {'min ldr':>8} {'unsafe':>7} {'infeas':>7} "
        f"{'bound':>7} {'arrival':>10} {'ms/step':>9} {'wall s':>7} {'sat':>7}"
    )
    for name in filter(None, args.cases.split(",")):
        ratios: dict[str, list[float]] = {}
        for r in range(args.rounds):
            costs = {}
            for mode, update in runs if r % 2 == 0 else runs[::-1]:  # back to back, both orders
                s, why, wall = _run(name, mode, args, update)
                label = _label(name, mode, update=update)
                print(f"{label:<34} {why}" if s is None else _row(label, s, wall), flush=True)
                if s is not None:
                    costs[label] = s.step_seconds
            apf = costs.pop(_label(name, "apf", update="stage"), None)
            for label, cost in costs.items() if apf and args.rounds > 1 else ():
                ratios.setdefault(label, []).append(cost / apf)
        for label, rs in ratios.items():
            each = ", ".join(f"{x:.2f}" for x in rs)
            print(f"{label}: over apf {each}; median {statistics.median(rs):.2f}", flush=True)
    v, w = (float(x) for x in args.unicycle_limits.split(","))
    bodies = {
        "unicycle": {"followers.model": "unicycle"},
        f"unicycle {v:g},{w:g}": {
            "followers.model": "unicycle", "followers.max_speed": v, "followers.max_turn_rate": w
        },
    }  # fmt: skip
    for name in filter(None, args.unicycle.split(",")):
        for body, extra in bodies.items():
            for mode, update in runs:
                s, why, wall = _run(name, mode, args, update, **extra)
                label = _label(name, body, mode, update=update)
                print(f"{label:<34} {why}" if s is None else _row(label, s, wall), flush=True)
    if args.seeds:
        _seeds(args)


if __name__ == "__main__":
    main()
