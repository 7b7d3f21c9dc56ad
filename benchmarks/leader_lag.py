"""Steady lag behind a leader at constant velocity: direct, observer and relay (issue 18).

A linear simulation of the consensus loop only (no repulsion, no obstacles): ``N`` followers hold
the slots ``x_0 + delta_i`` of the ``swarm`` scenario's grid formation (``followers.spacing``,
``control.rho`` and ``control.k`` from ``sim/scenarios/swarm.toml``) on the fixed graph of the
initial formation, and the leader moves from their centre along +x at a constant speed. Each
mode is integrated with a fixed-step RK4 vectorised over the agents (``scipy.sparse``
Laplacian; ``C(s)`` realised by :class:`leadfollow.consensus.controller.Controller`):

* ``direct``: ``dx/dt = -k C(s) [L (x - delta) + D_0 (x - delta - x_0)]`` (the paper);
* ``observer``: ``+ v_hat``, ``dv_hat/dt`` from
  :func:`leadfollow.consensus.leader_info.observer_rate` (``v_hat(0) = 0``: the followers do
  not know the leader's velocity at the start);
* ``relay``: one :func:`~leadfollow.consensus.leader_info.relay_round` per step (relay period
  = dt), the leader term on ``x0_hat`` of :func:`~leadfollow.consensus.leader_info.relay_estimate`
  at every RK4 stage, ``+ u_0`` relayed as feed-forward; ``H_relay = L + diag(pinned)``.

Printed per mode: the steady slot lag ``max_i |x_i - delta_i - x_0|`` and centroid lag
``|mean(x_i - delta_i) - x_0|`` (means over the last ``--window`` seconds, and their drift over
that window), against the predictions ``v max(H^-1 1) / (k C(0))`` and ``v mean(H^-1 1) / (k C(0))``
(:func:`~leadfollow.consensus.leader_info.direct_lag`) for the direct mode; the gain analysis of
each mode (``k*`` of the direct graph and of ``H_relay``, the observer's rate and RK4 limit);
the issue's checks: direct within 5 % of the prediction, observer and relay at most 1 % of the
direct lag; wall time.

Usage::

    python benchmarks/leader_lag.py [--followers 1000] [--speed 0.5] [--duration 300]
        [--dt 0.01] [--gamma-v 5] [--controller swarm|paper] [--k K] [--modes direct,observer,relay]

``--controller swarm`` (default) is the scenario's ``C(s) = 1/(0.02 s + 1)^2`` (GM = 100);
``paper`` is the paper's ``1/(0.05 s + 1)^2`` (GM = 40): on this graph its ``k*`` is 1.223
(direct, observer) and 1.188 (relay, ``lambda_max(H_relay)`` = 33.67), so the swarm's
``k = 1.2`` is beyond the relay's bound with it (pass ``--k``, e.g. 1.0).

Measured here (defaults: 1000 followers, 28 pinned, speed 0.5, 300 s, dt 0.01, gamma_v 5, on a
loaded shared 2-core machine): direct slot lag 18.083 against 18.088 predicted (-0.03 %),
centroid 17.577 against 17.582; observer 0.0015 (0.008 % of direct; peak 2.77 during the
start); relay 3e-13 (the leader reaches all 1000 followers in 7 hops, 0.06 s); wall 281 s,
567 s and 444 s.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from leadfollow.consensus import leader_info as LI
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.gain import gain_margin
from leadfollow.consensus.graph import extreme_eigenvalues, grounded_from_pairs
from leadfollow.consensus.neighbors import adjacency, leader_links, radius_pairs
from leadfollow.sim.formations import formation_offsets
from leadfollow.sim.scenario import load_scenario
from scipy import sparse

CONTROLLERS = {"paper": ([1.0], [0.0025, 0.1, 1.0])}


def simulate(mode, setup, args):
    """Integrate one mode; returns (times, slot lag, centroid lag) sampled every 0.5 s."""
    delta, lap, pairs, mask, ctrl, k = setup
    n, d = delta.shape
    a, b, c, dd = ctrl.A, ctrl.B[:, 0], ctrl.C[0], float(ctrl.D[0, 0])
    u0 = np.zeros(d)
    u0[0] = args.speed
    dt = args.dt
    steps = round(args.duration / dt)
    every = max(1, round(0.5 / dt))
    pin = mask.astype(float)[:, None]

    def rate(t, x, z, vh, est):
        ex = x - delta
        if est is None:
            e = lap @ ex + pin * (ex - u0 * t)  # the leader at x_0(t) = u_0 t
        else:
            e = lap @ ex + est.pinned[:, None] * (ex - est.x0_hat)
        y = z @ c + dd * e
        dx = -k * y
        dz = z @ a.T + e[..., None] * b
        dv = None
        if mode == "observer":
            dx += vh
            dv = LI.observer_rate(vh, u0, pairs, mask, args.gamma_v)
        elif est is not None:
            dx += est.u0
        return dx, dz, dv

    x = delta.copy()
    z = np.zeros((n, d, ctrl.order))
    vh = np.zeros((n, d)) if mode == "observer" else None
    relay = LI.RelayState.empty(n, d) if mode == "relay" else None
    times, slot, centre = [], [], []
    for s in range(steps + 1):
        t = s * dt
        if s % every == 0:
            err = x - delta - u0 * t
            times.append(t)
            slot.append(float(np.sqrt(np.einsum("nd,nd->n", err, err)).max()))
            centre.append(float(np.linalg.norm(err.mean(axis=0))))
        if s == steps:
            break
        if relay is not None:  # one communication round per step, at its start
            relay = LI.relay_round(relay, u0 * t, u0, t, pairs, mask)
        est = [None] * 3
        if relay is not None:
            est = [LI.relay_estimate(relay, t + h) for h in (0.0, dt / 2, dt)]
        k1 = rate(t, x, z, vh, est[0])
        y2 = [x + dt / 2 * k1[0], z + dt / 2 * k1[1], None if vh is None else vh + dt / 2 * k1[2]]
        k2 = rate(t + dt / 2, *y2, est[1])
        y3 = [x + dt / 2 * k2[0], z + dt / 2 * k2[1], None if vh is None else vh + dt / 2 * k2[2]]
        k3 = rate(t + dt / 2, *y3, est[1])
        y4 = [x + dt * k3[0], z + dt * k3[1], None if vh is None else vh + dt * k3[2]]
        k4 = rate(t + dt, *y4, est[2])
        x = x + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        z = z + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        if vh is not None:
            vh = vh + dt / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return np.array(times), np.array(slot), np.array(centre)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--followers", type=int, default=1000)
    p.add_argument("--speed", type=float, default=0.5)
    p.add_argument("--duration", type=float, default=300.0)
    p.add_argument("--window", type=float, default=20.0)
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--gamma-v", type=float, default=5.0)
    p.add_argument("--controller", choices=("swarm", "paper"), default="swarm")
    p.add_argument("--k", type=float, default=None, help="default: the swarm scenario's k")
    p.add_argument("--modes", default="direct,observer,relay")
    args = p.parse_args()

    sc = load_scenario("swarm")
    num, den = (
        (sc.control.num, sc.control.den) if args.controller == "swarm" else CONTROLLERS["paper"]
    )
    ctrl = Controller(num, den)
    k = sc.control.k if args.k is None else args.k
    n, dim, rho = args.followers, 2, sc.control.rho
    delta = formation_offsets("grid", n, dim, sc.followers.spacing)
    pairs = radius_pairs(delta, rho, method="tree")  # the fixed graph of the initial formation
    mask = leader_links(delta, np.zeros(dim), rho)
    adj = adjacency(pairs, n).astype(float)
    lap = sparse.csr_array(sparse.diags_array(np.asarray(adj.sum(axis=1)).ravel()) - adj)

    gm = gain_margin(ctrl).gm
    ev = extreme_eigenvalues(grounded_from_pairs(n, *pairs, mask))
    pred = LI.direct_lag(ctrl, k, args.speed, n, pairs, mask)
    obs = LI.observer_analysis(n, pairs, mask, args.gamma_v)
    rel = LI.relay_analysis(ctrl, n, pairs, mask, relay_period=args.dt)
    print(
        f"{n} followers, grid spacing {sc.followers.spacing}, rho {rho}, {int(mask.sum())} hear "
        f"the leader, {len(pairs[0])} edges; {ctrl} (C(0) = {ctrl.dc_gain:g}, GM = {gm:g}), "
        f"k = {k:g}, speed {args.speed:g}, dt {args.dt:g}, {args.duration:g} s"
    )
    print(
        f"  direct:   lambda_min(H) {ev.lambda_min:.5g}, lambda_max {ev.lambda_max:.5g} "
        f"({ev.method}), k* = {gm / ev.lambda_max:.4g}; max(H^-1 1) {pred.h_inv_one_max:.4g}, "
        f"mean {pred.h_inv_one_mean:.4g}"
    )
    print(
        f"  observer: gamma_v {args.gamma_v:g}, rate gamma_v lambda_min {obs.rate:.4g}/s "
        f"({'exact' if obs.rate_exact else 'bound'}), stiffness {obs.stiffness:.4g}/s, "
        f"RK4 dt <= {obs.dt_max_rk4:.4g}; k* unchanged"
    )
    print(
        f"  relay:    {rel.n_pinned} pinned, {rel.max_hops} hops, delay <= {rel.max_delay:.3g} s, "
        f"lambda_min(H_relay) {rel.lambda_min:.4g}, lambda_max {rel.lambda_max:.5g}, "
        f"k* = {rel.k_star:.4g} ({'exact' if rel.k_star_exact else 'lower bound'})"
    )
    for name, kstar in (("direct/observer", gm / ev.lambda_max), ("relay", rel.k_star)):
        if k >= kstar:
            print(f"  WARNING: k = {k:g} >= k* = {kstar:.4g} of the {name} loop: it diverges")
    setup = (delta, lap, pairs, mask, ctrl, k)
    rows = {}
    print(
        f"{'mode':>9} {'slot lag':>10} {'drift':>9} {'centroid':>10} {'drift':>9} "
        f"{'peak slot':>10} {'wall s':>7}"
    )
    for mode in args.modes.split(","):
        w0 = time.perf_counter()
        t, slot, centre = simulate(mode, setup, args)
        wall = time.perf_counter() - w0
        last = t >= t[-1] - args.window
        rows[mode] = (slot[last].mean(), centre[last].mean())
        print(
            f"{mode:>9} {slot[last].mean():>10.5g} {slot[last][-1] - slot[last][0]:>9.2g} "
            f"{centre[last].mean():>10.5g} {centre[last][-1] - centre[last][0]:>9.2g} "
            f"{slot.max():>10.4g} {wall:>7.1f}"
        )
    print(
        f"predicted direct: slot {pred.lag_max:.5g} = v max(H^-1 1)/(k C(0)), "
        f"centroid {pred.lag_centroid:.5g} = v mean(H^-1 1)/(k C(0))"
    )
    if "direct" in rows:
        ds, dc = rows["direct"]
        es, ec = ds / pred.lag_max - 1, dc / pred.lag_centroid - 1
        ok = abs(es) <= 0.05 and abs(ec) <= 0.05
        verdict = "PASS" if ok else "FAIL"
        print(f"direct vs prediction: slot {es:+.3%}, centroid {ec:+.3%} -> {verdict} (5 %)")
        for mode in ("observer", "relay"):
            if mode in rows:
                rs, rc = rows[mode][0] / ds, rows[mode][1] / dc
                ok = max(rs, rc) <= 0.01 and math.isfinite(rs)
                print(
                    f"{mode} / direct: slot {rs:.3%}, centroid {rc:.3%} -> "
                    f"{'PASS' if ok else 'FAIL'} (1 %)"
                )


if __name__ == "__main__":
    main()
