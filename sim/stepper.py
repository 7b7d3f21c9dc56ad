"""A compiled step loop: many fixed RK4 or Euler steps per Python call, metrics fused in.

:func:`leadfollow.sim.simulate.simulate` with ``loop="compiled"`` (the default when numba is
installed) advances the run by :func:`advance`, which integrates up to a chunk of steps in one
numba call and computes, in the same pass over each new state, everything the Python loop
computes after a step:

* the finite/explode/jump test of :func:`leadfollow.sim.integrator.check_finite` (on failure
  the chunk stops and that function raises its own message on the same two states);
* the nearest follower-follower distance, from the neighbour candidates (exact: the
  candidates hold every pair within ``reach - 2 m`` of the current positions, ``m`` the
  largest displacement since they were built; when the nearest candidate is farther than
  that, an exact all-pairs search). The candidate pass is the one of the next step's first
  RK4 stage, which the metrics compute (it is kept for that step), so they need no pass of
  their own; the degrees and the union-find below take one only on recorded steps or when
  the guard needs the current degrees;
* the follower-obstacle clearance (surface distance), the leader's clearance, collision steps,
  the closest follower-leader approach (``min_leader_distance``), the steps with a follower
  outside the workspace box (``excursions``) and the largest distance outside it
  (``max_excursion``);
* the runtime gain guard's bound (``leadfollow.sim.simulate``'s module docstring): up to
  ``EXACT_GUARD_N`` followers the exact ``lambda_max(H(t))`` (dense ``eigvalsh``); above, the
  Gershgorin bound of the candidate graph (given per list), then ``max_i 2 deg_i + a_i0`` of
  the current graph; when that reaches ``GM / k`` the chunk returns and the caller runs the
  Python guard (Weyl bound, exact sparse solve, stop or warn) on that state;
* the leader's waypoint advance and arrival;
* on recorded steps, the state and the graph statistics (edges, leader links, followers with a
  path to the leader, by union-find) into a buffer of rows the caller hands to the recorder.

The ρ-graph of every RK4 stage is the candidate list filtered by distance, as in
:func:`leadfollow.consensus.protocol.closed_loop`; a list is rebuilt (by the caller, with
:func:`leadfollow.consensus.neighbors.refresh_candidates`) at the same steps as in the Python
loop: when the positions moved more than ``skin / 4`` since it was built. Up to
``ALL_PAIRS_N`` followers the candidates are every pair (never stale). A stage that finds the
list not exact (it moved more than the skin allows within one step: rare) returns too, and the
caller rebuilds the list at the step's start and repeats the step.

Results equal the Python loop's up to the order in which sums are accumulated: bit for bit when
both use the compiled kernel with the same lists (many followers), within rounding otherwise
(the NumPy laws for few followers sum per endpoint).

Examples
--------
>>> import numpy as np
>>> ALL_PAIRS_N >= 4, EXACT_GUARD_N
(True, 64)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from leadfollow.consensus.kernels import closed_loop_rate
from numpy.typing import NDArray

__all__ = [
    "ALL_PAIRS_N",
    "EXACT_GUARD_N",
    "Chunk",
    "Status",
    "advance",
    "all_pairs",
    "kernel_steps",
]

#: Up to this many followers the neighbour candidates are every pair (no Verlet list).
ALL_PAIRS_N = 64

#: Up to this many followers the gain guard computes lambda_max(H(t)) exactly each step.
EXACT_GUARD_N = 64


_DONE, _FULL, _REBUILD, _STAGE, _ERROR, _GUARD = 0, 1, 2, 3, 4, 5


class Status:
    """Why :func:`advance` returned (``Chunk.status``)."""

    DONE = 0  #: the requested steps are done
    FULL = 1  #: the record buffer is full
    REBUILD = 2  #: the Verlet list is stale after the step (its metrics are pending)
    STAGE = 3  #: an RK4 stage found the list not exact: rebuild at the step's start, repeat
    ERROR = 4  #: the new state failed the finite/explode/jump test (in ``Chunk.failed``)
    GUARD = 5  #: the guard's bound reached GM / k: run the exact guard on this state


@dataclass(frozen=True, eq=False)
class Chunk:
    """Mutable work arrays of one run of :func:`advance` (allocated once, reused per call).

    ``acc`` (float): global min distance, global clearance, leader clearance, min leader
    distance, max excursion, worst gain ratio, its time, last min distance, last clearance,
    failed-step time. ``iacc`` (int): step, target, collisions, excursions, arrival step (-1),
    pending metrics (0/1), status, recorded rows in the buffer, arrival (0/1), follower-leader
    collisions, k1 valid (0/1: ``work[0]`` holds the rate of ``y`` with the current list; the
    caller clears it when it changes the list).
    """

    y: NDArray[np.float64]
    work: NDArray[np.float64]
    failed: NDArray[np.float64]
    rec_y: NDArray[np.float64]
    rec_f: NDArray[np.float64]
    rec_i: NDArray[np.int64]
    acc: NDArray[np.float64]
    iacc: NDArray[np.int64]

    @property
    def status(self) -> int:
        """The last :class:`Status`."""
        return int(self.iacc[6])


def all_pairs(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Every pair ``i < j`` of ``n`` points, row by row.

    Examples
    --------
    >>> [a.tolist() for a in all_pairs(3)]
    [[0, 0, 1], [1, 2, 2]]
    """
    i, j = np.triu_indices(n, 1)
    return np.ascontiguousarray(i, np.intp), np.ascontiguousarray(j, np.intp)


