"""Wall time per RK4 step of the closed loop for 4 ... 10 000 followers at the paper's density.

The paper spawns 4 followers in an 8 x 8 box (rho = 6, d_b = d_c = 2, mu = 80); here the box
side grows as ``8 sqrt(N / 4)`` so the density (1/16 per unit area, about 7 neighbours within
rho) stays constant. Followers start on a jittered lattice (no pair closer than 1, none within
d_c/2 of an obstacle) so that the run stays finite; four obstacles of radius 3 sit inside the
box; ``C(s) = 1 / (0.01 s^2 + 0.2 s + 1)``, k = 0.5, RK4 with dt = 0.005; ``check_finite`` is
called after every step and is part of the timed step.

Two neighbour modes are timed:

* ``fresh``  — the graph is searched afresh in every RHS evaluation: a KD-tree build and
  ``query_pairs(rho)`` on the NumPy backend, the compiled cell list on the numba backend;
* ``verlet`` — a Verlet list of reach ``rho + skin`` refreshed once per step when stale
  (``leadfollow.consensus.neighbors.refresh_candidates``, as ``leadfollow.sim.simulate`` does);
  each RHS still uses
  exactly the edges within rho of its own positions. Rebuild cost is included.

and any of the backends of ``leadfollow.sim.dynamics.rhs`` (``--backend``): ``numpy`` (vectorised
laws,
KD-tree rebuilds), ``numba`` (fused compiled kernel, cell-list rebuilds) and ``auto`` (what a
run uses: numba from ``leadfollow.consensus.numerics.COMPILED_MIN_AGENTS`` followers on). Each row
reports the
mean wall time per step of the best repeat, its median, the mean process CPU time per step
(other jobs share the cores: CPU time is the steadier number), ns per agent-step and the peak
of NumPy's allocations during one step (``tracemalloc``; the kernels allocate only a few bytes
themselves, every array they fill comes from NumPy).

``--first-call`` measures what the compiled path costs a new process: importing numba and the
kernels, then the first Verlet rebuild and the first RHS at N = 1000 (2-D), with a cold cache
(an empty ``NUMBA_CACHE_DIR``: everything is compiled) and then a warm one (loaded from disk).

Run ``python benchmarks/sim_scaling.py [--sizes 4 100 1000 10000] [--backend numpy numba]
[--tune-malloc] [--first-call]``. ``--tune-malloc`` raises glibc's trim/mmap thresholds
(``mallopt``) so that the temporaries of each evaluation are not returned to the kernel and
page-faulted back every time (expensive in this VM); it changes nothing else.

Examples
--------
>>> rows = run(sizes=(4,), steps=2, repeats=1, modes=("fresh",), backends=("numpy",))
>>> rows[0]["n"], rows[0]["mode"], rows[0]["backend"]
(4, 'fresh', 'numpy')
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from leadfollow.consensus.backend import kernels_for
from leadfollow.consensus.neighbors import refresh_candidates
from leadfollow.consensus.numerics import build_tree
from leadfollow.consensus.params import ProtocolParams
from leadfollow.sim.dynamics import State, rhs
from leadfollow.sim.integrator import check_finite, max_stable_dt_hint, rk4_step

__all__ = ["first_call_cost", "run", "scenario", "tune_malloc"]

RHO, D_B, D_C, MU = 6.0, 2.0, 2.0, 80.0
DT = 0.005
SKIN = 1.0


def tune_malloc() -> bool:
    """Keep freed memory in the process (glibc ``mallopt``); ``False`` if unavailable."""
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    big = 1 << 30
    return bool(libc.mallopt(m_trim_threshold, big)) and bool(libc.mallopt(m_mmap_threshold, big))


def scenario(n: int, seed: int = 0) -> tuple[State, ProtocolParams, np.ndarray]:
    """Spawn ``n`` followers at the paper's density; returns (state, params, leader target)."""
    rng = np.random.default_rng(seed)
    side = 8.0 * math.sqrt(n / 4.0)
    m = 4
    radii = np.full(m, 3.0) if n >= 100 else np.full(m, 1.0)
    centers = rng.uniform(0.15 * side, 0.85 * side, (m, 2))
    g = math.ceil(math.sqrt(1.3 * n)) + 1  # extra sites replace the ones near obstacles
    spacing = side / g
    grid = np.stack(np.meshgrid(np.arange(g), np.arange(g), indexing="ij"), -1).reshape(-1, 2)
    jitter = rng.uniform(-0.3, 0.3, grid.shape) * spacing  # pairs >= 0.4 spacing apart
    pts = (grid + 0.5) * spacing + jitter
    clear = np.sqrt(((pts[:, None, :] - centers[None]) ** 2).sum(-1)) - radii
    free = pts[np.all(clear > D_C / 2, axis=1)]
    assert len(free) >= n, "not enough free lattice sites"
    pts = free[np.sort(rng.choice(len(free), n, replace=False))]
    params = ProtocolParams.from_transfer_function(  # python-control's C(s), as the runs
        [1.0],
        [0.01, 0.2, 1.0],
        k=0.5,
        rho=RHO,
        d_b=D_B,
        d_c=D_C,
        mu_b=MU,
        mu_c=MU,
        gamma=0.2,
        leader_gain=1.0,
        centers=centers,
        radii=radii,
    )
    x0 = np.array([side / 2, side / 2])
    return State.pack(x0, pts, nc=params.nc), params, np.array([side, side])


