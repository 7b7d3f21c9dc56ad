"""Packed state of the leader + followers closed loop and its right-hand side (paper eq. 3).

The control laws live in ``leadfollow.consensus.protocol`` (follower law, eq. 11; leader law,
eq. 12); this module only packs the state into one vector, unpacks it into views and calls
:func:`leadfollow.consensus.protocol.closed_loop`.

State layout
------------
One contiguous float64 vector ``flat`` of length ``d + N d (1 + nc + nl) + N nh`` holds, in order,

* ``x0`` — the leader position, shape ``(d,)``;
* the follower positions stored *axis-major* as a ``(d, N)`` block (all x coordinates, then
  all y, ...), exposed as ``State.x`` of shape ``(N, d)`` (a transposed view);
* the controller states stored as an ``(nc, d, N)`` block, exposed as ``State.z`` of shape
  ``(N, d, nc)``: ``z[i, a]`` is the state of follower ``i``'s realisation of ``C(s)`` on
  axis ``a`` (see ``leadfollow.consensus.laws``);
* the leader-information block, ``(nl, d, N)``, exposed as ``State.w`` of shape
  ``(N, d, nl)``: ``nl = 0`` in the direct mode (the paper: no block), ``nl = 1`` with
  ``control.leader_info = "observer"`` (the estimates ``v_hat``) or ``"relay"`` (the
  age-compensated leader estimates ``x0_hat``; the rest of the relay's packets, discrete
  state, are kept by the step loop: ``leadfollow.consensus.protocol.RelayInput``);
* the headings, ``(nh * N,)``, exposed as ``State.heading``: ``nh = 1`` with
  ``followers.model = "unicycle"`` (the positions are then the look-ahead points;
  ``leadfollow.consensus.unicycle``), else ``nh = 0`` (no block).

The views share memory with ``flat`` (no copies): the integrator does its arithmetic on
``flat`` (one vector operation per stage) and :func:`rhs` has the protocol read and write the
named blocks. The axis-major storage makes every per-axis column contiguous, which is what the
``take`` / ``bincount`` kernels of ``leadfollow.consensus.laws`` read (about 10x faster than
strided columns) and what the compiled kernels read and write in place.
``nc = 0`` (a static gain ``C(s) = D``) is allowed.

Cost of :func:`rhs`
-------------------
See ``leadfollow.consensus.protocol`` for the closed loop's cost. On the NumPy backend each
call allocates ~1 MB of temporaries at N = 10^4; glibc hands them back to the kernel and page-
faults them in again, which costs ~0.5 ms in this VM; setting ``MALLOC_TRIM_THRESHOLD_`` and
``MALLOC_MMAP_THRESHOLD_`` to ~1e9 in the environment (or ``benchmarks/sim_scaling.py --tune-
malloc``) avoids that. An RK4 step on the compiled backend costs about 2.5-3 ms of CPU at N =
10^4, a third of the NumPy path's. Non-finite positions give a NaN derivative on the compiled
backend (the integrator's ``check_finite`` then names the time), where the NumPy backend raises
the KD-tree's ``ValueError``.

Examples
--------
>>> import numpy as np
>>> p = ProtocolParams.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0,
...     d_c=2.0, mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
>>> s = State.pack(np.zeros(2), np.array([[3.0, 0.0], [0.0, 3.0]]), nc=p.nc)
>>> ds = rhs(0.0, s, p, target=np.array([10.0, 0.0]))
>>> ds.x0.tolist()
[2.0, 0.0]
>>> ds.z[:, :, 0].tolist()  # dz/dt = -z + e, e_i = (x_i - x_j) + (x_i - x0)
[[6.0, -3.0], [-3.0, 6.0]]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.neighbors import CandidatePairs
from leadfollow.consensus.numerics import Backend
from leadfollow.consensus.params import ProtocolParams
from leadfollow.consensus.protocol import (
    ClosedLoopRate,
    DelayedInput,
    FilterHold,
    RelayInput,
    closed_loop,
)
from leadfollow.sim.errors import ScenarioError
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from leadfollow.sim.scenario import Scenario

__all__ = ["Params", "State", "advance_waypoint", "make_params", "rhs"]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class State:
    """Packed state: ``flat`` plus views ``x0`` (d,), ``x`` (N, d), ``z`` (N, d, nc) and ``w``
    (N, d, nl), the leader-information block (``nl = 0``: none).

    Build with :meth:`pack` (copies the blocks in) or :meth:`from_flat` (wraps a vector, no
    copy). The views share memory with ``flat``; ``xt`` (d, N) and ``zt`` (nc, d, N) are the
    C-contiguous blocks behind ``x`` and ``z`` (``wt`` (nl, d, N) behind ``w``).

    Examples
    --------
    >>> s = State.pack([1.0, 2.0], [[3.0, 4.0], [5.0, 6.0]], nc=1)
    >>> s.flat.tolist()  # x0, then x axis-major, then z
    [1.0, 2.0, 3.0, 5.0, 4.0, 6.0, 0.0, 0.0, 0.0, 0.0]
    >>> t = State.from_flat(s.flat * 2, n=2, dim=2, nc=1)
    >>> t.x.tolist(), t.z.shape
    ([[6.0, 8.0], [10.0, 12.0]], (2, 2, 1))
    """

    flat: Array
    n: int
    dim: int
    nc: int
    nl: int = 0
    nh: int = 0
    x0: Array = field(init=False, repr=False)
    x: Array = field(init=False, repr=False)
    z: Array = field(init=False, repr=False)
    w: Array = field(init=False, repr=False)
    xt: Array = field(init=False, repr=False)
    zt: Array = field(init=False, repr=False)
    wt: Array = field(init=False, repr=False)
    heading: Array = field(init=False, repr=False)

    def __post_init__(self) -> None:
        n, d, nc, nl = self.n, self.dim, self.nc, self.nl
        f = self.flat
        if not isinstance(f, np.ndarray) or f.ndim != 1 or f.dtype != np.float64:
            raise ScenarioError("state.flat", getattr(f, "shape", f), "a 1-D float64 array")
        if not f.flags.c_contiguous:
            raise ScenarioError("state.flat", "a strided array", "a contiguous array")
        if f.size != self.size:
            raise ScenarioError(
                "state.flat", f.size, f"length d + N d (1 + nc + nl) + N nh = {self.size}"
            )
        z0 = d + n * d
        w0 = z0 + nc * d * n
        h0 = w0 + nl * d * n
        xt = f[d:z0].reshape(d, n)
        zt = f[z0:w0].reshape(nc, d, n)
        wt = f[w0:h0].reshape(nl, d, n)
        object.__setattr__(self, "heading", f[h0:])
        object.__setattr__(self, "x0", f[:d])
        object.__setattr__(self, "xt", xt)
        object.__setattr__(self, "zt", zt)
        object.__setattr__(self, "x", xt.T)
        object.__setattr__(self, "z", zt.T)
        object.__setattr__(self, "wt", wt)
        object.__setattr__(self, "w", wt.T)

    @property
    def size(self) -> int:
        """Length of ``flat``."""
        return self.dim + self.n * self.dim * (1 + self.nc + self.nl) + self.n * self.nh

    @classmethod
    def from_flat(cls, flat: Array, n: int, dim: int, nc: int, nl: int = 0, nh: int = 0) -> State:
        """Wrap an existing contiguous float64 vector (no copy)."""
        return cls(flat, n, dim, nc, nl, nh)

    def like(self, flat: Array) -> State:
        """A state with this one's shape around another vector (no copy)."""
        return State(flat, self.n, self.dim, self.nc, self.nl, self.nh)

    def copy(self) -> State:
        """A deep copy."""
        return self.like(self.flat.copy())

    @classmethod
    def pack(
        cls,
        x0: ArrayLike,
        x: ArrayLike,
        z: ArrayLike | None = None,
        *,
        nc: int | None = None,
        nl: int = 0,
        heading: ArrayLike | None = None,
    ) -> State:
        """Copy ``x0`` (d,), ``x`` (N, d) and ``z`` (N, d, nc) (default zeros) into a new state
        with ``nl`` leader-information blocks (zeros) and the unicycles' ``heading`` (N,)
        (``None``: point followers, no block)."""
        xl = np.asarray(x0, dtype=np.float64)
        xf = np.asarray(x, dtype=np.float64)
        if xl.ndim != 1 or xl.shape[0] not in (2, 3):
            raise ScenarioError("x0", xl.shape, "shape (2,) or (3,)")
        d = xl.shape[0]
        if xf.ndim != 2 or xf.shape[1] != d:
            raise ScenarioError("x", xf.shape, f"shape (N, {d})")
        n = xf.shape[0]
        if z is None:
            if nc is None:
                raise ScenarioError("nc", None, "a controller order when z is not given")
            zf = np.zeros((n, d, nc))
        else:
            zf = np.asarray(z, dtype=np.float64)
            if zf.ndim != 3 or zf.shape[:2] != (n, d) or (nc is not None and zf.shape[2] != nc):
                raise ScenarioError("z", zf.shape, f"shape ({n}, {d}, nc)")
        if nl not in (0, 1):
            raise ScenarioError("nl", nl, "0 or 1 leader-information blocks")
        th = np.zeros(0) if heading is None else np.asarray(heading, dtype=np.float64)
        if heading is not None and th.shape != (n,):
            raise ScenarioError("heading", th.shape, f"shape ({n},)")
        flat = np.concatenate([xl, xf.T.ravel(), zf.T.ravel(), np.zeros(nl * n * d), th])
        return cls(flat, n, d, zf.shape[2], nl, 0 if heading is None else 1)


