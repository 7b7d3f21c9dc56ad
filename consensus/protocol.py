"""The closed loop of the paper in one place: the follower law (eq. 11) and the leader law (eq. 12).

Followers move as ``dx_i/dt = u_i`` (eq. 3) with (eq. 11)

    u_i = u_a,i + u_b,i + u_c,i,

* ``u_a = -k C(s) e`` (eq. 4, with the project's negative sign), ``e_i = sum_j a_ij (x_i - x_j) +
  a_i0 (x_i - x_0)``, ``a_ij = 1`` iff ``|x_i - x_j| <= rho`` and ``a_i0 = 1`` iff
  ``|x_i - x_0| <= rho``. ``C(s)`` is realised as ``(A, B, C, D)`` and every follower carries one
  controller state per axis, ``z`` of shape ``(N, d, nc)``: ``dz/dt = A z + B e``,
  ``y = C z + D e`` (layout: ``leadfollow.consensus.laws``);
* ``u_b`` the inter-agent repulsion of eqs. (7) and (9), over the edges within ``rho``;
* ``u_c`` the obstacle repulsion of eqs. (8) and (10).

The leader moves as ``dx_0/dt = u_0`` with (eq. 12) ``u_0 = gamma (u_a,0 + u_c,0)``,
``u_a,0 = leader_gain (target - x_0)`` towards its current waypoint: no ``C(s)``, no ``u_b``
(it is never pushed back), obstacle repulsion like every agent. With
``ProtocolParams.leader_repulsion`` the *followers* are repelled by it (eq. 7 with ``j = 0``:
the leader is a robot too); without it (the paper-literal law) they may run through it. With
``ProtocolParams.walls`` the faces of the box repel the followers like obstacle surfaces
(eqs. 8, 10 with ``mu_c``, ``d_c``).

Formations
----------
With offsets ``delta_i`` (``ProtocolParams.offsets``, shape ``(N, d)``; zeros are the paper)
consensus acts on ``x_i - delta_i``:

    u_a,i = -k C(s) [sum_j a_ij ((x_i - delta_i) - (x_j - delta_j)) + a_i0 ((x_i - delta_i) - x_0)]

The graph (``a_ij``, ``a_i0``), the repulsion and the obstacles stay on the real positions
``x_i``, so a formation bends around obstacles. Why the analysis does not change: write
``e_i = x_i - delta_i - x_0`` (the formation error; ``delta`` is constant, so
``de_i/dt = u_i`` when the leader is still). The bracket is
``sum_j a_ij (e_i - e_j) + a_i0 e_i``, i.e. ``(H kron I_d) e`` with the *same* grounded
Laplacian ``H = L + D_0`` as without offsets (``x_0`` cancels in the differences and appears
once in the leader term exactly as before). Hence ``s E = -k C(s) (H kron I_d) E``: the same
modes ``s d(s) + k lambda_m n(s) = 0`` for every eigenvalue ``lambda_m`` of ``H``, the same
``k* = GM / lambda_max(H)``, the same switching certificate; only the equilibrium moves, from
``x_i = x_0`` to ``x_i = x_0 + delta_i``. (That the graph is the one of the real positions is
what it always was: ``H(t)`` switches with them.)

Leader information
------------------
``ProtocolParams.leader_info`` (``control.leader_info``) says what the followers know of the
leader; every mode keeps communication local (``rho``-disk neighbours only).

* ``"direct"`` (the paper): only the followers within ``rho`` hear ``x_0``. With the leader
  at constant velocity ``u_0`` and ``eps_i = x_i - delta_i - x_0``,
  ``d eps/dt = -k C(s) (H kron I) eps - 1 kron u_0``; in steady state ``C(s)`` passes its DC
  gain, so ``eps_ss = -(H^-1 1) kron u_0 / (k C(0))``: follower ``i`` trails by
  ``|u_0| (H^-1 1)_i / (k C(0))`` (exact for the linear loop on a fixed graph;
  ``leadfollow.consensus.leader_info.direct_lag``). ``max H^-1 1`` grows like
  ``N / n_pinned``: a large group cannot follow a fast leader.
* ``"observer"``: every follower carries ``v_hat_i`` (a state block after ``z``),
  ``dv_hat_i/dt = -gamma_v [sum_j a_ij (v_hat_i - v_hat_j) + a_i0 (v_hat_i - u_0)]`` (the
  leader sends its velocity with its position), and ``u_i = v_hat_i + u_a + u_b + u_c``. For
  constant ``u_0`` the error ``e = v_hat - 1 kron u_0`` obeys ``de/dt = -gamma_v (H(t) kron I)
  e`` (``L 1 = 0``), so ``V = |e|^2`` has ``dV/dt <= -2 gamma_v lambda_min(H(t)) V <= 0``: a
  common Lyapunov function under arbitrary switching, decreasing while the graph is pinned;
  on a fixed graph the rate is ``gamma_v lambda_min(H)`` (exact: the slowest eigenvector).
  The position loop is ``d eps/dt = e(t) - k C(s) (H kron I) eps``: the paper's loop (same
  ``H``, SNI test and ``k* = GM / lambda_max(H)``) driven by an exogenous, decaying input, so
  ``eps -> 0``: no steady lag. The observer is stiff at ``gamma_v lambda_max(H)``; explicit RK4
  needs ``dt gamma_v lambda_max <= 2.785`` (the dt check).
* ``"relay"``: at each communication step every follower keeps the freshest time-stamped
  packet ``(x_0, u_0, stamp)`` it hears, from the leader or from a ``rho``-neighbour's
  previous round, and is pinned to ``x0_hat_i = x_0 + u_0 (t - stamp)`` (a state block after
  ``z`` integrated as ``d x0_hat / dt = u_0``, reset at each round) with ``u_0`` as
  feed-forward. A follower ``h`` hops away holds a packet ``(h - 1)`` periods old (fixed graph):
  pinned within ``h x period``. Every follower with a path is pinned: ``H_relay = L +
  diag(pinned)``, and since the packets are copies of leader samples (never of follower
  states) the estimate error is an exogenous input: ``d eps/dt = (u_0(stamp) - u_0(t)) -
  k C(s) [(H_relay kron I) eps - (D_p kron I)(x0_hat - x_0)]``, zero for constant ``u_0``
  (no steady lag), and Theorem 1 applies with ``H_relay``: ``k*_relay = GM /
  lambda_max(H_relay)``, exact when ``lambda_max`` is (dense or Lanczos) and a lower bound
  with the Gershgorin fallback. By Weyl ``lambda_max(H) <= lambda_max(H_relay) <=
  lambda_max(H) + 1`` (a bound).

Delay and the leader information
--------------------------------
With ``ProtocolParams.delay = tau > 0`` (``closed_loop(..., delayed=DelayedInput(...))``)
follower ``i`` hears every neighbour's broadcast and the leader's ``tau`` late; the graph
``a_ij(t)``, ``a_i0(t)`` and the repulsion stay on the current positions.

* ``"observer"``: ``dv_i/dt = -gamma_v [sum_j a_ij (s_i - v_j(t - tau)) + a_i0 (s_i -
  u_0(t - tau))]``, ``s_i = v_i(t)`` ("neighbors") or ``v_i(t - tau)`` ("all"); the
  feed-forward ``u_i += v_i(t)`` is the follower's own current estimate (not communicated).
  For constant ``u_0``, "all": ``de/dt = -gamma_v (H kron I) e(t - tau)``, stable iff
  ``tau < pi / (2 gamma_v lambda_max(H))`` (Olfati-Saber & Murray 2004; exact on a fixed
  graph: the mode ``s + gamma_v lambda e^{-s tau}`` reaches the axis at ``s = j gamma_v
  lambda`` when ``gamma_v lambda tau = pi/2``). "neighbors": ``de/dt = -gamma_v [(D + P) e -
  A e(t - tau)]``: the undelayed matrix ``-(D + P)`` is Metzler and the delayed one ``A``
  nonnegative, a positive delay system, stable for every ``tau`` iff ``-(D + P) + A = -H`` is
  Hurwitz (Haddad & Chellaboina 2004), i.e. iff every follower has a path to the leader
  (delay-independent, exact). Without a path, ``H`` is singular: the unreachable estimates
  stay bounded and never reach ``u_0``. The position loop's ``tau*`` is unchanged: the
  observer's error is a decaying exogenous input, as without delay.
* ``"relay"``: packets are delayed per hop (``leader_info.relay_round_delayed``): a round at
  ``t`` takes the freshest of the own packet, the leader's broadcast of the last round at or
  before ``t - tau`` and the neighbours' packets as held then, age-compensated to ``t``
  (exact for constant ``u_0``, whatever ``tau``). The pin term is ``x_i(t) - delta_i -
  x0_hat_i(t)`` ("neighbors") or ``x_i(t - tau) - delta_i - x0_hat_i(t - tau)`` with the
  pins of ``t - tau`` ("all"); the feed-forward is the held ``u_0``. The estimate error is
  still exogenous, so the position loop is the delayed paper loop on ``H_relay``: its delay
  figures (``leadfollow.sim.delay_check``) are computed on ``H_relay = L + D_pinned``.

Full derivations, and the analysis functions, are in ``leadfollow.consensus.leader_info``.

Functions (pure, over ``(n_agents, dim)`` arrays, 2-D and 3-D alike; results are frozen
dataclasses of arrays):

* :func:`consensus_input` — eq. (4): ``u_a``, the controller-state derivative and ``e``;
* :func:`follower_law` — eq. (11): the follower velocity and the controller-state derivative;
* :func:`leader_law` — eq. (12): the leader velocity;
* :func:`closed_loop` — both at once, with the graph of the current positions searched here
  (KD-tree, cell list or a Verlet list): what ``leadfollow.sim.dynamics.rhs`` integrates.

Backends: ``backend="numpy"`` runs the vectorised laws of ``leadfollow.consensus.laws``,
``"numba"`` the fused compiled kernel ``leadfollow.consensus.kernels.closed_loop_into`` (one pass
over the edges, a few over the agents), ``"auto"`` the compiled one from
``leadfollow.consensus.numerics.COMPILED_MIN_AGENTS`` agents on when numba is installed
(:func:`leadfollow.consensus.backend.kernels_for`). Both compute the same terms with the same
formulas (clamps, cut-off tests); their sums are accumulated in different orders, so they agree
to rounding (~1e-15 relative), and each is deterministic (bitwise equal for equal inputs). With
more than ``leadfollow.consensus.numerics.TREE_OBSTACLES`` obstacles the obstacle term stays on
the NumPy KD-tree path on both backends.

Cost of :func:`closed_loop`
---------------------------
NumPy cost per call: one KD-tree build and ``query_pairs(rho)`` (O(N log N); about 4 of the
5 ms at N = 10^4), then O(N + E + N M) array work for ``E`` edges and ``M`` obstacles; no
Python loop over agents. With a fresh Verlet list the tree is skipped. Compiled cost per
call at N = 10^4 with a fresh Verlet list: about 0.5 ms of CPU, allocating only the output
and one ``(d, N)`` scratch array; without a fresh list a cell list (about 1.2 ms) replaces
the tree. Non-finite positions give a NaN derivative on the compiled backend, where the
NumPy backend raises the KD-tree's ``ValueError``.

Examples
--------
>>> import numpy as np
>>> from leadfollow.consensus.controller import Controller
>>> p = ProtocolParams.from_controller(Controller([1.0], [1.0, 1.0]), k=1.0, rho=6.0, d_b=2.0,
...                                    d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
>>> x = np.array([[3.0, 0.0], [0.0, 3.0]])
>>> rate = closed_loop(x, np.zeros(2), np.zeros((2, 2, 1)), np.array([10.0, 0.0]), p)
>>> rate.leader_velocity.tolist()  # 0.2 * 1.0 * (10 - 0)
[2.0, 0.0]
>>> rate.controller_rate[:, :, 0].tolist()  # dz/dt = -z + e, e_i = (x_i - x_j) + (x_i - x0)
[[6.0, -3.0], [-3.0, 6.0]]
>>> leader_law(np.zeros(2), np.array([10.0, 0.0]), p).tolist()
[2.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np
from leadfollow.consensus.backend import check_backend, kernels_for
from leadfollow.consensus.cbf import cbf_filter
from leadfollow.consensus.checks import check_pairs, check_positions, check_vector
from leadfollow.consensus.controller import Controller  # noqa: F401 (the examples use it)
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.laws import (
    controller_derivative,
    controller_output,
    delayed_consensus_error,
    leader_repulsion,
    obstacle_repulsion_sum,
    pair_repulsion_sum,
    pair_sum,
    wall_repulsion,
)
from leadfollow.consensus.leader_info import observer_rate
from leadfollow.consensus.neighbors import CandidatePairs
from leadfollow.consensus.numerics import TREE_OBSTACLES, Backend, build_tree
from leadfollow.consensus.params import ProtocolParams
from leadfollow.consensus.unicycle import unicycle_rate
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = [
    "ClosedLoopRate",
    "ConsensusInput",
    "DelayedInput",
    "FilterHold",
    "FollowerRate",
    "ProtocolParams",
    "RelayInput",
    "closed_loop",
    "consensus_input",
    "follower_law",
    "leader_law",
]

Array = NDArray[np.float64]
Index = NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class ConsensusInput:
    """Eq. (4) for every follower: ``u_a = -k y``, ``y = C z + D e``.

    Attributes
    ----------
    u_a : ndarray, shape (N, d)
    controller_rate : ndarray, shape (N, d, nc)
        ``dz/dt = A z + B e``.
    error : ndarray, shape (N, d)
        The consensus error ``e`` that ``C(s)`` filters.
    """

    u_a: Array
    controller_rate: Array
    error: Array


@dataclass(frozen=True, eq=False)
class FollowerRate:
    """Eq. (11) for every follower: the velocity ``u = u_a + u_b + u_c`` and ``dz/dt``.

    Attributes
    ----------
    velocity : ndarray, shape (N, d)
    controller_rate : ndarray, shape (N, d, nc)
    """

    velocity: Array
    controller_rate: Array


@dataclass(frozen=True, eq=False)
class ClosedLoopRate:
    """Time derivative of the whole closed loop: leader (eq. 12) and followers (eq. 11).

    Attributes
    ----------
    leader_velocity : ndarray, shape (d,)
    velocity : ndarray, shape (N, d)
        Follower velocities.
    controller_rate : ndarray, shape (N, d, nc)
        Derivative of the followers' controller states.
    leader_state_rate : ndarray, shape (N, d), optional
        Derivative of the leader-information state (``leader_info`` "observer": ``dv_hat/dt``;
        "relay": ``d x0_hat / dt``, the relayed ``u_0``); None in the direct mode.
    heading_rate : ndarray, shape (N,), optional
        ``dtheta/dt`` of unicycle followers (``ProtocolParams.model = "unicycle"``; their
        ``velocity`` is then that of the look-ahead points); None for points.

    Built by :func:`closed_loop`; pass one as ``out=`` to have the arrays filled in place (the
    compiled backend writes straight into them when ``velocity.T`` and ``controller_rate.T``
    are C-contiguous, as the blocks of ``leadfollow.sim.dynamics.State`` are).
    """

    leader_velocity: Array
    velocity: Array
    controller_rate: Array
    leader_state_rate: Array | None = None
    heading_rate: Array | None = None


@dataclass(frozen=True, eq=False)
class RelayInput:
    """The relay's packets between two rounds, as the follower law reads them.

    Attributes
    ----------
    u0 : ndarray, shape (N, d)
        The relayed leader velocity (the feed-forward; zeros where not pinned).
    pinned : ndarray of bool, shape (N,)
        Followers holding a packet: the diagonal of ``H_relay = L + diag(pinned)``.

    The age-compensated estimate ``x0_hat`` is the leader-information state block (module
    docstring, "Leader information").
    """

    u0: Array
    pinned: NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class FilterHold:
    """The CBF filter's output held over an integration step (``cbf_update = "step"``).

    Attributes
    ----------
    velocity_t : ndarray, shape (d, N)
        The held filtered velocities, axis-major (C-contiguous): written by the step's first
        rate, read by the others. Before the unicycle map: a unicycle's look-ahead point gets
        the held velocity, its map is taken at each stage's heading.
    first : bool
        This rate is at the step's start: the filter runs and its output is stored; otherwise
        the stored output is used and the filter does not run.

    Examples
    --------
    >>> h = FilterHold.new(3, 2)
    >>> h.velocity_t.shape, h.first, h.at(False).first
    ((2, 3), True, False)
    """

    velocity_t: Array
    first: bool = True

    @classmethod
    def new(cls, n: int, d: int) -> FilterHold:
        """A zeroed hold for ``n`` followers in ``d`` dimensions, at a step's start."""
        return cls(np.zeros((d, n)))

    def at(self, first: bool) -> FilterHold:
        """The same buffer, at a step's start (``first``) or at a later stage."""
        return FilterHold(self.velocity_t, bool(first))