_jit = numba.njit(cache=True, nogil=True)


@numba.njit(inline="always", cache=False)
def _views(y, d, n, nc):
    return y[:d], y[d : d + d * n].reshape((d, n)), y[d + d * n :].reshape((nc, d, n))


@numba.njit(inline="always", cache=False)
def _max_disp(xt, ref):
    d, n = xt.shape
    best = 0.0
    for p in range(n):
        s = 0.0
        for a in range(d):
            t = xt[a, p] - ref[a, p]
            s += t * t
        if not s <= best:
            best = s
    return math.sqrt(best)


@numba.njit(inline="always", cache=False)
def _find(parent, p):
    while parent[p] != p:
        parent[p] = parent[parent[p]]
        p = parent[p]
    return p


@_jit
def _metrics(y, n, ci, cj, consts, geo, ref, reach, deg, parent, want_stats, want_guard, best2):
    """Post-step figures of state ``y``: (min dist, clearance, leader clearance, min leader
    distance, max excursion, gain bound, edges, links, reachable, gershgorin). ``best2`` is the
    smallest squared candidate distance (the rate at ``y`` computed it)."""
    dtag, ctag = consts[-2], consts[-1]
    d, nc = len(dtag), len(ctag)
    rho2 = consts[5]
    centers, radii, lo, hi, verlet, n_exact, _ = geo
    x0, xt, _ = _views(y, d, n, nc)
    # on demand, one pass over the candidates: the degrees (the guard's bound, the edge count)
    # and the union-find of the recorded graph statistics (followers with a path to the
    # leader); the nearest candidate pair came with best2 (exact within reach - 2 m)
    edges = 0
    if want_stats:
        for p in range(n + 1):
            parent[p] = p
    if want_stats or want_guard:
        for p in range(n):
            deg[p] = 0
        for m in range(ci.shape[0]):
            p, q = ci[m], cj[m]
            d2 = 0.0
            for a in range(d):
                t = xt[a, p] - xt[a, q]
                d2 += t * t
            if d2 <= rho2:
                deg[p] += 1
                deg[q] += 1
                edges += 1
                if want_stats:
                    rp, rq = _find(parent, p), _find(parent, q)
                    if rp != rq:
                        parent[max(rp, rq)] = min(rp, rq)
    mind = math.sqrt(best2) if n >= 2 else math.inf
    if verlet and n >= 2:
        trust = reach - 2.0 * _max_disp(xt, ref)
        if not mind <= trust:  # no candidate within reach: all pairs (exact)
            best2 = math.inf
            for p in range(n):
                for q in range(p + 1, n):
                    d2 = 0.0
                    for a in range(d):
                        t = xt[a, p] - xt[a, q]
                        d2 += t * t
                    if d2 < best2:
                        best2 = d2
            mind = math.sqrt(best2)
    # per follower: clearance, leader link (and its union), leader distance, box excursion
    clear = math.inf
    lead2 = math.inf
    exc2 = 0.0
    links = 0
    gersh = 0.0
    for p in range(n):
        for k in range(centers.shape[0]):
            s = 0.0
            for a in range(d):
                t = xt[a, p] - centers[k, a]
                s += t * t
            cr = clear + radii[k]  # only a centre closer than clear + r can beat the best
            if cr > 0.0 and s <= cr * cr * (1.0 + 1e-12):  # (a margin for rounding)
                c = math.sqrt(s) - radii[k]
                if c < clear:
                    clear = c
        l2 = 0.0
        o2 = 0.0
        for a in range(d):
            t = xt[a, p] - x0[a]
            l2 += t * t
            v = xt[a, p]
            if v < lo[a]:
                o2 += (lo[a] - v) * (lo[a] - v)
            elif v > hi[a]:
                o2 += (v - hi[a]) * (v - hi[a])
        if l2 < lead2:
            lead2 = l2
        if o2 > exc2:
            exc2 = o2
        pinned = l2 <= rho2
        links += pinned
        if want_stats and pinned:  # the leader (node n) joins the union-find by its links
            rp, rq = _find(parent, p), _find(parent, n)
            if rp != rq:
                parent[max(rp, rq)] = min(rp, rq)
        g = 2.0 * deg[p] + (1.0 if pinned else 0.0)
        if g > gersh:
            gersh = g
    lclear = math.inf
    for k in range(centers.shape[0]):
        s = 0.0
        for a in range(d):
            t = x0[a] - centers[k, a]
            s += t * t
        c = math.sqrt(s) - radii[k]
        if c < lclear:
            lclear = c
    lam = gersh
    if want_guard and n <= n_exact and n >= 1:  # dense grounded Laplacian, exact lambda_max
        h = np.zeros((n, n))
        for m in range(ci.shape[0]):
            p, q = ci[m], cj[m]
            d2 = 0.0
            for a in range(d):
                t = xt[a, p] - xt[a, q]
                d2 += t * t
            if d2 <= rho2:
                h[p, q] -= 1.0
                h[q, p] -= 1.0
        for p in range(n):
            l2 = 0.0
            for a in range(d):
                t = xt[a, p] - x0[a]
                l2 += t * t
            h[p, p] = deg[p] + (1.0 if l2 <= rho2 else 0.0)
        lam = np.linalg.eigvalsh(h)[-1]
    reachable = 0
    if want_stats:  # followers in the leader's set
        root = _find(parent, n)
        for p in range(n):
            reachable += _find(parent, p) == root
    return (
        mind,
        clear,
        lclear,
        math.sqrt(lead2) if n else math.inf,
        math.sqrt(exc2),
        lam,
        edges,
        links,
        reachable,
        gersh,
    )