#: The protocol's parameters: one class, :class:`leadfollow.consensus.params.ProtocolParams`
#: (this name is kept for the callers that spell it so).
Params = ProtocolParams


def make_params(scenario: Scenario) -> ProtocolParams:
    """The protocol's parameters of a scenario, built once per run: ``C(s)`` realised by
    python-control (:class:`~leadfollow.consensus.controller.Controller`), the gains, the
    obstacles, the formation offsets, the leader's repulsion and the walls.

    The one object the NumPy laws (:func:`rhs`) and the compiled step loop
    (``leadfollow.consensus.kernels.rate_constants`` of it) both read.

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> p = make_params(load_scenario("paper"))
    >>> p.nc, p.k, p.leader_repulsion
    (2, 1.5, True)
    """
    c, ws = scenario.control, scenario.workspace
    walls = np.array([ws.lower, ws.upper], dtype=float) if scenario.walls else None
    return ProtocolParams.from_controller(
        Controller(c.num, c.den),
        k=c.k,
        rho=c.rho,
        d_b=c.d_b,
        d_c=c.d_c,
        mu_b=c.mu_b,
        mu_c=c.mu_c,
        gamma=c.gamma,
        leader_gain=scenario.leader.gain,
        centers=ws.centers,
        radii=ws.radii,
        measure=c.obstacle_distance,
        offsets=scenario.followers.offsets_array(scenario.dim),
        leader_repulsion=c.leader_repulsion,
        walls=walls,
        leader_info=c.leader_info,
        observer_gain=c.observer_gain,
        delay=c.delay,
        delay_model=c.delay_model,
        safety=c.safety,
        safety_distance=c.safety_distance,
        cbf_alpha=c.cbf_alpha,
        cbf_radius=c.cbf_radius,
        max_speed=math.inf if c.max_speed is None else c.max_speed,
        cbf_update=c.cbf_update,
        **_body_params(scenario),
    )


