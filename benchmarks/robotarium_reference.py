"""Reference row of issue 19: Robotarium's centralised barrier certificate against our
decentralised filter, time per step at N = 50 (its testbed's cap).

Robotarium (``rps/utilities/barrier_certificates.py``, ``create_si_barrier_certificate``)
solves one QP over all 2N velocities with CVXOPT: one row per pair, ``-2 (x_i - x_j)^T (u_i -
u_j) <= gamma h^3``, and an octagon speed limit per robot. Ours
(``leadfollow.consensus.cbf.cbf_filter``) solves N small exact QPs, each follower half of its
pair rows (``2 (x_i - x_j)^T u_i >= -(alpha/2) h``) and a box speed limit. The two barriers
differ (h^3 against alpha h, octagon against box), so the row compares what each method costs
on the same states, and what each leaves of the separation after one Euler step; it is not a
claim that they compute the same velocity.

States: N robots at Robotarium's scale (a 3.2 x 2.0 arena, safety radius 0.17 between centres,
spawned at least 0.2 apart), nominal velocities towards random goals (0.2 m/s, its limit).
Both run on the same ``--states`` random states (``--seed``); printed: ms per call (median over
``--repeat`` passes) and the smallest pair distance after ``x + dt u`` (dt = 0.033 s, its step).

Requires Robotarium's simulator and CVXOPT, which leadfollow does not depend on::

    .venv/bin/pip install cvxopt git+https://github.com/robotarium/robotarium_python_simulator
    python benchmarks/robotarium_reference.py [--n 50] [--states 20] [--repeat 5] [--seed 0]

(without them the script says so in one line and exits 2). Measured here (2-core machine, N =
50, 20 states, Robotarium's simulator at b23069e with CVXOPT 1.3): Robotarium 39.4 ms per step,
ours 0.19 ms (through the validated ``cbf_filter`` entry point, Python overhead included: about
200x); after one step the nearest pair is 0.2005 and 0.1908, both above 0.17.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from leadfollow.consensus.cbf import CBFParams, cbf_filter

DT = 0.033  # Robotarium's time step (s)
SAFETY = 0.17  # centre distance kept (its default safety_radius 0.15 plus margin)
LIMIT = 0.2  # m/s, its magnitude limit


def _states(n: int, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` states of ``n`` robots at least 0.2 apart, with nominal velocities."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        x: list[np.ndarray] = []
        while len(x) < n:
            p = rng.uniform([-1.5, -0.9], [1.5, 0.9])
            if all(np.linalg.norm(p - q) >= 0.2 for q in x):
                x.append(p)
        pos = np.array(x)
        goal = rng.uniform([-1.5, -0.9], [1.5, 0.9], size=(n, 2))
        v = goal - pos
        v *= LIMIT / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
        out.append((pos, v))
    return out


def _nearest(x: np.ndarray) -> float:
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) + np.eye(len(x)) * 1e9
    return float(d.min())


def _time(fn, states, repeat: int) -> tuple[float, float]:
    """Median ms per call over ``repeat`` passes, and the nearest pair after one step."""
    passes, nearest = [], np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for pos, v in states:
            u = fn(pos, v)
            nearest = min(nearest, _nearest(pos + DT * u))
        passes.append((time.perf_counter() - t0) / len(states))
    return 1e3 * statistics.median(passes), nearest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--states", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    try:
        from rps.utilities.barrier_certificates import create_si_barrier_certificate
    except ImportError as exc:
        print(f"robotarium: not installed ({exc}); see this script's docstring", file=sys.stderr)
        raise SystemExit(2) from None
    states = _states(args.n, args.states, args.seed)
    cert = create_si_barrier_certificate(
        safety_radius=SAFETY, barrier_gain=100.0, magnitude_limit=LIMIT
    )
    i, j = np.triu_indices(args.n, 1)
    params = CBFParams(safety_distance=SAFETY, alpha=1.0 / DT, radius=10.0, max_speed=LIMIT)
    cbf_filter(states[0][0], states[0][1], i, j, params)  # compile before timing

    def ours(pos: np.ndarray, v: np.ndarray) -> np.ndarray:
        return cbf_filter(pos, v, i, j, params).u

    def robotarium(pos: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.asarray(cert(np.ascontiguousarray(v.T), np.ascontiguousarray(pos.T))).T

    print(f"N = {args.n}, {args.states} states, safety distance {SAFETY}, dt = {DT}")
    for name, fn in (
        ("robotarium (centralised, CVXOPT)", robotarium),
        ("leadfollow (per agent)", ours),
    ):
        ms, near = _time(fn, states, args.repeat)
        print(f"{name:<34} {ms:>9.3f} ms per step   nearest pair after a step {near:.4f}")


if __name__ == "__main__":
    main()
