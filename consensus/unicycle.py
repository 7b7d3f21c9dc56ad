"""Unicycle (differential-drive) followers through the look-ahead (near-identity) map.

A unicycle at ``x = (x, y)`` with heading ``theta`` moves by ``dx/dt = v cos(theta)``,
``dy/dt = v sin(theta)``, ``dtheta/dt = omega``. Its look-ahead point

    p = x + d [cos(theta), sin(theta)],   d > 0,

obeys ``dp/dt = R(theta) [v, d omega]``; choosing

    v = cos(theta) u_x + sin(theta) u_y,   omega = (-sin(theta) u_x + cos(theta) u_y) / d

gives ``dp/dt = u`` exactly (Olfati-Saber, ACC 2002; Robotarium's ``transformations.py``). So
the single-integrator protocol, its gain bound and the CBF filter act on ``p`` unchanged, and
the body stays within ``d`` of ``p`` (a filter keeping ``p`` at ``D_s`` keeps the body discs
apart only with ``D_s`` and the obstacle radii inflated by ``d``).

Saturation: ``|v| <= max_speed`` and ``|omega| <= max_turn_rate``. Both are scaled by one
factor ``s = min(1, max_speed / |v|, max_turn_rate / |omega|)`` (not clipped each), so that
``dp/dt = s u``: the look-ahead point still moves in the commanded direction, slower. An agent
is *saturated* when ``s < 1``; the functions return the flag and ``s`` per agent, so a caller
can report the fraction of saturated steps.

Planar only: a 3-D input is refused with one line naming the field.

:func:`unicycle_rate` is the NumPy reference; :func:`unicycle_rate_kernel` its compiled twin
on axis-major ``(2, N)`` arrays, callable from other compiled code (same formulas, same order
of operations).

In the step loops
-----------------
With ``followers.model = "unicycle"`` the loops integrate the look-ahead points ``p`` and the
headings ``theta``: a change of coordinates of the body's ``(x, theta)`` in which the
protocol's positions are the state itself. Their rates are ``dp/dt = s u`` and
``dtheta/dt = s omega`` (:func:`lookahead_rate_kernel`, in place on the protocol's velocity,
after the safety filter). Unsaturated (``s = 1``), ``dp/dt = u`` bit for bit, so the points
follow the single-integrator run exactly and the body is ``x = p - d [cos, sin](theta)``
(:func:`body_position`). Saturation scales ``u`` by ``s <= 1``; on the safe set a CBF row
``a^T u >= b`` between followers, towards an obstacle or a wall has ``b <= 0``, so
``a^T (s u) >= s b >= b``: the scaled velocity still meets it. The leader's row does not keep
(its ``b`` carries the leader's velocity), nor the potential fields' balance.

Examples
--------
>>> import numpy as np
>>> r = unicycle_rate([0.0], [[0.0, 1.0]], 0.5)
>>> r.velocity.tolist(), r.turn_rate.tolist(), r.saturated.tolist()
([[0.0, 0.0]], [2.0], [False])
>>> r = unicycle_rate([0.0], [[3.0, 0.0]], 0.5, max_speed=1.5)
>>> r.velocity.tolist(), r.scale.tolist(), r.saturated.tolist()
([[1.5, 0.0]], [0.5], [True])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from leadfollow.consensus.jit import inline, jit
from numpy.typing import ArrayLike, NDArray

from .errors import ConsensusInputError

__all__ = [
    "UnicycleRate",
    "body_position",
    "lookahead_point",
    "lookahead_rate_kernel",
    "unicycle_rate",
    "unicycle_rate_kernel",
]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class UnicycleRate:
    """Body rates of :func:`unicycle_rate`: ``velocity`` ``(N, 2)`` (``dx/dt``), ``turn_rate``
    ``(N,)`` (``dtheta/dt``), the saturated inputs ``v`` and ``omega`` ``(N,)``, the common
    factor ``scale`` in ``(0, 1]`` and ``saturated`` (``scale < 1``)."""

    velocity: Array
    turn_rate: Array
    v: Array
    omega: Array
    scale: Array
    saturated: NDArray[np.bool_]


def _planar(field: str, value: ArrayLike) -> Array:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConsensusInputError(field, value, "an array of numbers") from None
    if a.ndim != 2 or a.shape[1] != 2:
        raise ConsensusInputError(
            field, f"shape {a.shape}", "planar (N, 2) values: the unicycle model is 2-D only"
        )
    if not np.isfinite(a).all():
        raise ConsensusInputError(field, "non-finite entries", "finite numbers")
    return a


def _headings(value: ArrayLike, n: int) -> Array:
    try:
        th = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConsensusInputError("headings", value, "an array of angles") from None
    if th.shape != (n,) or not np.isfinite(th).all():
        raise ConsensusInputError("headings", f"shape {th.shape}", f"{n} finite angles")
    return th


def _positive(field: str, value: float, allow_inf: bool) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and value > 0
    if not ok or (not allow_inf and not math.isfinite(value)):
        raise ConsensusInputError(field, value, "a positive number" + ("" if allow_inf else
                                  " (finite)"))  # fmt: skip
    return float(value)


def _lookahead_offset(
    field: str, points: ArrayLike, headings: ArrayLike, lookahead: float
) -> tuple[Array, Array]:
    """The checked ``points`` and the offsets ``d [cos(theta), sin(theta)]``, both ``(N, 2)``."""
    p = _planar(field, points)
    th = _headings(headings, len(p))
    d = _positive("lookahead", lookahead, False)
    return p, d * np.stack([np.cos(th), np.sin(th)], axis=1)


def lookahead_point(positions: ArrayLike, headings: ArrayLike, lookahead: float) -> Array:
    """``p = x + d [cos(theta), sin(theta)]`` for every agent, ``(N, 2)``.

    Examples
    --------
    >>> lookahead_point([[1.0, 1.0]], [np.pi / 2], 0.5).round(12).tolist()
    [[1.0, 1.5]]
    """
    x, offset = _lookahead_offset("positions", positions, headings, lookahead)
    return x + offset


def body_position(points: ArrayLike, headings: ArrayLike, lookahead: float) -> Array:
    """The body ``x = p - d [cos(theta), sin(theta)]`` of look-ahead points ``p``, ``(N, 2)``.

    Examples
    --------
    It undoes :func:`lookahead_point`:

    >>> p = lookahead_point([[1.0, 1.0]], [np.pi / 2], 0.5)
    >>> body_position(p, [np.pi / 2], 0.5).round(12).tolist()
    [[1.0, 1.0]]
    """
    p, offset = _lookahead_offset("points", points, headings, lookahead)
    return p - offset


def unicycle_rate(
    headings: ArrayLike,
    u: ArrayLike,
    lookahead: float,
    max_speed: float = math.inf,
    max_turn_rate: float = math.inf,
) -> UnicycleRate:
    """Body rates that make the look-ahead points move with velocities ``u`` (saturated).

    Parameters
    ----------
    headings : array_like, shape (N,)
        ``theta`` of every agent.
    u : array_like, shape (N, 2)
        Commanded look-ahead velocities (the protocol's, after the safety filter).
    lookahead : float
        ``d > 0``.
    max_speed, max_turn_rate : float
        Limits on ``|v|`` and ``|omega|`` (``inf``: none).

    Returns
    -------
    UnicycleRate

    Examples
    --------
    >>> r = unicycle_rate([0.0], [[0.0, 1.0]], 0.5, max_turn_rate=1.0)
    >>> r.omega.tolist(), r.scale.tolist(), r.saturated.tolist()
    ([1.0], [0.5], [True])
    """
    uu = _planar("u", u)
    th = _headings(headings, len(uu))
    d = _positive("lookahead", lookahead, False)
    vmax = _positive("max_speed", max_speed, True)
    wmax = _positive("max_turn_rate", max_turn_rate, True)
    c, s = np.cos(th), np.sin(th)
    v = c * uu[:, 0] + s * uu[:, 1]
    w = (-s * uu[:, 0] + c * uu[:, 1]) / d
    av, aw = np.abs(v), np.abs(w)
    with np.errstate(divide="ignore"):
        scale = np.minimum(1.0, np.minimum(np.where(av > vmax, vmax / av, 1.0),
                                           np.where(aw > wmax, wmax / aw, 1.0)))  # fmt: skip
    v = v * scale
    w = w * scale
    vel = np.stack([v * c, v * s], axis=1)
    return UnicycleRate(vel, w, v, w, scale, scale < 1.0)


@inline
def _inputs(theta, ux, uy, lookahead, max_speed, max_turn_rate):
    """``cos, sin`` of ``theta``, the unsaturated ``v``, ``omega`` of ``(ux, uy)`` and the common
    factor ``s = min(1, max_speed / |v|, max_turn_rate / |omega|)`` (:func:`unicycle_rate`)."""
    c = math.cos(theta)
    s = math.sin(theta)
    v = c * ux + s * uy
    w = (-s * ux + c * uy) / lookahead
    f = 1.0
    if abs(v) > max_speed:
        f = min(f, max_speed / abs(v))
    if abs(w) > max_turn_rate:
        f = min(f, max_turn_rate / abs(w))
    return c, s, v, w, f


@jit
def unicycle_rate_kernel(theta, ut, lookahead, max_speed, max_turn_rate, out_xt, out_theta,
                         scale):  # fmt: skip
    """:func:`unicycle_rate` on axis-major arrays (compiled): ``ut`` and ``out_xt`` ``(2, N)``,
    ``theta``, ``out_theta`` and ``scale`` ``(N,)``. Returns the number of saturated agents.
    No validation.

    Examples
    --------
    >>> out, om, s = np.empty((2, 1)), np.empty(1), np.empty(1)
    >>> unicycle_rate_kernel(np.zeros(1), np.array([[3.0], [0.0]]), 0.5, 1.5, np.inf, out, om, s)
    1
    >>> out[:, 0].tolist(), s.tolist()
    ([1.5, 0.0], [0.5])
    """
    n = len(theta)
    count = 0
    for i in range(n):
        c, s, v, w, f = _inputs(theta[i], ut[0, i], ut[1, i], lookahead, max_speed, max_turn_rate)
        v = v * f
        w = w * f
        out_xt[0, i] = v * c
        out_xt[1, i] = v * s
        out_theta[i] = w
        scale[i] = f
        if f < 1.0:
            count += 1
    return count


@inline
def lookahead_rate_kernel(theta, ut, lookahead, max_speed, max_turn_rate, out_theta):
    """The look-ahead state's rates in place (compiled, inlined into the closed loop):
    ``ut`` ``(2, N)`` holds the commanded ``u`` and becomes ``dp/dt = s u``; ``out_theta``
    ``(N,)`` gets ``dtheta/dt = s omega`` (:func:`unicycle_rate`'s ``scale`` and ``turn_rate``,
    same formulas). Returns the number of saturated agents (``s < 1``). No validation.
    """
    count = 0
    for i in range(len(theta)):
        _, _, _, w, f = _inputs(theta[i], ut[0, i], ut[1, i], lookahead, max_speed, max_turn_rate)
        if f < 1.0:
            ut[0, i] *= f
            ut[1, i] *= f
            count += 1
        out_theta[i] = w * f
    return count