def _body_params(scenario: Scenario) -> dict[str, Any]:
    """The followers' body model of :class:`ProtocolParams` (none for points: the defaults)."""
    fo = scenario.followers
    if fo.model == "single":
        return {}
    inf = math.inf
    return {
        "model": fo.model,
        "lookahead": fo.lookahead,
        "max_forward_speed": inf if fo.max_speed is None else fo.max_speed,
        "max_turn_rate": inf if fo.max_turn_rate is None else fo.max_turn_rate,
    }


def rhs(
    t: float,
    state: State,
    params: ProtocolParams,
    target: ArrayLike,
    *,
    neighbors: CandidatePairs | None = None,
    backend: Backend = "auto",
    relay: RelayInput | None = None,
    delayed: DelayedInput | tuple[Array, Array] | None = None,
    safety_stats: Array | None = None,
    saturation_stats: Array | None = None,
    filter_hold: FilterHold | None = None,
) -> State:
    """Time derivative of the packed closed-loop state, by ``consensus.protocol.closed_loop``.

    Parameters
    ----------
    t : float
        Time (the system is autonomous given ``target``; kept for the integrator's signature).
    state : State
    params : Params
    target : array_like, shape (d,)
        The leader's current waypoint, held constant over a step.
    neighbors : CandidatePairs, optional
        A Verlet list (``leadfollow.consensus.neighbors.refresh_candidates``) of reach at least
        ``rho``; see ``closed_loop``. The graph is always the one of the current positions.
    backend : {"auto", "numpy", "numba"}
        ``numpy``: vectorised NumPy laws. ``numba``: the fused compiled kernel. ``auto``:
        ``numba`` from ``leadfollow.consensus.numerics.COMPILED_MIN_AGENTS`` followers on when
        numba is installed. Both agree to rounding (~1e-15 relative) and each is deterministic.
    relay : RelayInput, optional
        The relay's packets between rounds (``leader_info = "relay"``; required then).
    delayed : optional
        A ``DelayedInput`` or ``(x0 (d,), x (N, d))``: what is read at ``t - params.delay``
        (required with a delay: ``closed_loop``'s ``delayed``;
        ``leadfollow.sim.history.DelayHistory.delayed`` gives it).
    safety_stats : ndarray, shape (2,), optional
        The CBF filter's figures (``closed_loop``'s ``safety_stats``).
    saturation_stats : ndarray, shape (1,), optional
        The unicycles' saturated count (``closed_loop``'s ``saturation_stats``).
    filter_hold : FilterHold, optional
        The CBF filter held over the step (``params.cbf_update = "step"``; ``closed_loop``'s
        ``filter_hold``): its ``first`` at the step's first stage.

    Returns
    -------
    State
        The derivative, same layout, in a new vector (the protocol writes into its blocks).
    """
    del t
    n, d, nc = state.n, state.dim, state.nc
    if params.dim is not None and params.dim != d:
        raise ScenarioError("centers", params.centers.shape, f"{d}-D obstacles for a {d}-D state")
    if nc != params.nc:
        raise ScenarioError("state.nc", nc, f"the controller order {params.nc}")
    if state.nl != params.nl:
        raise ScenarioError("state.nl", state.nl, f"{params.nl} for {params.leader_info!r}")
    if state.nh != params.nh:
        raise ScenarioError("state.nh", state.nh, f"{params.nh} for model {params.model!r}")
    if backend not in ("auto", "numpy", "numba"):
        raise ScenarioError("backend", backend, "'auto', 'numpy' or 'numba'")
    out = State(np.empty(state.size), n, d, nc, state.nl, state.nh)
    closed_loop(
        state.x,
        state.x0,
        state.z,
        np.asarray(target, dtype=np.float64),
        params,
        neighbors=neighbors,
        backend=backend,
        out=ClosedLoopRate(
            leader_velocity=out.x0,
            velocity=out.x,
            controller_rate=out.z,
            leader_state_rate=out.w[:, :, 0] if state.nl else None,
            heading_rate=out.heading if state.nh else None,
        ),
        leader_state=state.w[:, :, 0] if state.nl else None,
        relay=relay,
        delayed=delayed,
        safety_stats=safety_stats,
        heading=state.heading if state.nh else None,
        saturation_stats=saturation_stats,
        filter_hold=filter_hold,
    )
    return out


