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
  their own; on the pair list (up to ``ALL_PAIRS_N`` followers) the degrees and the
  union-find below take one only on recorded steps or when the guard needs the current
  degrees, and so does the threaded pass over the per-follower rows above it;
* the follower-obstacle clearance (surface distance), the leader's clearance, collision steps,
  the closest follower-leader approach (``min_leader_distance``), the steps with a follower
  outside the workspace box (``excursions``) and the largest distance outside it
  (``max_excursion``);
* the runtime gain guard's bound (``leadfollow.sim.simulate``'s module docstring): up to
  ``EXACT_GUARD_N`` (``leadfollow.sim.guard``) followers the exact ``lambda_max(H(t))``
  (dense ``eigvalsh``); above, the
  Gershgorin bound of the candidate graph (given per list), then ``max_i 2 deg_i + a_i0`` of
  the current graph; when that reaches ``GM / k`` the chunk returns and the caller runs the
  Python guard (Weyl bound, exact sparse solve, stop or warn) on that state;
* the leader's waypoint advance and arrival;
* on recorded steps, the state and the graph statistics (edges, leader links, followers with a
  path to the leader: by union-find on the pair list, by a breadth-first search over the
  rows from the followers within rho of the leader above it, which reads each row once) into
  a buffer of rows the caller hands to the recorder.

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

import enum
import math
from typing import NamedTuple

import numba
import numpy as np
from leadfollow.consensus.adjacency import Adjacency, empty_adjacency
from leadfollow.consensus.jit import threaded
from leadfollow.consensus.kernels import (
    RateConstants,
    closed_loop_rate,
    leader_velocity,
    relay_rows_kernel,
)
from leadfollow.consensus.leader_info import leader_kernels
from leadfollow.sim.guard import EXACT_GUARD_N
from leadfollow.sim.history import HistoryBuffers
from leadfollow.sim.integrator import EXPLODE_LIMIT
from numpy.typing import NDArray

__all__ = [
    "ACC",
    "ALL_PAIRS_N",
    "EXACT_GUARD_N",
    "IACC",
    "REC_F",
    "REC_I",
    "VECTOR_THREADS_MIN",
    "Chunk",
    "Geometry",
    "GuardBounds",
    "LeaderInfo",
    "Lists",
    "Setup",
    "Status",
    "advance",
    "all_pairs",
    "kernel_steps",
]

#: Up to this many followers the neighbour candidates are every pair (no Verlet list).
ALL_PAIRS_N = 64

Array = NDArray[np.float64]


class Status(enum.IntEnum):
    """Why :func:`advance` returned (``Chunk.status``)."""

    DONE = 0  #: the requested steps are done
    FULL = 1  #: the record buffer is full
    REBUILD = 2  #: the Verlet list is stale after the step (its metrics are pending)
    STAGE = 3  #: an RK4 stage found the list not exact: rebuild at the step's start, repeat
    ERROR = 4  #: the new state failed the finite/explode/jump test (in ``Chunk.failed``)
    GUARD = 5  #: the guard's bound reached GM / k: run the exact guard on this state


# the same codes as plain ints for the compiled code (derived from Status, not restated)
_DONE, _FULL, _REBUILD, _STAGE, _ERROR, _GUARD = (int(s) for s in Status)
_GO_ON = -1  # a step helper's "no reason to return"


class ACC(enum.IntEnum):
    """Slots of ``Chunk.acc`` (float64): what the loop accumulates over the steps."""

    MIN_DISTANCE = 0  #: the smallest follower-follower distance so far
    CLEARANCE = 1  #: the smallest follower-obstacle clearance so far
    LEADER_CLEARANCE = 2  #: the smallest leader-obstacle clearance so far
    MIN_LEADER_DISTANCE = 3  #: the closest follower-leader approach so far
    MAX_EXCURSION = 4  #: the largest distance of a follower outside the box so far
    WORST_RATIO = 5  #: the worst gain ratio k lambda_max / GM so far
    WORST_TIME = 6  #: its time
    LAST_DISTANCE = 7  #: the last step's nearest pair
    LAST_CLEARANCE = 8  #: the last step's clearance
    FAILED_TIME = 9  #: the time of the state that failed the finite/jump test
    MAX_VIOLATION = 10  #: the CBF filter's largest relaxation violation so far (0: none)


class IACC(enum.IntEnum):
    """Slots of ``Chunk.iacc`` (int64): counters and the loop's own state."""

    STEP = 0  #: the step of ``Chunk.y``
    TARGET = 1  #: the leader's current waypoint
    COLLISIONS = 2  #: collision steps
    EXCURSIONS = 3  #: steps with a follower outside the box
    ARRIVAL_STEP = 4  #: the arrival step (-1 before)
    PENDING = 5  #: 1 while the metrics of ``Chunk.y`` are still to compute
    STATUS = 6  #: the last :class:`Status`
    ROWS = 7  #: recorded rows in the buffer
    ARRIVED = 8  #: 1 once arrived
    LEADER_COLLISIONS = 9  #: follower-leader collision steps
    RATE_VALID = 10  #: 1 while ``work[0]`` holds the rate of ``y`` with the current list
    INFEASIBLE = 11  #: steps with a relaxed CBF QP at some stage (``control.safety``)
    UNSAFE = 12  #: steps with two agents (the leader included) closer than ``safety_dist``
    SATURATED = 13  #: steps with a saturated unicycle at some stage (``followers.model``)


# the slots as plain ints for the compiled code (derived from ACC and IACC)
(
    _A_MIN_DISTANCE, _A_CLEARANCE, _A_LEADER_CLEARANCE, _A_MIN_LEADER_DISTANCE,
    _A_MAX_EXCURSION, _A_WORST_RATIO, _A_WORST_TIME, _A_LAST_DISTANCE, _A_LAST_CLEARANCE,
    _A_FAILED_TIME, _A_MAX_VIOLATION,
) = (int(s) for s in ACC)  # fmt: skip
(
    _I_STEP, _I_TARGET, _I_COLLISIONS, _I_EXCURSIONS, _I_ARRIVAL_STEP, _I_PENDING, _I_STATUS,
    _I_ROWS, _I_ARRIVED, _I_LEADER_COLLISIONS, _I_RATE_VALID, _I_INFEASIBLE, _I_UNSAFE,
    _I_SATURATED,
) = (int(s) for s in IACC)  # fmt: skip


