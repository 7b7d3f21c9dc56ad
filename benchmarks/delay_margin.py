"""Simulated onset of instability under communication delay against the predicted tau*.

The "all" delay model (every position in the consensus term, the follower's own and the
leader's included, arrives tau late) on a fixed graph, the leader at rest, no repulsion, no
switching: per coordinate the linear delay system ``z_i' = A_g z_i + B_g w_i``,
``w = -k H x(t - tau)``, with the realisation of ``C(s)/s`` of
:meth:`leadfollow.consensus.controller.Controller.loop_state_space`, integrated by the reference
RK4 of ``tests/_dde.py`` (cubic Hermite history, order 4; tau a multiple of dt). The onset is
found by bisection over tau: a run is unstable when the envelope of its controller states
grows over the second half of the horizon (least-squares slope of the windowed log-maximum).
It is printed next to ``tau*`` of :func:`leadfollow.consensus.delay.delay_margin` (the exact
crossover-polynomial margin, minimised over the eigenvalues of H).

The paper's C(s) = 1/(0.05 s + 1)^2 and k = 1.5 (``sim/scenarios/paper.toml``), on

* the paper's initial disk graph of 4 followers
  (:func:`leadfollow.sim.analysis.scenario_graph`), and the path of 4 pinned at one end;
* 1 000 followers on a 40 x 25 grid (4-neighbour), the leader linked to the 25 followers of
  the first column; H sparse, the state ``(1000, 3)``, one sparse product per RK4 stage.

Usage::

    python benchmarks/delay_margin.py [--iterations 8] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.delay import delay_margin
from leadfollow.consensus.graph import adjacency_from_edges, grounded_laplacian_sparse
from leadfollow.sim.analysis import scenario_graph
from leadfollow.sim.scenario import load_scenario
from scipy import sparse

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _dde import is_unstable


def grid_adjacency(nx: int, ny: int) -> sparse.csr_array:
    """Leader (node 0) + an nx x ny 4-neighbour grid, the leader linked to the first column."""
    idx = np.arange(nx * ny).reshape(nx, ny) + 1
    edges = [(int(a), int(b)) for a, b in zip(idx[:-1].ravel(), idx[1:].ravel(), strict=True)]
    edges += [
        (int(a), int(b)) for a, b in zip(idx[:, :-1].ravel(), idx[:, 1:].ravel(), strict=True)
    ]
    edges += [(0, int(b)) for b in idx[0]]
    i, j = np.array(edges).T
    n = nx * ny + 1
    A = sparse.coo_array((np.ones(len(edges)), (i, j)), shape=(n, n))
    return sparse.csr_array(A + A.T)


def onset(
    c: Controller, k: float, A, tau_star: float, iterations: int, t_end: float, steps: int
) -> tuple[float, float, float, int]:
    """Bisection over tau in [0.9, 1.1] tau*: ``(onset, lo, hi, runs)``."""
    lo, hi = 0.9 * tau_star, 1.1 * tau_star
    runs = 0
    for end, want in ((lo, False), (hi, True)):
        got, rate = is_unstable(c, k, A, end, t_end=t_end, steps_per_tau=steps)
        runs += 1
        if got is not want:
            raise SystemExit(
                f"bracket failed at tau = {end:.6g}: unstable = {got}, rate {rate:.3g}"
            )
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        got, _ = is_unstable(c, k, A, mid, t_end=t_end, steps_per_tau=steps)
        runs += 1
        if got:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi), lo, hi, runs


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=8, help="bisection steps after the bracket")
    p.add_argument("--quick", action="store_true", help="skip the 1 000-follower grid")
    args = p.parse_args()
    sc = load_scenario("paper")
    c = Controller(sc.control.num, sc.control.den)
    k = sc.control.k
    graphs: list[tuple[str, object, float, int]] = [
        ("paper initial disk graph, N = 4", scenario_graph(sc)[1], 80.0, 20),
        (
            "path 0-1-2-3-4, N = 4",
            adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)]),
            30.0,
            40,
        ),
    ]
    if not args.quick:
        graphs.append(
            ("40 x 25 grid, first column pinned, N = 1000", grid_adjacency(40, 25), 40.0, 20)
        )
    print(f"{c}, k = {k:g}; 'all' delay model, leader at rest, no repulsion, fixed graph")
    head = (
        f"{'graph':46s} {'lambda_max':>10s} {'tau* (s)':>10s} {'onset (s)':>10s} "
        f"{'bracket (s)':>21s} {'onset/tau*':>10s} {'runs':>4s} {'wall':>7s}"
    )
    print(head)
    print("-" * len(head))
    for name, A, t_end, steps in graphs:
        H = grounded_laplacian_sparse(A) if sparse.issparse(A) else None
        if H is not None and H.shape[0] > 300:
            lam = np.linalg.eigvalsh(H.toarray())  # every eigenvalue: tau* exact over the spectrum
            r = delay_margin(c, k, lam)
        else:
            from leadfollow.consensus.graph import grounded_laplacian

            r = delay_margin(c, k, grounded_laplacian(np.asarray(A)))
        t0 = time.perf_counter()
        tau_on, lo, hi, runs = onset(c, k, A, r.tau, args.iterations, t_end, steps)
        wall = time.perf_counter() - t0
        print(
            f"{name:46s} {r.lambda_max:10.5f} {r.tau:10.6f} {tau_on:10.6f} "
            f"[{lo:9.6f}, {hi:9.6f}] {tau_on / r.tau:10.4f} {runs:4d} {wall:6.1f}s"
        )
        sys.stdout.flush()
        if abs(tau_on / r.tau - 1) > 0.05:
            raise SystemExit(f"{name}: onset {tau_on:.6g} not within 5 % of tau* = {r.tau:.6g}")
    print("every onset within 5 % of tau*")


if __name__ == "__main__":
    main()