@_jit
def _rate(y, out, n, offs, ci, cj, target, consts, e):
    d, nc = len(consts[-2]), len(consts[-1])
    x0, xt, zt = _views(y, d, n, nc)
    o0, oxt, ozt = _views(out, d, n, nc)
    return closed_loop_rate(xt, x0, zt, offs, ci, cj, target, consts, oxt, ozt, o0, e)


@_jit
def _stage_ok(y, n, d, ref, rho, reach, verlet):
    if not verlet:
        return True
    xt = y[d : d + d * n].reshape((d, n))
    return rho + 2.0 * _max_disp(xt, ref) <= reach


@numba.njit(inline="always", cache=False)
def _rk4_rest(y, out, work, n, offs, ci, cj, target, consts, e, dt, ref, rho, reach, verlet):
    """Stages 2-4 of an RK4 step from ``y`` (its rate, k1, already in ``work[0]``) and the new
    state into ``out`` (``y`` itself is allowed); False, leaving ``out`` undefined, when a
    stage finds the candidate list not exact (:func:`_stage_ok`)."""
    d = len(consts[-2])
    size = y.shape[0]
    k1, k2, k3, k4, ys = work[0], work[1], work[2], work[3], work[4]
    h = 0.5 * dt
    for q in range(size):
        ys[q] = k1[q] * h + y[q]
    if not _stage_ok(ys, n, d, ref, rho, reach, verlet):
        return False
    _rate(ys, k2, n, offs, ci, cj, target, consts, e)
    for q in range(size):
        ys[q] = k2[q] * h + y[q]
    if not _stage_ok(ys, n, d, ref, rho, reach, verlet):
        return False
    _rate(ys, k3, n, offs, ci, cj, target, consts, e)
    for q in range(size):
        ys[q] = k3[q] * dt + y[q]
    if not _stage_ok(ys, n, d, ref, rho, reach, verlet):
        return False
    _rate(ys, k4, n, offs, ci, cj, target, consts, e)
    c6 = dt / 6.0
    for q in range(size):
        v = k2[q] + k3[q]
        v *= 2.0
        v += k1[q]
        v += k4[q]
        v *= c6
        v += y[q]
        out[q] = v
    return True