class REC_F(enum.IntEnum):
    """Columns of ``Chunk.rec_f`` (float64), one row per recorded step."""

    T = 0  #: the time
    MIN_DISTANCE = 1  #: the nearest follower pair
    CLEARANCE = 2  #: the smallest follower-obstacle clearance
    RELAY_AGE = 3  #: the relay's oldest held packet, ``max (t - stamp)`` over pinned (NaN: none)


class REC_I(enum.IntEnum):
    """Columns of ``Chunk.rec_i`` (int64), one row per recorded step."""

    TARGET = 0  #: the leader's waypoint
    EDGES = 1  #: edges of the rho-graph
    LINKS = 2  #: leader links
    REACHABLE = 3  #: followers with a path to the leader
    PINNED = 4  #: the relay's pinned followers (0 outside the relay mode)


_F_T, _F_MIN_DISTANCE, _F_CLEARANCE, _F_RELAY_AGE = (int(s) for s in REC_F)
_R_TARGET, _R_EDGES, _R_LINKS, _R_REACHABLE, _R_PINNED = (int(s) for s in REC_I)


class Chunk(NamedTuple):
    """Mutable work arrays of one run of :func:`advance` (allocated once, reused per call).

    ``acc`` and ``iacc`` are indexed by :class:`ACC` and :class:`IACC`; ``rec_y`` holds the
    recorded states, ``rec_f`` and ``rec_i`` their figures (columns :class:`REC_F`,
    :class:`REC_I`).
    """

    y: Array
    work: Array
    failed: Array
    rec_y: Array
    rec_f: Array
    rec_i: NDArray[np.int64]
    acc: Array
    iacc: NDArray[np.int64]

    @classmethod
    def new(
        cls, size: int, n: int, d: int, rows: int, y: Array, worst: float, worst_t: float
    ) -> Chunk:
        """The arrays for a packed state ``y`` of ``size`` entries, ``rows`` buffered rows and
        the guard's worst ratio so far (at ``t = 0``: the check before the first step)."""
        acc = np.zeros(len(ACC))
        acc[[ACC.MIN_DISTANCE, ACC.CLEARANCE, ACC.LEADER_CLEARANCE]] = math.inf
        acc[ACC.MIN_LEADER_DISTANCE] = math.inf
        acc[ACC.WORST_RATIO], acc[ACC.WORST_TIME] = worst, worst_t
        iacc = np.zeros(len(IACC), dtype=np.int64)
        iacc[IACC.ARRIVAL_STEP], iacc[IACC.PENDING] = -1, 1
        return cls(
            y=y,
            work=np.zeros((6, max(size, d * n))),
            failed=np.zeros(size),
            rec_y=np.zeros((rows, size)),
            rec_f=np.zeros((rows, len(REC_F))),
            rec_i=np.zeros((rows, len(REC_I)), dtype=np.int64),
            acc=acc,
            iacc=iacc,
        )

    @property
    def status(self) -> int:
        """The last :class:`Status`."""
        return int(self.iacc[IACC.STATUS])


class Geometry(NamedTuple):
    """The run's fixed geometry for the metrics and the jump test."""

    centers: Array  #: obstacle centres, (M, d)
    radii: Array  #: (M,)
    lower: Array  #: the workspace box, (d,)
    upper: Array
    verlet: bool  #: candidates from a Verlet list (else every pair)
    max_step: float  #: the largest jump of an agent in one step (d_b)


class GuardBounds(NamedTuple):
    """The gain guard's figures for the fused bound (``leadfollow.sim.guard``)."""

    limit: float  #: GM / k: lambda_max must stay below
    k: float
    gm: float  #: the gain margin GM
    cand_bound: float  #: Gershgorin on the candidate graph (above EXACT_GUARD_N), else 0


class Setup(NamedTuple):
    """The run's fixed arguments of :func:`advance`."""

    n: int
    total: int  #: steps of the run
    rk4: bool  #: RK4, else Euler
    dt: float
    offs: Array  #: formation offsets, axis-major (d, N)
    consts: RateConstants
    geo: Geometry
    rho: float
    waypoints: Array
    tol: float  #: the leader's waypoint tolerance
    goal: Array
    arrival_radius: float
    collision_dist: float
    record_every: int
    deg: NDArray[np.int64]  #: scratch: follower degrees, (N,)
    parent: NDArray[np.int64]  #: scratch: the union-find or the search's marks, (N + 1,)
    li: LeaderInfo  #: the relay's packets (mutated by the rounds)
    hist: HistoryBuffers  #: the delay's ring buffer (empty without ``control.delay``)
    safety_dist: float = 0.0  #: D_s of the CBF filter: closer pairs are unsafe steps (0: none)


class Lists(NamedTuple):
    """The neighbour candidates of :func:`advance` (replaced at each list rebuild)."""

    ci: NDArray[np.intp]
    cj: NDArray[np.intp]
    ref: Array  #: positions the list was built at, axis-major (d, N)
    reach: float  #: the list's radius (rho + skin; inf for every pair)
    skin: float
    guard: GuardBounds
    #: per-follower rows of the list and obstacle lists (the threaded passes); empty arrays:
    #: the serial passes (``leadfollow.consensus.adjacency``)
    adj: Adjacency = empty_adjacency()