def _time_steps(state, params, target, steps, mode, skin, backend):
    nb = None
    rebuilds = 0
    times = []
    cpu = []
    method = "tree" if backend == "numpy" else "auto"
    for _ in range(steps):
        t0 = time.perf_counter()
        c0 = time.process_time()
        if mode == "verlet":
            new = refresh_candidates(nb, state.x, params.rho, skin, method=method)
            rebuilds += new is not nb
            nb = new

        def f(t, y, nb=nb):
            return rhs(t, y, params, target, neighbors=nb, backend=backend)

        new_state = rk4_step(f, 0.0, state, DT)
        check_finite(new_state, 0.0, previous=state, max_step=params.d_b, dt=DT)
        state = new_state
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return state, np.array(times), np.array(cpu), rebuilds


def run(
    sizes=(4, 100, 1000, 10000),
    steps=None,
    repeats=3,
    modes=("fresh", "verlet"),
    quiet=True,
    skin=SKIN,
    backends=("auto",),
) -> list[dict]:
    """Time every (size, backend, mode); returns one dict per row (printed unless ``quiet``).

    ``backend`` in a row is the path actually taken (``auto`` resolved by size).
    """
    rows = []
    for n in sizes:
        state0, params, target = scenario(n)
        nsteps = steps or int(min(400, max(20, 2e5 / n)))
        tree = build_tree(state0.x)
        n_edges = len(tree.query_pairs(RHO, output_type="ndarray"))
        for requested in backends:
            backend = "numba" if kernels_for(n, requested) is not None else "numpy"
            for mode in modes:
                _time_steps(state0, params, target, 2, mode, skin, backend)  # warm-up
                best = None
                for _ in range(repeats):
                    _, times, cpu, rebuilds = _time_steps(
                        state0, params, target, nsteps, mode, skin, backend
                    )
                    mean = float(times.mean())  # includes the Verlet rebuilds
                    if best is None or mean < best[0]:
                        best = (mean, float(np.median(times)), float(cpu.mean()), rebuilds)
                tracemalloc.start()
                _time_steps(state0, params, target, 1, mode, skin, backend)
                peak = tracemalloc.get_traced_memory()[1]
                tracemalloc.stop()
                mean, med, cpu_mean, rebuilds = best
                rows.append(
                    dict(
                        n=n,
                        mode=mode,
                        backend=backend,
                        steps=nsteps,
                        ms_step=mean * 1e3,
                        ms_median=med * 1e3,
                        ms_cpu=cpu_mean * 1e3,
                        ns_agent=mean / n * 1e9,
                        ns_agent_cpu=cpu_mean / n * 1e9,
                        edges=n_edges,
                        degree=2 * n_edges / n,
                        rebuilds=rebuilds,
                        peak_mb=peak / 2**20,
                    )
                )
                if not quiet:
                    _print_row(rows[-1])
    return rows


def _graph_time(x: np.ndarray, method: str) -> float:
    from leadfollow.consensus.neighbors import radius_pairs

    t0 = time.perf_counter()
    radius_pairs(x, RHO, method=method)
    return time.perf_counter() - t0


def _print_row(r: dict) -> None:
    extra = f"  rebuilds {r['rebuilds']:3d}/{r['steps']}" if r["mode"] == "verlet" else ""
    print(
        f"N={r['n']:6d} {r['backend']:5s} {r['mode']:6s} {r['ms_step']:8.3f} ms/step"
        f" (median {r['ms_median']:7.3f}, cpu {r['ms_cpu']:7.3f})"
        f"  {r['ns_agent']:8.1f} ns/agent-step (cpu {r['ns_agent_cpu']:8.1f})"
        f"  edges {r['edges']:6d} (mean degree {r['degree']:4.1f})"
        f"  peak {r['peak_mb']:6.1f} MB{extra}",
        flush=True,
    )