@dataclass(frozen=True, eq=False)
class DelayedInput:
    """What a delayed closed loop reads from ``t - tau`` (``params.delay > 0``).

    Attributes
    ----------
    x0 : ndarray, shape (d,)
        The leader's position.
    x : ndarray, shape (N, d)
        The followers' positions.
    leader_state : ndarray, shape (N, d), optional
        Outside the direct mode: the leader-information block (the observer's ``v_hat``, the
        relay's ``x0_hat``).
    leader_velocity : ndarray, shape (d,), optional
        The observer's: the leader's velocity (what the linked followers heard).
    pinned : ndarray of bool, shape (N,), optional
        The relay's "all" model: the followers pinned then.

    A plain ``(x0, x)`` pair is accepted where the direct mode needs nothing more.
    """

    x0: Array
    x: Array
    leader_state: Array | None = None
    leader_velocity: Array | None = None
    pinned: NDArray[np.bool_] | None = None


# -- shared pieces: _arrays validates, the others trust their (validated) arguments ------------


def _arrays(
    x: ArrayLike, x0: ArrayLike, z: ArrayLike, p: ProtocolParams
) -> tuple[Array, Array, Array]:
    """``(x0 (d,), xt (d, N), zt (nc, d, N))`` checked against each other and ``p``."""
    xa = check_positions(x)
    n, d = xa.shape
    xl = check_vector(x0, d, "x0")
    za = np.asarray(z, dtype=np.float64)
    if za.shape != (n, d, p.nc):
        raise ConsensusInputError("z", za.shape, f"shape ({n}, {d}, {p.nc})")
    if p.dim is not None and p.dim != d:
        raise ConsensusInputError("centers", p.centers.shape, f"{d}-D obstacles for {d}-D agents")
    if p.offsets is not None:
        p.offsets_t(n, d)  # shape check
    if p.walls is not None and p.walls.shape[1] != d:
        raise ConsensusInputError("walls", p.walls.shape, f"a (2, {d}) box for {d}-D agents")
    return xl, np.ascontiguousarray(xa.T), np.ascontiguousarray(za.T)