class LeaderInfo(NamedTuple):
    """The relay's packets between rounds (``control.leader_info = "relay"``), mutated in place
    by the rounds; zero-size arrays and ``period = 0`` in the other modes. The age-compensated
    estimate ``x0_hat`` is the state's leader-information block (integrated with
    ``d x0_hat / dt = u0``), so a round only resets it. With a delay (``shift > 0`` rounds
    back, ``leadfollow.consensus.leader_info.relay_sent_round``) a ring of the last rounds'
    packets (``ring_*``, ``shift + 2`` rounds) is what the followers hear."""

    period: int  #: steps between two rounds (0: no relay)
    stamp: Array  #: the packets' leader times, (N,); -inf: nothing heard
    ru0t: Array  #: the relayed leader velocities, axis-major (d, N); zeros where not pinned
    rpin: Array  #: 1.0 where a packet is held (pinned), (N,)
    nstamp: Array  #: scratch of a round (double buffer), (N,)
    nx0t: Array  #: (d, N)
    nu0t: Array  #: (d, N)
    u0: Array  #: scratch: the leader's velocity at a round, (d,)
    uc: Array  #: scratch, (d,)
    since: Array  #: the step of the first packet, (N,); inf before
    shift: int = 0  #: rounds between sending and hearing (0: no delay)
    ring_stamp: Array = np.zeros((0, 0))  #: the rounds' stamps, (R, N)
    ring_x0t: Array = np.zeros((0, 0, 0))  #: the rounds' estimates x0_hat, (R, d, N)
    ring_u0t: Array = np.zeros((0, 0, 0))  #: the rounds' relayed u0, (R, d, N)
    ring_lead: Array = np.zeros((0, 0))  #: the rounds' leader (x0, u0, time), (R, 2 d + 1)

    @classmethod
    def new(cls, n: int, d: int, period: int, shift: int = 0) -> LeaderInfo:
        """Empty packets for ``n`` followers (``period = 0``: not a relay run, no arrays);
        ``shift`` rounds of delay (a ring of ``shift + 2`` rounds)."""
        m = n if period > 0 else 0
        rounds = shift + 2 if shift and period > 0 else 0
        return cls(
            period=int(period),
            stamp=np.full(m, -np.inf),
            ru0t=np.zeros((d, m)),
            rpin=np.zeros(m),
            nstamp=np.zeros(m),
            nx0t=np.zeros((d, m)),
            nu0t=np.zeros((d, m)),
            u0=np.zeros(d),
            uc=np.zeros(d),
            since=np.full(m, np.inf),
            shift=int(shift) if rounds else 0,
            ring_stamp=np.full((rounds, m), -np.inf),
            ring_x0t=np.zeros((rounds, d, m)),
            ring_u0t=np.zeros((rounds, d, m)),
            ring_lead=np.zeros((rounds, 2 * d + 1)),
        )


class Figures(NamedTuple):
    """The post-step figures of one state (:func:`_metrics`)."""

    min_distance: float
    clearance: float
    leader_clearance: float
    leader_distance: float
    excursion: float
    lam: float  #: the guard's bound on lambda_max (exact up to EXACT_GUARD_N followers)
    edges: int
    links: int
    reachable: int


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
_inline = numba.njit(inline="always", cache=False)
_threaded = threaded

_LEADER_KERNELS = leader_kernels()  # numba is imported above: never None here
assert _LEADER_KERNELS is not None
_relay_round_into = _LEADER_KERNELS.relay_round_into
_relay_delayed_into = _LEADER_KERNELS.relay_delayed_into


@_inline
def _views(y, d, n, nc, li_code, uni):
    """``x0, xt, zt``, the leader-information block ``lt`` ``(nl, d, N)`` and the headings
    ``ht`` ``(nh N,)`` of a packed state (``nl = 0`` in direct mode, ``li_code = 0``; ``nh =
    1`` for unicycles, ``uni``)."""
    nl = 0 if li_code == 0 else 1
    z0 = d + d * n
    z1 = z0 + nc * d * n
    z2 = z1 + nl * d * n
    return (
        y[:d],
        y[d:z0].reshape((d, n)),
        y[z0:z1].reshape((nc, d, n)),
        y[z1:z2].reshape((nl, d, n)),
        y[z2 : z2 + (n if uni else 0)],
    )


@_inline
def _dist2(xt, p, q, d):
    """``|x_p - x_q|^2`` of axis-major positions."""
    s = 0.0
    for a in range(d):
        t = xt[a, p] - xt[a, q]
        s += t * t
    return s


@_inline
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


@_inline
def _find(parent, p):
    while parent[p] != p:
        parent[p] = parent[parent[p]]
        p = parent[p]
    return p


@_inline
def _union(parent, p, q):
    rp, rq = _find(parent, p), _find(parent, q)
    if rp != rq:
        parent[max(rp, rq)] = min(rp, rq)


# -- pieces of a step: each defined once, used by every loop of this module -----------------


@_inline
def _advance_target(x0, waypoints, tgt, tol, dtag):
    """The leader's next target: skip every waypoint within ``tol`` but the last (the compiled
    ``leadfollow.sim.dynamics.advance_waypoint``)."""
    last = waypoints.shape[0] - 1
    while tgt < last:
        s = 0.0
        for a in range(len(dtag)):
            v = x0[a] - waypoints[tgt, a]
            s += v * v
        if not math.sqrt(s) <= tol:
            break
        tgt += 1
    return tgt


@_inline
def _arrived(y, n, d, offs, goal, tol, radius):
    """Leader within ``tol`` of the goal and every ``x_i - delta_i`` within ``radius`` of it."""
    s = 0.0
    for a in range(d):
        v = y[a] - goal[a]
        s += v * v
    if not math.sqrt(s) <= tol:
        return False
    far = 0.0
    xt = y[d : d * (1 + n)].reshape((d, n))
    for p in range(n):
        s = 0.0
        for a in range(d):
            v = xt[a, p] - offs[a, p] - goal[a]  # on x_i - delta_i
            s += v * v
        far = max(far, math.sqrt(s))
    return far <= radius


@_inline
def _state_ok(ys, y, n, d, max_step):
    """``leadfollow.sim.integrator.check_finite`` of the step ``y -> ys``: every entry finite,
    every position within ``EXPLODE_LIMIT``, no agent jumped more than ``max_step``."""
    for q in range(ys.shape[0]):
        if not math.isfinite(ys[q]):
            return False
    for q in range(d * (1 + n)):
        if not abs(ys[q]) <= EXPLODE_LIMIT:
            return False
    s = 0.0
    for a in range(d):
        v = ys[a] - y[a]
        s += v * v
    jump2 = s
    for p in range(n):
        s = 0.0
        for a in range(d):
            v = ys[d + a * n + p] - y[d + a * n + p]
            s += v * v
        jump2 = max(jump2, s)
    return not math.sqrt(jump2) > max_step


#: from this many state entries a step's vector passes (:func:`_axpy`, :func:`_rk4_combine`)
#: are threaded (below, a threaded launch costs more than it saves: 2.8 against 2.3 us at
#: 16 384 entries, 6.7 against 15.2 at 65 536 on the 2-core machine)
VECTOR_THREADS_MIN = 32768


@_inline
def _rk4_entry(y, k1, k2, k3, k4, c6, q):
    """Entry ``q`` of ``y + c6 (k1 + 2 k2 + 2 k3 + k4)``, in the operation order of
    ``leadfollow.sim.integrator.rk4_step``."""
    v = k2[q] + k3[q]
    v *= 2.0
    v += k1[q]
    v += k4[q]
    v *= c6
    v += y[q]
    return v


