"""Simulated onset of instability under communication delay against the predicted tau*,
through the product loop (``leadfollow.sim.simulate``, compiled step loop, ``control.delay``).

The "all" delay model on a fixed graph, the leader at rest, no repulsion, no switching: each
scenario holds its followers in formation around their start (``followers.offsets`` = the
start positions relative to the leader, so the equilibrium *is* the start and the rho-disk
graph stays the initial one), starts them 0.01 off their slots, sets ``mu_b = mu_c = 0``, no
obstacles, and a leader gain of 1e-12 (at rest). A run is unstable when the largest slot
error over the last tenth of the run exceeds the largest over the tenth after its middle
(the fast modes' transient is over by then). The onset is found by bisection over tau
between 0.8 tau* and 1.2 tau* (both ends checked), and printed next to ``tau*`` of
``leadfollow.sim.delay_check.delay_report`` (exact crossover polynomial; what
``scenario check`` prints). Runs above tau* pass ``allow_unstable_gain`` (the admission
refuses them otherwise, and the guard warns once).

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
import warnings
from typing import Any

import numpy as np
from leadfollow.consensus.delay import delay_margin, mode_delay_margin
from leadfollow.consensus.graph import grounded_laplacian
from leadfollow.sim.admission import scenario_delay
from leadfollow.sim.analysis import scenario_graph
from leadfollow.sim.scenario import initial_positions, load_scenario, scenario_from_dict
from leadfollow.sim.simulate import simulate

PAPER_C = ([1.0], [0.0025, 0.1, 1.0])


def formation_scenario(
    leader: np.ndarray, slots: np.ndarray, num: list[float], den: list[float], k: float, dt: float
) -> dict[str, Any]:
    """A fixed-graph delay experiment: followers held at ``leader + slots``, perturbed."""
    rng = np.random.default_rng(7)
    pos = leader + slots + rng.normal(scale=0.01, size=slots.shape)
    lo = np.minimum(pos.min(axis=0), leader) - 20.0
    hi = np.maximum(pos.max(axis=0), leader) + 20.0
    return {
        "name": "delay-onset",
        "workspace": {"bounds": [lo.tolist(), hi.tolist()]},
        "leader": {
            "start": leader.tolist(),
            "goal": (leader + np.array([0.0, 10.0])).tolist(),
            "gain": 1e-12,
        },
        "planner": {"algorithm": "exact"},
        "followers": {
            "count": len(slots),
            "positions": pos.tolist(),
            "offsets": slots.tolist(),
        },
        "control": {
            "k": k,
            "controller": {"num": num, "den": den},
            "mu_b": 0.0,
            "mu_c": 0.0,
            "leader_repulsion": False,
            "delay_model": "all",
        },
        "sim": {"dt": dt, "duration": 20.0},
    }


def growth(data: dict[str, Any], tau: float, duration: float) -> float:
    """Late over mid-run largest slot error of one run with delay ``tau``."""
    d = {**data, "control": {**data["control"], "delay": tau}}
    d["sim"] = {**data["sim"], "duration": duration}
    sc = scenario_from_dict(d)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate(sc, allow_unstable_gain=True)
    slots = np.asarray(sc.followers.offsets_array(sc.dim))
    dev = np.abs(res.positions[:, 1:] - res.positions[:, :1] - slots).max(axis=(1, 2))
    m = max(1, len(dev) // 10)
    return float(dev[-m:].max() / dev[5 * m : 6 * m].max())


def onset(data: dict[str, Any], tau_star: float, iterations: int, duration: float) -> float:
    """Bisection over tau between 0.8 tau* (stable) and 1.2 tau* (unstable)."""
    lo, hi = 0.8 * tau_star, 1.2 * tau_star
    g_lo, g_hi = growth(data, lo, duration), growth(data, hi, duration)
    if not (g_lo < 1.0 < g_hi):
        raise SystemExit(f"bracket failed: growth {g_lo:.3g} at 0.8 tau*, {g_hi:.3g} at 1.2")
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if growth(data, mid, duration) > 1.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def paper_graph() -> tuple[np.ndarray, np.ndarray]:
    sc = load_scenario("paper")
    leader = np.asarray(sc.leader.start, dtype=float)
    return leader, initial_positions(sc) - leader


def grid_graph(nx: int = 40, ny: int = 25, spacing: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    gx, gy = np.meshgrid(np.arange(nx) * spacing, np.arange(ny) * spacing, indexing="ij")
    slots = np.stack([gx.ravel(), gy.ravel()], axis=1) + np.array([3.0, 3.0])
    return np.zeros(2), slots  # the leader 4.2 from the corner follower: one pin


def report(name: str, data: dict[str, Any], iterations: int, duration: float) -> float:
    t0 = time.perf_counter()
    sc = scenario_from_dict(data)
    r = scenario_delay(sc)
    if r is not None:
        tau_star, lam = r.tau_star, r.lambda_max
    else:  # C(s) = 1 is not SNI (GM of 1/s is infinite): the one-mode margin, pi / (2 K)
        _, A = scenario_graph(sc)
        lam = float(np.linalg.eigvalsh(grounded_laplacian(A))[-1])
        c = sc.control
        tau_star = mode_delay_margin((list(c.num), list(c.den)), c.k * lam).tau
    found = onset(data, tau_star, iterations, duration)
    err = found / tau_star - 1.0
    print(
        f"{name:<28} lambda_max {lam:8.4f}  tau* {tau_star:.5f} s  onset "
        f"{found:.5f} s  ({100 * err:+.2f} %, bracket +-{20 / 2**iterations:.2f} %)  "
        f"{time.perf_counter() - t0:.0f} s"
    )
    return err


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=5, help="bisection steps (default 5)")
    ap.add_argument("--quick", action="store_true", help="the 4-follower graphs only")
    args = ap.parse_args()
    leader, slots = paper_graph()
    errs = [
        report(
            "paper C(s), 4 followers",
            formation_scenario(leader, slots, *PAPER_C, 1.5, 0.01),
            args.iterations,
            20.0,
        ),
        report(
            "C(s) = 1, 4 followers",
            formation_scenario(leader, slots, [1.0], [1.0], 1.5, 0.01),
            args.iterations,
            20.0,
        ),
    ]
    if not args.quick:
        gl, gs = grid_graph()
        errs.append(
            report(
                "paper C(s), 1000 on a grid",
                formation_scenario(gl, gs, *PAPER_C, 1.5, 0.01),
                args.iterations,
                20.0,
            )
        )
    print(f"largest |onset / tau* - 1| = {100 * max(abs(e) for e in errs):.2f} % (target 5 %)")
    _, A = scenario_graph(
        scenario_from_dict(formation_scenario(leader, slots, *PAPER_C, 1.5, 0.01))
    )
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
