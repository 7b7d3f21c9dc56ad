"""Cost of the gain analysis (``leadfollow gain`` and the check before a run) against N.

For the built-in ``swarm`` scenario rescaled to N followers (``followers.count``; the spawn box
keeps the density, 1 follower per 9 area), prints per N the wall and process CPU time of each
part: spawning the followers (:func:`leadfollow.sim.scenario.initial_positions`), the initial
disk graph (:func:`leadfollow.sim.analysis.scenario_graph`, sparse above ``DENSE_LIMIT``), the
whole :func:`leadfollow.sim.analysis.analyse_scenario` without and with the switching
certificate, and the number of SDP solves of the certificate (bounded bisection). Also
lambda_max, how it was obtained (dense / lanczos) and the Gershgorin bound, and k*. The machine
is shared: CPU time is the steadier number. The process-level import cost (``control``,
``cvxpy``, ~2-5 s on a loaded machine) is not included; run ``time leadfollow gain swarm
--followers N`` for the end-to-end figure.

Usage::

    python benchmarks/gain_scaling.py [--sizes 100,1000,2000,10000]
"""

from __future__ import annotations

import argparse
import time

from leadfollow.sim.analysis import analyse_scenario, scenario_graph
from leadfollow.sim.scenario import initial_positions, load_scenario, with_overrides


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="100,1000,2000,10000")
    args = p.parse_args()
    base = load_scenario("swarm")
    analyse_scenario(with_overrides(base, {"followers.count": 50}))  # warm imports and caches
    head = (
        f"{'N':>6} {'spawn s':>8} {'graph s':>8} {'no-sw s':>8} {'cpu':>6} {'full s':>7} "
        f"{'cpu':>6} {'solves':>6} {'lambda_max':>10} {'method':>8} {'gersh':>6} {'k*':>7} "
        f"{'k_cert':>8}"
    )
    print(head)
    for n in (int(v) for v in args.sizes.split(",")):
        sc = with_overrides(base, {"followers.count": n})
        _, ws, _ = _timed(lambda sc=sc: initial_positions(sc))
        _, wg, _ = _timed(lambda sc=sc: scenario_graph(sc))
        _, w1, c1 = _timed(lambda sc=sc: analyse_scenario(sc, switching=False))
        a, w2, c2 = _timed(lambda sc=sc: analyse_scenario(sc))
        r = a.report
        print(
            f"{n:>6} {ws:>8.3f} {wg:>8.3f} {w1:>8.3f} {c1:>6.2f} {w2:>7.3f} {c2:>6.2f} "
            f"{r.switching_solves:>6} {r.lambda_max:>10.5g} {r.lambda_method:>8} "
            f"{r.lambda_gershgorin:>6.0f} {r.k_star:>7.4g} {r.k_certified_switching:>8.4g}"
        )


if __name__ == "__main__":
    main()