@_inline
def _rk4_combine(y, k1, k2, k3, k4, dt, out):
    """``y + dt/6 (k1 + 2 k2 + 2 k3 + k4)`` into ``out``, in the operation order of
    ``leadfollow.sim.integrator.rk4_step``."""
    if y.shape[0] >= VECTOR_THREADS_MIN:
        _rk4_combine_threads(y, k1, k2, k3, k4, dt, out)
        return
    c6 = dt / 6.0
    for q in range(y.shape[0]):
        out[q] = _rk4_entry(y, k1, k2, k3, k4, c6, q)


@_threaded
def _rk4_combine_threads(y, k1, k2, k3, k4, dt, out):
    """:func:`_rk4_combine` on numba's threads (the same operations on every entry; ``out``
    may be ``y``)."""
    c6 = dt / 6.0
    for q in numba.prange(y.shape[0]):
        out[q] = _rk4_entry(y, k1, k2, k3, k4, c6, q)


@_inline
def _axpy(a, x, y, out):
    """``a x + y`` into ``out`` (an Euler step, an RK4 stage); threaded from
    :data:`VECTOR_THREADS_MIN` entries (:func:`_axpy_threads`, the same bits)."""
    if y.shape[0] >= VECTOR_THREADS_MIN:
        _axpy_threads(a, x, y, out)
        return
    for q in range(y.shape[0]):
        out[q] = x[q] * a + y[q]


@_threaded
def _axpy_threads(a, x, y, out):
    """:func:`_axpy` on numba's threads: every entry gets the same operations, so the same
    bits with any thread count. ``out`` may be ``y``."""
    for q in numba.prange(y.shape[0]):
        out[q] = x[q] * a + y[q]


@_inline
def _count_collisions(acc, iacc, f, collision_dist, safety_dist):
    """Fold one state's :class:`Figures` into the run's minima, maxima and counts."""
    acc[_A_MIN_DISTANCE] = min(acc[_A_MIN_DISTANCE], f.min_distance)
    acc[_A_CLEARANCE] = min(acc[_A_CLEARANCE], f.clearance)
    acc[_A_LEADER_CLEARANCE] = min(acc[_A_LEADER_CLEARANCE], f.leader_clearance)
    acc[_A_MIN_LEADER_DISTANCE] = min(acc[_A_MIN_LEADER_DISTANCE], f.leader_distance)
    acc[_A_MAX_EXCURSION] = max(acc[_A_MAX_EXCURSION], f.excursion)
    acc[_A_LAST_DISTANCE], acc[_A_LAST_CLEARANCE] = f.min_distance, f.clearance
    lead = f.leader_distance
    if f.clearance <= 0 or f.min_distance < collision_dist or lead < collision_dist:
        iacc[_I_COLLISIONS] += 1
    if lead < collision_dist:
        iacc[_I_LEADER_COLLISIONS] += 1
    if f.excursion > 0:
        iacc[_I_EXCURSIONS] += 1
    if f.min_distance < safety_dist or lead < safety_dist:
        iacc[_I_UNSAFE] += 1


# -- the metrics of one state ---------------------------------------------------------------


@_inline
def _degree_pass(xt, ci, cj, rho2, deg, parent, want_stats, dtag):
    """Degrees over the edges within rho (and their unions); returns the edge count."""
    d = len(dtag)
    edges = 0
    for p in range(deg.shape[0]):
        deg[p] = 0
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        if _dist2(xt, p, q, d) <= rho2:
            deg[p] += 1
            deg[q] += 1
            edges += 1
            if want_stats:
                _union(parent, p, q)
    return edges


@_inline
def _nearest_all_pairs(xt, dtag):
    """The smallest squared distance over every pair (exact, O(N^2))."""
    d, n = len(dtag), xt.shape[1]
    best2 = math.inf
    for p in range(n):
        for q in range(p + 1, n):
            d2 = _dist2(xt, p, q, d)
            if d2 < best2:
                best2 = d2
    return best2


@_inline
def _clearance_of(xt, p, centers, radii, clear, dtag):
    """``min(clear, surface distance of follower p to the obstacles)``."""
    d = len(dtag)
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
    return clear


@_inline
def _leader_clearance(x0, centers, radii, dtag):
    lclear = math.inf
    for k in range(centers.shape[0]):
        s = 0.0
        for a in range(len(dtag)):
            t = x0[a] - centers[k, a]
            s += t * t
        c = math.sqrt(s) - radii[k]
        if c < lclear:
            lclear = c
    return lclear


@_inline
def _leader_excursion(xt, p, x0, lo, hi, d):
    """``(|x_p - x0|^2, squared distance of x_p outside the box [lo, hi])``, axis by axis."""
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
    return l2, o2


@_inline
def _follower_pass(xt, x0, geo, rho2, deg, parent, want_stats, dtag, rpin):
    """Per follower: clearance, leader link (and its union), leader distance, box excursion
    and the Gershgorin bound ``max_i 2 deg_i + a_i0`` (the relay's: ``+ pinned_i``, from
    ``rpin`` when it has one entry per follower)."""
    d, n = len(dtag), xt.shape[1]
    lo, hi = geo.lower, geo.upper
    clear, lead2, exc2, links, gersh = math.inf, math.inf, 0.0, 0, 0.0
    for p in range(n):
        clear = _clearance_of(xt, p, geo.centers, geo.radii, clear, dtag)
        l2, o2 = _leader_excursion(xt, p, x0, lo, hi, d)
        lead2 = min(lead2, l2)
        exc2 = max(exc2, o2)
        pinned = l2 <= rho2
        links += pinned
        if want_stats and pinned:  # the leader (node n) joins the union-find by its links
            _union(parent, p, n)
        diag = rpin[p] if rpin.shape[0] == n else (1.0 if pinned else 0.0)
        gersh = max(gersh, 2.0 * deg[p] + diag)
    return clear, lead2, exc2, links, gersh


@_threaded
def _follower_rows(xt, x0, lo, hi, rho2, ptr, nbr, deg, fig, degrees):
    """:func:`_follower_pass` and (``degrees``) the degrees, follower by follower over numba's
    threads: ``fig[:, p]`` = (``|x_p - x0|^2``, the squared box excursion), ``deg[p]`` the
    edges within rho of row ``p`` (``ptr``, ``nbr``). The caller reduces them (minima, maxima
    and counts: the same values in any order)."""
    d = xt.shape[0]
    for p in numba.prange(xt.shape[1]):
        l2, o2 = _leader_excursion(xt, p, x0, lo, hi, d)
        fig[0, p], fig[1, p] = l2, o2
        if not degrees:
            continue
        count = 0
        for r in range(ptr[p], ptr[p + 1]):
            q = nbr[r]
            s = 0.0
            for a in range(d):
                t = xt[a, p] - xt[a, q]
                s += t * t
            count += s <= rho2
        deg[p] = count


