"""Decentralised control-barrier-function (CBF) safety filter: one small exact QP per follower.

Follower ``i`` replaces its nominal velocity ``u_nom`` by the closest velocity that satisfies
its barrier constraints (issue 19), every constraint written ``a^T u >= b``:

==========================  =======================================  ==============================
towards                     barrier ``h``                            constraint on ``u_i``
==========================  =======================================  ==============================
follower ``j``,             ``|x_i - x_j|^2 - D_s^2``                ``2 (x_i - x_j)^T u_i >=
``|x_i - x_j| <= radius``                                            -(alpha / 2) h`` (half)
leader ``x_0`` (does not    ``|x_i - x_0|^2 - D_s^2``                ``2 (x_i - x_0)^T u_i >=
cooperate), same radius                                              -alpha h + 2 (x_i - x_0)^T u_0
                                                                     + 2 |x_i - x_0| V_0`` (full)
obstacle ``(w_k, r_k)``,    ``|x_i - w_k|^2 - (r_k + D_s / 2)^2``    ``2 (x_i - w_k)^T u_i >=
surface within ``radius``                                            -alpha h`` (full)
wall ``lo_a`` / ``hi_a``    ``x_a - lo_a - D_s / 2`` /               ``u_a >= -alpha h`` /
(when on), within radius    ``hi_a - D_s / 2 - x_a``                 ``-u_a >= -alpha h`` (full)
speed limit ``U``           (actuation, not a barrier)               ``u_a >= -U``, ``-u_a >= -U``
==========================  =======================================  ==============================

Every agent is a disc of radius ``D_s / 2``: two agents (the leader included) keep their
centres ``D_s`` apart, an agent keeps ``D_s / 2`` from an obstacle's surface and from a wall.
Half responsibility between followers: the two constraints of a pair add up to
``dh/dt = 2 (x_i - x_j)^T (u_i - u_j) >= -alpha h``. The leader does not cooperate, so the
follower takes it all: ``dh/dt = 2 (x_i - x_0)^T (u_i - u_0) >= -alpha h`` gives the term
``2 (x_i - x_0)^T u_0`` when the leader's velocity ``u_0`` is known (pass it); when only a
bound ``|u_0| <= V_0`` is known, pass ``leader_velocity = 0`` and ``leader_speed = V_0``: the
robust term ``2 |x_i - x_0| V_0`` bounds ``-2 (x_i - x_0)^T u_0`` from above, so the condition
holds for every leader velocity within the bound. Both may be given (a known velocity with an
uncertainty ``V_0``). Without either, the leader is treated as standing still.

Solver
------
Each QP ``min |u - u_nom|^2 s.t. a_k^T u >= b_k`` is a Euclidean projection onto a polyhedron
of R^d, d = 2 or 3. :func:`qp_project` solves it exactly with the dual active-set method of
Goldfarb and Idnani (Math. Prog. 27, 1983) specialised to the identity Hessian: start at
``u_nom`` (the unconstrained optimum), add the most violated constraint, step along the
projection of its normal onto the null space of the active normals, drop an active constraint
whose multiplier reaches zero. Rows are normalised first (``a / |a|``, ``b / |a|``, so that a
residual is a velocity), at most ``d`` constraints are ever active, every direction comes from
a ``q x q`` Gram system (``q <= d + 1``) solved by Gaussian elimination, and the final point is
recomputed from the active set (``u = u_nom + A_S^T lambda``, ``A_S A_S^T lambda = b_S -
A_S u_nom``), so the result is exact to rounding: about 1e-15 relative, 1e-12 against cvxpy
(CLARABEL at tight tolerances) in ``tests/test_cbf.py``. Work: each iteration is
``O(m d + d^3)``; the dual objective increases strictly, so no active set repeats; the loop is
also capped at ``10 m + 20`` iterations (status 2 if ever reached; never observed).

Screen: when ``u = 0`` meets every row (every ``b_k <= 0``, which the barrier rows of a safe
state do: ``h >= 0`` everywhere), the rows that ``u_nom`` meets by more than ``|u_nom|`` in
their unit form are left out before the solve. This is exact: the dual method's objective
``|y - u_nom|^2`` rises monotonically to the optimum's, at most ``|0 - u_nom|^2`` since ``0`` is
feasible, so every iterate lies within ``|u_nom|`` of ``u_nom`` and never violates such a row;
the method takes the same steps without them. (The tolerance, ``1e-13`` times the largest
``|u_nom|`` or ``|b_k| / |a_k|`` of the rows solved, is the one thing they change.) A screened
solve that is not optimal is done again on every row. In a formation moving at a moderate
nominal velocity most of an agent's neighbours are far and few rows are left: on ``swarm10k``'s
grid with every follower nominally at 1.5-3 units/s, 3 to 11 of 25 (``benchmarks/cbf_qp.py``).
Where the consensus term has wound up against the filter (``swarm10k`` at ``alpha = 2`` after a
few seconds) ``|u_nom|`` is large and nearly every row stays: the screen then saves nothing
(the same cost per step with it disabled).

Over all agents (:func:`filter_kernel` and its variants) an agent's QP is solved only when it
must be: the velocity ``u_nom`` clipped to the speed box (``u_nom`` itself without a limit, or
inside the box) is checked against every row first, and when it meets them all it is the
solution (the box's projection is the optimum over the box, and it is feasible), with the
clipped axes as its active rows. A group driven faster than ``max_speed`` is then clipped, not
solved: at 10 000 followers most agents take this path at every stage.

One active row: a bound agent's QP is tried first as the projection of ``u_nom`` onto its most
violated row; when that point meets every other row exactly it is the optimum (one active row,
a positive multiplier, every row met: the KKT conditions), computed as the dual method's last
step computes it on that active set, so the shortcut decides only how the result is found. It
is the common case of a formation held back by the half-responsibility rows: on ``swarm10k`` at
``alpha = 2`` every bound follower has one active row, the follower ahead of it. Otherwise (two
or more active rows, a conflict) the dual method solves the QP from the start.

Candidates: no pair row is built beyond :func:`pair_reach` (``radius``, or nearer with a speed
limit, where the speed box implies every farther row), so the step loops cut each follower's
candidates to that reach plus the Verlet list's skin (``leadfollow.consensus.adjacency``):
the same rows in the same order, fewer candidates to read (on ``swarm10k`` at ``alpha = 2``
and ``max_speed = 3``, 20 of 35). After a bound agent, the next agent's pair rows are built and
checked in one pass (it is likely bound too); after a free one, checked without being stored.
Both make the same decision by the same arithmetic, so the order the agents are visited in
changes no bit.

Infeasibility
-------------
When the constraints conflict (detected by the dual method: a violated constraint whose normal
is a non-positive combination of the active ones, Farkas), the filter solves instead the
*least-violation* relaxation: one shared violation ``t >= 0`` (a velocity, on the normalised
rows) for every barrier row, the speed-limit rows kept hard,

    min |u - u_nom|^2 + W t^2   s.t.   a_k^T u / |a_k| + t >= b_k / |a_k|   (barrier rows),
                                       a_k^T u >= b_k                        (speed rows),

``W = slack_weight`` (default 1e6): as ``W`` grows, ``t`` tends to the least achievable maximum
violation ``min_u max_k (b_k - a_k^T u) / |a_k|``, and ``u`` to the closest velocity achieving
it. With ``tau = sqrt(W) t`` this is again a projection, of ``(u_nom, 0)`` in R^(d+1), solved by
the same method (exact to about 1e-10: the lifted Gram matrices have condition number about
``W``). The agent's status is 1 (relaxed) and its violation ``t`` is returned: a
caller counts the infeasible steps, never silently. A row with ``a = 0`` (two agents at the same
point) cannot be met by any ``u`` if ``b > 0``: it is left out and the agent flagged status 1.

Guarantees
----------
For the single integrator ``dx_i/dt = u_i`` in continuous time, with every follower's QP
feasible, exact neighbour lists and ``radius > D_s`` (a pair enters the lists while ``h > 0``),
``dh/dt >= -alpha h`` on every barrier, so ``{h >= 0}`` is forward invariant: no two agents
closer than ``D_s``, none closer than ``D_s / 2`` to an obstacle's surface or a wall
(Ames et al., 2017; Wang, Ames & Egerstedt, T-RO 2017).

Sampled in time, with step ``dt``, ``alpha dt <= 1`` and ``|u| <= U`` (Euclidean) for every
agent at every stage:

* filter evaluated once per step and held (forward Euler, or ``control.cbf_update = "step"``
  with RK4: ``leadfollow.consensus.protocol.FilterHold``; a zero-order hold): *exact*. Each
  ``h`` above is convex along a straight line (``|d + s v|^2`` has second derivative
  ``2 |v|^2 >= 0``; the wall barriers are linear), so ``h(t + dt) >= h + dt dh/dt >= (1 -
  alpha dt) h >= 0``. For the leader this needs ``u_0`` to be its displacement over the step
  divided by ``dt``; with its velocity at the step's start instead, the error is at most
  ``|x_i - x_0| A_0 dt^2`` for a leader acceleration bounded by ``A_0``. An agent that moves
  by ``sigma u_i``, ``0 < sigma <= dt`` (a saturated unicycle's point, its speed scaled along
  ``u_i``), keeps its follower, obstacle and wall barriers too: their rows have ``b <= 0``
  where ``h >= 0``, so ``sigma a^T u_i >= sigma b >= dt b``. Not its leader barrier, whose row
  has ``b > 0`` while the leader closes in: it falls short by up to ``(dt - sigma) b``.
* filter evaluated at each stage of classic RK4 (stage times ``c = 0, 1/2, 1/2, 1``, weights
  ``1/6, 1/3, 1/3, 1/6``): with ``V`` a bound on the relative speed of the pair (``2 U``
  between followers, ``U + V_0`` to the leader, ``U`` to an obstacle) and ``D`` the barrier's
  distance (``D_s``, or ``r_k + D_s / 2``), one step from ``h >= 0`` gives

      h(t + dt) >= -C dt^2,   C = V^2 + alpha V D + alpha V^2 dt / 3,

  and over any number of steps ``h >= -C dt / alpha`` (by induction: ``h+ >= (1 - alpha dt)
  h - C dt^2`` whenever ``h <= 0``), so the distance stays above ``sqrt(D^2 - C dt / alpha)``.
  Derivation: with ``Delta_s`` the separation at stage ``s``, ``|Delta_s - Delta| <= c_s dt V``;
  the stage constraint ``2 Delta_s^T dv_s >= -alpha h_s`` then gives ``2 Delta^T dv_s >=
  -alpha h_s - 2 c_s dt V^2`` and ``h_s <= h + 2 c_s dt V |Delta| + c_s^2 dt^2 V^2``; sum with
  the RK4 weights (``sum b c = 1/2``, ``sum b c^2 = 1/3``) and drop ``dt^2 |dv|^2 >= 0``.
  :func:`separation_bound` evaluates both numbers. The neighbour lists must hold every pair
  closer than ``D_s + dt V`` at the step's start (``radius >= D_s + dt V`` suffices).

What it does not guarantee: anything on a step where some QP was relaxed (status 1) — the
violation ``t`` is returned and the step must be counted; anything for a unicycle's body unless
``D_s`` and the obstacle radii are inflated by the look-ahead distance ``d`` (the filter acts
on the look-ahead point, the body is within ``d`` of it); convergence to the leader (the
filter may stop a follower, e.g. behind an obstacle or in a deadlock of symmetric agents).

Compiled entry points
---------------------
:func:`qp_project` (one agent), :func:`qp_project_many` (a batch), :func:`filter_kernel` (all
agents, axis-major ``(d, N)`` arrays, callable from other compiled code, with the CSR lists of
``leadfollow.consensus.adjacency.neighbour_csr``), :func:`filter_pairs` (the same on a pair
list: the step loops' serial path) and :func:`filter_rows` (the same over per-agent rows and
obstacle lists, threaded: the step loops' path above 64 followers) are ``numba`` functions;
the per-agent loop and the QP are compiled without reference counting
(``leadfollow.consensus.jit.kernel``: the atomic counts of the arrays every inlined helper
binds cost 2-3x the arithmetic), and the pair rows are built without a branch;
:func:`solve_qp` and :func:`cbf_filter` are their validated NumPy wrappers, returning result
dataclasses. Each agent's QP is computed alone, in a fixed order, no ``fastmath``: equal
inputs give bitwise-equal outputs, whatever the entry point and the thread count.

Examples
--------
>>> import numpy as np
>>> r = solve_qp([1.0, 0.0], [[-1.0, 0.0]], [-0.5])  # u_x <= 0.5
>>> r.u.tolist(), r.active.tolist(), r.status
([0.5, 0.0], [0], 0)
>>> p = CBFParams(safety_distance=1.0, alpha=1.0, radius=3.0)
>>> x = np.array([[0.0, 0.0], [1.5, 0.0]])
>>> out = cbf_filter(x, np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([0]), np.array([1]), p)
>>> out.u.round(4).tolist(), out.active.tolist(), int(out.infeasible.sum())
([[0.2083, 0.0], [-0.2083, 0.0]], [1, 1], 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
from leadfollow.consensus.adjacency import neighbour_csr
from leadfollow.consensus.jit import inline as _inline
from leadfollow.consensus.jit import jit as _jit
from leadfollow.consensus.jit import kernel as _kernel
from leadfollow.consensus.jit import threaded as _threaded
from numpy.typing import ArrayLike, NDArray

from .errors import ConsensusInputError

__all__ = [
    "STATUS_FAILED",
    "STATUS_OK",
    "STATUS_RELAXED",
    "CBFParams",
    "FilterResult",
    "QPResult",
    "SeparationBound",
    "cbf_filter",
    "filter_kernel",
    "filter_pairs",
    "filter_rows",
    "pair_reach",
    "qp_project",
    "qp_project_many",
    "separation_bound",
    "solve_qp",
]

Array = NDArray[np.float64]

#: Agent status: the QP was feasible and solved exactly.
STATUS_OK = 0
#: The constraints conflicted: the least-violation relaxation was solved (count this step).
STATUS_RELAXED = 1
#: The iteration cap was reached (never observed; the returned ``u`` is the last iterate).
STATUS_FAILED = 2

_DEP = 1e-20  # |z|^2 below this (unit normals): the entering normal is dependent on the active
_RPOS = 1e-14  # dual step component counted positive above this
_REACH = (1.0 + 1e-9) ** 2  # the screen's margin on |u_nom|^2 (_solve), for the rounding


# ----------------------------------------------------------------------------- dense kernel


@_inline
def _gauss(G, q):
    """Solve the ``q x q`` system stored augmented in ``G[:q, :q+1]`` in place (partial
    pivoting); the solution ends in ``G[:q, q]``. False if singular."""
    for k in range(q):
        piv = k
        best = abs(G[k, k])
        for i in range(k + 1, q):
            if abs(G[i, k]) > best:
                best = abs(G[i, k])
                piv = i
        if best == 0.0:
            return False
        if piv != k:
            for jj in range(k, q + 1):
                tmp = G[k, jj]
                G[k, jj] = G[piv, jj]
                G[piv, jj] = tmp
        for i in range(k + 1, q):
            f = G[i, k] / G[k, k]
            for jj in range(k, q + 1):
                G[i, jj] -= f * G[k, jj]
    for k in range(q - 1, -1, -1):
        s = G[k, q]
        for jj in range(k + 1, q):
            s -= G[k, jj] * G[jj, q]
        G[k, q] = s / G[k, k]
    return True


@_inline
def _gram(N, act, q, nd, G):
    """``G[:q, :q] = N_A N_A^T``, the Gram matrix of the active normals."""
    for i in range(q):
        ai = act[i]
        for j in range(q):
            aj = act[j]
            s = 0.0
            for a in range(nd):
                s += N[ai, a] * N[aj, a]
            G[i, j] = s


@_inline
def _directions(N, act, q, p, nd, G, r, z):
    """Dual step ``r = (N_A N_A^T)^-1 N_A n_p`` and primal step ``z = n_p - N_A^T r``."""
    _gram(N, act, q, nd, G)
    for i in range(q):
        s = 0.0
        for a in range(nd):
            s += N[act[i], a] * N[p, a]
        G[i, q] = s
    if q > 0:
        _gauss(G, q)
    for i in range(q):
        r[i] = G[i, q]
    zz = 0.0
    for a in range(nd):
        s = N[p, a]
        for i in range(q):
            s -= r[i] * N[act[i], a]
        z[a] = s
        zz += s * s
    return zz


@_inline
def _polish(y0, N, c, act, q, nd, y, lam, G):
    """Recompute ``y`` and the multipliers from the active set alone (removes the drift of
    the iterations)."""
    _gram(N, act, q, nd, G)
    for i in range(q):
        ai = act[i]
        s = c[ai]
        for a in range(nd):
            s -= N[ai, a] * y0[a]
        G[i, q] = s
    if q > 0 and not _gauss(G, q):
        return
    for a in range(nd):
        s = y0[a]
        for i in range(q):
            s += G[i, q] * N[act[i], a]
        y[a] = s
    for i in range(q):
        lam[i] = G[i, q]


@_inline
def _dual_active_set(y0, N, c, m, nd, y, act, lam, G, r, z, tol, max_iter):
    """Goldfarb–Idnani for ``min |y - y0|^2 s.t. N_k . y >= c_k`` (unit rows ``N_k``).

    Returns ``(q, status)``: ``q`` active rows in ``act[:q]`` with multipliers ``lam[:q]``,
    ``status`` 0 optimal, 1 infeasible, 2 iteration cap."""
    for a in range(nd):
        y[a] = y0[a]
    q = 0
    it = 0
    while True:
        p = -1
        worst = -tol
        for k in range(m):
            s = -c[k]
            for a in range(nd):
                s += N[k, a] * y[a]
            if s < worst:
                isact = False
                for i in range(q):
                    if act[i] == k:
                        isact = True
                if not isact:
                    worst = s
                    p = k
        if p < 0:
            _polish(y0, N, c, act, q, nd, y, lam, G)
            return q, 0
        lam_p = 0.0
        while True:
            it += 1
            if it > max_iter:
                return q, 2
            zz = _directions(N, act, q, p, nd, G, r, z)
            s_p = -c[p]
            for a in range(nd):
                s_p += N[p, a] * y[a]
            t2 = -s_p / zz if zz > _DEP else math.inf
            t1 = math.inf
            drop = -1
            for i in range(q):
                if r[i] > _RPOS:
                    v = lam[i] / r[i]
                    if v < t1:
                        t1 = v
                        drop = i
            if t1 == math.inf and t2 == math.inf:
                return q, 1
            t = t2 if t2 <= t1 else t1
            if t2 != math.inf:
                for a in range(nd):
                    y[a] += t * z[a]
            for i in range(q):
                lam[i] -= t * r[i]
            lam_p += t
            if t2 <= t1:
                act[q] = p
                lam[q] = lam_p
                q += 1
                break
            for i in range(drop, q - 1):
                act[i] = act[i + 1]
                lam[i] = lam[i + 1]
            q -= 1


@_inline
def _feasible(u_nom, A, b, m, d):
    """Does ``u_nom`` meet every row exactly as given (no tolerance)?"""
    for k in range(m):
        s = -b[k]
        for a in range(d):
            s += A[k, a] * u_nom[a]
        if not s >= 0.0:
            return False
    return True


@_inline
def _agent_qp(u_nom, A, b, hard, m, dtag, w, u_out, act_out, S):
    """One agent's safety QP on rows ``A[:m, :d] u >= b[:m]`` (``hard[k]``: never relaxed),
    ``dtag`` an array of ``d`` dimensions (the compiled code is specialised on it).

    ``S`` is the scratch tuple of :func:`_scratch`. Returns ``(q, status, violation)`` with the
    active original rows in ``act_out[:q]``."""
    d = dtag.ndim
    if _feasible(u_nom, A, b, m, d):  # fast path: u_nom meets every row as given
        for a in range(d):
            u_out[a] = u_nom[a]
        return 0, 0, 0.0
    return _agent_qp_full(u_nom, A, b, hard, m, dtag, w, u_out, act_out, S)


@_inline
def _one_row(u_nom, A, b, m, d, u_out, act_out):
    """The QP's solution when it has one active row: the projection of ``u_nom`` onto its
    most violated row (the largest ``(b_k - a_k^T u_nom) / |a_k|``), if that meets every
    other row exactly. Then it is optimal: one active row with a positive multiplier and every
    row met are the KKT conditions of the strictly convex QP, so the choice of the row only
    decides whether this path is taken, never the result. Written to ``u_out`` as
    :func:`_polish` computes it (the dual method's last step on that active set: the same
    bits), with ``act_out[0]``; True. False (nothing written but the scratch ``u_out``): the
    dual method solves it."""
    p = -1
    best = 0.0  # the largest s_k^2 / |a_k|^2 over the violated rows (s_k < 0)
    bn2 = 1.0
    for k in range(m):
        s = -b[k]
        n2 = 0.0
        for a in range(d):
            s += A[k, a] * u_nom[a]
            n2 += A[k, a] * A[k, a]
        if s < 0.0:  # (rare: a branch, no chain through the loop)
            if n2 == 0.0:
                return False  # a zero row that cannot be met
            v = s * s / n2
            if v > best:
                best = v
                p = k
                bn2 = n2
    if p < 0:
        return False
    nrm = math.sqrt(bn2)
    G = 0.0
    rhs = b[p] / nrm
    for a in range(d):
        na = A[p, a] / nrm
        G += na * na
        rhs -= na * u_nom[a]
    lam = rhs / G
    for a in range(d):
        u_out[a] = u_nom[a] + lam * (A[p, a] / nrm)
    for k in range(m):
        if k != p:
            dot = 0.0
            for a in range(d):
                dot += A[k, a] * u_out[a]
            if not dot - b[k] >= 0.0:
                return False
    act_out[0] = p
    return True


@_inline
def _agent_qp_full(u_nom, A, b, hard, m, dtag, w, u_out, act_out, S):
    """:func:`_agent_qp` past its fast path: the one-row solution (:func:`_one_row`, inlined:
    the common case), else the dual method (:func:`_dual_qp`)."""
    if _one_row(u_nom, A, b, m, dtag.ndim, u_out, act_out):
        return 1, 0, 0.0
    return _dual_qp(u_nom, A, b, hard, m, dtag, w, u_out, act_out, S)


@_kernel
def _dual_qp(u_nom, A, b, hard, m, dtag, w, u_out, act_out, S):
    """One agent's QP by the dual method, with the rows screened when ``u = 0`` meets them
    all (:func:`_solve`); a screened solve that is not optimal (status 1 or 2) is done again
    on every row."""
    d = dtag.ndim
    reach2 = 0.0
    for a in range(d):
        reach2 += u_nom[a] * u_nom[a]
    zero_ok = True
    for k in range(m):
        zero_ok &= not b[k] > 0.0
    reach2 = _REACH * reach2 if zero_ok else math.inf
    while True:  # (one call site: the solver is inlined once)
        q, status, violation = _solve(u_nom, A, b, hard, m, dtag, w, u_out, act_out, S, reach2)
        if status == 0 or reach2 == math.inf:
            return q, status, violation
        reach2 = math.inf


@_inline
def _solve(u_nom, A, b, hard, m, dtag, w, u_out, act_out, S, reach2):
    """One agent's QP by :func:`_dual_active_set` on the unit rows, with the least-violation
    relaxation when they conflict; the rows that ``u_nom`` meets with a margin beyond
    ``sqrt(reach2)`` in their unit form ``a/|a| u >= b/|a|`` are left out (``reach2 = inf``:
    none).

    The screen is exact when ``u = 0`` meets every row and ``reach2 >= |u_nom|^2``: the dual
    method's objective ``|y - u_nom|^2`` rises monotonically to the optimum's, at most
    ``|0 - u_nom|^2``, so no iterate ``y`` violates a row left out, and the method takes the
    same steps with them as without (its tolerance, relative to the rows it keeps, aside)."""
    d = dtag.ndim
    N, c, idx, N2, c2, y0, y, act, lam, G, r, z = S
    scale = 1.0
    for a in range(d):
        scale = max(scale, abs(u_nom[a]))
    forced = False
    mm = 0
    for k in range(m):  # which rows stay, in idx[:mm] (no branch: the screen is unpredictable)
        s = -b[k]
        n2 = 0.0
        for a in range(d):
            s += A[k, a] * u_nom[a]
            n2 += A[k, a] * A[k, a]
        forced |= (n2 == 0.0) & (b[k] > 0.0) & (not hard[k])  # a zero row that cannot be met
        idx[mm] = k
        c[mm] = n2  # kept for the normalisation below (c[kk] is overwritten there)
        mm += (n2 > 0.0) & (not ((s > 0.0) & (s * s > reach2 * n2)))
    for kk in range(mm):
        k = idx[kk]
        nrm = math.sqrt(c[kk])
        for a in range(d):
            N[kk, a] = A[k, a] / nrm
        c[kk] = b[k] / nrm
        scale = max(scale, abs(c[kk]))
    tol = 1e-13 * scale
    max_iter = 10 * mm + 20
    for a in range(d):
        y0[a] = u_nom[a]
    q, status = _dual_active_set(y0, N, c, mm, d, y, act, lam, G, r, z, tol, max_iter)
    violation = 0.0
    if status == 1:
        # least-violation relaxation in R^(d+1): rows [n, 1/sqrt(W)] / sqrt(1 + 1/W) (soft),
        # [n, 0] (hard), and tau >= 0
        sw = 1.0 / math.sqrt(w)
        nn = math.sqrt(1.0 + 1.0 / w)
        for k in range(mm):
            if hard[idx[k]]:
                for a in range(d):
                    N2[k, a] = N[k, a]
                N2[k, d] = 0.0
                c2[k] = c[k]
            else:
                for a in range(d):
                    N2[k, a] = N[k, a] / nn
                N2[k, d] = sw / nn
                c2[k] = c[k] / nn
        for a in range(d):
            N2[mm, a] = 0.0
        N2[mm, d] = 1.0
        c2[mm] = 0.0
        y0[d] = 0.0
        q, st2 = _dual_active_set(y0, N2, c2, mm + 1, d + 1, y, act, lam, G, r, z, tol,
                                  10 * (mm + 1) + 20)  # fmt: skip
        violation = y[d] * sw
        status = 1 if st2 == 0 else 2
        qq = 0
        for i in range(q):
            if act[i] < mm:
                act[qq] = act[i]
                qq += 1
        q = qq
    for a in range(d):
        u_out[a] = y[a]
    for i in range(q):
        act_out[i] = idx[act[i]]
    if forced and status == 0:
        status = 1
    return q, status, violation


@_jit
def _scratch(mmax, d):
    nd = d + 1
    return (
        np.empty((mmax + 1, nd)),
        np.empty(mmax + 1),
        np.empty(mmax + 1, dtype=np.int64),
        np.empty((mmax + 1, nd)),
        np.empty(mmax + 1),
        np.empty(nd),
        np.empty(nd),
        np.empty(nd + 1, dtype=np.int64),
        np.empty(nd + 1),
        np.empty((nd + 1, nd + 2)),
        np.empty(nd + 1),
        np.empty(nd),
    )


@_jit
def qp_project(u_nom, A, b, hard, slack_weight, u_out, active_out):
    """Exact solution of one agent's QP ``min |u - u_nom|^2 s.t. A u >= b`` (compiled).

    ``A`` is ``(m, d)``, ``d`` 2 or 3, ``b`` ``(m,)``, ``hard`` ``(m,)`` booleans (rows kept
    hard by the relaxation: the speed limit). Writes ``u_out`` (``d``) and the active rows in
    ``active_out[:q]`` (length ``>= d``). Returns ``(q, status, violation)``: status 0
    (:data:`STATUS_OK`), 1 (:data:`STATUS_RELAXED`: least-violation relaxation with shared
    violation ``violation``) or 2 (:data:`STATUS_FAILED`). No validation (see
    :func:`solve_qp`).

    Examples
    --------
    >>> u, act = np.empty(2), np.empty(2, dtype=np.int64)
    >>> qp_project(np.array([1.0, 1.0]), np.array([[-1.0, 0.0], [0.0, -1.0]]),
    ...            np.array([0.0, 0.0]), np.zeros(2, dtype=np.bool_), 1e6, u, act)
    (2, 0, 0.0)
    >>> u.tolist()
    [0.0, 0.0]
    """
    m, d = A.shape
    S = _scratch(m, d)
    if d == 2:
        return _agent_qp(u_nom, A, b, hard, m, np.zeros((0, 0)), slack_weight, u_out, active_out,
                         S)  # fmt: skip
    return _agent_qp(u_nom, A, b, hard, m, np.zeros((0, 0, 0)), slack_weight, u_out, active_out, S)


@_jit
def qp_project_many(u_nom, A, b, hard, slack_weight, u_out, status):
    """:func:`qp_project` for ``B`` independent instances of ``m`` rows each (compiled, one
    scratch for all): ``u_nom`` ``(B, d)``, ``A`` ``(B, m, d)``, ``b`` and ``hard`` ``(B, m)``;
    writes ``u_out`` ``(B, d)`` and ``status`` ``(B,)``, returns the total active count.
    What ``benchmarks/cbf_qp.py`` times per solve.

    Examples
    --------
    >>> u, st = np.empty((1, 2)), np.empty(1, dtype=np.int8)
    >>> qp_project_many(np.array([[1.0, 0.0]]), np.array([[[-1.0, 0.0]]]), np.array([[-0.5]]),
    ...                 np.zeros((1, 1), dtype=np.bool_), 1e6, u, st)
    1
    >>> u.tolist(), st.tolist()
    ([[0.5, 0.0]], [0])
    """
    _, m, d = A.shape
    S, act = _scratch(m, d), np.empty(d + 1, dtype=np.int64)
    if d == 2:  # the dimension as an array's (the axis loops unroll)
        return _project_batch(u_nom, A, b, hard, slack_weight, u_out, status, np.zeros((0, 0)),
                              S, act)  # fmt: skip
    return _project_batch(u_nom, A, b, hard, slack_weight, u_out, status, np.zeros((0, 0, 0)), S,
                          act)  # fmt: skip


@_kernel
def _project_batch(u_nom, A, b, hard, w, u_out, status, dtag, S, act):
    """:func:`qp_project_many` for ``d = dtag.ndim`` on its scratch (no reference counting)."""
    B, m, d = A.shape
    total = 0
    for k in range(B):
        if _feasible(u_nom[k], A[k], b[k], m, d):  # fast path: u_nom meets every row
            for a in range(d):
                u_out[k, a] = u_nom[k, a]
            status[k] = 0
            continue
        q, st, _ = _agent_qp_full(u_nom[k], A[k], b[k], hard[k], m, dtag, w, u_out[k], act, S)
        status[k] = st
        total += q
    return total


# ----------------------------------------------------------------------------- all agents


@_inline
def _row(A, b, hard, m, d, xi, c, rhs_scale, h_shift):
    """Row ``m``: ``2 (x_i - c)^T u >= -rhs_scale (|x_i - c|^2 - h_shift)``; returns the
    squared distance."""
    r2 = 0.0
    for a in range(d):
        dx = xi[a] - c[a]
        A[m, a] = 2.0 * dx
        r2 += dx * dx
    b[m] = -rhs_scale * (r2 - h_shift)
    hard[m] = False
    return r2


@_inline
def _axis_row(A, b, hard, m, d, ax, sgn, rhs, is_hard):
    """Row ``m``: ``sgn u[ax] >= rhs``."""
    for a in range(d):
        A[m, a] = 0.0
    A[m, ax] = sgn
    b[m] = rhs
    hard[m] = is_hard


@_inline
def _pair_rows(i, xt, xi, uc, indptr, indices, prm, A, b, hard, dtag):
    """Agent ``i``'s rows towards the other followers (half responsibility), from row 0, and
    whether ``uc`` fails one of them (the test of :func:`_agent_meets`, the same arithmetic):
    ``(m, unmet)``. ``dtag``: an array of ``d`` dimensions (the axis loops unroll). Every
    candidate's row is written whether or not it counts, the count raised by the test (no
    branch: a mispredicted one per candidate cost 3x the row), so ``A`` and ``b`` have room for
    every candidate. The rows after them: :func:`_other_rows`."""
    d = dtag.ndim
    ds, alpha, radius, vmax = prm[0], prm[1], prm[2], prm[3]
    ds2, rad2 = ds * ds, radius * radius
    # a row a^T u >= b that the speed box implies (b <= -U |a|_1) is left out: never active
    m = 0
    unmet = False
    for e in range(indptr[i], indptr[i + 1]):  # half responsibility towards each follower
        j = indices[e]  # (read by index: a column view per pair costs more than the row)
        r2 = 0.0
        l1 = 0.0
        dot = 0.0
        for a in range(d):
            dx = xi[a] - xt[a, j]
            A[m, a] = 2.0 * dx
            r2 += dx * dx
            l1 += abs(dx)
            dot += 2.0 * dx * uc[a]
        rhs = -0.5 * alpha * (r2 - ds2)
        b[m] = rhs
        hard[m] = False
        unmet |= _pair_unmet(r2, l1, dot, alpha, ds2, rad2, vmax)  # _agent_meets' own test
        m += (r2 <= rad2) & (not rhs <= -2.0 * vmax * l1)
    return m, unmet


@_inline
def _other_rows(m, xi, x0, u0, centers, radii, ol, wlo, whi, prm, A, b, hard, dtag):
    """Agent ``i``'s rows after the pairs' (:func:`_pair_rows`) from row ``m``: the leader
    (full responsibility: it does not cooperate), the obstacles ``ol`` (ascending indices,
    every obstacle within reach among them; rows written as the pairs'), the walls and the
    speed box (:func:`_box_rows`); the new count."""
    d = dtag.ndim
    ds, alpha, radius, vmax, v0 = prm[0], prm[1], prm[2], prm[3], prm[5]
    ds2, rad2, half = ds * ds, radius * radius, 0.5 * ds
    if len(x0) == d:  # full responsibility towards the leader, which does not cooperate
        r2 = _row(A, b, hard, m, d, xi, x0, alpha, ds2)
        if r2 <= rad2:
            dot = 0.0
            for a in range(d):
                dot += A[m, a] * u0[a]
            b[m] = b[m] + dot + 2.0 * math.sqrt(r2) * v0
            m += 1
    for k in ol:
        rr = radii[k] + half
        r2 = 0.0
        l1 = 0.0
        for a in range(d):
            dx = xi[a] - centers[k, a]
            A[m, a] = 2.0 * dx
            r2 += dx * dx
            l1 += abs(dx)
        rhs = -alpha * (r2 - rr * rr)
        b[m] = rhs
        hard[m] = False
        m += (r2 <= (radius + radii[k]) * (radius + radii[k])) & (not rhs <= -2.0 * vmax * l1)
    return _box_rows(A, b, hard, m, d, xi, wlo, whi, half, radius, alpha, vmax)


@_inline
def _box_rows(A, b, hard, m, d, xi, wlo, whi, half, radius, alpha, vmax):
    """The wall rows (``wlo`` of length 0: none) and the speed box's (``vmax = inf``: none)
    from row ``m``; the new count."""
    if len(wlo) == d:
        for ax in range(d):
            h = xi[ax] - wlo[ax] - half
            if h <= radius:
                _axis_row(A, b, hard, m, d, ax, 1.0, -alpha * h, False)
                m += 1
            h = whi[ax] - half - xi[ax]
            if h <= radius:
                _axis_row(A, b, hard, m, d, ax, -1.0, -alpha * h, False)
                m += 1
    if vmax < math.inf:
        for ax in range(d):
            _axis_row(A, b, hard, m, d, ax, 1.0, -vmax, True)
            _axis_row(A, b, hard, m + 1, d, ax, -1.0, -vmax, True)
            m += 2
    return m


@_inline
def _agent_meets(i, xt, xi, un, indptr, indices, x0, u0, centers, radii, ol, wlo, whi, prm, dtag):
    """Does ``un`` meet every row :func:`_pair_rows` and :func:`_other_rows` would build for
    agent ``i`` (the same rows, nothing stored)? The filter's fast path: most agents are free.
    The pair rows are checked without a branch (:func:`_pair_unmet`), all of them: several
    times faster than stopping at the first unmet row."""
    d = dtag.ndim
    ds, alpha, radius, vmax = prm[0], prm[1], prm[2], prm[3]
    ds2, rad2 = ds * ds, radius * radius
    unmet = False
    for e in range(indptr[i], indptr[i + 1]):
        j = indices[e]
        r2 = 0.0
        l1 = 0.0
        dot = 0.0
        for a in range(d):
            dx = xi[a] - xt[a, j]
            r2 += dx * dx
            l1 += abs(dx)
            dot += 2.0 * dx * un[a]
        unmet |= _pair_unmet(r2, l1, dot, alpha, ds2, rad2, vmax)
    if unmet:
        return False
    return _others_meet(xi, un, x0, u0, centers, radii, ol, wlo, whi, prm, d)


@_inline
def _pair_unmet(r2, l1, dot, alpha, ds2, rad2, vmax):
    """Is the pair row of :func:`_pair_rows` at squared distance ``r2`` (``l1``: the 1-norm
    of the separation, ``dot``: ``2 (x_i - x_j)^T u``) built, and not met by ``u``? (A row
    the speed box implies is not built.) Branch-free."""
    rhs = -0.5 * alpha * (r2 - ds2)
    return (r2 <= rad2) & (not rhs <= -2.0 * vmax * l1) & (not dot - rhs >= 0.0)


@_inline
def _others_meet(xi, un, x0, u0, centers, radii, ol, wlo, whi, prm, d):
    """:func:`_agent_meets` for the rows other than the pairs (leader, obstacles ``ol``, walls,
    speed)."""
    ds, alpha, radius, vmax, v0 = prm[0], prm[1], prm[2], prm[3], prm[5]
    ds2, rad2, half = ds * ds, radius * radius, 0.5 * ds
    if len(x0) == d:
        r2 = 0.0
        for a in range(d):
            dx = xi[a] - x0[a]
            r2 += dx * dx
        if r2 <= rad2:
            lead = 0.0
            for a in range(d):
                lead += 2.0 * (xi[a] - x0[a]) * u0[a]
            rhs = -alpha * (r2 - ds2) + lead + 2.0 * math.sqrt(r2) * v0
            s = -rhs
            for a in range(d):
                s += 2.0 * (xi[a] - x0[a]) * un[a]
            if not s >= 0.0:
                return False
    for k in ol:
        rr = radii[k] + half
        r2 = 0.0
        l1 = 0.0
        for a in range(d):
            dx = xi[a] - centers[k, a]
            r2 += dx * dx
            l1 += abs(dx)
        rhs = -alpha * (r2 - rr * rr)
        if r2 <= (radius + radii[k]) * (radius + radii[k]) and not rhs <= -2.0 * vmax * l1:
            s = -rhs
            for a in range(d):
                s += 2.0 * (xi[a] - centers[k, a]) * un[a]
            if not s >= 0.0:
                return False
    if len(wlo) == d:
        for ax in range(d):
            h = xi[ax] - wlo[ax] - half
            if h <= radius and not alpha * h + un[ax] >= 0.0:
                return False
            h = whi[ax] - half - xi[ax]
            if h <= radius and not alpha * h - un[ax] >= 0.0:
                return False
    if vmax < math.inf:
        for ax in range(d):
            if not (vmax + un[ax] >= 0.0 and vmax - un[ax] >= 0.0):
                return False
    return True


@_jit
def filter_kernel(
    xt, ut_nom, indptr, indices, x0, u0, centers, radii, wlo, whi, params, out_ut, status,
    active, violation,
):  # fmt: skip
    """The safety filter over all agents, axis-major (compiled, callable from compiled code).

    ``xt``, ``ut_nom`` and ``out_ut`` are ``(d, N)``; ``indptr``/``indices`` the CSR list of
    :func:`neighbour_csr` (candidates: pairs farther than the radius are skipped, so a Verlet
    list with a skin serves as is); ``x0``, ``u0`` the leader's position and velocity ``(d,)``
    (``x0`` of length 0: no leader); ``centers`` ``(K, d)``, ``radii`` ``(K,)``; ``wlo``,
    ``whi`` the wall box ``(d,)`` (length 0: no walls); ``params`` the array of
    :meth:`CBFParams.pack`. Writes ``out_ut`` (may be ``ut_nom`` itself), ``status`` (int8),
    ``active`` (int64, active constraint count) and ``violation`` (the relaxation's shared
    violation, 0 when feasible) per agent. Returns the number of agents with status != 0.
    """
    every = np.arange(len(radii))
    todo = np.arange(xt.shape[1])
    if xt.shape[0] == 2:  # the dimension as an array's (the axis loops unroll)
        return _filter_agents(
            xt, ut_nom, indptr, indices, every[:0], every, x0, u0, centers, radii, wlo, whi,
            params, out_ut, status, active, violation, todo, np.zeros((0, 0)),
        )  # fmt: skip
    return _filter_agents(
        xt, ut_nom, indptr, indices, every[:0], every, x0, u0, centers, radii, wlo, whi, params,
        out_ut, status, active, violation, todo, np.zeros((0, 0, 0)),
    )  # fmt: skip


@_inline
def _clip(v, vmax):
    """``v`` clipped to ``[-vmax, vmax]`` (``vmax = inf``: ``v``)."""
    return min(max(v, -vmax), vmax)


@_inline
def _obstacles_of(i, optr, oidx):
    """Agent ``i``'s candidate obstacles: its row of ``(optr, oidx)``, or all of ``oidx`` when
    ``optr`` is empty."""
    return oidx if optr.shape[0] == 0 else oidx[optr[i] : optr[i + 1]]


@_inline
def _filter_agents(
    xt, ut_nom, indptr, indices, optr, oidx, x0, u0, centers, radii, wlo, whi, params, out_ut,
    status, active, violation, todo, dtag,
):  # fmt: skip
    """:func:`filter_kernel` for the agents ``todo`` (the others are left as they are), agent
    ``i`` seeing the obstacles :func:`_obstacles_of` gives; the count of status != 0.
    ``dtag``: an array of ``d`` dimensions. Allocates the scratch for :func:`_filter_loop`."""
    d = dtag.ndim
    maxdeg = 0
    maxobs = 0
    for i in todo:
        maxdeg = max(maxdeg, indptr[i + 1] - indptr[i])
        maxobs = max(maxobs, len(_obstacles_of(i, optr, oidx)))
    mmax = maxdeg + 1 + maxobs + 4 * d
    rows = (np.empty((mmax, d)), np.empty(mmax), np.zeros(mmax, dtype=np.bool_))
    vecs = (np.empty(d), np.empty(d), np.empty(d), np.empty(d), np.empty(d + 1, dtype=np.int64))
    return _filter_loop(
        xt, ut_nom, indptr, indices, optr, oidx, x0, u0, centers, radii, wlo, whi, params, out_ut,
        status, active, violation, todo, dtag, rows, vecs, _scratch(mmax, d),
    )  # fmt: skip


@_kernel
def _filter_loop(
    xt, ut_nom, indptr, indices, optr, oidx, x0, u0, centers, radii, wlo, whi, params, out_ut,
    status, active, violation, todo, dtag, rows, vecs, S,
):  # fmt: skip
    """The per-agent loop of :func:`_filter_agents` on its scratch (``rows``: ``A, b, hard``;
    ``vecs``: four ``d``-vectors and the active-row buffer; ``S``: :func:`_scratch`), compiled
    without reference counting (:func:`leadfollow.consensus.jit.kernel`). After a bound
    agent the next one's rows are built and checked in one pass, after a free one checked
    alone (the same decision); a bound agent's QP: :func:`_one_row`, else :func:`_dual_qp`."""
    d = dtag.ndim
    w = params[4]
    vmax = params[3]
    A, b, hard = rows
    xi, un, uc, uo, act = vecs
    bad = 0
    fused = False
    m = 0
    for i in todo:
        ol = _obstacles_of(i, optr, oidx)
        q = 0
        for a in range(d):
            xi[a] = xt[a, i]
            un[a] = ut_nom[a, i]
            uc[a] = _clip(un[a], vmax)
            q += uc[a] != un[a]  # an active row of the speed box
        # fast path, no row built: the box's projection of u_nom (u_nom itself inside the box)
        # meets every row, so it solves the QP (the optimum over the box, and feasible)
        if fused:  # the last agent was bound: build its pair rows and check them at once
            m, unmet = _pair_rows(i, xt, xi, uc, indptr, indices, params, A, b, hard, dtag)
            free = not unmet and _others_meet(xi, uc, x0, u0, centers, radii, ol, wlo, whi,
                                              params, d)  # fmt: skip
        else:
            free = _agent_meets(i, xt, xi, uc, indptr, indices, x0, u0, centers, radii, ol, wlo,
                                whi, params, dtag)  # fmt: skip
        if free:
            st, viol = 0, 0.0
            for a in range(d):
                uo[a] = uc[a]
        else:
            # u_nom fails a row too: inside the box it is uc, outside it fails the box's
            if not fused:
                m, _ = _pair_rows(i, xt, xi, uc, indptr, indices, params, A, b, hard, dtag)
            m = _other_rows(m, xi, x0, u0, centers, radii, ol, wlo, whi, params, A, b, hard, dtag)
            if _one_row(un, A, b, m, d, uo, act):  # the common case, inlined
                q, st, viol = 1, 0, 0.0
            else:
                q, st, viol = _dual_qp(un, A, b, hard, m, dtag, w, uo, act, S)
        fused = not free
        for a in range(d):
            out_ut[a, i] = uo[a]
        status[i] = st
        active[i] = q
        violation[i] = viol
        if st != 0:
            bad += 1
    return bad


#: agents per block of :func:`filter_rows` (one scratch each)
_BLOCK = 256


@_threaded
def filter_rows(
    xt, ut_nom, ptr, nbr, optr, oidx, x0, u0, centers, radii, wlo, whi, params, out_ut, status,
    active, violation, dtag,
):  # fmt: skip
    """:func:`filter_kernel` over the per-agent rows of ``leadfollow.consensus.adjacency``,
    threaded over blocks of agents, with the same results bit for bit and for any thread count.

    ``ptr``/``nbr``: every agent's candidates (:func:`neighbour_csr`); ``optr``/``oidx``: its
    candidate obstacles, ascending, holding every obstacle whose rows can be built (centre
    within ``radius + r_k``). Each agent's QP reads only its own nominal velocity and the
    positions, so ``out_ut`` may be ``ut_nom`` and the blocks are independent. ``dtag``: an
    array of ``d`` dimensions (``np.zeros((0,) * d)``). Returns the count of agents with
    status != 0.
    """
    n = xt.shape[1]
    nblk = (n + _BLOCK - 1) // _BLOCK
    bad = np.zeros(nblk, dtype=np.int64)
    for blk in numba.prange(nblk):
        bad[blk] = _filter_agents(
            xt, ut_nom, ptr, nbr, optr, oidx, x0, u0, centers, radii, wlo, whi, params, out_ut,
            status, active, violation, np.arange(blk * _BLOCK, min(n, (blk + 1) * _BLOCK)), dtag,
        )  # fmt: skip
    return bad.sum()


@_jit
def filter_pairs(
    xt, ut_nom, ci, cj, x0, u0, centers, radii, wlo, whi, params, out_ut, status, active,
    violation, dtag,
):  # fmt: skip
    """:func:`filter_kernel` on the unordered candidate pairs ``(ci, cj)`` themselves, with the
    same results: one pass over the pairs checks both agents' pair rows at their nominal
    velocities clipped to the speed box (each pair once, with the same arithmetic as the
    per-agent check), then each agent's other rows; an agent whose clipped velocity meets them
    all gets it (the QP's solution) without its neighbour list. The lists (:func:`neighbour_csr`)
    are built only when some agent does not, and the full filter runs for those agents alone.
    ``dtag = np.zeros((0,) * d)`` specialises the compiled code on the dimension (the axis
    loops unroll)."""
    d = dtag.ndim
    n = xt.shape[1]
    ds, alpha, radius, vmax = params[0], params[1], params[2], params[3]
    ds2, rad2 = ds * ds, radius * radius
    free = np.ones(n, dtype=np.bool_)
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        r2 = 0.0
        l1 = 0.0
        dp = 0.0
        dq = 0.0
        for a in range(d):  # each end's row, as _agent_meets sums it (q's separation is -t)
            t = xt[a, p] - xt[a, q]
            r2 += t * t
            l1 += abs(t)
            dp += 2.0 * t * _clip(ut_nom[a, p], vmax)
            dq += 2.0 * -t * _clip(ut_nom[a, q], vmax)
        if _pair_unmet(r2, l1, dp, alpha, ds2, rad2, vmax):
            free[p] = False
        if _pair_unmet(r2, l1, dq, alpha, ds2, rad2, vmax):
            free[q] = False
    every = np.arange(len(radii))
    busy = np.empty(n, dtype=np.int64)
    nb = 0
    xi, uc = np.empty(d), np.empty(d)
    for i in range(n):
        q = 0
        for a in range(d):
            xi[a] = xt[a, i]
            uc[a] = _clip(ut_nom[a, i], vmax)
            q += uc[a] != ut_nom[a, i]
        if free[i] and _others_meet(xi, uc, x0, u0, centers, radii, every, wlo, whi, params, d):
            for a in range(d):
                out_ut[a, i] = uc[a]
            status[i] = 0
            active[i] = q
            violation[i] = 0.0
        else:
            busy[nb] = i
            nb += 1
    if nb == 0:
        return 0
    indptr, indices = neighbour_csr(ci, cj, n)
    return _filter_agents(
        xt, ut_nom, indptr, indices, every[:0], every, x0, u0, centers, radii, wlo, whi, params,
        out_ut, status, active, violation, busy[:nb], dtag,
    )  # fmt: skip


# ----------------------------------------------------------------------------- NumPy API


@dataclass(frozen=True)
class CBFParams:
    """Settings of the safety filter (issue 19's ``control.*`` keys).

    Parameters
    ----------
    safety_distance : float
        ``D_s > 0``, the centre distance every pair of agents keeps (``control.safety_distance``).
    alpha : float
        ``alpha > 0``, the class-K gain of ``dh/dt >= -alpha h`` (``control.cbf_alpha``).
    radius : float
        Sensing radius ``> D_s`` (``control.cbf_radius``, default rho in a scenario).
    max_speed : float
        Speed limit per axis, ``|u|_inf <= max_speed`` (``inf``: none).
    slack_weight : float
        ``W`` of the least-violation relaxation (large: close to the min-max violation).
    leader_speed : float
        Bound ``V_0 >= 0`` on the leader's speed not covered by the velocity passed (robust term).

    Examples
    --------
    >>> CBFParams(1.0, 2.0, 3.0).pack().tolist()
    [1.0, 2.0, 3.0, inf, 1000000.0, 0.0]
    >>> try:
    ...     CBFParams(1.0, 2.0, 0.5)
    ... except ValueError as e:
    ...     print(e)
    radius: got 0.5; expected a number > safety_distance = 1.0
    """

    safety_distance: float
    alpha: float
    radius: float
    max_speed: float = math.inf
    slack_weight: float = 1e6
    leader_speed: float = 0.0

    def __post_init__(self) -> None:
        for name in ("safety_distance", "alpha", "radius", "max_speed", "slack_weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
                raise ConsensusInputError(name, v, "a positive number")
            if name != "max_speed" and not math.isfinite(v):
                raise ConsensusInputError(name, v, "a finite positive number")
        v0 = self.leader_speed
        if isinstance(v0, bool) or not isinstance(v0, int | float) or not 0 <= v0 < math.inf:
            raise ConsensusInputError("leader_speed", v0, "a finite number >= 0")
        if not self.radius > self.safety_distance:
            raise ConsensusInputError(
                "radius", self.radius, f"a number > safety_distance = {self.safety_distance}"
            )

    def pair_reach(self, dim: int) -> float:
        """The centre distance beyond which no pair row is built (:func:`pair_reach`).

        Examples
        --------
        >>> round(CBFParams(1.0, 2.0, 10.5, max_speed=3.0).pair_reach(2), 4)
        8.6015
        """
        return pair_reach(self.pack(), dim)

    def pack(self) -> Array:
        """The ``params`` array of :func:`filter_kernel`."""
        return np.array(
            [
                self.safety_distance,
                self.alpha,
                self.radius,
                self.max_speed,
                self.slack_weight,
                self.leader_speed,
            ],
            dtype=np.float64,
        )


@dataclass(frozen=True)
class QPResult:
    """One agent's QP (:func:`solve_qp`): the velocity, the active rows (indices into the rows
    passed, in the order they entered), the status (:data:`STATUS_OK`,
    :data:`STATUS_RELAXED`, :data:`STATUS_FAILED`) and the relaxation's shared violation."""

    u: Array
    active: NDArray[np.int64]
    status: int
    violation: float


@dataclass(frozen=True)
class FilterResult:
    """The filter over all agents (:func:`cbf_filter`).

    ``u`` ``(N, d)`` filtered velocities; ``status`` ``(N,)`` int8; ``infeasible`` ``(N,)``
    bool, ``status != 0`` (count the step when any); ``active`` ``(N,)`` active constraint
    counts; ``violation`` ``(N,)`` shared violation of the relaxation (0 where feasible)."""

    u: Array
    status: NDArray[np.int8]
    infeasible: NDArray[np.bool_]
    active: NDArray[np.int64]
    violation: Array


def _floats(field: str, value: ArrayLike, shape: tuple[int | None, ...]) -> Array:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConsensusInputError(field, value, "an array of numbers") from None
    ok = a.ndim == len(shape) and all(
        s is None or s == t for s, t in zip(shape, a.shape, strict=True)
    )
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
    if not ok:
        raise ConsensusInputError(field, f"shape {a.shape}", f"an array of shape {want}")
    if not np.isfinite(a).all():
        raise ConsensusInputError(field, "non-finite entries", "finite numbers")
    return a


def solve_qp(
    u_nom: ArrayLike,
    A: ArrayLike,
    b: ArrayLike,
    hard: ArrayLike | None = None,
    slack_weight: float = 1e6,
) -> QPResult:
    """One agent's QP ``min |u - u_nom|^2 s.t. A u >= b``, exactly (see the module notes).

    Parameters
    ----------
    u_nom : array_like, shape (d,)
        Nominal velocity, ``d`` 2 or 3.
    A, b : array_like, shapes (m, d) and (m,)
        Constraint rows ``A[k] . u >= b[k]``.
    hard : array_like of bool, shape (m,), optional
        Rows the infeasibility relaxation keeps hard (default none).
    slack_weight : float
        ``W`` of the relaxation.

    Returns
    -------
    QPResult

    Examples
    --------
    >>> r = solve_qp([0.0, 0.0], [[1.0, 0.0], [-1.0, 0.0]], [1.0, 1.0])  # x >= 1, x <= -1
    >>> r.status, round(r.violation, 6), r.u.round(6).tolist()
    (1, 1.0, [0.0, 0.0])
    """
    u = _floats("u_nom", u_nom, (None,))
    d = len(u)
    if d not in (2, 3):
        raise ConsensusInputError("u_nom", f"length {d}", "a 2-D or 3-D velocity")
    Am = _floats("A", np.reshape(A, (-1, d)) if np.size(A) == 0 else A, (None, d))
    bv = _floats("b", b, (len(Am),))
    hv = np.zeros(len(Am), dtype=np.bool_) if hard is None else np.asarray(hard, dtype=np.bool_)
    if hv.shape != (len(Am),):
        raise ConsensusInputError("hard", f"shape {hv.shape}", f"shape ({len(Am)},)")
    w = float(slack_weight)
    if not (math.isfinite(w) and w > 0):
        raise ConsensusInputError("slack_weight", slack_weight, "a finite positive number")
    out = np.empty(d)
    act = np.empty(d + 1, dtype=np.int64)
    q, status, viol = qp_project(u, np.ascontiguousarray(Am), bv, hv, w, out, act)
    return QPResult(out, act[:q].copy(), int(status), float(viol))


def cbf_filter(
    positions: ArrayLike,
    nominal: ArrayLike,
    pairs_i: ArrayLike,
    pairs_j: ArrayLike,
    params: CBFParams,
    *,
    leader_position: ArrayLike | None = None,
    leader_velocity: ArrayLike | None = None,
    obstacle_centers: ArrayLike | None = None,
    obstacle_radii: ArrayLike | None = None,
    walls: tuple[ArrayLike, ArrayLike] | None = None,
) -> FilterResult:
    """Filter every follower's nominal velocity (validated wrapper of :func:`filter_kernel`).

    Parameters
    ----------
    positions, nominal : array_like, shape (N, d)
        Followers' positions and nominal velocities, ``d`` 2 or 3.
    pairs_i, pairs_j : array_like of int
        Candidate unordered pairs (each once; pairs beyond ``params.radius`` are skipped).
    params : CBFParams
    leader_position, leader_velocity : array_like, shape (d,), optional
        The leader (none when ``leader_position`` is None; velocity zero when omitted).
    obstacle_centers, obstacle_radii : array_like, shapes (K, d) and (K,), optional
    walls : (lo, hi), optional
        The workspace box, when its walls are on.

    Returns
    -------
    FilterResult

    Examples
    --------
    >>> p = CBFParams(safety_distance=1.0, alpha=1.0, radius=3.0, max_speed=0.5)
    >>> r = cbf_filter([[0.0, 0.0]], [[2.0, 0.0]], [], [], p, leader_position=[2.0, 0.0])
    >>> r.u.tolist(), r.active.tolist()
    ([[0.5, 0.0]], [1])
    """
    x = _floats("positions", positions, (None, None))
    n, d = x.shape
    if d not in (2, 3):
        raise ConsensusInputError("positions", f"shape {x.shape}", "2-D or 3-D positions (N, d)")
    u = _floats("nominal", nominal, (n, d))
    ci = np.asarray(pairs_i, dtype=np.int64).reshape(-1)
    cj = np.asarray(pairs_j, dtype=np.int64).reshape(-1)
    if ci.shape != cj.shape:
        raise ConsensusInputError("pairs_j", f"length {len(cj)}", f"length {len(ci)}")
    if len(ci) and (min(ci.min(), cj.min()) < 0 or max(ci.max(), cj.max()) >= n):
        raise ConsensusInputError("pairs", "an index out of range", f"indices in [0, {n})")
    if not isinstance(params, CBFParams):
        raise ConsensusInputError("params", type(params).__name__, "a CBFParams")
    if leader_position is None:
        x0 = np.empty(0)
        u0 = np.empty(0)
    else:
        x0 = _floats("leader_position", leader_position, (d,))
        u0 = (
            np.zeros(d)
            if leader_velocity is None
            else _floats("leader_velocity", leader_velocity, (d,))
        )
    if obstacle_centers is None:
        centers = np.empty((0, d))
        radii = np.empty(0)
    else:
        centers = _floats("obstacle_centers", obstacle_centers, (None, d))
        radii = _floats(
            "obstacle_radii", np.empty(0) if obstacle_radii is None else obstacle_radii,
            (len(centers),),
        )  # fmt: skip
    if walls is None:
        wlo = whi = np.empty(0)
    else:
        wlo = _floats("walls", walls[0], (d,))
        whi = _floats("walls", walls[1], (d,))
        if not (whi - wlo > params.safety_distance).all():
            raise ConsensusInputError("walls", (wlo.tolist(), whi.tolist()),
                                      "a box wider than safety_distance on every axis")  # fmt: skip
    indptr, indices = neighbour_csr(ci, cj, n)
    out = np.empty((d, n))
    status = np.empty(n, dtype=np.int8)
    active = np.empty(n, dtype=np.int64)
    violation = np.empty(n)
    filter_kernel(
        np.ascontiguousarray(x.T), np.ascontiguousarray(u.T), indptr, indices, x0, u0,
        np.ascontiguousarray(centers), radii, wlo, whi, params.pack(), out, status, active,
        violation,
    )  # fmt: skip
    return FilterResult(out.T, status, status != 0, active, violation)


def pair_reach(params: ArrayLike, dim: int) -> float:
    """The centre distance beyond which the filter builds no row towards another follower,
    for the packed ``params`` of :meth:`CBFParams.pack` in ``dim`` dimensions.

    A pair row ``2 (x_i - x_j)^T u >= -(alpha / 2) (r^2 - D_s^2)`` at distance ``r`` is built
    when ``r <= radius`` and the speed box ``|u|_inf <= U`` does not imply it, which it does
    when ``(alpha / 2) (r^2 - D_s^2) >= 2 U |x_i - x_j|_1``; as ``|x_i - x_j|_1 <= sqrt(dim)
    r``, that holds from ``r = (2 U sqrt(dim) + sqrt(4 U^2 dim + alpha^2 D_s^2)) / alpha`` on.
    The reach is the smaller of that and ``radius`` (``radius`` without a limit). The
    candidates the filter reads can be cut to it (``leadfollow.consensus.adjacency``) without
    changing a bit of its result.

    Examples
    --------
    >>> round(pair_reach(CBFParams(1.0, 2.0, 10.5, max_speed=3.0).pack(), 2), 4)
    8.6015
    >>> pair_reach(CBFParams(1.0, 2.0, 10.5).pack(), 2)  # no speed limit: the radius
    10.5
    """
    ds, alpha, radius, vmax = (float(v) for v in np.asarray(params, dtype=float)[:4])
    if not math.isfinite(vmax):
        return radius
    w = 2.0 * vmax * math.sqrt(dim)
    return min(radius, (w + math.sqrt(w * w + alpha * alpha * ds * ds)) / alpha)


@dataclass(frozen=True)
class SeparationBound:
    """How far a barrier ``h`` can fall below 0 with a fixed-step integrator
    (:func:`separation_bound`): after one step from ``h >= 0`` (``one_step``), over a whole
    run (``run``), and the distance that ``run`` allows (``min_distance``)."""

    one_step: float
    run: float
    min_distance: float


def separation_bound(
    distance: float,
    alpha: float,
    dt: float,
    relative_speed: float,
    method: Literal["euler", "rk4"] = "rk4",
) -> SeparationBound:
    """The integration error bound of the module notes for a barrier
    ``h = |Delta|^2 - distance^2``.

    ``relative_speed`` bounds the pair's relative speed at every stage (``2 U`` between
    followers, ``U + V_0`` to the leader, ``U`` to an obstacle, ``distance`` then
    ``r_k + D_s / 2``). ``"euler"``: the filter held over the step, exact (0). ``"rk4"``: the
    filter at each RK4 stage, ``C = V^2 + alpha V D + alpha V^2 dt / 3``, one step ``-C dt^2``,
    run ``-C dt / alpha``. Requires ``alpha dt <= 1``.

    Examples
    --------
    >>> b = separation_bound(1.0, 2.0, 0.01, 2.0)
    >>> round(b.one_step, 8), round(b.run, 6), round(b.min_distance, 6)
    (-0.00080267, -0.040133, 0.979728)
    """
    vals = {"distance": distance, "alpha": alpha, "dt": dt}
    for name, v in vals.items():
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise ConsensusInputError(name, v, "a finite positive number")
    if not (isinstance(relative_speed, int | float) and 0 <= relative_speed < math.inf):
        raise ConsensusInputError("relative_speed", relative_speed, "a finite number >= 0")
    if alpha * dt > 1:
        raise ConsensusInputError("dt", dt, f"alpha * dt <= 1 (alpha = {alpha})")
    if method == "euler":
        return SeparationBound(0.0, 0.0, float(distance))
    if method != "rk4":
        raise ConsensusInputError("method", method, "'euler' or 'rk4'")
    v = float(relative_speed)
    c = v * v + alpha * v * distance + alpha * v * v * dt / 3.0
    run = -c * dt / alpha
    return SeparationBound(-c * dt * dt, run, math.sqrt(max(distance * distance + run, 0.0)))
