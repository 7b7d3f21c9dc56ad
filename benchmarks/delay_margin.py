"""Simulated onset of instability under communication delay against the predicted tau*,
through the product loop (``leadfollow.sim.simulate``, compiled step loop, ``control.delay``).

The experiment is :func:`leadfollow.sim.delay_onset.delay_onset` (its module docstring: the
"all" delay model on a fixed graph, the leader at rest, no repulsion, no switching; the
followers held in formation around their start, 0.01 off their slots; a run unstable when the
largest slot error over its last tenth exceeds the largest over the tenth after its middle).
The onset is found by bisection over tau between 0.8 tau* and 1.2 tau* (both ends checked),
20 s runs at dt = 0.01, and printed next to the predicted ``tau*`` (exact crossover
polynomial, :func:`leadfollow.consensus.delay.delay_margin`; what ``scenario check`` prints).

Graphs, with the paper's C(s) = 1/(0.05 s + 1)^2 and k = 1.5:

* the paper's 4 followers (its initial disk graph);
* 1 000 followers on a 40 x 25 grid of spacing 5 (rho = 6: 4-neighbour), the leader beside a
  corner.

And the static limit: C(s) = 1 on the paper's graph, tau* = pi / (2 k lambda_max)
(Olfati-Saber and Murray), and a very fast lag ``1/(eps s + 1)^2`` from the analysis.

Usage::

    python benchmarks/delay_margin.py [--iterations 5] [--quick]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from leadfollow.consensus.delay import delay_margin
from leadfollow.consensus.graph import grounded_laplacian
from leadfollow.sim.analysis import scenario_graph
from leadfollow.sim.delay_onset import (
    FollowerLayout,
    delay_onset,
    grid_layout,
    onset_scenario,
    paper_layout,
)

PAPER_C = ([1.0], [0.0025, 0.1, 1.0])


def report(
    name: str, controller: tuple[list[float], list[float]], layout: FollowerLayout, iterations: int
) -> float:
    t0 = time.perf_counter()
    r = delay_onset(controller, 1.5, layout, iterations=iterations, dt=0.01, duration=20.0)
    print(
        f"{name:<28} lambda_max {r.lambda_max:8.4f}  tau* {r.tau_star:.5f} s  onset "
        f"{r.onset:.5f} s  ({100 * r.relative_error:+.2f} %, bracket "
        f"+-{100 * r.bracket_error:.2f} %)  {time.perf_counter() - t0:.0f} s"
    )
    return r.relative_error


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=5, help="bisection steps (default 5)")
    ap.add_argument("--quick", action="store_true", help="the 4-follower graphs only")
    args = ap.parse_args()
    paper = paper_layout()
    errs = [
        report("paper C(s), 4 followers", PAPER_C, paper, args.iterations),
        report("C(s) = 1, 4 followers", ([1.0], [1.0]), paper, args.iterations),
    ]
    if not args.quick:
        errs.append(report("paper C(s), 1000 on a grid", PAPER_C, grid_layout(), args.iterations))
    print(f"largest |onset / tau* - 1| = {100 * max(abs(e) for e in errs):.2f} % (target 5 %)")
    _, A = scenario_graph(onset_scenario(PAPER_C, 1.5, paper))
    lam = float(np.linalg.eigvalsh(grounded_laplacian(A))[-1])
    classical = math.pi / (2 * 1.5 * lam)
    for eps in (1e-2, 1e-3, 1e-4):
        tau = delay_margin(([1.0], [eps * eps, 2 * eps, 1.0]), 1.5, [lam]).tau
        print(
            f"C(s) = 1/({eps:g} s + 1)^2: tau* = {tau:.6f} s, pi/(2 k lambda_max) = "
            f"{classical:.6f} s ({100 * (tau / classical - 1):+.3f} %)"
        )


if __name__ == "__main__":
    main()