@_inline
def _leader_component(xt, fig, rho2, ptr, nbr, seen):
    """The followers joined to the leader by links within rho (the union-find's set of the
    leader, node ``n``), counted by a breadth-first search over the candidate rows ``ptr``,
    ``nbr`` from the followers within rho of it (``fig[0]``: the squared leader distances);
    ``seen`` (``n`` entries or more) is scratch. Each row is read once: no union per edge."""
    d, n = xt.shape
    queue = np.empty(n, dtype=np.int64)
    tail = 0
    for p in range(n):
        seen[p] = fig[0, p] <= rho2
        if seen[p]:
            queue[tail] = p
            tail += 1
    head = 0
    while head < tail:
        p = queue[head]
        head += 1
        for r in range(ptr[p], ptr[p + 1]):
            q = nbr[r]
            if seen[q] == 0 and _dist2(xt, p, q, d) <= rho2:
                seen[q] = 1
                queue[tail] = q
                tail += 1
    return tail


@_inline
def _follower_reduce(xt, x0, geo, rho2, deg, parent, want_stats, want_guard, dtag, rpin, adj):
    """:func:`_follower_pass`'s figures from :func:`_follower_rows` (threaded), the edge
    count and (``want_stats``) the followers joined to the leader (:func:`_leader_component`,
    ``parent`` its scratch; else 0); the clearance is exact (over ``adj``'s pairs that can hold
    it). The degrees (a pass over every row) only for ``want_stats`` or ``want_guard``, as on
    the pair list: else the edge count and the Gershgorin bound are 0 (nothing reads them)."""
    n = xt.shape[1]
    fig = np.empty((2, n))
    degrees = want_stats or want_guard
    _follower_rows(xt, x0, geo.lower, geo.upper, rho2, adj.ptr, adj.nbr, deg, fig, degrees)
    clear, lead2, exc2, links, gersh, edges2 = math.inf, math.inf, 0.0, 0, 0.0, 0
    for m in range(adj.cfol.shape[0]):
        p, k = adj.cfol[m], adj.cobs[m]
        s = 0.0
        for a in range(len(dtag)):
            t = xt[a, p] - geo.centers[k, a]
            s += t * t
        c = math.sqrt(s) - geo.radii[k]
        if c < clear:
            clear = c
    for p in range(n):
        lead2 = min(lead2, fig[0, p])
        exc2 = max(exc2, fig[1, p])
        pinned = fig[0, p] <= rho2
        links += pinned
        if degrees:
            diag = rpin[p] if rpin.shape[0] == n else (1.0 if pinned else 0.0)
            gersh = max(gersh, 2.0 * deg[p] + diag)
            edges2 += deg[p]
    reachable = 0
    if want_stats:
        reachable = _leader_component(xt, fig, rho2, adj.ptr, adj.nbr, parent)
    return clear, lead2, exc2, links, gersh, edges2 // 2, reachable


@_inline
def _dense_lambda_max(xt, x0, ci, cj, rho2, deg, dtag, rpin):
    """lambda_max of the dense grounded Laplacian ``H = L + D_0`` (degrees in ``deg``; the
    relay's ``L + diag(pinned)`` when ``rpin`` has one entry per follower)."""
    d, n = len(dtag), xt.shape[1]
    h = np.zeros((n, n))
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        if _dist2(xt, p, q, d) <= rho2:
            h[p, q] -= 1.0
            h[q, p] -= 1.0
    for p in range(n):
        l2 = 0.0
        for a in range(d):
            t = xt[a, p] - x0[a]
            l2 += t * t
        h[p, p] = deg[p] + (rpin[p] if rpin.shape[0] == n else (1.0 if l2 <= rho2 else 0.0))
    return np.linalg.eigvalsh(h)[-1]


@_jit
def _metrics(
    y, n, ci, cj, consts, geo, ref, reach, deg, parent, want_stats, want_guard, best2, rpin, adj
):  # fmt: skip
    """The :class:`Figures` of state ``y``. ``best2`` is the smallest squared candidate
    distance (the rate at ``y`` computed it; exact within ``reach - 2 m``). With ``adj``'s
    rows the per-follower figures are threaded (:func:`_follower_rows`)."""
    dtag = consts.dim_tag
    d, nc = len(dtag), len(consts.order_tag)
    rho2 = consts.rho2
    x0, xt, _, _, _ = _views(y, d, n, nc, consts.leader_info, consts.unicycle)
    edges = 0
    rows = adj.ptr.shape[0] > 0 and adj.optr.shape[0] > 0
    if want_stats and not rows:
        for p in range(n + 1):
            parent[p] = p
    if not rows and (want_stats or want_guard):  # one pass over the candidates, on demand
        edges = _degree_pass(xt, ci, cj, rho2, deg, parent, want_stats, dtag)
    mind = math.sqrt(best2) if n >= 2 else math.inf
    if geo.verlet and n >= 2 and not mind <= reach - 2.0 * _max_disp(xt, ref):
        mind = math.sqrt(_nearest_all_pairs(xt, dtag))  # no candidate within reach: all pairs
    reachable = 0
    if rows:
        clear, lead2, exc2, links, gersh, edges, reachable = _follower_reduce(
            xt, x0, geo, rho2, deg, parent, want_stats, want_guard, dtag, rpin, adj
        )
    else:
        clear, lead2, exc2, links, gersh = _follower_pass(
            xt, x0, geo, rho2, deg, parent, want_stats, dtag, rpin
        )
        if want_stats:  # followers in the leader's set
            root = _find(parent, n)
            for p in range(n):
                reachable += _find(parent, p) == root
    lam = gersh
    if want_guard and n <= EXACT_GUARD_N and n >= 1:  # exact lambda_max
        lam = _dense_lambda_max(xt, x0, ci, cj, rho2, deg, dtag, rpin)
    return Figures(
        mind,
        clear,
        _leader_clearance(x0, geo.centers, geo.radii, dtag),
        math.sqrt(lead2) if n else math.inf,
        math.sqrt(exc2),
        lam,
        edges,
        links,
        reachable,
    )


# -- the rate and the step ------------------------------------------------------------------