def _edge_vectors(xt: Array, i: Index, j: Index, rho2: float, masked: bool) -> tuple[Array, Array]:
    """``x_i - x_j`` (axis-major ``(d, m)``) and ``|x_i - x_j|^2``; with ``masked`` the edges
    beyond ``rho`` get a zero difference (``a_ij = 0``: no consensus term, no repulsion)."""
    d = xt.shape[0]
    diff = np.empty((d, len(i)))
    tmp = np.empty(len(i))
    for a in range(d):
        np.take(xt[a], i, out=diff[a])
        np.take(xt[a], j, out=tmp)
        diff[a] -= tmp
    dist2 = np.einsum("am,am->m", diff, diff)
    if masked:
        diff *= dist2 <= rho2
    return diff, dist2


def _consensus_numpy(
    xt: Array,
    x0: Array,
    zt: Array,
    i: Index,
    j: Index,
    diff: Array,
    p: ProtocolParams,
    dist2: Array | None = None,
    pins: tuple[Array, NDArray[np.bool_]] | None = None,
    delayed: DelayedInput | None = None,
) -> tuple[Array, Array, Array]:
    """Eq. (4) from the edge differences: ``(u_a, dz/dt, e)`` as ``(N, d)``/``(N, d, nc)``.

    ``diff`` is masked (zero beyond ``rho``) or every edge is within ``rho``; with a formation,
    ``dist2`` (the real squared edge lengths) masks the offset differences the same way.
    ``pins = (x0_hat axis-major (d, N), pinned (N,))``: the relay's leader term, each pinned
    follower on its own estimate (else ``a_i0`` and ``x_0``).
    ``delayed``: the error of the delayed links instead
    (:func:`~leadfollow.consensus.laws.delayed_consensus_error`; with ``pins`` the relay's
    pin on ``x0_hat(t)`` ("neighbors") or ``x0_hat(t - tau)`` with the pins then ("all"))."""
    n = xt.shape[1]
    z = zt.T
    e = pair_sum(i, j, diff.T, n)  # sum_j a_ij (x_i - x_j), an (N, d) view
    if pins is None:
        lead = xt - x0[:, None]
        pinned = np.einsum("an,an->n", lead, lead) <= p.rho * p.rho  # a_i0 on the real x
    else:
        lead = xt - pins[0]
        pinned = pins[1]
    if p.offsets is not None:  # consensus on x_i - delta_i: subtract H(t) delta
        ot = p.offsets_t(n, xt.shape[0])
        od = np.empty_like(diff)
        for a in range(xt.shape[0]):
            np.subtract(ot[a].take(i), ot[a].take(j), out=od[a])
        if dist2 is not None:
            od *= dist2 <= p.rho * p.rho
        e -= pair_sum(i, j, od.T, n)
        lead -= ot
    lead *= pinned
    e.T[...] += lead  # + a_i0 (x_i - delta_i - x0)
    if delayed is not None:  # the delayed links: the same graph, positions from t - tau
        anchor = pin = None
        if pins is not None:
            every = p.delay_model == "all"
            anchor = delayed.leader_state if every else pins[0].T
            pin = delayed.pinned if every else pins[1]
        e = delayed_consensus_error(
            xt.T, x0, delayed.x, delayed.x0, (i, j), p.rho, p.delay_model, p.offsets,
            anchor=anchor, pinned=pin,
        )  # fmt: skip
    ua = controller_output(z, e, p.C, p.D)
    ua *= -p.k
    return ua, controller_derivative(z, e, p.A, p.B), e