def advance_waypoint(x0: ArrayLike, waypoints: ArrayLike, index: int, tol: float) -> int:
    """Index of the leader's next target: skip every waypoint already within ``tol``.

    Starting at ``index``, advance while the leader is within ``tol`` of the current waypoint
    and it is not the last one (the last waypoint is kept as the final target).

    Examples
    --------
    >>> wps = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
    >>> advance_waypoint([0.2, 0.0], wps, 0, 0.5)
    1
    >>> advance_waypoint([0.5, 0.0], wps, 0, 1.0)  # within 1.0 of both of the first two
    2
    >>> advance_waypoint([5.0, 0.0], wps, 2, 0.5)
    2
    """
    w = np.asarray(waypoints, dtype=np.float64)
    p = np.asarray(x0, dtype=np.float64)
    if w.ndim != 2 or len(w) == 0 or w.shape[1] != p.shape[-1]:
        raise ScenarioError("waypoints", w.shape, f"a non-empty (K, {p.shape[-1]}) array")
    if not 0 <= index < len(w):
        raise ScenarioError("index", index, f"an index in [0, {len(w)})")
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise ScenarioError("tol", tol, "a number") from None
    if not (math.isfinite(tol) and tol > 0):
        raise ScenarioError("tol", tol, "a positive finite number")
    while index < len(w) - 1 and float(np.linalg.norm(p - w[index])) <= tol:
        index += 1
    return index