@_jit
def _rate(y, out, n, offs, ci, cj, adj, target, consts, e, li, first):
    """The closed loop's rate of ``y`` into ``out``; ``first``: at a step's start (the held
    CBF filter runs only there, ``closed_loop_rate``)."""
    d, nc = len(consts.dim_tag), len(consts.order_tag)
    x0, xt, zt, lt, ht = _views(y, d, n, nc, consts.leader_info, consts.unicycle)
    o0, oxt, ozt, olt, oht = _views(out, d, n, nc, consts.leader_info, consts.unicycle)
    return closed_loop_rate(
        xt,
        x0,
        zt,
        offs,
        ci,
        cj,
        target,
        consts,
        oxt,
        ozt,
        o0,
        e,
        lt,
        olt,
        li.ru0t,
        li.rpin,
        ht,
        oht,
        adj,
        first,
    )


@_inline
def _relay_round(y, n, ci, cj, adj, target, consts, step, t, li):
    """One relay round at step ``step`` (time ``t``) on state ``y``
    (``leadfollow.consensus.leader_info``'s ``relay_round``, or with a delay
    ``relay_round_delayed`` on the ring's round ``li.shift`` back): the packets in ``li`` and
    the estimate block of ``y`` are replaced, and with a delay this round's packets stored."""
    d, nc = len(consts.dim_tag), len(consts.order_tag)
    x0, xt, _, lt, _ = _views(y, d, n, nc, consts.leader_info, consts.unicycle)
    leader_velocity(x0, target, consts, li.u0, li.uc)
    r = step // li.period
    if li.shift == 0 and adj.ptr.shape[0]:  # the rows, threaded (the same bits)
        relay_rows_kernel(
            li.stamp, lt[0], li.ru0t, xt, x0, li.u0, t, adj.ptr, adj.nbr, consts.rho2,
            li.nstamp, li.nx0t, li.nu0t,
        )  # fmt: skip
    elif li.shift == 0:
        _relay_round_into(
            li.stamp, lt[0], li.ru0t, xt, x0, li.u0, t, ci, cj, consts.rho2, li.nstamp,
            li.nx0t, li.nu0t,
        )  # fmt: skip
    else:
        rounds = li.ring_stamp.shape[0]
        sr = (r - li.shift) % rounds
        _relay_delayed_into(
            li.stamp, lt[0], li.ru0t, li.ring_stamp[sr], li.ring_x0t[sr], li.ring_u0t[sr],
            li.ring_lead[sr], r >= li.shift, xt, x0, t, ci, cj, consts.rho2, li.nstamp,
            li.nx0t, li.nu0t,
        )  # fmt: skip
    for p in range(n):
        li.stamp[p] = li.nstamp[p]
        li.rpin[p] = 1.0 if li.stamp[p] > -math.inf else 0.0
        if li.rpin[p] != 0.0 and li.since[p] == math.inf:
            li.since[p] = float(step)
        for a in range(d):
            lt[0, a, p] = li.nx0t[a, p]
            li.ru0t[a, p] = li.nu0t[a, p]
    if li.shift:  # what this round sends, heard ``shift`` rounds later
        w = r % li.ring_stamp.shape[0]
        for p in range(n):
            li.ring_stamp[w, p] = li.stamp[p]
            for a in range(d):
                li.ring_x0t[w, a, p] = lt[0, a, p]
                li.ring_u0t[w, a, p] = li.ru0t[a, p]
        for a in range(d):
            li.ring_lead[w, a] = x0[a]
            li.ring_lead[w, d + a] = li.u0[a]
        li.ring_lead[w, 2 * d] = t


# -- the delay's history (leadfollow.sim.history: the same formula as DelayHistory) ---------


@_inline
def _fill_delayed(hist, tc, d):
    """The slot at step time ``tc - tau / dt`` into ``hist.out`` (cubic Hermite between the two
    stored steps around it; the slot itself at a step; x(0) before the start) and, after it,
    the leader's velocity there (the interpolant's derivative; 0 before the start)."""
    s = tc - hist.lag
    pos, vel, out = hist.pos, hist.vel, hist.out
    slots, w = pos.shape[0], pos.shape[1]
    if s <= 0.0:
        out[:w] = pos[0]
        out[w:] = 0.0
        return
    m = math.floor(s)
    theta = s - m
    a = int(m) % slots
    if theta == 0.0:
        out[:w] = pos[a]
        out[w:] = vel[a, :d]
        return
    b = (int(m) + 1) % slots
    t2 = theta * theta
    t3 = t2 * theta
    h00 = 2.0 * t3 - 3.0 * t2 + 1.0
    h10 = (t3 - 2.0 * t2 + theta) * hist.dt
    h01 = -2.0 * t3 + 3.0 * t2
    h11 = (t3 - t2) * hist.dt
    for q in range(w):
        out[q] = pos[a, q] * h00 + vel[a, q] * h10 + pos[b, q] * h01 + vel[b, q] * h11
    g00, g10 = 6.0 * t2 - 6.0 * theta, 3.0 * t2 - 4.0 * theta + 1.0
    g01, g11 = 6.0 * theta - 6.0 * t2, 3.0 * t2 - 2.0 * theta
    for q in range(d):  # the leader's velocity (leadfollow.sim.history.hermite_slopes)
        u = (pos[a, q] * g00 + pos[b, q] * g01) / hist.dt
        out[w + q] = u + vel[a, q] * g10 + vel[b, q] * g11


@_inline
def _push_history(hist, y, k1, step):
    """Store step ``step``'s positions (leader, followers), the leader-information block
    (``hist.nlw`` entries from ``hist.lead``) and their rate ``k1``."""
    r = step % hist.pos.shape[0]
    w = hist.pos.shape[1] - hist.nlw
    for q in range(w):
        hist.pos[r, q] = y[q]
        hist.vel[r, q] = k1[q]
    for q in range(hist.nlw):
        hist.pos[r, w + q] = y[hist.lead + q]
        hist.vel[r, w + q] = k1[hist.lead + q]


@_inline
def _rate_at(y, out, n, offs, ci, cj, adj, target, consts, e, li, hist, tc, first):
    """:func:`_rate` at step time ``tc`` (the delayed slot read from the history first, and
    with the relay the pins of ``t - tau``: a follower pinned since a step at or before)."""
    if consts.delay_model:
        _fill_delayed(hist, tc, len(consts.dim_tag))
        for p in range(min(hist.pin.shape[0], li.since.shape[0])):  # (relay only)
            hist.pin[p] = 1.0 if li.since[p] <= tc - hist.lag else 0.0
    return _rate(y, out, n, offs, ci, cj, adj, target, consts, e, li, first)