def _obstacles(p: ProtocolParams) -> tuple[Array, Array, float, float, str]:
    return (p.centers, p.radii, p.mu_c, p.d_c, p.measure)


def _follower_numpy(
    xt: Array,
    x0: Array,
    zt: Array,
    i: Index,
    j: Index,
    masked: bool,
    p: ProtocolParams,
    tree: cKDTree | None,
    uc: Array | None = None,
    info: _Info | None = None,
    delayed: DelayedInput | None = None,
) -> tuple[Array, Array]:
    """Eq. (11) on the NumPy backend: ``(u, dz/dt)``. ``uc`` is the obstacle term when the
    caller computed it (for the leader too, in one pass); ``tree`` (on the positions) is reused
    for many obstacles. ``info``: the leader information (observer, relay), whose rate is
    written into ``info.rate`` (the leader's velocity ``info.u0`` must be there already)."""
    diff, dist2 = _edge_vectors(xt, i, j, p.rho * p.rho, masked)
    pins = None
    if info is not None and info.relay is not None:
        pins = (np.ascontiguousarray(info.state.T), info.relay.pinned)
    u, dz, _ = _consensus_numpy(
        xt, x0, zt, i, j, diff, p, dist2 if masked else None, pins, delayed=delayed
    )
    if p.follower_apf:  # the potential fields (off under the CBF filter alone)
        _apf_numpy(xt, x0, i, j, diff, dist2, p, tree, uc, u)
    if info is not None and info.relay is not None:  # the relayed u_0 and d x0_hat/dt
        u += info.relay.u0
        info.rate[...] = info.relay.u0
    elif info is not None and delayed is not None:  # the observer over delayed links
        u += info.state
        late_v, late_u0 = np.asarray(delayed.leader_state), np.asarray(delayed.leader_velocity)
        e = delayed_consensus_error(
            xt.T, x0, late_v, late_u0, (i, j), p.rho, p.delay_model, values=info.state
        )
        e *= p.observer_gain
        info.rate[...] = np.subtract(0.0, e, out=e)
    elif info is not None:  # the observer: the feed-forward v_hat and dv_hat/dt
        u += info.state
        keep = dist2 <= p.rho * p.rho
        lead = xt - x0[:, None]
        a_i0 = np.einsum("an,an->n", lead, lead) <= p.rho * p.rho
        info.rate[...] = observer_rate(
            info.state, info.u0, (i[keep], j[keep]), a_i0, p.observer_gain
        )
    return u, dz


def _apf_numpy(
    xt: Array,
    x0: Array,
    i: Index,
    j: Index,
    diff: Array,
    dist2: Array,
    p: ProtocolParams,
    tree: cKDTree | None,
    uc: Array | None,
    u: Array,
) -> None:
    """``u += u_b + u_c``: the pair, leader and wall repulsion and the obstacles' (eqs. 7-10)."""
    n = xt.shape[1]
    u += pair_repulsion_sum(i, j, diff.T, dist2, p.mu_b, p.d_b, n)  # eqs. (7), (9)
    if p.leader_repulsion:  # eq. (7) over j = 0
        u += leader_repulsion(xt.T, x0, p.mu_b, p.d_b, p.rho)
    if p.walls is not None:  # the box faces, eqs. (8), (10)
        u += wall_repulsion(xt.T, p.walls[0], p.walls[1], p.mu_c, p.d_c)
    m = len(p.centers)
    if uc is not None:
        u += uc
    elif m and m <= TREE_OBSTACLES:  # eqs. (8), (10)
        u += obstacle_repulsion_sum(xt.T, *_obstacles(p), method="dense")
    elif m:
        u += obstacle_repulsion_sum(xt.T, *_obstacles(p), method="tree", tree=tree)


def _filter_numpy(
    xt: Array, x0: Array, u: Array, i: Index, j: Index, u0: Array, p: ProtocolParams,
    stats: Array | None,
) -> Array:  # fmt: skip
    """The CBF filter on the followers' velocities ``u`` (N, d) (``leadfollow.consensus.cbf``):
    the leader with its velocity ``u0``, the obstacles, the walls; ``stats`` as the compiled
    loop's ``cbf_stats`` (relaxed count added, largest violation maxed)."""
    centers = p.centers if len(p.centers) else None
    r = cbf_filter(
        xt.T, u, i, j, p.cbf_params(), leader_position=x0, leader_velocity=u0,
        obstacle_centers=centers, obstacle_radii=p.radii if centers is not None else None,
        walls=None if p.walls is None else (p.walls[0], p.walls[1]),
    )  # fmt: skip
    if stats is not None:
        stats[0] += float(r.infeasible.sum())
        stats[1] = max(stats[1], float(r.violation.max(initial=0.0)))
    return r.u


def _unicycle_numpy(u: Array, p: ProtocolParams, body: _Body) -> Array:
    """The look-ahead map on the followers' velocities ``u`` (N, 2): ``s u`` returned,
    ``s omega`` into ``body.rate``, the saturated count added to ``body.stats``
    (``leadfollow.consensus.unicycle.unicycle_rate``)."""
    if not (np.isfinite(u).all() and np.isfinite(body.heading).all()):
        body.rate.fill(np.nan)  # a blown-up stage: the integrator's finite check reports it
        return np.full_like(u, np.nan)
    r = unicycle_rate(body.heading, u, p.lookahead, p.max_forward_speed, p.max_turn_rate)
    body.rate[...] = r.turn_rate
    body.stats[0] += float(np.count_nonzero(r.saturated))
    return u * r.scale[:, None]  # scale is exactly 1.0 where nothing saturates