@_jit
def _advance(
    ch_y, work, failed, rec_y, rec_f, rec_i, acc, iacc, n, end, total, rk4, dt, offs, ci, cj,
    consts, geo, ref, reach, rho, skin, waypoints, tol, goal, arrival_radius, collision_dist,
    record_every, guard, deg, parent,
):  # fmt: skip
    """The chunk loop (see :func:`advance`)."""
    d = len(consts[-2])
    verlet = geo[4]
    size = ch_y.shape[0]
    n_pos = d * (1 + n)
    k1, ys = work[0], work[4]  # the rate at ch_y, the new state (work[1:4]: _rk4_rest's)
    e = work[5, : d * n].reshape((d, n))
    limit, k_gain, gm, cand_bound = guard
    last = waypoints.shape[0] - 1
    step = iacc[0]
    while True:
        if iacc[7] == rec_y.shape[0]:
            iacc[6] = _FULL
            return
        if iacc[5]:  # metrics of the state at `step` (the list is fresh for it)
            t = step * dt
            rec = step % record_every == 0 or step == total
            use_guard = limit < math.inf
            big = n > EXACT_GUARD_N
            x0 = ch_y[:d]
            tgt = iacc[1]
            while tgt < last:  # waypoint advance
                s = 0.0
                for a in range(d):
                    v = x0[a] - waypoints[tgt, a]
                    s += v * v
                if not math.sqrt(s) <= tol:
                    break
                tgt += 1
            iacc[1] = tgt
            # the next step's first stage, at this state: its pass over the candidates gives
            # the nearest pair, so the metrics need no pass of their own for it
            if not _stage_ok(ch_y, n, d, ref, rho, reach, verlet):
                iacc[6] = _STAGE
                return
            best2 = _rate(ch_y, k1, n, offs, ci, cj, waypoints[tgt], consts, e)
            iacc[10] = 1
            m = _metrics(
                ch_y, n, ci, cj, consts, geo, ref, reach, deg, parent, rec,
                use_guard and not (big and cand_bound < limit), best2,
            )  # fmt: skip
            mind, clear, lclear, lead, exc, lam = m[0], m[1], m[2], m[3], m[4], m[5]
            acc[0] = min(acc[0], mind)
            acc[1] = min(acc[1], clear)
            acc[2] = min(acc[2], lclear)
            acc[3] = min(acc[3], lead)
            acc[4] = max(acc[4], exc)
            acc[7], acc[8] = mind, clear
            if clear <= 0 or mind < collision_dist or lead < collision_dist:
                iacc[2] += 1
            if lead < collision_dist:
                iacc[9] += 1
            if exc > 0:
                iacc[3] += 1
            if step > 0 and iacc[8] == 0 and tgt == last:  # arrival
                s = 0.0
                for a in range(d):
                    v = x0[a] - goal[a]
                    s += v * v
                if math.sqrt(s) <= tol:
                    far = 0.0
                    xt = ch_y[d:n_pos].reshape((d, n))
                    for p in range(n):
                        s = 0.0
                        for a in range(d):
                            v = xt[a, p] - offs[a, p] - goal[a]  # on x_i - delta_i
                            s += v * v
                        far = max(far, math.sqrt(s))
                    if far <= arrival_radius:
                        iacc[8] = 1
                        iacc[4] = step
            if rec:
                r = iacc[7]
                rec_y[r, :] = ch_y
                rec_f[r, 0], rec_f[r, 1], rec_f[r, 2] = t, mind, clear
                rec_i[r, 0], rec_i[r, 1], rec_i[r, 2], rec_i[r, 3] = tgt, m[6], m[7], m[8]
                iacc[7] = r + 1
            iacc[5] = 0
            if use_guard:
                if big and cand_bound < limit:
                    lam = cand_bound
                if lam >= limit:  # the caller's exact guard decides (and records)
                    iacc[6] = _GUARD
                    return
                ratio = k_gain * lam / gm
                if ratio > acc[5]:
                    acc[5], acc[6] = ratio, t
        if step >= end:
            iacc[6] = _DONE
            return
        # one step from ch_y (k1 is its rate when the metrics just computed it)
        target = waypoints[iacc[1]]
        if not iacc[10]:
            if not _stage_ok(ch_y, n, d, ref, rho, reach, verlet):
                iacc[6] = _STAGE
                return
            _rate(ch_y, k1, n, offs, ci, cj, target, consts, e)
            iacc[10] = 1
        if rk4:
            if not _rk4_rest(ch_y, ys, work, n, offs, ci, cj, target, consts, e, dt, ref, rho,
                             reach, verlet):  # fmt: skip
                iacc[6] = _STAGE
                return
        else:
            for q in range(size):
                ys[q] = k1[q] * dt + ch_y[q]
        # check_finite: every entry finite, |positions| <= 1e6, no jump beyond d_b
        bad = False
        for q in range(size):
            if not math.isfinite(ys[q]):
                bad = True
                break
        if not bad:
            for q in range(n_pos):
                if not abs(ys[q]) <= 1e6:
                    bad = True
                    break
        if not bad:
            s = 0.0
            for a in range(d):
                v = ys[a] - ch_y[a]
                s += v * v
            jump2 = s
            for p in range(n):
                s = 0.0
                for a in range(d):
                    v = ys[d + a * n + p] - ch_y[d + a * n + p]
                    s += v * v
                jump2 = max(jump2, s)
            bad = math.sqrt(jump2) > geo[6]  # max_step = d_b
        if bad:
            failed[:] = ys
            acc[9] = (step + 1) * dt
            iacc[6] = _ERROR
            return
        ch_y[:] = ys
        step += 1
        iacc[0] = step
        iacc[5] = 1
        iacc[10] = 0
        if verlet and _max_disp(ch_y[d:n_pos].reshape((d, n)), ref) > skin / 4:
            iacc[6] = _REBUILD
            return