@_jit
def _stage_ok(y, n, d, ref, rho, reach, verlet):
    if not verlet:
        return True
    xt = y[d : d + d * n].reshape((d, n))
    return rho + 2.0 * _max_disp(xt, ref) <= reach


@_inline
def _rk4_rest(
    y,
    out,
    work,
    n,
    offs,
    ci,
    cj,
    adj,
    target,
    consts,
    e,
    li,
    dt,
    ref,
    rho,
    reach,
    verlet,
    hist,
    tc,
):
    """Stages 2-4 of an RK4 step from ``y`` (its rate, k1, already in ``work[0]``) and the new
    state into ``out`` (``y`` itself is allowed); False, leaving ``out`` undefined, when a
    stage finds the candidate list not exact (:func:`_stage_ok`). ``tc`` is ``y``'s step (the
    stages' delayed positions are read at ``tc + 1/2`` and ``tc + 1``)."""
    d = len(consts.dim_tag)
    k1, k2, k3, k4, ys = work[0], work[1], work[2], work[3], work[4]
    h = 0.5 * dt
    _axpy(h, k1, y, ys)
    if not _stage_ok(ys, n, d, ref, rho, reach, verlet):
        return False
    _rate_at(ys, k2, n, offs, ci, cj, adj, target, consts, e, li, hist, tc + 0.5, False)
    _axpy(h, k2, y, ys)
    if not _stage_ok(ys, n, d, ref, rho, reach, verlet):
        return False
    _rate_at(ys, k3, n, offs, ci, cj, adj, target, consts, e, li, hist, tc + 0.5, False)
    _axpy(dt, k3, y, ys)
    if not _stage_ok(ys, n, d, ref, rho, reach, verlet):
        return False
    _rate_at(ys, k4, n, offs, ci, cj, adj, target, consts, e, li, hist, tc + 1.0, False)
    _rk4_combine(y, k1, k2, k3, k4, dt, out)
    return True


@_inline
def _relay_figures(li, t):
    """The relay's oldest held packet's age (NaN when none is held) and the pinned count."""
    age, pinned = math.nan, 0
    for p in range(li.stamp.shape[0]):
        if li.rpin[p] != 0.0:
            pinned += 1
            a = t - li.stamp[p]
            if not a <= age:  # (NaN at first)
                age = a
    return age, pinned


@_inline
def _record(c, t, f, tgt, li):
    r = c.iacc[_I_ROWS]
    age, pinned = _relay_figures(li, t)
    c.rec_f[r, _F_RELAY_AGE] = age
    c.rec_i[r, _R_PINNED] = pinned
    c.rec_y[r, :] = c.y
    c.rec_f[r, _F_T] = t
    c.rec_f[r, _F_MIN_DISTANCE] = f.min_distance
    c.rec_f[r, _F_CLEARANCE] = f.clearance
    c.rec_i[r, _R_TARGET] = tgt
    c.rec_i[r, _R_EDGES] = f.edges
    c.rec_i[r, _R_LINKS] = f.links
    c.rec_i[r, _R_REACHABLE] = f.reachable
    c.iacc[_I_ROWS] = r + 1


@_inline
def _guard_step(c, f, t, g, big):
    """The fused gain guard on one state: GUARD when its bound reaches GM / k."""
    lam = f.lam
    if big and g.cand_bound < g.limit:
        lam = g.cand_bound
    if lam >= g.limit:  # the caller's exact guard decides (and records)
        return _GUARD
    ratio = g.k * lam / g.gm
    if ratio > c.acc[_A_WORST_RATIO]:
        c.acc[_A_WORST_RATIO], c.acc[_A_WORST_TIME] = ratio, t
    return _GO_ON


@_inline
def _state_metrics(c, s, lists, k1, e):
    """Everything measured on the state at the current step (the list is fresh for it)."""
    d, n = len(s.consts.dim_tag), s.n
    step = c.iacc[_I_STEP]
    t = step * s.dt
    rec = step % s.record_every == 0 or step == s.total
    g = lists.guard
    use_guard = g.limit < math.inf
    big = n > EXACT_GUARD_N
    tgt = _advance_target(c.y[:d], s.waypoints, c.iacc[_I_TARGET], s.tol, s.consts.dim_tag)
    c.iacc[_I_TARGET] = tgt
    # the next step's first stage, at this state: its pass over the candidates gives the
    # nearest pair, so the metrics need no pass of their own for it
    if not _stage_ok(c.y, n, d, lists.ref, s.rho, lists.reach, s.geo.verlet):
        return _STAGE
    li = s.li
    if li.period > 0 and step % li.period == 0:  # a relay round, before this step's rate
        _relay_round(c.y, n, lists.ci, lists.cj, lists.adj, s.waypoints[tgt], s.consts, step, t, li)
    best2 = _rate_at(
        c.y, k1, n, s.offs, lists.ci, lists.cj, lists.adj, s.waypoints[tgt], s.consts, e, li,
        s.hist,
        float(step),
        True,
    )  # fmt: skip
    c.iacc[_I_RATE_VALID] = 1
    want_guard = use_guard and not (big and g.cand_bound < g.limit)
    f = _metrics(
        c.y, n, lists.ci, lists.cj, s.consts, s.geo, lists.ref, lists.reach, s.deg, s.parent,
        rec, want_guard, best2, li.rpin, lists.adj,
    )  # fmt: skip
    _count_collisions(c.acc, c.iacc, f, s.collision_dist, s.safety_dist)
    last = s.waypoints.shape[0] - 1
    if step > 0 and c.iacc[_I_ARRIVED] == 0 and tgt == last:
        if _arrived(c.y, n, d, s.offs, s.goal, s.tol, s.arrival_radius):
            c.iacc[_I_ARRIVED] = 1
            c.iacc[_I_ARRIVAL_STEP] = step
    if rec:
        _record(c, t, f, tgt, li)
    c.iacc[_I_PENDING] = 0
    if use_guard:
        return _guard_step(c, f, t, g, big)
    return _GO_ON


@_inline
def _fold_filter(c, stats):
    """A step with a relaxed QP at some stage counts once; the step's count is reset (the
    next step's first stage, computed by the metrics, adds to it before that step ends)."""
    if stats[0] > 0.0:
        c.iacc[_I_INFEASIBLE] += 1
    stats[0] = 0.0
    c.acc[_A_MAX_VIOLATION] = max(c.acc[_A_MAX_VIOLATION], stats[1])


@_inline
def _fold_saturation(c, stats):
    """A step with a saturated unicycle at some stage counts once (as :func:`_fold_filter`)."""
    if stats[0] > 0.0:
        c.iacc[_I_SATURATED] += 1
    stats[0] = 0.0