@dataclass(frozen=True, eq=False)
class _Info:
    """The leader information of one call: ``state`` (N, d) (``v_hat`` or ``x0_hat``), the
    leader's velocity ``u0``, the relay's packets, and ``rate`` (N, d) to fill."""

    state: Array
    u0: Array
    relay: RelayInput | None
    rate: Array


def _leader_numpy(
    x0: Array, target: Array, p: ProtocolParams, out: Array, uc0: Array | None = None
) -> Array:
    """Eq. (12) on the NumPy backend, into ``out``; ``uc0`` as ``uc`` of :func:`_follower_numpy`."""
    u0 = target - x0
    u0 *= p.leader_gain  # u_a,0
    if uc0 is not None:
        u0 += uc0
    elif len(p.centers):  # + u_c,0
        u0 += obstacle_repulsion_sum(x0[None, :], *_obstacles(p), method="dense")[0]
    return np.multiply(u0, p.gamma, out=out)


def _numba_into(
    kern: ModuleType,
    x0: Array,
    xt: Array,
    zt: Array,
    i: Index,
    j: Index,
    target: Array,
    p: ProtocolParams,
    out: tuple[Array, Array, Array],
    info: _Info | None = None,
    delayed: tuple[Array, ...] | None = None,
    safety_stats: Array | None = None,
    body: _Body | None = None,
    hold: FilterHold | None = None,
) -> None:
    """The fused compiled closed loop into ``out = (dx0, dxt, dzt)`` (C-contiguous blocks);
    ``info.rate`` gets the leader-information rate (``info.u0`` is not read: the kernel
    computes the leader's velocity itself); ``delayed = (x0d (d,), xdt (d, N))`` with
    ``p.delay > 0``; ``safety_stats`` the CBF filter's figures (``rate_constants``)."""
    dense = len(p.centers) <= TREE_OBSTACLES or p.filtered  # the filter reads every obstacle
    uc0 = None
    if not dense:  # many obstacles: KD-tree per centre on the NumPy path, added below
        uc0 = obstacle_repulsion_sum(x0[None, :], *_obstacles(p), method="dense")[0]
    consts = kern.rate_constants(
        p, len(x0), dense_obstacles=dense, leader_force=uc0, delayed=delayed,
        safety_stats=safety_stats, saturation_stats=None if body is None else body.stats,
        filter_hold=None if hold is None else hold.velocity_t,
    )  # fmt: skip
    dx0, dxt, dzt = out
    offsets = None if p.offsets is None or not xt.shape[1] else p.offsets_t(*xt.shape[::-1])
    lstate = relay = None
    rate_t = None
    if info is not None:
        rate_t = np.empty((1, *xt.shape))
        lstate = (np.ascontiguousarray(info.state.T)[None], rate_t)
        if info.relay is not None:
            pin = info.relay.pinned.astype(np.float64)
            relay = (np.ascontiguousarray(info.relay.u0.T), pin)
    heading = None if body is None else (body.heading, body.rate)
    kern.closed_loop_into(
        xt, x0, zt, i, j, target, consts, (dxt, dzt, dx0), offsets=offsets,
        leader_state=lstate, relay=relay, heading=heading,
        first_stage=True if hold is None else hold.first,
    )  # fmt: skip
    if info is not None and rate_t is not None:
        info.rate[...] = rate_t[0].T
    if not dense:
        dxt += obstacle_repulsion_sum(xt.T, *_obstacles(p), method="tree").T


def _blocks(d: int, n: int, nc: int) -> tuple[Array, Array, Array]:
    """Fresh C-contiguous ``(d,)``, ``(d, N)``, ``(nc, d, N)`` output blocks."""
    return np.empty(d), np.empty((d, n)), np.empty((nc, d, n))


# -- the protocol ---------------------------------------------------------------------------


def consensus_input(
    x: ArrayLike,
    x0: ArrayLike,
    z: ArrayLike,
    pairs: tuple[ArrayLike, ArrayLike],
    params: ProtocolParams,
) -> ConsensusInput:
    """Eq. (4): ``u_a = -k C(s) e`` through the controller state, for every follower.

    Parameters
    ----------
    x : array_like, shape (N, d)
        Follower positions.
    x0 : array_like, shape (d,)
        Leader position.
    z : array_like, shape (N, d, nc)
        Controller states.
    pairs : (i, j) index arrays
        Candidate follower-follower edges; those longer than ``rho`` are ignored (``a_ij = 0``),
        so a Verlet list or the exact radius graph give the same result.
    params : ProtocolParams

    Returns
    -------
    ConsensusInput

    Examples
    --------
    >>> p = ProtocolParams.from_controller(Controller([2.0], [1.0]), k=0.5, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)  # static C(s) = 2
    >>> r = consensus_input([[1.0, 0.0], [9.0, 0.0]], [0.0, 0.0], np.zeros((2, 2, 0)),
    ...                     ([0], [1]), p)
    >>> r.error.tolist(), (r.u_a + 0.0).tolist()  # 8 apart: no edge; one follower sees x0
    ([[1.0, 0.0], [0.0, 0.0]], [[-1.0, 0.0], [0.0, 0.0]])
    """
    _refuse_delay(params)
    xl, xt, zt = _arrays(x, x0, z, params)
    i, j = check_pairs(pairs, xt.shape[1])
    diff, dist2 = _edge_vectors(xt, i, j, params.rho * params.rho, True)
    ua, dz, e = _consensus_numpy(xt, xl, zt, i, j, diff, params, dist2)
    return ConsensusInput(u_a=ua, controller_rate=dz, error=e)


def follower_law(
    x: ArrayLike,
    x0: ArrayLike,
    z: ArrayLike,
    pairs: tuple[ArrayLike, ArrayLike],
    params: ProtocolParams,
    *,
    backend: Backend = "auto",
) -> FollowerRate:
    """Eq. (11): the follower velocity ``u = u_a + u_b + u_c`` and the controller-state rate.

    Parameters
    ----------
    x, x0, z, pairs, params
        As :func:`consensus_input`; ``u_b`` (eqs. 7, 9) acts along the same edges within
        ``rho`` when they are also within ``d_b``, ``u_c`` (eqs. 8, 10) from every obstacle
        within ``d_c``.
    backend : {"auto", "numpy", "numba"}
        See the module docstring.

    Returns
    -------
    FollowerRate

    Examples
    --------
    >>> p = ProtocolParams.from_controller(Controller([1.0], [1.0]), k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=1.0, mu_c=1.0, gamma=0.2, leader_gain=1.0)
    >>> x = np.array([[0.0, 1.0], [0.0, -1.0]])
    >>> r = follower_law(x, [0.0, 0.0], np.zeros((2, 2, 0)), ([0], [1]), p)
    >>> r.velocity[:, 1].tolist()  # -k e = -(2 + 1), -(-2 - 1); u_b = (1/2 - 1/2) / 2 = 0
    [-3.0, 3.0]
    """
    backend = check_backend(backend)
    _refuse_delay(params)
    _refuse_filter(params)
    xl, xt, zt = _arrays(x, x0, z, params)
    n = xt.shape[1]
    i, j = check_pairs(pairs, n)
    kern = kernels_for(n, backend)
    if kern is None:
        u, dz = _follower_numpy(xt, xl, zt, i, j, True, params, None)
        return FollowerRate(velocity=u, controller_rate=dz)
    dx0, dxt, dzt = _blocks(xt.shape[0], n, params.nc)
    _numba_into(kern, xl, xt, zt, i, j, xl, params, (dx0, dxt, dzt))
    return FollowerRate(velocity=dxt.T, controller_rate=dzt.T)