_PROBE = """
import json, sys, time
sys.path.insert(0, {root!r})
from benchmarks.sim_scaling import SKIN, scenario
from leadfollow.consensus.neighbors import refresh_candidates
from leadfollow.sim.dynamics import rhs
out = {{}}
def lap(name, f):
    t0, c0 = time.perf_counter(), time.process_time()
    r = f()
    out[name] = (time.perf_counter() - t0, time.process_time() - c0)
    return r
lap("import numba + kernels", lambda: __import__("leadfollow.consensus.kernels"))
state, params, target = scenario(1000)
cand = lap("first Verlet rebuild (cell list)",
           lambda: refresh_candidates(None, state.x, params.rho, SKIN, method="cells"))
lap("first rhs (closed-loop kernel)",
    lambda: rhs(0.0, state, params, target, neighbors=cand, backend="numba"))
lap("second rhs", lambda: rhs(0.0, state, params, target, neighbors=cand, backend="numba"))
print(json.dumps(out))
"""


def first_call_cost() -> dict[str, dict[str, tuple[float, float]]]:
    """(wall, cpu) seconds of the compiled path's first calls in a new process, cold and warm.

    Each probe is a fresh interpreter with ``NUMBA_CACHE_DIR`` set to one temporary directory:
    the first finds it empty (compiles and writes the cache), the second loads from it.
    """
    root = str(Path(__file__).resolve().parents[1])
    code = _PROBE.format(root=root)
    res = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold cache", "warm cache"):
            p = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            )
            res[label] = json.loads(p.stdout.strip().splitlines()[-1])
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 100, 1000, 10000])
    ap.add_argument("--steps", type=int, default=None, help="timed steps per repeat")
    ap.add_argument("--repeats", type=int, default=3, help="the best mean is reported")
    ap.add_argument(
        "--backend",
        nargs="+",
        choices=["auto", "numpy", "numba"],
        default=["auto"],
        help="rhs backends to time (auto: numba from COMPILED_MIN_AGENTS followers on)",
    )
    ap.add_argument("--modes", nargs="+", choices=["fresh", "verlet"], default=["fresh", "verlet"])
    ap.add_argument("--tune-malloc", action="store_true", help="mallopt: keep freed memory")
    ap.add_argument("--skin", type=float, default=SKIN, help="Verlet skin")
    ap.add_argument(
        "--first-call", action="store_true", help="also time numba's first calls (cold/warm)"
    )
    args = ap.parse_args(argv)
    tuned = tune_malloc() if args.tune_malloc else False
    _, p, _ = scenario(4)
    hint = max_stable_dt_hint(p, 4, max_degree=20, min_separation=1.0)
    try:
        import numba

        nb_version = numba.__version__
    except ImportError:
        nb_version = "not installed"
    print(
        f"RK4 dt={DT} (hint {hint.dt:.4f}, {hint.limiting}); C(s)=1/(0.01s^2+0.2s+1); "
        f"rho={RHO} d_b={D_B} d_c={D_C} mu={MU}; skin={args.skin}; malloc tuned: {tuned}; "
        f"per step: mean wall time of the best repeat (rebuilds included), its median, "
        f"mean process CPU time; numpy {np.__version__}, numba {nb_version}; "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}",
        flush=True,
    )
    rows = run(
        args.sizes,
        args.steps,
        args.repeats,
        modes=tuple(args.modes),
        quiet=False,
        skin=args.skin,
        backends=tuple(args.backend),
    )
    for backend in ("numpy", "numba"):
        for mode in args.modes:
            by_n = {
                r["n"]: (r["ns_agent"], r["ns_agent_cpu"])
                for r in rows
                if r["mode"] == mode and r["backend"] == backend
            }
            if 1000 in by_n and 10000 in by_n:
                g_wall = by_n[10000][0] / by_n[1000][0]
                g_cpu = by_n[10000][1] / by_n[1000][1]
                print(
                    f"{backend} {mode}: per-agent cost x{g_wall:.2f} wall, x{g_cpu:.2f} cpu "
                    f"from N=1000 to 10000 (N log N predicts x"
                    f"{math.log(10000) / math.log(1000):.2f})"
                )
    if 10000 in args.sizes:
        st, _, _ = scenario(10000)
        xs = np.ascontiguousarray(st.x)
        for method in ("tree", "cells"):
            if method == "cells" and kernels_for(10000) is None:
                continue
            best = min(_graph_time(xs, method) for _ in range(20))
            print(f"radius_pairs(rho, method={method!r}) alone at N=10000: {best * 1e3:.2f} ms")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"max RSS of the process: {rss:.0f} MB (includes numba/LLVM when loaded)")
    if args.first_call:
        for label, laps in first_call_cost().items():
            parts = ", ".join(f"{k} {w:.2f} s (cpu {c:.2f})" for k, (w, c) in laps.items())
            print(f"first calls, {label}: {parts}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