@_inline
def _one_step(c, s, lists, k1, ys, e):
    """One RK4 or Euler step from ``c.y`` (``k1`` is its rate when the metrics just computed
    it), checked by :func:`_state_ok`; REBUILD when the list went stale."""
    d, n = len(s.consts.dim_tag), s.n
    target = s.waypoints[c.iacc[_I_TARGET]]
    verlet = s.geo.verlet
    if not c.iacc[_I_RATE_VALID]:
        if not _stage_ok(c.y, n, d, lists.ref, s.rho, lists.reach, verlet):
            return _STAGE
        _rate_at(c.y, k1, n, s.offs, lists.ci, lists.cj, lists.adj, target, s.consts, e, s.li,
                 s.hist,
                 float(c.iacc[_I_STEP]), True)  # fmt: skip
        c.iacc[_I_RATE_VALID] = 1
    step = c.iacc[_I_STEP]
    if s.consts.delay_model:  # the history gets this step (its rate is final now)
        _push_history(s.hist, c.y, k1, step)
    if s.rk4:
        if not _rk4_rest(c.y, ys, c.work, n, s.offs, lists.ci, lists.cj, lists.adj, target,
                         s.consts, e,
                         s.li, s.dt, lists.ref, s.rho, lists.reach, verlet, s.hist,
                         float(step)):  # fmt: skip
            return _STAGE
    else:
        _axpy(s.dt, k1, c.y, ys)
    if not _state_ok(ys, c.y, n, d, s.geo.max_step):
        c.failed[:] = ys
        c.acc[_A_FAILED_TIME] = (step + 1) * s.dt
        return _ERROR
    c.y[:] = ys
    if s.consts.safety:  # the filter's figures of this step's stages (k1's too)
        _fold_filter(c, s.consts.cbf_stats)
    if s.consts.unicycle:
        _fold_saturation(c, s.consts.uni_stats)
    c.iacc[_I_STEP] = step + 1
    c.iacc[_I_PENDING] = 1
    c.iacc[_I_RATE_VALID] = 0
    if verlet and _max_disp(c.y[d : d * (1 + n)].reshape((d, n)), lists.ref) > lists.skin / 4:
        return _REBUILD
    return _GO_ON


@_jit
def _advance(c, end, s, lists):
    """The chunk loop (see :func:`advance`); returns the :class:`Status`."""
    d = len(s.consts.dim_tag)
    k1, ys = c.work[0], c.work[4]  # the rate at c.y, the new state (work[1:4]: _rk4_rest's)
    e = c.work[5, : d * s.n].reshape((d, s.n))
    while True:
        if c.iacc[_I_ROWS] == c.rec_y.shape[0]:
            return _FULL
        if c.iacc[_I_PENDING]:
            status = _state_metrics(c, s, lists, k1, e)
            if status != _GO_ON:
                return status
        if c.iacc[_I_STEP] >= end:
            return _DONE
        status = _one_step(c, s, lists, k1, ys, e)
        if status != _GO_ON:
            return status


def advance(chunk: Chunk, *, end: int, setup: Setup, lists: Lists) -> int:
    """Advance ``chunk`` until step ``end``, a full record buffer, a list rebuild, a failed
    state or a guard check; returns the :class:`Status` (also in ``chunk.status``).

    ``setup`` holds the run's fixed arguments, ``lists`` the current neighbour candidates
    (``leadfollow.sim.simulate``'s compiled loop builds both).
    """
    chunk.iacc[IACC.STATUS] = _advance(chunk, end, setup, lists)
    return chunk.status


@_jit
def _kernel_steps(y, n, offs, ci, cj, adj, target, consts, dt, rk4, steps, work, li, hist):
    d = len(consts.dim_tag)
    k1 = work[0]
    e = work[5, : d * n].reshape((d, n))
    none = np.zeros((d, n))
    for _ in range(steps):
        _rate(y, k1, n, offs, ci, cj, adj, target, consts, e, li, True)
        if rk4:  # every candidate pair is exact here (no stage check): the step into y
            _rk4_rest(
                y, y, work, n, offs, ci, cj, adj, target, consts, e, li, dt, none, 0.0, 0.0, False,
                hist, 0.0,
            )  # fmt: skip
        else:
            _axpy(dt, k1, y, y)


def kernel_steps(
    y: Array,
    n: int,
    ci: NDArray[np.intp],
    cj: NDArray[np.intp],
    target: Array,
    consts: RateConstants,
    dt: float,
    *,
    rk4: bool = True,
    steps: int = 1,
    adjacency: Adjacency | None = None,
) -> None:
    """``steps`` bare integration steps of the packed state ``y`` (in place) with the same
    compiled right-hand side as :func:`advance` and nothing else (no metrics, no checks, a
    fixed candidate list and target): the kernel-only cost the benchmarks compare with.
    ``adjacency`` (``leadfollow.consensus.adjacency.build_adjacency`` of the list, with a
    margin for the steps' motion) selects the threaded passes, as :func:`advance` does above
    :data:`ALL_PAIRS_N` followers.

    Examples
    --------
    >>> from leadfollow.consensus.kernels import rate_constants
    >>> from leadfollow.consensus.params import ProtocolParams
    >>> p = ProtocolParams.from_transfer_function([1.0], [1.0], k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)  # C(s) = 1: nc = 0
    >>> y = np.zeros(2 + 2 * 1)  # leader at 0, one follower at 0, no controller state
    >>> kernel_steps(y, 1, np.empty(0, np.intp), np.empty(0, np.intp), np.array([1.0, 0.0]),
    ...              rate_constants(p, 2), 0.1, rk4=False)
    >>> np.round(y[:2], 12).tolist()  # 0.1 * 0.2 * (1 - 0)
    [0.02, 0.0]
    """
    d = len(consts.dim_tag)
    if consts.delay_model:
        raise ValueError("kernel_steps: no history here (rate constants without a delay)")
    work = np.zeros((6, max(y.shape[0], d * n)))
    relay = consts.leader_info == 2  # no rounds here: a relay run's packets stay empty
    li = LeaderInfo.new(n, d, 1 if relay else 0)
    hist = HistoryBuffers.new(0.0, float(dt), 0, n, d)
    adj = empty_adjacency() if adjacency is None else adjacency
    _kernel_steps(
        y, n, np.zeros((d, n)), ci, cj, adj, target, consts, float(dt), rk4, steps, work, li, hist
    )