def leader_law(
    x0: ArrayLike, target: ArrayLike, params: ProtocolParams, *, backend: Backend = "auto"
) -> Array:
    """Eq. (12): the leader velocity ``u_0 = gamma (leader_gain (target - x_0) + u_c,0)``.

    The leader tracks its current waypoint with a static proportional law (``C(s)`` filters the
    followers only); it is virtual (no body), so it has no ``u_b`` and repels no follower, and
    it avoids obstacles like every agent (eqs. 8, 10).

    Parameters
    ----------
    x0, target : array_like, shape (d,)
        Leader position and its current waypoint.
    params : ProtocolParams
    backend : {"auto", "numpy", "numba"}
        ``auto`` is NumPy (one agent).

    Returns
    -------
    ndarray, shape (d,)

    Examples
    --------
    >>> p = ProtocolParams.from_controller(Controller([1.0], [1.0, 1.0]), k=1.0, rho=6.0,
    ...     d_b=2.0, d_c=2.0, mu_b=80.0, mu_c=1.0, gamma=0.5, leader_gain=1.0,
    ...     centers=[[0.0, -3.0]], radii=[2.0])
    >>> leader_law([0.0, 0.0], [4.0, 0.0], p).tolist()  # clearance 1: u_c,0 = (1 - 1/2) along +y
    [2.0, 0.25]
    """
    backend = check_backend(backend)
    xl = np.asarray(x0, dtype=np.float64)
    if xl.ndim != 1 or xl.shape[0] not in (2, 3):
        raise ConsensusInputError("x0", xl.shape, "shape (2,) or (3,)")
    d = xl.shape[0]
    tg = check_vector(target, d, "target")
    if params.dim is not None and params.dim != d:
        raise ConsensusInputError("centers", params.centers.shape, f"{d}-D obstacles for {d}-D")
    kern = kernels_for(1, backend)
    if kern is None:
        return _leader_numpy(xl, tg, params, np.empty(d))
    dx0, dxt, dzt = _blocks(d, 0, params.nc)
    empty = np.empty(0, dtype=np.intp)
    late: tuple[Array, ...] | None = None  # no followers: nothing is delayed
    if params.delay:
        late = (xl, dxt) if params.leader_info == "direct" else (xl, dxt, dxt, xl, np.zeros(0))
    _numba_into(kern, xl, dxt, dzt, empty, empty, tg, params, (dx0, dxt, dzt), delayed=late)
    return dx0


def closed_loop(
    x: ArrayLike,
    x0: ArrayLike,
    z: ArrayLike,
    target: ArrayLike,
    params: ProtocolParams,
    *,
    neighbors: CandidatePairs | None = None,
    backend: Backend = "auto",
    out: ClosedLoopRate | None = None,
    leader_state: ArrayLike | None = None,
    relay: RelayInput | None = None,
    delayed: DelayedInput | tuple[ArrayLike, ArrayLike] | None = None,
    safety_stats: Array | None = None,
    heading: ArrayLike | None = None,
    saturation_stats: Array | None = None,
    filter_hold: FilterHold | None = None,
) -> ClosedLoopRate:
    """The whole closed loop: leader (eq. 12) and followers (eq. 11) on the current graph.

    Parameters
    ----------
    x : array_like, shape (N, d)
        Follower positions (fastest when ``x.T`` is C-contiguous).
    x0 : array_like, shape (d,)
        Leader position.
    z : array_like, shape (N, d, nc)
        Controller states (fastest when ``z.T`` is C-contiguous).
    target : array_like, shape (d,)
        The leader's current waypoint.
    params : ProtocolParams
    neighbors : CandidatePairs, optional
        A Verlet list (``leadfollow.consensus.neighbors.refresh_candidates``) of reach at least
        ``rho``. When it is still exact for ``x`` the edges are its candidates filtered by
        distance (no tree); otherwise, or without it, the graph is searched afresh (KD-tree, or
        cell list on the compiled backend). The edge set is the same either way: the graph is
        always the one of the current positions.
    backend : {"auto", "numpy", "numba"}
        See the module docstring.
    out : ClosedLoopRate, optional
        Arrays to fill (shapes ``(d,)``, ``(N, d)``, ``(N, d, nc)``, and ``(N, d)`` for
        ``leader_state_rate`` outside the direct mode); returned.
    leader_state : array_like, shape (N, d), optional
        Required outside ``params.leader_info = "direct"``: the observer's ``v_hat`` or the
        relay's ``x0_hat`` (module docstring, "Leader information").
    relay : RelayInput, optional
        Required with ``leader_info = "relay"``: the packets held between rounds.
    delayed : optional
        A ``DelayedInput``, or ``(x0_delayed, x_delayed)``: the leader ``(d,)`` and the
        followers ``(N, d)`` at ``t - params.delay``: required
        when ``params.delay > 0`` (the consensus error of the delayed links,
        :func:`~leadfollow.consensus.laws.delayed_consensus_error`; the graph and the
        repulsion stay on the current positions), refused otherwise. Outside the direct mode
        a ``DelayedInput`` with the leader information of ``t - tau`` too (module
        docstring, "Delay and the leader information").
    safety_stats : ndarray, shape (2,), optional
        With ``params.safety`` other than ``"apf"``: the CBF filter adds the number of
        followers whose QP was relaxed (constraints in conflict) to ``safety_stats[0]`` and
        raises ``safety_stats[1]`` to the largest violation (a step's figures, summed over its
        stages by the caller). The filtered velocity is the last term: it acts on ``u_a``
        plus whatever the mode adds (the feed-forward, the potential fields of ``"apf+cbf"``).
    heading, saturation_stats : ndarray, shapes (N,) and (1,), optional
        The headings, required with ``params.model = "unicycle"`` (2-D; ``x`` are the look-ahead
        points, and ``velocity = s u``, ``heading_rate = s omega`` the last step: module
        ``leadfollow.consensus.unicycle``); the saturated count (``s < 1``) is added to the other.
    filter_hold : FilterHold, optional
        The filter held over a step (``params.cbf_update = "step"``; ``None``: it runs).

    Returns
    -------
    ClosedLoopRate

    Examples
    --------
    >>> p = ProtocolParams.from_controller(Controller([1.0], [1.0]), k=1.0, rho=6.0, d_b=2.0,
    ...     d_c=2.0, mu_b=1.0, mu_c=1.0, gamma=0.5, leader_gain=1.0)
    >>> r = closed_loop([[1.0, 0.0, 0.0]], [0.0, 0.0, 0.0], np.zeros((1, 3, 0)),
    ...                 [0.0, 0.0, 2.0], p)  # 3-D, one follower one unit from the leader
    >>> (r.velocity + 0.0).tolist(), r.leader_velocity.tolist()
    ([[-1.0, 0.0, 0.0]], [0.0, 0.0, 1.0])
    """
    backend = check_backend(backend)
    xl, xt, zt = _arrays(x, x0, z, params)
    d, n = xt.shape
    tg = check_vector(target, d, "target")
    result, blocks = _out_blocks(out, d, n, params.nc)
    info = _leader_info(params, leader_state, relay, result, n, d)
    if info is not None and result.leader_state_rate is None:
        result = ClosedLoopRate(*blocks[:1], result.velocity, result.controller_rate, info.rate)
    exact = neighbors is not None and neighbors.exact_for(xt.T, params.rho)
    kern = kernels_for(n, backend)
    late = _delayed_inputs(delayed, params, n, d)
    hold = _filter_inputs(safety_stats, filter_hold, params, n, d)
    body, result = _body(params, heading, result, n, d, saturation_stats)
    args = (xl, xt, zt, tg, params, neighbors if exact else None, blocks, info, late)
    if kern is not None:
        _closed_loop_numba(kern, *args, safety_stats, body, hold)
    else:
        _closed_loop_numpy(*args, safety_stats, body, hold)
    return result


