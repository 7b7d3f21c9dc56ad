"""The history of a delayed run: a ring buffer of the agents' positions and velocities.

A run with ``control.delay = tau > 0`` needs, at every RK4 stage time ``t``, the positions at
``t - tau`` (the leader's and every follower's: the consensus term reads them,
:func:`leadfollow.consensus.laws.delayed_consensus_error`). They are kept here, one *slot* per
step ``n``: the positions ``x(t_n)`` (leader first, then the followers axis-major: the first
``d (N + 1)`` entries of the packed state) and their velocities ``x'(t_n)`` (the same block of
the step's first RK4 stage, the rate at ``t_n``).

Interpolation: cubic Hermite between the two stored steps around ``t - tau``. In step units,
``s = c - tau / dt`` for a stage at step time ``c`` (``n``, ``n + 1/2`` or ``n + 1``),
``m = floor(s)``, ``theta = s - m``:

    x(t - tau) = h00 x_m + h10 dt v_m + h01 x_{m+1} + h11 dt v_{m+1},
    h00 = 2 t^3 - 3 t^2 + 1, h10 = t^3 - 2 t^2 + t, h01 = -2 t^3 + 3 t^2, h11 = t^3 - t^2.

Its error is ``O(dt^4)`` for a smooth solution (``dt^4 / 384 max |x''''|``), the order of RK4
itself, so the delayed run keeps RK4's order (tested: the interpolation error falls 16x per
halving of dt, ``tests/test_delay_sim.py``). ``theta = 0`` reads the slot itself (no velocity,
so a stage never reads a velocity not yet stored). Because ``tau >= dt`` (refused otherwise on
load), every delayed time of a step's stages lies at or before ``t_n + dt - tau <= t_n``: no
extrapolation. Before the start the history is constant, ``x(t) = x(0)`` for ``t <= 0``.

Outside the direct mode a slot also holds the leader-information block of the packed state
(the observer's ``v_hat``, the relay's ``x0_hat``) and its rate, interpolated by the same
formula, and the read gives the leader's velocity at ``t - tau`` too: the derivative of its
interpolant, ``(h00' x_m + h01' x_{m+1}) / dt + h10' v_m + h11' v_{m+1}``
(:func:`hermite_slopes`; exact at ``theta = 0``, 0 before the start).

The buffer holds :func:`history_slots` slots of ``2 d (N + 1)`` floats (``2 d (2 N + 1)``
with the leader-information block)
(:func:`leadfollow.sim.budget.check_run` counts them and refuses a ``tau / dt`` too large for
the memory). The compiled loop (``leadfollow.sim.stepper``) reads and writes the same arrays
with the same formula; :class:`DelayHistory` is the reference loop's NumPy version.

Examples
--------
>>> import numpy as np
>>> h = DelayHistory(dim=1, n=0, delay=0.2, dt=0.1, steps=10)
>>> for step in range(4):  # x(t) = t^2 on the grid, x' = 2 t
...     t = 0.1 * step
...     h.push(step, np.array([t * t]), np.array([2 * t]))
>>> round(float(h.at(3.5)[0][0]), 12)  # t - tau = 0.15: the cubic is exact for t^2
0.0225
>>> history_slots(0.2, 0.1, 10), history_slots(0.0, 0.1, 10)
(5, 0)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from leadfollow.consensus.leader_info import relay_sent_round
from leadfollow.consensus.protocol import DelayedInput
from numpy.typing import NDArray

__all__ = [
    "DelayHistory",
    "HistoryBuffers",
    "hermite_slopes",
    "hermite_weights",
    "history_bytes",
    "history_slots",
    "relay_ring_rounds",
]

Array = NDArray[np.float64]


def history_slots(delay: float, dt: float, steps: float) -> int:
    """Slots of the ring buffer: ``ceil(tau / dt) + 3`` (the oldest step a stage can read, the
    newest, and one of slack), at most ``steps + 2``; 0 without a delay.

    Examples
    --------
    >>> history_slots(0.25, 0.01, 6000), history_slots(1e9, 0.01, 6000)
    (28, 6002)
    """
    if not delay > 0:
        return 0
    lag = delay / dt
    return int(min(math.ceil(lag) + 3, steps + 2))


def relay_ring_rounds(delay: float, dt: float, period: int) -> int:
    """Rounds the delayed relay keeps: ``ceil(tau / (period dt)) + 2`` (0 without a delay or a
    relay, ``period = 0``).

    Examples
    --------
    >>> relay_ring_rounds(0.05, 0.01, 1), relay_ring_rounds(0.05, 0.01, 0)
    (7, 0)
    """
    if not (delay > 0 and period > 0):
        return 0
    return relay_sent_round(period * dt, delay) + 2


def history_bytes(
    delay: float,
    dt: float,
    steps: float,
    n_followers: int,
    dim: int,
    *,
    leader_blocks: int = 0,
    relay_period: int = 0,
) -> float:
    """Bytes of the buffer: :func:`history_slots` slots of positions and velocities of the
    ``N + 1`` agents and of the ``leader_blocks`` leader-information blocks (float64); with a
    relay (``relay_period > 0``) also its ring of :func:`relay_ring_rounds` rounds of packets
    (stamp, ``x0_hat``, ``u0`` per follower, the leader's ``(x0, u0, time)``) and the pins.

    Examples
    --------
    >>> history_bytes(0.25, 0.01, 6000, 4, 2)  # 28 slots x 2 x 10 floats
    4480.0
    >>> history_bytes(0.25, 0.01, 6000, 4, 2, leader_blocks=1)  # 28 x 2 x 18 floats
    8064.0
    """
    slots = history_slots(delay, dt, steps)
    width = (n_followers + 1) * dim + leader_blocks * n_followers * dim
    ring = relay_ring_rounds(delay, dt, relay_period)
    packets = ring * (n_followers * (1 + 2 * dim) + 2 * dim + 1) + 2 * n_followers
    return 8.0 * (2 * slots * width + (packets if ring else 0))


def hermite_weights(theta: float) -> tuple[float, float, float, float]:
    """``(h00, h10, h01, h11)`` of the cubic Hermite interpolant at ``theta`` in [0, 1).

    Examples
    --------
    >>> hermite_weights(0.0), hermite_weights(0.5)
    ((1.0, 0.0, 0.0, 0.0), (0.5, 0.125, 0.5, -0.125))
    """
    t2 = theta * theta
    t3 = t2 * theta
    return (2.0 * t3 - 3.0 * t2 + 1.0, t3 - 2.0 * t2 + theta, -2.0 * t3 + 3.0 * t2, t3 - t2)


def hermite_slopes(theta: float) -> tuple[float, float, float, float]:
    """The derivatives ``(h00', h10', h01', h11')`` in ``theta``: the interpolant's velocity
    is ``(h00' x_m + h01' x_{m+1}) / dt + h10' v_m + h11' v_{m+1}``.

    Examples
    --------
    >>> hermite_slopes(0.0), hermite_slopes(0.5)
    ((0.0, 1.0, 0.0, 0.0), (-1.5, -0.25, 1.5, -0.25))
    """
    t2 = theta * theta
    return (6.0 * t2 - 6.0 * theta, 3.0 * t2 - 4.0 * theta + 1.0, 6.0 * theta - 6.0 * t2,
            3.0 * t2 - 2.0 * theta)  # fmt: skip


class HistoryBuffers(NamedTuple):
    """The ring buffer as the compiled loop reads it (``leadfollow.sim.stepper``).

    ``pos`` and ``vel`` are ``(slots, d (N + 1) + nlw)``: the positions (leader first, then
    the followers axis-major) and, outside the direct mode, the leader-information block
    (``nlw = d N`` entries from ``lead`` in the packed state: the observer's ``v_hat`` or the
    relay's ``x0_hat``); ``out`` ``(width + d,)`` receives the interpolated slot and, last, the
    leader's velocity at ``t - tau`` (the derivative of its interpolant; the compiled closed
    loop's delayed inputs are views of it); ``pin`` ``(N,)`` the relay's pins at ``t - tau``
    ("all" model); ``lag`` is ``tau / dt``, ``dt`` the step. Without a delay every array is
    empty and ``lag`` 0.
    """

    pos: Array
    vel: Array
    out: Array
    lag: float
    dt: float
    lead: int = 0
    nlw: int = 0
    pin: Array = np.zeros(0)

    @classmethod
    def new(
        cls, delay: float, dt: float, steps: float, n: int, dim: int, *, lead: int = 0,
        nl: int = 0,
    ) -> HistoryBuffers:  # fmt: skip
        """Zeroed buffers for a run (empty without a delay); ``nl = 1``: the leader-information
        block at offset ``lead`` of the packed state is kept too."""
        slots = history_slots(delay, dt, steps)
        nlw = nl * dim * n if slots else 0
        width = dim * (n + 1) + nlw
        return cls(
            pos=np.zeros((slots, width)),
            vel=np.zeros((slots, width)),
            out=np.zeros(width + dim),
            lag=delay / dt if slots else 0.0,
            dt=float(dt),
            lead=int(lead),
            nlw=int(nlw),
            pin=np.zeros(n if nlw else 0),
        )

    def delayed_views(self, n: int, dim: int) -> tuple[Array, ...]:
        """``(x0d (d,), xdt (d, N))``: views of ``out``, leader first, followers axis-major;
        with a leader-information block also ``(ldt (d, N), u0d (d,), pd (N,))``."""
        w = dim * (n + 1)
        pair = (self.out[:dim], self.out[dim:w].reshape(dim, n))
        if not self.nlw:
            return pair
        block = self.out[w : w + self.nlw].reshape(dim, n)
        return (*pair, block, self.out[w + self.nlw :], self.pin)

    def slot_of(self, flat: Array) -> Array:
        """The entries of a packed state (or rate) that a slot stores."""
        w = self.pos.shape[1] - self.nlw
        if not self.nlw:
            return flat[:w]
        return np.concatenate([flat[:w], flat[self.lead : self.lead + self.nlw]])


class DelayHistory:
    """The reference loop's history: :class:`HistoryBuffers` filled and read with NumPy.

    Parameters
    ----------
    dim, n : int
        Dimension and followers.
    delay, dt : float
        ``tau > 0`` and the step.
    steps : float
        Steps of the run (caps the slots).
    lead, nl : int
        The leader-information block kept too (``nl = 1``) and its offset in the packed
        state (:class:`HistoryBuffers`).
    """

    def __init__(
        self, dim: int, n: int, delay: float, dt: float, steps: float, *, lead: int = 0,
        nl: int = 0,
    ) -> None:  # fmt: skip
        self.dim, self.n, self.dt = dim, n, float(dt)
        self.buf = HistoryBuffers.new(delay, dt, steps, n, dim, lead=lead, nl=nl)
        self.slots = self.buf.pos.shape[0]

    def push(self, step: int, positions: Array, velocities: Array) -> None:
        """Store step ``step``'s slot (flat, the width of a slot each; :meth:`push_state`
        picks it from a packed state and its rate)."""
        r = step % self.slots
        self.buf.pos[r] = positions
        self.buf.vel[r] = velocities

    def push_state(self, step: int, state: Array, rate: Array) -> None:
        """Store step ``step``'s slot from the packed state and its rate."""
        self.push(step, self.buf.slot_of(state), self.buf.slot_of(rate))

    def flat_at(self, stage: float) -> Array:
        """The interpolated slot at step time ``stage - tau / dt`` and, appended, the leader's
        velocity there (module docstring)."""
        s = stage - self.buf.lag
        pos, vel, m_slots, d = self.buf.pos, self.buf.vel, self.slots, self.dim
        if s <= 0.0:
            return np.concatenate([pos[0], np.zeros(d)])  # x(0) before the start, at rest
        m = math.floor(s)
        theta = s - m
        a = m % m_slots
        if theta == 0.0:
            return np.concatenate([pos[a], vel[a, :d]])
        b = (m + 1) % m_slots
        h00, h10, h01, h11 = hermite_weights(theta)
        dt = self.dt
        flat = pos[a] * h00 + vel[a] * (h10 * dt) + pos[b] * h01 + vel[b] * (h11 * dt)
        g00, g10, g01, g11 = hermite_slopes(theta)
        u0 = (pos[a, :d] * g00 + pos[b, :d] * g01) / dt + vel[a, :d] * g10 + vel[b, :d] * g11
        return np.concatenate([flat, u0])

    def at(self, stage: float) -> tuple[Array, Array]:
        """``(x0 (d,), x (N, d))`` at step time ``stage - tau / dt`` (module docstring)."""
        flat = self.flat_at(stage)
        d = self.dim
        return flat[:d], flat[d : d * (self.n + 1)].reshape(d, self.n).T

    def delayed(self, stage: float, since: Array | None = None) -> DelayedInput:
        """What the closed loop reads at step time ``stage - tau / dt``
        (``leadfollow.consensus.protocol.DelayedInput``); ``since``: the relay's step of
        each follower's first packet, whose pins then it gives."""
        x0d, xd = self.at(stage)
        if not self.buf.nlw:
            return DelayedInput(x0d, xd)
        block, u0d = self.leader_info_at(stage)
        pins = None if since is None else since <= stage - self.buf.lag
        return DelayedInput(x0d, xd, block, u0d, pins)

    def leader_info_at(self, stage: float) -> tuple[Array, Array]:
        """``(block (N, d), u0 (d,))``: the leader-information block and the leader's velocity
        at step time ``stage - tau / dt``."""
        flat = self.flat_at(stage)
        d, w = self.dim, self.dim * (self.n + 1)
        return flat[w : w + self.buf.nlw].reshape(d, self.n).T, flat[w + self.buf.nlw :]