def advance(chunk: Chunk, *, end: int, **kw: object) -> int:
    """Advance ``chunk`` until step ``end``, a full record buffer, a list rebuild, a failed
    state or a guard check; returns the :class:`Status`.

    Keywords: the run's fixed arguments (``leadfollow.sim.simulate``'s compiled loop builds
    them): ``n, total, rk4, dt, offs, ci, cj, consts, geo, ref, reach, rho, skin, waypoints, tol,
    goal, arrival_radius, collision_dist, record_every, guard, deg, parent``.
    """
    c = chunk
    _advance(
        c.y, c.work, c.failed, c.rec_y, c.rec_f, c.rec_i, c.acc, c.iacc, kw["n"], end, kw["total"],
        kw["rk4"], kw["dt"], kw["offs"], kw["ci"], kw["cj"], kw["consts"], kw["geo"],
        kw["ref"], kw["reach"], kw["rho"], kw["skin"], kw["waypoints"], kw["tol"], kw["goal"],
        kw["arrival_radius"], kw["collision_dist"], kw["record_every"], kw["guard"],
        kw["deg"], kw["parent"],
    )  # fmt: skip
    return c.status


@_jit
def _kernel_steps(y, n, offs, ci, cj, target, consts, dt, rk4, steps, work):
    size = y.shape[0]
    d = len(consts[-2])
    k1 = work[0]
    e = work[5, : d * n].reshape((d, n))
    none = np.zeros((d, n))
    for _ in range(steps):
        _rate(y, k1, n, offs, ci, cj, target, consts, e)
        if rk4:  # every candidate pair is exact here (no stage check): the step into y
            _rk4_rest(y, y, work, n, offs, ci, cj, target, consts, e, dt, none, 0.0, 0.0, False)
        else:
            for q in range(size):
                y[q] = k1[q] * dt + y[q]


def kernel_steps(
    y: NDArray[np.float64],
    n: int,
    ci: NDArray[np.intp],
    cj: NDArray[np.intp],
    target: NDArray[np.float64],
    consts: tuple,
    dt: float,
    *,
    rk4: bool = True,
    steps: int = 1,
) -> None:
    """``steps`` bare integration steps of the packed state ``y`` (in place) with the same
    compiled right-hand side as :func:`advance` and nothing else (no metrics, no checks, a
    fixed candidate list and target): the kernel-only cost the benchmarks compare with.

    Examples
    --------
    >>> from leadfollow.consensus.kernels import rate_constants
    >>> c = rate_constants(([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), 1.0, 6.0, 80.0, 2.0,
    ...                    (np.empty((0, 2)), np.empty(0), 80.0, 2.0, "surface"), 1.0, 0.2, 2)
    >>> y = np.zeros(2 + 2 * 1 * 2)  # leader at 0, one follower at 0, no controller state
    >>> kernel_steps(y, 1, np.empty(0, np.intp), np.empty(0, np.intp), np.array([1.0, 0.0]),
    ...              c, 0.1, rk4=False)
    >>> np.round(y[:2], 12).tolist()  # 0.1 * 0.2 * (1 - 0)
    [0.02, 0.0]
    """
    d = len(consts[-2])
    work = np.zeros((6, max(y.shape[0], d * n)))
    _kernel_steps(y, n, np.zeros((d, n)), ci, cj, target, consts, float(dt), rk4, steps, work)