def _filter_inputs(
    stats: Array | None, hold: FilterHold | None, p: ProtocolParams, n: int, d: int
) -> FilterHold | None:
    """The checked filter inputs of a call: ``safety_stats`` of shape ``(2,)``, and the hold
    (returned): a ``FilterHold`` of shape ``(d, N)``, with the filter on."""
    if stats is not None and np.shape(stats) != (2,):
        raise ConsensusInputError("safety_stats", np.shape(stats), "an array of shape (2,)")
    if hold is None:
        return None
    if not isinstance(hold, FilterHold):
        raise ConsensusInputError("filter_hold", type(hold).__name__, "a FilterHold or None")
    if not p.filtered:
        raise ConsensusInputError("filter_hold", "given", "None with safety 'apf' (no filter)")
    v = hold.velocity_t
    if not (isinstance(v, np.ndarray) and v.dtype == np.float64 and v.flags.c_contiguous):
        got = f"{v.dtype} strided" if isinstance(v, np.ndarray) else type(v).__name__
        raise ConsensusInputError("filter_hold.velocity_t", got, "a C-contiguous float64 array")
    if v.shape != (d, n):
        raise ConsensusInputError("filter_hold.velocity_t", v.shape, f"shape ({d}, {n})")
    return hold


@dataclass(frozen=True, eq=False)
class _Body:
    """The unicycles' headings of one call, their rate to fill and the saturation count."""

    heading: Array
    rate: Array
    stats: Array


def _body(
    p: ProtocolParams,
    heading: ArrayLike | None,
    out: ClosedLoopRate,
    n: int,
    d: int,
    stats: Array | None,
) -> tuple[_Body | None, ClosedLoopRate]:
    """The checked headings of a call (None for point followers) and the result with their
    rate."""
    if not p.unicycle:
        if heading is not None:
            raise ConsensusInputError("heading", "given", "None with model 'single' (no headings)")
        return None, out
    if d != 2:
        raise ConsensusInputError("x", f"{d}-D positions", "2-D positions for model 'unicycle'")
    th = None if heading is None else np.ascontiguousarray(np.asarray(heading, dtype=np.float64))
    if th is None or th.shape != (n,):  # (a blown-up stage's NaN goes through, as for x)
        got = None if th is None else th.shape
        raise ConsensusInputError("heading", got, f"{n} headings for model 'unicycle'")
    rate = out.heading_rate
    if rate is None:
        rate = np.empty(n)
    elif rate.shape != (n,):
        raise ConsensusInputError("out.heading_rate", rate.shape, f"shape ({n},)")
    if stats is not None and np.shape(stats) != (1,):
        raise ConsensusInputError("saturation_stats", np.shape(stats), "an array of shape (1,)")
    if out.heading_rate is None:
        out = ClosedLoopRate(
            out.leader_velocity, out.velocity, out.controller_rate, out.leader_state_rate, rate
        )
    return _Body(th, rate, np.zeros(1) if stats is None else stats), out


def _leader_info(
    p: ProtocolParams,
    state: ArrayLike | None,
    relay: RelayInput | None,
    out: ClosedLoopRate,
    n: int,
    d: int,
) -> _Info | None:
    """The checked leader information of a call (None in the direct mode)."""
    if p.leader_info == "direct":
        if state is not None or relay is not None:
            raise ConsensusInputError(
                "leader_state", "given", "None with leader_info 'direct' (no such state)"
            )
        return None
    w = np.asarray(state, dtype=np.float64) if state is not None else None
    if w is None or w.shape != (n, d):
        got = None if w is None else w.shape
        raise ConsensusInputError("leader_state", got, f"shape ({n}, {d}) for {p.leader_info!r}")
    if p.leader_info == "relay":
        if not isinstance(relay, RelayInput):
            raise ConsensusInputError("relay", relay, "a RelayInput for leader_info 'relay'")
        if relay.u0.shape != (n, d) or relay.pinned.shape != (n,):
            got = (relay.u0.shape, relay.pinned.shape)
            raise ConsensusInputError("relay", got, f"shapes ({n}, {d}) and ({n},)")
    elif relay is not None:
        raise ConsensusInputError("relay", "given", "None outside leader_info 'relay'")
    rate = out.leader_state_rate
    if rate is None:
        rate = np.empty((n, d))
    elif rate.shape != (n, d):
        raise ConsensusInputError("out.leader_state_rate", rate.shape, f"shape ({n}, {d})")
    return _Info(w, out.leader_velocity, relay, rate)


def _delayed_inputs(
    delayed: DelayedInput | tuple[ArrayLike, ArrayLike] | None, p: ProtocolParams, n: int, d: int
) -> DelayedInput | None:
    """The delayed inputs checked: given iff ``p.delay > 0``, with what the mode reads."""
    if p.delay == 0:
        if delayed is not None:
            raise ConsensusInputError("delayed", "positions", "None when params.delay = 0")
        return None
    if delayed is None:
        raise ConsensusInputError(
            "delayed", None, f"the positions at t - tau (params.delay = {p.delay:g})"
        )
    if isinstance(delayed, DelayedInput):
        given = delayed
    else:
        given = DelayedInput(np.asarray(delayed[0], float), np.asarray(delayed[1], float))
    x0d = check_vector(given.x0, d, "delayed[0]")
    xd = np.asarray(given.x, dtype=np.float64)
    if xd.shape != (n, d) or not np.all(np.isfinite(xd)):
        raise ConsensusInputError("delayed[1]", xd.shape, f"finite positions of shape ({n}, {d})")
    if p.leader_info == "direct":
        return DelayedInput(x0d, xd)
    ls = given.leader_state
    if ls is None or np.shape(ls) != (n, d):
        raise ConsensusInputError(
            "delayed.leader_state", None if ls is None else np.shape(ls),
            f"shape ({n}, {d}) for {p.leader_info!r}",
        )  # fmt: skip
    lv = pin = None
    if p.leader_info == "observer":
        if given.leader_velocity is None:
            raise ConsensusInputError("delayed.leader_velocity", None, f"shape ({d},) (observer)")
        lv = check_vector(given.leader_velocity, d, "delayed.leader_velocity")
    elif p.delay_model == "all":
        pin = np.asarray(given.pinned, dtype=bool)
        if pin.shape != (n,):
            raise ConsensusInputError("delayed.pinned", pin.shape, f"shape ({n},) for 'relay'")
    return DelayedInput(x0d, xd, np.asarray(ls, dtype=np.float64), lv, pin)


