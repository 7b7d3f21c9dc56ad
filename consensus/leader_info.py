"""Leader information beyond the leader's radius (issue 18): a velocity observer and a relay.

With the paper's protocol (``control.leader_info = "direct"``) only the followers within ``rho``
of the leader hear it, and a group following a leader at constant velocity ``u_0`` trails it.
Two standard fixes keep communication local (``rho``-disk neighbours only); this module holds
their laws, their compiled twins and their analysis, as pure functions over ``(N, d)`` arrays
(``d`` = 2 or 3 from the data). Graphs follow ``leadfollow.consensus.laws``: follower edges
``pairs = (i, j)`` (each unordered pair once, any orientation) and the leader links ``a_i0``,
a boolean mask of shape ``(N,)``; ``H = L + diag(a_i0)`` is the grounded Laplacian.

* :func:`observer_rate` (``"observer"``; Hong, Hu & Gao, Automatica 2006; Ren, Systems &
  Control Letters 2007): every follower carries an estimate ``v_i`` of the leader's velocity,

      dv_i/dt = -gamma_v [sum_j a_ij (v_i - v_j) + a_i0 (v_i - u_0)],

  and adds it to its input as a feed-forward, ``u_i = v_i + u_a,i + u_b,i + u_c,i``;
* :func:`relay_round` and :func:`relay_estimate` (``"relay"``): at each communication step
  every follower keeps the freshest time-stamped leader packet ``(x_0, u_0, stamp)`` heard
  directly or from a ``rho``-neighbour and passes it on; it is pinned to the age-compensated
  ``x0_hat_i = x_0 + u_0 * age`` and adds the relayed ``u_0`` as feed-forward;
* :func:`observer_analysis`, :func:`relay_analysis`, :func:`direct_lag`, :func:`leader_hops`:
  what each mode guarantees (below);
* :func:`leader_kernels`: the compiled (numba) twins, for compiled step loops.

Direct mode: the steady lag
---------------------------
Write ``eps_i = x_i - delta_i - x_0`` (the formation error, ``delta_i`` the slot offsets,
zeros for the paper) and ignore the repulsion. With ``dx_0/dt = u_0`` constant,

    d eps/dt = -k C(s) (H kron I) eps - 1 kron u_0.

In steady state the controller state of ``C(s) = (A, B, C, D)`` settles where
``A z + B e = 0``, so ``y = (D - C A^-1 B) e = C(0) e``: the SNI filter passes its DC gain.
Then ``0 = -k C(0) (H kron I) eps_ss - 1 kron u_0``, i.e.

    eps_ss = -(H^-1 1) kron u_0 / (k C(0)).

``H`` is a nonsingular M-matrix when every follower has a path to the leader, so ``H^-1 >= 0``
entrywise and every slot trails *behind* the leader along ``u_0``: follower ``i`` by
``|u_0| (H^-1 1)_i / (k C(0))``, the farthest by ``|u_0| max(H^-1 1) / (k C(0))`` and the
formation's centre, ``|mean(x_i - delta_i) - x_0|``, by ``|u_0| mean(H^-1 1) / (k C(0))``
(:func:`direct_lag`; exact for the linear loop on a fixed graph).

Observer: what it guarantees
----------------------------
Let ``u_0`` be constant and ``e_i = v_i - u_0``. Since ``L 1 = 0``,
``sum_j a_ij (v_i - v_j) = sum_j a_ij (e_i - e_j)`` and ``a_i0 (v_i - u_0) = a_i0 e_i``, so

    de/dt = -gamma_v (H(t) kron I_d) e.

``V = |e|^2`` gives ``dV/dt = -2 gamma_v e^T (H(t) kron I) e <= -2 gamma_v lambda_min(H(t)) V``.
Every ``H(t)`` is symmetric positive semidefinite, so ``V`` is a *common* Lyapunov function:
``|e|`` never grows under arbitrary switching (no dwell time), and decreases while every
follower has a path to the leader (``H(t)`` nonsingular). On a fixed graph
``|e(t)| <= exp(-gamma_v lambda_min(H) t) |e(0)|`` and the rate ``gamma_v lambda_min(H)`` is
attained by the slowest eigenvector (exact). Under switching among connected pinned graphs of
``N`` followers ``lambda_min(H) >= 2 - 2 cos(pi / (2N + 1))``
(:func:`leadfollow.consensus.graph.spectrum_bounds`), so ``gamma_v`` times that is a rate every
such graph guarantees (a bound). The observer is stiff at ``gamma_v lambda_max(H)``: explicit
RK4 on ``de/dt = -gamma_v H e`` is stable iff ``dt gamma_v lambda_max(H) <=`` :data:`RK4_REAL_LIMIT`
(= 2.7853, the real root of ``x^3 - 4 x^2 + 12 x - 24``, where RK4's
``R(-x) = 1 - x + x^2/2 - x^3/6 + x^4/24`` returns to 1).

With the feed-forward, ``d eps/dt = e(t) - k C(s) (H kron I) eps``: the paper's loop (same
``H``, same SNI test, same ``k* = GM / lambda_max(H)``, same switching certificate) driven by
the exogenous input ``e(t)``, which decays exponentially and does not depend on ``eps``. A
stable loop driven by a decaying input converges: ``eps -> 0``, the steady lag is **zero** for
constant ``u_0`` (the feed-forward cancels the ramp that made the direct mode's lag).

Relay: what it guarantees
-------------------------
A round at time ``t_r`` (one per communication period ``P``) is synchronous:

    stamp_i <- t_r                                      if a_i0 (heard from the leader),
    stamp_i <- max(stamp_i, max_{j in N(i)} stamp_j)    otherwise (previous-round packets),

and the packet ``(x_0, u_0)`` travels with its stamp. A stamp names one leader sample, so
packets with equal stamps are equal and the choice among them does not matter. By induction a
follower ``h`` hops from the leader (``h = 1``: linked directly; :func:`leader_hops`) on a fixed
graph holds, after round ``r >= h - 1``, the sample of round ``r - h + 1``: it is pinned
``(h - 1) P <= h P`` after the first round and its packet's age at a round is
``(h - 1) P``. A follower with no path to the leader never receives a packet.

The estimate ``x0_hat_i(t) = x_0(tau_i) + u_0(tau_i) (t - tau_i)`` (``tau_i`` the stamp) equals
``x_0(t)`` when ``u_0`` is constant on ``[tau_i, t]``; in general
``|x0_hat_i - x_0(t)| <= max|du_0/dt| age^2 / 2``. The packets are copies of leader samples,
never computed from follower states, so the estimate error is an *exogenous* input, not
feedback. The position loop is

    d eps/dt = (u_0(tau) - u_0(t)) - k C(s) [(L kron I) eps + (D_p kron I)(eps - (x0_hat - x_0))],

``D_p = diag(pinned)``: the paper's loop with ``H_relay = L + D_p`` and bounded exogenous
inputs that vanish for constant ``u_0``. Hence the steady lag is **zero** for constant ``u_0``,
and Theorem 1 applies with ``H_relay``: ``k*_relay = GM / lambda_max(H_relay)``, exact on a
fixed graph when ``lambda_max`` is (dense or Lanczos), a lower bound when it falls back to the
Gershgorin upper bound (:func:`relay_analysis`). ``D_p >= D_0`` in the PSD order, so
``lambda_max(H) <= lambda_max(H_relay) <= lambda_max(H) + 1`` (Weyl): the relay costs at most
one unit of ``lambda_max``, while ``lambda_min`` grows (to 1 exactly when all are pinned:
``L + I``).

How a step loop uses them
-------------------------
* observer: ``v`` is integrated with the positions and controller states, at every RK4 stage:
  ``dv/dt = observer_rate(v, u_0, pairs, a_i0, gamma_v)`` with the stage's graph and the
  stage's leader velocity ``u_0 = dx_0/dt``, and ``dx/dt += v``. Compiled: ``observer_rate_into``
  of :func:`leader_kernels` with axis-major ``(d, N)`` blocks and the candidate pairs;
* relay: the packets are discrete state, updated once per communication period at the start of
  a step: ``state = relay_round(state, x_0, u_0, t, pairs, a_i0)``; at every RK4 stage
  ``relay_estimate(state, t_stage)`` gives ``x0_hat`` and ``u_0`` per follower (``pinned``
  fixed over the step), which replace ``x_0`` in the leader term and add the feed-forward.

Examples
--------
>>> import numpy as np
>>> pairs = (np.array([0, 1]), np.array([1, 2]))  # a chain of 3, the first hears the leader
>>> pin = np.array([True, False, False])
>>> observer_rate(np.zeros((3, 2)), [1.0, 0.0], pairs, pin, 2.0).tolist()
[[2.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
>>> s = RelayState.empty(3, 2)
>>> for r in range(3):
...     s = relay_round(s, [float(r), 0.0], [1.0, 0.0], float(r), pairs, pin)
>>> s.stamp.tolist()  # the farthest (3 hops) holds the sample of two rounds ago
[2.0, 1.0, 0.0]
>>> relay_estimate(s, 2.5).x0_hat[:, 0].tolist()  # x_0 + u_0 age: the leader is at 2.5
[2.5, 2.5, 2.5]
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.consensus.checks import check_pairs
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import gain_margin
from leadfollow.consensus.graph import (
    ExtremeEigenvalues,
    extreme_eigenvalues,
    gershgorin_bound,
    grounded_from_pairs,
    sparse_adjacency,
    spectrum_bounds,
)
from leadfollow.consensus.laws import consensus_error
from leadfollow.consensus.neighbors import adjacency, leader_reachable
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.sparse import csgraph
from scipy.sparse.linalg import spsolve

__all__ = [
    "RK4_REAL_LIMIT",
    "LagPrediction",
    "LeaderKernels",
    "ObserverReport",
    "RelayEstimate",
    "RelayReport",
    "RelaySent",
    "RelayState",
    "direct_lag",
    "leader_hops",
    "leader_kernels",
    "observer_analysis",
    "observer_rate",
    "relay_analysis",
    "relay_estimate",
    "relay_round",
    "relay_round_delayed",
    "relay_sent_round",
]

Array = NDArray[np.float64]


def _rk4_real_limit() -> float:
    roots = np.roots([1.0, -4.0, 12.0, -24.0])  # R(-x) = 1 at x > 0: x^3 - 4x^2 + 12x - 24 = 0
    return float(roots[np.argmin(np.abs(roots.imag))].real)


#: Largest ``dt * lambda`` for which explicit RK4 is stable on ``dy/dt = -lambda y``
#: (``lambda > 0``): the real root of ``x^3 - 4 x^2 + 12 x - 24``, 2.78529...
RK4_REAL_LIMIT: float = _rk4_real_limit()


# -- validation --------------------------------------------------------------------------------


def _positive(name: str, v: object) -> float:
    if isinstance(v, bool):
        raise ConsensusInputError(name, v, "a positive finite number")
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConsensusInputError(name, v, "a positive finite number") from None
    if not (math.isfinite(f) and f > 0):
        raise ConsensusInputError(name, v, "a positive finite number")
    return f


def _finite_time(name: str, v: object) -> float:
    try:
        f = float(v)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConsensusInputError(name, v, "a finite time") from None
    if isinstance(v, bool) or not math.isfinite(f):
        raise ConsensusInputError(name, v, "a finite time")
    return f


def _rows(name: str, v: ArrayLike, n: int | None = None, d: int | None = None) -> Array:
    """``v`` as a finite ``(N, 2)`` or ``(N, 3)`` float array (``N``, ``d`` checked if given)."""
    a = np.asarray(v, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ConsensusInputError(name, a.shape, "an (N, 2) or (N, 3) array")
    if (n is not None and a.shape[0] != n) or (d is not None and a.shape[1] != d):
        raise ConsensusInputError(name, a.shape, f"shape ({n}, {d})")
    if not np.all(np.isfinite(a)):
        raise ConsensusInputError(name, "non-finite values", "finite values")
    return a


def _vector(name: str, v: ArrayLike, d: int) -> Array:
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (d,):
        raise ConsensusInputError(name, a.shape, f"shape ({d},)")
    if not np.all(np.isfinite(a)):
        raise ConsensusInputError(name, a.tolist(), "finite values")
    return a


def _mask(v: ArrayLike, n: int, name: str = "leader_mask") -> NDArray[np.bool_]:
    a = np.asarray(v)
    if a.shape != (n,):
        raise ConsensusInputError(name, a.shape, f"shape ({n},)")
    if a.dtype != np.bool_ and not np.all(np.isin(a, (0, 1))):
        raise ConsensusInputError(name, "values other than 0/1", "booleans")
    return a.astype(bool)


def _count(v: object) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise ConsensusInputError("n_followers", v, "an integer >= 1")
    return int(v)


# -- observer ----------------------------------------------------------------------------------


def observer_rate(
    v_hat: ArrayLike,
    u0: ArrayLike,
    pairs: tuple[ArrayLike, ArrayLike],
    leader_mask: ArrayLike,
    gamma_v: float,
) -> Array:
    """The leader-velocity observer: ``dv_i/dt`` for every follower.

    ``dv_i/dt = -gamma_v [sum_j a_ij (v_i - v_j) + a_i0 (v_i - u_0)]``; the bracket is
    :func:`leadfollow.consensus.laws.consensus_error` of the estimates.

    Parameters
    ----------
    v_hat : array_like, shape (N, d)
        The followers' estimates of the leader's velocity.
    u0 : array_like, shape (d,)
        The leader's velocity (what the followers with ``a_i0`` hear).
    pairs : (i, j) index arrays
        Follower edges ``a_ij = 1`` (each once, any orientation).
    leader_mask : array_like of bool, shape (N,)
        ``a_i0``.
    gamma_v : float
        Observer gain, positive.

    Returns
    -------
    ndarray, shape (N, d)

    Examples
    --------
    >>> v = np.array([[1.0, 0.0], [0.0, 0.0]])
    >>> observer_rate(v, [1.0, 0.0], ([0], [1]), [True, False], 1.0).tolist()
    [[-1.0, 0.0], [1.0, 0.0]]
    """
    g = _positive("gamma_v", gamma_v)
    v = _rows("v_hat", v_hat)
    n, d = v.shape
    u = _vector("u0", u0, d)
    mask = _mask(leader_mask, n)
    e = consensus_error(v, u, pairs, mask)
    e *= g
    return np.subtract(0.0, e, out=e)  # -g e, with +0.0 (not -0.0) where e = 0


# -- relay -------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class RelayState:
    """The leader packet every follower holds: the relay's state between communication steps.

    Attributes
    ----------
    x0, u0 : ndarray, shape (N, d)
        Leader position and velocity of the freshest packet.
    stamp : ndarray, shape (N,)
        The leader time at which it was sampled; ``-inf``: nothing heard yet.

    Examples
    --------
    >>> RelayState.empty(2, 3).stamp.tolist()
    [-inf, -inf]
    """

    x0: Array
    u0: Array
    stamp: Array

    def __post_init__(self) -> None:
        x0 = np.asarray(self.x0, dtype=np.float64)
        if x0.ndim != 2 or x0.shape[1] not in (2, 3):
            raise ConsensusInputError("state.x0", x0.shape, "an (N, 2) or (N, 3) array")
        u0 = np.asarray(self.u0, dtype=np.float64)
        if u0.shape != x0.shape:
            raise ConsensusInputError("state.u0", u0.shape, f"shape {x0.shape}")
        s = np.asarray(self.stamp, dtype=np.float64)
        if s.shape != (x0.shape[0],):
            raise ConsensusInputError("state.stamp", s.shape, f"shape ({x0.shape[0]},)")
        if np.any(np.isnan(s)) or np.any(s == np.inf):
            raise ConsensusInputError("state.stamp", "NaN or +inf", "finite times or -inf")
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "u0", u0)
        object.__setattr__(self, "stamp", s)

    @classmethod
    def empty(cls, n: int, d: int) -> RelayState:
        """No follower has heard the leader: zeros and ``stamp = -inf``."""
        n = _count(n)
        if d not in (2, 3):
            raise ConsensusInputError("d", d, "2 or 3")
        return cls(np.zeros((n, d)), np.zeros((n, d)), np.full(n, -np.inf))


@dataclass(frozen=True, eq=False)
class RelayEstimate:
    """What the relay gives every follower at one instant.

    Attributes
    ----------
    x0_hat : ndarray, shape (N, d)
        ``x_0 + u_0 * age``, the age-compensated leader position (zeros where not pinned).
    u0 : ndarray, shape (N, d)
        The relayed leader velocity, the feed-forward (zeros where not pinned).
    age : ndarray, shape (N,)
        ``t - stamp`` (``inf``: nothing heard).
    pinned : ndarray of bool, shape (N,)
        Holds a packet no older than ``max_age``: the follower's ``a_i0`` in ``H_relay``.
    """

    x0_hat: Array
    u0: Array
    age: Array
    pinned: NDArray[np.bool_]


def relay_round(
    state: RelayState,
    x0: ArrayLike,
    u0: ArrayLike,
    t: float,
    pairs: tuple[ArrayLike, ArrayLike],
    leader_mask: ArrayLike,
) -> RelayState:
    """One synchronous relay round (one hop): each follower takes the freshest packet among its
    own, its neighbours' (of the previous round) and, with ``a_i0``, the leader's ``(x0, u0, t)``.

    Parameters
    ----------
    state : RelayState
        The packets after the previous round (not modified).
    x0, u0 : array_like, shape (d,)
        The leader's position and velocity at ``t``.
    t : float
        The time of this round; at least every stamp held.
    pairs : (i, j) index arrays
        Follower edges within ``rho`` (each once).
    leader_mask : array_like of bool, shape (N,)
        ``a_i0``: the followers within ``rho`` of the leader.

    Returns
    -------
    RelayState
        New arrays. Equal stamps carry equal packets (one leader sample), so which neighbour a
        tie is taken from does not change the result.

    Notes
    -----
    Vectorised: the freshest neighbour stamp by :func:`numpy.maximum.at` over both
    orientations of the edges, then the packet copied from a neighbour holding it.

    Examples
    --------
    >>> s = RelayState.empty(3, 2)
    >>> s = relay_round(s, [0.0, 0.0], [1.0, 0.0], 0.0, ([0, 1], [1, 2]), [True, False, False])
    >>> s.stamp.tolist()
    [0.0, -inf, -inf]
    >>> s = relay_round(s, [1.0, 0.0], [1.0, 0.0], 1.0, ([0, 1], [1, 2]), [True, False, False])
    >>> s.stamp.tolist()
    [1.0, 0.0, -inf]
    """
    if not isinstance(state, RelayState):
        raise ConsensusInputError("state", type(state).__name__, "a RelayState")
    n, d = state.x0.shape
    xl = _vector("x0", x0, d)
    ul = _vector("u0", u0, d)
    tt = _finite_time("t", t)
    newest = float(np.max(state.stamp))
    if tt < newest:
        raise ConsensusInputError("t", tt, f"at least the newest stamp held, {newest}")
    i, j = check_pairs(pairs, n)
    mask = _mask(leader_mask, n)
    s = state.stamp
    best = s.copy()
    np.maximum.at(best, i, s[j])
    np.maximum.at(best, j, s[i])
    dst = np.concatenate([i, j])
    src = np.concatenate([j, i])
    win = (s[src] == best[dst]) & (best[dst] > s[dst])
    take = np.arange(n)
    take[dst[win]] = src[win]  # ties: equal stamps, equal packets
    nx0 = state.x0[take]
    nu0 = state.u0[take]
    nx0[mask] = xl
    nu0[mask] = ul
    best[mask] = tt
    return RelayState(nx0, nu0, best)


@dataclass(frozen=True, eq=False)
class RelaySent:
    """What a delayed relay round hears: everything broadcast at one earlier round.

    Attributes
    ----------
    packets : RelayState
        Every follower's packet as it held it after that round (``x0`` its estimate
        ``x0_hat`` then, ``u0``, ``stamp``).
    x0, u0 : ndarray, shape (d,)
        The leader's broadcast at that round.
    time : float
        That round's time (the leader's stamp).
    """

    packets: RelayState
    x0: Array
    u0: Array
    time: float


def relay_sent_round(period: float, delay: float) -> int:
    """Rounds back a delayed round hears: the last round at or before ``t - delay`` is
    ``ceil(delay / period)`` rounds back (0 without a delay). The quotient is rounded to 1e-9
    first, so a delay of a whole number of periods is that number (not one more).

    Examples
    --------
    >>> relay_sent_round(0.01, 0.0), relay_sent_round(0.01, 0.03), relay_sent_round(0.1, 0.01)
    (0, 3, 1)
    """
    if not delay > 0:
        return 0
    q = delay / period
    return max(1, math.ceil(q - 1e-9 * max(1.0, q)))


def relay_round_delayed(
    state: RelayState,
    sent: RelaySent | None,
    t: float,
    pairs: tuple[ArrayLike, ArrayLike],
    leader_mask: ArrayLike,
) -> RelayState:
    """One relay round at ``t`` with delayed links: each follower takes the freshest of its own
    packet, the leader's broadcast ``sent`` (with ``a_i0`` now) and its ``rho``-neighbours'
    packets as they held them at ``sent``'s round, age-compensated to now
    (``x0_hat_j + u0_j (t - sent.time)``); ``sent = None`` (before the first broadcast
    arrives, ``t < tau``): nothing is heard.

    Examples
    --------
    >>> s = RelayState.empty(2, 2)
    >>> sent = RelaySent(s, np.array([0.0, 0.0]), np.array([1.0, 0.0]), 0.0)
    >>> s = relay_round_delayed(s, sent, 0.5, ([0], [1]), [True, False])
    >>> s.stamp.tolist(), s.x0[0].tolist()  # the leader's packet of t = 0, aged 0.5
    ([0.0, -inf], [0.5, 0.0])
    """
    if not isinstance(state, RelayState):
        raise ConsensusInputError("state", type(state).__name__, "a RelayState")
    n, d = state.x0.shape
    tt = _finite_time("t", t)
    i, j = check_pairs(pairs, n)
    mask = _mask(leader_mask, n)
    if sent is None:
        return RelayState(state.x0.copy(), state.u0.copy(), state.stamp.copy())
    if not isinstance(sent, RelaySent) or sent.packets.x0.shape != (n, d):
        raise ConsensusInputError("sent", type(sent).__name__, f"a RelaySent of {n} packets")
    age = tt - _finite_time("sent.time", sent.time)
    if age < 0:
        raise ConsensusInputError("sent.time", sent.time, f"at most t = {tt}")
    ss, own = sent.packets.stamp, state.stamp
    best = own.copy()
    np.maximum.at(best, i, ss[j])
    np.maximum.at(best, j, ss[i])
    dst = np.concatenate([i, j])
    src = np.concatenate([j, i])
    win = (ss[src] == best[dst]) & (best[dst] > own[dst])
    nx0, nu0 = state.x0.copy(), state.u0.copy()
    got = sent.packets.x0[src[win]] + sent.packets.u0[src[win]] * age
    nx0[dst[win]] = got
    nu0[dst[win]] = sent.packets.u0[src[win]]
    nx0[mask] = _vector("sent.x0", sent.x0, d) + _vector("sent.u0", sent.u0, d) * age
    nu0[mask] = sent.u0
    best[mask] = sent.time
    return RelayState(nx0, nu0, best)


def relay_estimate(state: RelayState, t: float, *, max_age: float = math.inf) -> RelayEstimate:
    """The relayed leader estimate at time ``t``: ``x0_hat = x_0 + u_0 (t - stamp)``, ``u_0``.

    Parameters
    ----------
    state : RelayState
    t : float
        Evaluation time (an RK4 stage's), at least every stamp held.
    max_age : float
        Packets older than this are dropped (the follower is not pinned); ``inf`` keeps every
        packet ever heard.

    Returns
    -------
    RelayEstimate

    Examples
    --------
    >>> s = RelayState(np.array([[1.0, 0.0], [0.0, 0.0]]), np.array([[2.0, 0.0], [0.0, 0.0]]),
    ...                np.array([0.5, -np.inf]))
    >>> r = relay_estimate(s, 1.0)
    >>> r.x0_hat.tolist(), r.age.tolist(), r.pinned.tolist()
    ([[2.0, 0.0], [0.0, 0.0]], [0.5, inf], [True, False])
    >>> relay_estimate(s, 1.0, max_age=0.25).pinned.tolist()
    [False, False]
    """
    if not isinstance(state, RelayState):
        raise ConsensusInputError("state", type(state).__name__, "a RelayState")
    tt = _finite_time("t", t)
    if not (isinstance(max_age, int | float | np.floating) and max_age >= 0):
        raise ConsensusInputError("max_age", max_age, "a non-negative number or inf")
    newest = float(np.max(state.stamp))
    if tt < newest:
        raise ConsensusInputError("t", tt, f"at least the newest stamp held, {newest}")
    age = tt - state.stamp  # inf where nothing was heard
    pinned = np.isfinite(state.stamp) & (age <= max_age)
    w = np.where(pinned, age, 0.0)
    x0_hat = state.x0 + state.u0 * w[:, None]
    x0_hat[~pinned] = 0.0
    u0 = np.where(pinned[:, None], state.u0, 0.0)
    return RelayEstimate(x0_hat, u0, age, pinned)


# -- compiled twins ----------------------------------------------------------------------------


def _observer_rate_kernel(vt, u0, xt, x0, ci, cj, rho2, gamma_v, out_vt):
    """:func:`observer_rate` axis-major over candidate pairs, ``a_ij``/``a_i0`` by distance."""
    d, n = vt.shape
    for a in range(d):
        for p in range(n):
            out_vt[a, p] = 0.0
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        d2 = 0.0
        for a in range(d):
            t = xt[a, p] - xt[a, q]
            d2 += t * t
        if d2 <= rho2:
            for a in range(d):
                t = vt[a, p] - vt[a, q]
                out_vt[a, p] += t
                out_vt[a, q] -= t
    for p in range(n):
        l2 = 0.0
        for a in range(d):
            t = xt[a, p] - x0[a]
            l2 += t * t
        if l2 <= rho2:
            for a in range(d):
                out_vt[a, p] += vt[a, p] - u0[a]
    for a in range(d):
        for p in range(n):
            out_vt[a, p] = 0.0 - gamma_v * out_vt[a, p]


def _relay_round_kernel(
    stamp, px0t, pu0t, xt, x0, u0, t, ci, cj, rho2, out_stamp, out_x0t, out_u0t
):
    """:func:`relay_round` axis-major over candidate pairs; the outputs must not alias inputs."""
    d, n = xt.shape
    take = np.empty(n, dtype=np.intp)
    for p in range(n):
        out_stamp[p] = stamp[p]
        take[p] = p
    for m in range(ci.shape[0]):
        p, q = ci[m], cj[m]
        d2 = 0.0
        for a in range(d):
            s = xt[a, p] - xt[a, q]
            d2 += s * s
        if d2 <= rho2:
            if stamp[q] > out_stamp[p]:
                out_stamp[p] = stamp[q]
                take[p] = q
            if stamp[p] > out_stamp[q]:
                out_stamp[q] = stamp[p]
                take[q] = p
    for p in range(n):
        l2 = 0.0
        for a in range(d):
            s = xt[a, p] - x0[a]
            l2 += s * s
        if l2 <= rho2:
            out_stamp[p] = t
            for a in range(d):
                out_x0t[a, p] = x0[a]
                out_u0t[a, p] = u0[a]
        else:
            q = take[p]
            for a in range(d):
                out_x0t[a, p] = px0t[a, q]
                out_u0t[a, p] = pu0t[a, q]


def _relay_delayed_kernel(
    stamp, px0t, pu0t, sstamp, sx0t, su0t, lead, heard, xt, x0, t, ci, cj, rho2, out_stamp,
    out_x0t, out_u0t,
):  # fmt: skip
    """:func:`relay_round_delayed` axis-major: own packets ``(stamp, px0t, pu0t)``, the sent
    ones ``(sstamp, sx0t, su0t)`` and the leader's ``lead = (x0 (d), u0 (d), time)`` of the
    sending round; ``heard`` False: nothing arrives yet (the own packets are kept)."""
    d, n = xt.shape
    age = t - lead[2 * d]
    take = np.empty(n, dtype=np.intp)
    for p in range(n):
        out_stamp[p] = stamp[p]
        take[p] = -1
    for m in range(ci.shape[0] if heard else 0):
        p, q = ci[m], cj[m]
        d2 = 0.0
        for a in range(d):
            s = xt[a, p] - xt[a, q]
            d2 += s * s
        if d2 <= rho2:
            if sstamp[q] > out_stamp[p]:
                out_stamp[p], take[p] = sstamp[q], q
            if sstamp[p] > out_stamp[q]:
                out_stamp[q], take[q] = sstamp[p], p
    for p in range(n):
        l2 = 0.0
        for a in range(d):
            s = xt[a, p] - x0[a]
            l2 += s * s
        q = take[p]
        if heard and l2 <= rho2:
            out_stamp[p] = lead[2 * d]
            for a in range(d):
                out_x0t[a, p] = lead[a] + lead[d + a] * age
                out_u0t[a, p] = lead[d + a]
        elif q >= 0:
            for a in range(d):
                out_x0t[a, p] = sx0t[a, q] + su0t[a, q] * age
                out_u0t[a, p] = su0t[a, q]
        else:
            for a in range(d):
                out_x0t[a, p] = px0t[a, p]
                out_u0t[a, p] = pu0t[a, p]


def _relay_estimate_kernel(stamp, px0t, pu0t, t, max_age, out_x0t, out_u0t, out_age, out_pinned):
    """:func:`relay_estimate` axis-major."""
    d, n = px0t.shape
    for p in range(n):
        age = t - stamp[p]
        out_age[p] = age
        pin = stamp[p] > -math.inf and age <= max_age
        out_pinned[p] = pin
        for a in range(d):
            if pin:
                out_x0t[a, p] = px0t[a, p] + pu0t[a, p] * age
                out_u0t[a, p] = pu0t[a, p]
            else:
                out_x0t[a, p] = 0.0
                out_u0t[a, p] = 0.0


@dataclass(frozen=True)
class LeaderKernels:
    """The compiled (``numba.njit``) twins, axis-major like ``leadfollow.consensus.kernels``.

    No validation (hot paths inside compiled loops); positions ``xt`` and packet blocks are
    ``(d, N)`` C-contiguous float64, ``ci, cj`` candidate pairs (intp) filtered here by
    ``|x_i - x_j|^2 <= rho2``, and ``a_i0`` is ``|x_i - x_0|^2 <= rho2``. Outputs are written in
    place.

    Attributes
    ----------
    observer_rate_into : callable
        ``(vt, u0, xt, x0, ci, cj, rho2, gamma_v, out_vt)``: :func:`observer_rate`.
    relay_round_into : callable
        ``(stamp, px0t, pu0t, xt, x0, u0, t, ci, cj, rho2, out_stamp, out_x0t, out_u0t)``:
        :func:`relay_round` (double-buffer: the outputs must not alias the inputs).
    relay_estimate_into : callable
        ``(stamp, px0t, pu0t, t, max_age, out_x0t, out_u0t, out_age, out_pinned)``:
        :func:`relay_estimate` (``out_pinned`` a bool array).
    relay_delayed_into : callable
        ``(stamp, px0t, pu0t, sstamp, sx0t, su0t, lead, heard, xt, x0, t, ci, cj, rho2,
        out_stamp, out_x0t, out_u0t)``: :func:`relay_round_delayed` (``lead`` the sending
        round's leader ``(x0, u0, time)`` packed in ``2 d + 1`` floats).
    """

    observer_rate_into: Callable[..., Any]
    relay_round_into: Callable[..., Any]
    relay_estimate_into: Callable[..., Any]
    relay_delayed_into: Callable[..., Any]


@functools.cache
def leader_kernels() -> LeaderKernels | None:
    """The compiled twins (compiled on first use, cached on disk), or ``None`` without numba.

    Importing this module does not import numba; this call does (about 0.3 s), as
    ``leadfollow.consensus.backend.compiled_kernels`` does for the closed loop.

    Examples
    --------
    >>> k = leader_kernels()
    >>> k is None or callable(k.observer_rate_into)
    True
    """
    try:
        import numba
    except ImportError:  # pragma: no cover - numba is a runtime dependency
        return None

    def jit(fn: Callable[..., Any]) -> Callable[..., Any]:
        try:
            return numba.njit(cache=True, nogil=True)(fn)
        except RuntimeError:  # pragma: no cover - no writable cache directory
            return numba.njit(nogil=True)(fn)

    return LeaderKernels(
        jit(_observer_rate_kernel),
        jit(_relay_round_kernel),
        jit(_relay_estimate_kernel),
        jit(_relay_delayed_kernel),
    )


# -- analysis ----------------------------------------------------------------------------------


def _graph(
    n_followers: object, pairs: tuple[ArrayLike, ArrayLike], leader_mask: ArrayLike
) -> tuple[int, NDArray[np.intp], NDArray[np.intp], NDArray[np.bool_]]:
    n = _count(n_followers)
    i, j = check_pairs(pairs, n)
    if np.any(i == j):
        raise ConsensusInputError("pairs", "a self loop", "edges between distinct followers")
    return n, i, j, _mask(leader_mask, n)


def leader_hops(
    n_followers: int, pairs: tuple[ArrayLike, ArrayLike], leader_mask: ArrayLike
) -> NDArray[np.intp]:
    """Hops from the leader to every follower (1: linked directly; -1: no path).

    A breadth-first search from the leader node (``scipy.sparse.csgraph.shortest_path``,
    unweighted) over the graph of :func:`leadfollow.consensus.graph.sparse_adjacency`.

    Examples
    --------
    >>> leader_hops(4, ([0, 1], [1, 2]), [True, False, False, False]).tolist()
    [1, 2, 3, -1]
    """
    n, i, j, mask = _graph(n_followers, pairs, leader_mask)
    a = sparse_adjacency(n, i, j, mask)
    dist = csgraph.shortest_path(a, directed=False, unweighted=True, indices=0)[1:]
    out = np.full(n, -1, dtype=np.intp)
    ok = np.isfinite(dist)
    out[ok] = dist[ok].astype(np.intp)
    return out


@dataclass(frozen=True)
class ObserverReport:
    """What the observer guarantees on one graph (module docstring, "Observer").

    Attributes
    ----------
    gamma_v : float
    n_followers, n_unreachable : int
        Followers, and those with no path to the leader (their estimates never converge).
    lambda_min, lambda_max : float
        Of ``H = L + diag(a_i0)``.
    lambda_method : str
        ``"dense"`` / ``"lanczos"`` (both exact) or ``"gershgorin"`` (``lambda_max`` an upper
        bound, ``lambda_min`` the lower bound 0), as in
        :class:`~leadfollow.consensus.graph.ExtremeEigenvalues`.
    rate : float
        ``gamma_v lambda_min(H)``, the slowest decay rate of ``|e|`` on this graph.
    rate_exact : bool
        False: ``rate`` is a lower bound (0 from a failed solve).
    rate_switching_bound : float
        ``gamma_v (2 - 2 cos(pi / (2N + 1)))``: a rate every connected pinned graph of ``N``
        followers guarantees (a bound, valid under arbitrary switching among them).
    stiffness : float
        ``gamma_v lambda_max(H)``, the fastest observer mode.
    stiffness_exact : bool
        False: an upper bound (Gershgorin).
    stiffness_bound : float
        ``gamma_v`` times the Gershgorin bound ``max_i (2 deg_i + a_i0)``: an upper bound.
    dt_max_rk4 : float
        ``RK4_REAL_LIMIT / stiffness``: the largest RK4 step for the observer on this graph.
    """

    gamma_v: float
    n_followers: int
    n_unreachable: int
    lambda_min: float
    lambda_max: float
    lambda_method: str
    rate: float
    rate_exact: bool
    rate_switching_bound: float
    stiffness: float
    stiffness_exact: bool
    stiffness_bound: float
    dt_max_rk4: float


def observer_analysis(
    n_followers: int,
    pairs: tuple[ArrayLike, ArrayLike],
    leader_mask: ArrayLike,
    gamma_v: float,
    *,
    dense_limit: int | None = None,
    spectrum: ExtremeEigenvalues | None = None,
) -> ObserverReport:
    """The observer's slowest rate ``gamma_v lambda_min(H)`` and its RK4 step limit.

    Eigenvalues from :func:`leadfollow.consensus.graph.extreme_eigenvalues`: dense ``eigvalsh``
    up to ``dense_limit`` followers (default ``leadfollow.consensus.graph.DENSE_LIMIT``), sparse
    Lanczos / multigrid-preconditioned LOBPCG above (shift-invert Lanczos if LOBPCG stalls),
    Gershgorin if those fail (bounds). ``spectrum``: those of this graph's H, computed already
    (the gain analysis's, ``GainReport.spectrum``), taken instead of a second solve, and
    ``dense_limit`` is then not read. The caller vouches that it is this graph's H: only a
    Gershgorin bound that differs from this graph's is caught (then it is solved here), not
    another graph with the same bound.

    Examples
    --------
    >>> r = observer_analysis(2, ([0], [1]), [True, False], 2.0)  # H = [[2, -1], [-1, 1]]
    >>> round(r.rate, 6), round(r.stiffness, 6), r.lambda_method  # 2 (3 -+ sqrt 5) / 2
    (0.763932, 5.236068, 'dense')
    >>> round(r.dt_max_rk4, 4)
    0.5319
    """
    g = _positive("gamma_v", gamma_v)
    n, i, j, mask = _graph(n_followers, pairs, leader_mask)
    unreachable = int(n - np.count_nonzero(leader_reachable(adjacency((i, j), n), mask)))
    ev = spectrum
    if ev is None or ev.gershgorin != gershgorin_bound(n, i, j, mask):  # (another graph's)
        h = grounded_from_pairs(n, i, j, mask)
        ev = extreme_eigenvalues(h, singular=unreachable > 0, dense_limit=dense_limit)
    lo, _ = spectrum_bounds(n)
    stiff = g * ev.lambda_max
    return ObserverReport(
        gamma_v=g,
        n_followers=n,
        n_unreachable=unreachable,
        lambda_min=ev.lambda_min if unreachable == 0 else 0.0,
        lambda_max=ev.lambda_max,
        lambda_method=ev.method,
        rate=g * ev.lambda_min if unreachable == 0 else 0.0,
        rate_exact=(ev.exact and ev.lambda_min_exact) or unreachable > 0,
        rate_switching_bound=g * lo,
        stiffness=stiff,
        stiffness_exact=ev.exact,
        stiffness_bound=g * ev.gershgorin,
        dt_max_rk4=RK4_REAL_LIMIT / stiff if stiff > 0 else math.inf,
    )


@dataclass(frozen=True)
class RelayReport:
    """What the relay guarantees on one graph (module docstring, "Relay").

    Attributes
    ----------
    n_followers, n_direct, n_pinned : int
        Followers, those linked to the leader directly, and those with a path to it (pinned
        by the relay).
    max_hops : int
        Largest hop count of a pinned follower (0 when none is).
    relay_period : float
    max_delay : float
        ``(max_hops - 1) relay_period``: when the farthest follower is pinned after the first
        round, and its packet's age at a round (fixed graph; exact).
    arrival_bound : float
        ``max_hops * relay_period``, the issue's bound.
    lambda_min, lambda_max : float
        Of ``H_relay = L + diag(pinned)``. ``lambda_min`` is 1 exactly when every follower is
        pinned (``H_relay = L + I``, ``L 1 = 0``) and 0 otherwise (an unpinned group: singular),
        without a solve.
    lambda_method : str
        As :attr:`ObserverReport.lambda_method` (for ``lambda_max``).
    gain_margin : float
        GM of ``C(s)/s`` (:func:`leadfollow.consensus.gain.gain_margin`).
    k_star : float
        ``GM / lambda_max(H_relay)`` (0 when nobody is pinned).
    k_star_exact : bool
        False: ``lambda_max`` is the Gershgorin upper bound and ``k_star`` a lower bound.
    """

    n_followers: int
    n_direct: int
    n_pinned: int
    max_hops: int
    relay_period: float
    max_delay: float
    arrival_bound: float
    lambda_min: float
    lambda_max: float
    lambda_method: str
    gain_margin: float
    k_star: float
    k_star_exact: bool


def relay_analysis(
    controller: Controller | tuple[ArrayLike, ArrayLike],
    n_followers: int,
    pairs: tuple[ArrayLike, ArrayLike],
    leader_mask: ArrayLike,
    *,
    relay_period: float = 1.0,
    dense_limit: int | None = None,
) -> RelayReport:
    """``k*_relay = GM / lambda_max(L + diag(pinned))``, pinned = every follower with a path.

    Examples
    --------
    >>> r = relay_analysis(([1], [1, 2, 1]), 3, ([0, 1], [1, 2]), [True, False, False],
    ...                    relay_period=0.01)
    >>> r.n_pinned, r.max_hops, round(r.max_delay, 6)
    (3, 3, 0.02)
    >>> round(r.lambda_max, 6), round(r.k_star, 6)  # L + I of the path: eigenvalues 1, 2, 4
    (4.0, 0.5)
    """
    gm = gain_margin(controller).gm
    period = _positive("relay_period", relay_period)
    n, i, j, mask = _graph(n_followers, pairs, leader_mask)
    hops = leader_hops(n, (i, j), mask)
    pinned = hops > 0
    n_pin = int(np.count_nonzero(pinned))
    h = grounded_from_pairs(n, i, j, pinned)
    # Every follower pinned: H = L + I, and L is positive semi-definite with L 1 = 0, so
    # lambda_min(H) = 1 exactly; no solve (near 1 the spectrum of a large graph is clustered,
    # which no iterative solver resolves cheaply).
    ev = extreme_eigenvalues(h, singular=n_pin < n, dense_limit=dense_limit, smallest=False)
    max_hops = int(hops.max(initial=0)) if n_pin else 0
    return RelayReport(
        n_followers=n,
        n_direct=int(np.count_nonzero(mask)),
        n_pinned=n_pin,
        max_hops=max_hops,
        relay_period=period,
        max_delay=max(max_hops - 1, 0) * period,
        arrival_bound=max_hops * period,
        lambda_min=1.0 if n_pin == n else 0.0,
        lambda_max=ev.lambda_max,
        lambda_method=ev.method,
        gain_margin=gm,
        k_star=gm / ev.lambda_max if n_pin and ev.lambda_max > 0 else 0.0,
        k_star_exact=ev.exact,
    )


@dataclass(frozen=True)
class LagPrediction:
    """The direct mode's steady lag behind a leader at constant velocity (module docstring).

    Attributes
    ----------
    speed, k, dc_gain : float
        ``|u_0|``, the consensus gain and ``C(0)``.
    h_inv_one_max, h_inv_one_mean : float
        ``max`` and ``mean`` of ``H^-1 1``.
    farthest : int
        The follower (0-based) with the largest ``(H^-1 1)_i``.
    lag_max : float
        ``speed max(H^-1 1) / (k C(0))``: the slot farthest behind.
    lag_centroid : float
        ``speed mean(H^-1 1) / (k C(0))``: ``|mean(x_i - delta_i) - x_0|``.
    """

    speed: float
    k: float
    dc_gain: float
    h_inv_one_max: float
    h_inv_one_mean: float
    farthest: int
    lag_max: float
    lag_centroid: float


def direct_lag(
    controller: Controller | tuple[ArrayLike, ArrayLike],
    k: float,
    speed: float,
    n_followers: int,
    pairs: tuple[ArrayLike, ArrayLike],
    leader_mask: ArrayLike,
) -> LagPrediction:
    """Steady lag of the direct mode, ``speed (H^-1 1)_i / (k C(0))`` (exact, linear loop).

    ``H^-1 1`` by a sparse LU solve (``scipy.sparse.linalg.spsolve``). Every follower must
    have a path to the leader (else its lag grows without bound).

    Examples
    --------
    >>> c = Controller([1], [0.0025, 0.1, 1])  # the paper's 1 / (0.05 s + 1)^2
    >>> p = direct_lag(c, 0.5, 1.0, 3, ([0, 1], [1, 2]), [True, False, False])
    >>> round(p.h_inv_one_max, 9), p.farthest, round(p.lag_max, 9)  # H^-1 1 = (3, 5, 6)
    (6.0, 2, 12.0)
    """
    c = controller if isinstance(controller, Controller) else Controller(*controller)  # type: ignore[arg-type]
    kk = _positive("k", k)
    if isinstance(speed, bool) or not (isinstance(speed, int | float) and math.isfinite(speed)):
        raise ConsensusInputError("speed", speed, "a finite non-negative number")
    if speed < 0:
        raise ConsensusInputError("speed", speed, "a finite non-negative number")
    c0 = c.dc_gain
    if not c0 > 0:
        raise ConsensusInputError("controller", str(c), "C(0) > 0 (an SNI filter)")
    n, i, j, mask = _graph(n_followers, pairs, leader_mask)
    unreachable = int(n - np.count_nonzero(leader_reachable(adjacency((i, j), n), mask)))
    if unreachable:
        raise ConsensusInputError(
            "leader_mask",
            f"{unreachable} followers without a path to the leader",
            "a graph in which every follower has a path to the leader",
        )
    h = grounded_from_pairs(n, i, j, mask)
    x = np.atleast_1d(spsolve(sparse.csc_array(h), np.ones(n)))
    far = int(np.argmax(x))
    scale = float(speed) / (kk * c0) if math.isfinite(c0) else 0.0
    return LagPrediction(
        speed=float(speed),
        k=kk,
        dc_gain=c0,
        h_inv_one_max=float(x[far]),
        h_inv_one_mean=float(x.mean()),
        farthest=far,
        lag_max=scale * float(x[far]),
        lag_centroid=scale * float(x.mean()),
    )
