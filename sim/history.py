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

The buffer holds :func:`history_slots` slots of ``2 d (N + 1)`` floats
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
from numpy.typing import NDArray

__all__ = [
    "DelayHistory",
    "HistoryBuffers",
    "hermite_weights",
    "history_bytes",
    "history_slots",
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


def history_bytes(delay: float, dt: float, steps: float, n_followers: int, dim: int) -> float:
    """Bytes of the buffer: :func:`history_slots` slots of positions and velocities of the
    ``N + 1`` agents (float64).

    Examples
    --------
    >>> history_bytes(0.25, 0.01, 6000, 4, 2)  # 28 slots x 2 x 10 floats
    4480.0
    """
    return 8.0 * 2 * history_slots(delay, dt, steps) * (n_followers + 1) * dim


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


class HistoryBuffers(NamedTuple):
    """The ring buffer as the compiled loop reads it (``leadfollow.sim.stepper``).

    ``pos`` and ``vel`` are ``(slots, d (N + 1))``; ``out`` ``(d (N + 1),)`` receives the
    interpolated positions (the compiled closed loop's delayed inputs are views of it);
    ``lag`` is ``tau / dt``, ``dt`` the step. Without a delay every array is empty and
    ``lag`` 0.
    """

    pos: Array
    vel: Array
    out: Array
    lag: float
    dt: float

    @classmethod
    def new(cls, delay: float, dt: float, steps: float, n: int, dim: int) -> HistoryBuffers:
        """Zeroed buffers for a run (empty without a delay)."""
        slots = history_slots(delay, dt, steps)
        width = dim * (n + 1)
        return cls(
            pos=np.zeros((slots, width)),
            vel=np.zeros((slots, width)),
            out=np.zeros(width),
            lag=delay / dt if slots else 0.0,
            dt=float(dt),
        )

    def delayed_views(self, n: int, dim: int) -> tuple[Array, Array]:
        """``(x0d (d,), xdt (d, N))``: views of ``out``, leader first, followers axis-major."""
        return self.out[:dim], self.out[dim:].reshape(dim, n)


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
    """

    def __init__(self, dim: int, n: int, delay: float, dt: float, steps: float) -> None:
        self.dim, self.n, self.dt = dim, n, float(dt)
        self.buf = HistoryBuffers.new(delay, dt, steps, n, dim)
        self.slots = self.buf.pos.shape[0]

    def push(self, step: int, positions: Array, velocities: Array) -> None:
        """Store step ``step``'s positions and velocities (flat, ``d (N + 1)`` each)."""
        r = step % self.slots
        self.buf.pos[r] = positions
        self.buf.vel[r] = velocities

    def at(self, stage: float) -> tuple[Array, Array]:
        """``(x0 (d,), x (N, d))`` at step time ``stage - tau / dt`` (module docstring)."""
        s = stage - self.buf.lag
        pos, vel, m_slots = self.buf.pos, self.buf.vel, self.slots
        if s <= 0.0:
            flat = pos[0].copy()
        else:
            m = math.floor(s)
            theta = s - m
            a = m % m_slots
            if theta == 0.0:
                flat = pos[a].copy()
            else:
                b = (m + 1) % m_slots
                h00, h10, h01, h11 = hermite_weights(theta)
                dt = self.dt
                flat = pos[a] * h00 + vel[a] * (h10 * dt) + pos[b] * h01 + vel[b] * (h11 * dt)
        d = self.dim
        return flat[:d], flat[d:].reshape(d, self.n).T
