"""Cost of the CBF safety filter (leadfollow.consensus.cbf, issue 19): one agent's exact QP,
and the all-agents driver at 10 000 followers against an APF repulsion pass on the same lists.

Per-agent QP: ``qp_project_many`` over a batch of seeded random instances with ``m`` = 5, 20,
50 rows in 2-D and 3-D (rows through a random feasible point with exponential slack, the
nominal velocity 3 units off it, so several rows are active; and a "mostly free" batch where
the nominal velocity is feasible, the common case of a swarm cruising apart), nanoseconds per
solve, best of ``--repeat``.

Driver: ``N`` followers on the swarm10k grid (spacing 3.5, jitter 0.3, seeded), the
``rho``-neighbour pairs (rho = 10.5, swarm10k's) from ``scipy.spatial.cKDTree.query_pairs``,
then per call (one RK4 stage):

* ``filter_kernel`` (the CBF driver; D_s = 2, alpha = 1, speed limit 2, the obstacle-free
  case) with two nominal fields: ``cruise`` (all move alike, 0.5 units/s, plus 0.05 noise: few
  active rows) and ``squeeze`` (every follower heads for the centre at 1 unit/s: many active
  rows);
* ``neighbour_csr`` (the CSR list, once per Verlet rebuild, not per stage);
* APF repulsion (eqs. 7 and 9, d_b = 2, mu_b = 80) over the same pairs in vectorised NumPy
  (distances, cut-off, ``np.add.at`` both ways), and the compiled ``kernels.edge_sums`` (the
  consensus + repulsion edge pass of today's step, the number the 1.5x target compares with).

    .venv/bin/python benchmarks/cbf_qp.py [--agents 10000] [--repeat 5] [--batch 20000]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from leadfollow.consensus.adjacency import neighbour_csr
from leadfollow.consensus.cbf import CBFParams, filter_kernel, qp_project_many
from leadfollow.consensus.kernels import edge_sums
from scipy.spatial import cKDTree


def instances(rng, batch, m, d, free):
    A = rng.normal(size=(batch, m, d))
    xf = rng.normal(size=(batch, d))
    slack = rng.exponential(0.5, size=(batch, m))
    b = np.einsum("bmd,bd->bm", A, xf) - slack * np.linalg.norm(A, axis=2)
    u = xf if free else xf + 3.0 * rng.normal(size=(batch, d))
    return np.ascontiguousarray(u), A, b


def best(fn, repeat):
    """Best of ``repeat`` calls, in this thread's CPU time (the machine may be shared: CPU
    time of single-threaded code is what the step pays)."""
    out = math.inf
    for _ in range(repeat):
        t = time.thread_time()
        fn()
        out = min(out, time.thread_time() - t)
    return out


def per_agent(repeat, batch):
    rng = np.random.default_rng(0)
    print("per-agent QP (qp_project_many), ns per solve, best of", repeat, "(thread CPU time)")
    print(f"{'d':>2} {'m':>3} {'active rows':>12} {'ns (active)':>12} {'ns (u_nom free)':>16}")
    for d in (2, 3):
        for m in (5, 20, 50):
            row = []
            for free in (False, True):
                u, A, b = instances(rng, batch, m, d, free)
                hard = np.zeros((batch, m), dtype=np.bool_)
                out = np.empty((batch, d))
                st = np.empty(batch, dtype=np.int8)
                qp_project_many(u[:2], A[:2], b[:2], hard[:2], 1e6, out[:2], st[:2])  # compile
                total = qp_project_many(u, A, b, hard, 1e6, out, st)
                t = best(lambda: qp_project_many(u, A, b, hard, 1e6, out, st), repeat)  # noqa: B023
                row.append((total / batch, 1e9 * t / batch))
            print(f"{d:>2} {m:>3} {row[0][0]:>12.2f} {row[0][1]:>12.0f} {row[1][1]:>16.0f}")


def apf_numpy(x, i, j, d_b, mu_b):
    dx = x[i] - x[j]
    r = np.sqrt(np.einsum("ed,ed->e", dx, dx))
    near = r <= d_b
    rr = np.maximum(r[near], 1e-3 * d_b)
    f = (mu_b * (1.0 / rr - 1.0 / d_b) / rr**2)[:, None] * dx[near]
    out = np.zeros_like(x)
    np.add.at(out, i[near], f)
    np.add.at(out, j[near], -f)
    return out


def driver(n, repeat):
    rng = np.random.default_rng(1)
    side = math.ceil(math.sqrt(n))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side), indexing="ij"), -1).reshape(-1, 2)
    x = g[:n] * 3.5 + rng.uniform(-0.3, 0.3, (n, 2))
    rho = 10.5
    t = time.perf_counter()
    pairs = cKDTree(x).query_pairs(rho, output_type="ndarray").astype(np.int64)
    ci, cj = np.ascontiguousarray(pairs[:, 0]), np.ascontiguousarray(pairs[:, 1])
    t_pairs = time.perf_counter() - t
    xt = np.ascontiguousarray(x.T)
    neighbour_csr(np.zeros(1, np.int64), np.ones(1, np.int64), 2)  # compile
    t_csr = best(lambda: neighbour_csr(ci, cj, n), repeat)
    ptr, idx = neighbour_csr(ci, cj, n)
    p = CBFParams(safety_distance=2.0, alpha=1.0, radius=rho, max_speed=2.0).pack()
    centre = x.mean(0)
    to_c = centre - x
    fields = {
        "cruise": np.array([0.5, 0.2]) + 0.05 * rng.normal(size=(n, 2)),
        "squeeze": to_c / np.maximum(np.linalg.norm(to_c, axis=1, keepdims=True), 1e-9),
    }
    e0 = np.empty(0)
    none_c, none_r = np.empty((0, 2)), np.empty(0)
    out = np.empty((2, n))
    st = np.empty(n, dtype=np.int8)
    act = np.empty(n, dtype=np.int64)
    viol = np.empty(n)
    deg = 2 * len(ci) / n
    print(f"\ndriver at N = {n}: {len(ci)} pairs within rho = {rho} ({deg:.1f} neighbours "
          f"per agent; KD-tree {1e3 * t_pairs:.1f} ms)")  # fmt: skip
    print(f"  neighbour_csr (once per list rebuild): {1e3 * t_csr:.2f} ms")
    rows = {}
    for name, u in fields.items():
        ut = np.ascontiguousarray(u.T)
        args = (xt, ut, ptr, idx, e0, e0, none_c, none_r, e0, e0, p, out, st, act, viol)
        filter_kernel(*args)
        t = best(lambda: filter_kernel(*args), repeat)  # noqa: B023
        rows[name] = t
        print(f"  filter_kernel [{name:>7}]: {1e3 * t:7.2f} ms per call "
              f"({1e9 * t / n:.0f} ns/agent; mean active {act.mean():.2f}, "
              f"max active {act.max()}, relaxed {int((st != 0).sum())})")  # fmt: skip
    t_apf = best(lambda: apf_numpy(x, ci, cj, 2.0, 80.0), repeat)
    edge_sums(x[:3], ci[:0], cj[:0], rho, 80.0, 2.0)  # compile
    t_edge = best(lambda: edge_sums(x, ci, cj, rho, 80.0, 2.0), repeat)
    print(f"  APF repulsion, vectorised NumPy:      {1e3 * t_apf:7.2f} ms per call")
    print(f"  kernels.edge_sums (consensus + u_b): {1e3 * t_edge:7.2f} ms per call")
    for name, t in rows.items():
        print(
            f"  ratio filter [{name}] / NumPy APF = {t / t_apf:.2f}, / edge_sums = {t / t_edge:.2f}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--batch", type=int, default=20000)
    a = ap.parse_args()
    per_agent(a.repeat, a.batch)
    driver(a.agents, a.repeat)


if __name__ == "__main__":
    main()