def _refuse_delay(p: ProtocolParams) -> None:
    """The single laws have no history: a delayed protocol goes through :func:`closed_loop`."""
    if p.delay != 0:
        raise ConsensusInputError(
            "params.delay", p.delay, "0 here (a delayed law needs closed_loop(..., delayed=...))"
        )


def _refuse_filter(p: ProtocolParams) -> None:
    """The follower law alone has no leader velocity: the CBF filter goes through
    :func:`closed_loop`."""
    if p.filtered:
        raise ConsensusInputError(
            "params.safety", p.safety, "'apf' here (the CBF filter needs closed_loop)"
        )
    if p.unicycle:  # the look-ahead map needs the headings
        raise ConsensusInputError(
            "params.model", p.model, "'single' here (unicycles need closed_loop(heading=...))"
        )


def _out_blocks(
    out: ClosedLoopRate | None, d: int, n: int, nc: int
) -> tuple[ClosedLoopRate, tuple[Array, Array, Array]]:
    """The result and its axis-major blocks ``(dx0, dxt, dzt)``: ``out``'s, or fresh ones."""
    if out is None:
        dx0, dxt, dzt = _blocks(d, n, nc)
        result = ClosedLoopRate(leader_velocity=dx0, velocity=dxt.T, controller_rate=dzt.T)
        return result, (dx0, dxt, dzt)
    shapes = (out.leader_velocity.shape, out.velocity.shape, out.controller_rate.shape)
    if shapes != ((d,), (n, d), (n, d, nc)):
        raise ConsensusInputError("out", shapes, f"shapes ({d},), ({n}, {d}), ({n}, {d}, nc)")
    return out, (out.leader_velocity, out.velocity.T, out.controller_rate.T)


def _closed_loop_numba(
    kern: ModuleType,
    xl: Array,
    xt: Array,
    zt: Array,
    tg: Array,
    params: ProtocolParams,
    exact: CandidatePairs | None,
    blocks: tuple[Array, Array, Array],
    info: _Info | None = None,
    delayed: DelayedInput | None = None,
    safety_stats: Array | None = None,
    body: _Body | None = None,
    hold: FilterHold | None = None,
) -> None:
    """The compiled closed loop into ``blocks``; ``exact`` is a Verlet list still exact for
    ``xt`` (else the cell list searches the graph)."""
    d, n = xt.shape
    dx0, dxt, dzt = blocks
    if exact is not None:
        i, j = exact.i, exact.j
    elif not np.isfinite(xt).all():
        for block in blocks:  # a blown-up stage: the integrator reports it
            block.fill(np.nan)
        if info is not None:
            info.rate.fill(np.nan)
        if body is not None:
            body.rate.fill(np.nan)
        return
    else:
        i, j = kern.cell_pairs_t(xt, params.rho)
    contiguous = all(b.flags.c_contiguous for b in blocks)
    work = blocks if contiguous else _blocks(d, n, params.nc)
    _numba_into(
        kern, xl, xt, zt, i, j, tg, params, work, info, delayed=_late_t(delayed, n),
        safety_stats=safety_stats, body=body, hold=hold,
    )  # fmt: skip
    if not contiguous:
        dx0[...], dxt[...], dzt[...] = work


def _late_t(delayed: DelayedInput | None, n: int) -> tuple[Array, ...] | None:
    """The compiled loop's delayed inputs, axis-major (``rate_constants``' ``delayed``)."""
    if delayed is None:
        return None
    x0d, xdt = delayed.x0, np.ascontiguousarray(delayed.x.T)
    if delayed.leader_state is None:
        return x0d, xdt
    u0d = delayed.leader_velocity if delayed.leader_velocity is not None else np.zeros_like(x0d)
    pd = np.zeros(n) if delayed.pinned is None else delayed.pinned.astype(np.float64)
    return x0d, xdt, np.ascontiguousarray(delayed.leader_state.T), u0d, pd


def _closed_loop_numpy(
    xl: Array,
    xt: Array,
    zt: Array,
    tg: Array,
    params: ProtocolParams,
    exact: CandidatePairs | None,
    blocks: tuple[Array, Array, Array],
    info: _Info | None = None,
    delayed: DelayedInput | None = None,
    safety_stats: Array | None = None,
    body: _Body | None = None,
    hold: FilterHold | None = None,
) -> None:
    """The NumPy closed loop into ``blocks`` (the reference of the compiled one)."""
    d, n = xt.shape
    dx0, dxt, dzt = blocks
    # the graph of the current positions: edges (i, j), i < j, within rho. With an exact
    # Verlet list the candidates are used as they are and the edges beyond rho are masked out
    # (their difference vector is zeroed), which is cheaper than compacting them.
    tree = None
    if exact is not None:
        i, j = exact.i, exact.j
    elif n >= 2:
        tree = build_tree(xt.T)
        ij = tree.query_pairs(params.rho, output_type="ndarray").T
        i, j = np.ascontiguousarray(ij[0]), np.ascontiguousarray(ij[1])
    else:
        i = j = np.empty(0, dtype=np.intp)
    uc = uc0 = None
    m = len(params.centers)
    if m and m <= TREE_OBSTACLES:  # the same obstacle term for every agent: one dense pass
        both = np.empty((d, n + 1))
        both[:, :n] = xt
        both[:, n] = xl
        uc_all = obstacle_repulsion_sum(both.T, *_obstacles(params), method="dense")
        uc, uc0 = uc_all[:n], uc_all[n]
    _leader_numpy(xl, tg, params, dx0, uc0)  # first: the observer reads u_0 = dx0
    if info is not None:
        info = _Info(info.state, dx0, info.relay, info.rate)
    u, dz = _follower_numpy(xt, xl, zt, i, j, exact is not None, params, tree, uc, info, delayed)
    if params.filtered and (hold is None or hold.first):  # the filter on the whole velocity
        u = _filter_numpy(xt, xl, u, i, j, dx0, params, safety_stats)
        if hold is not None:  # held over the step: the other stages read it
            hold.velocity_t[...] = u.T
    elif params.filtered and hold is not None:  # a later stage of the step: the held output
        u = hold.velocity_t.T.copy()
    if body is not None:  # last: the look-ahead map of the unicycles
        u = _unicycle_numpy(u, params, body)
    dxt[...] = u.T
    dzt[...] = dz.T
