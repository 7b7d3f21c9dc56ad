"""Reference integrator for linear delay-differential equations, and the consensus loops.

Used by ``tests/test_delay.py`` to check the delay margins of
:mod:`leadfollow.consensus.delay` in the time domain, independently of the product loop (the
benchmark, the notebook and ``figure gain`` find their onsets with
:func:`leadfollow.sim.delay_onset.delay_onset`, through ``leadfollow.simulate``).

**Scheme.** Fixed-step classical RK4 for ``z'(t) = f(z(t), z(t - tau))`` with the constant
initial function ``z(t) = z0`` for ``t <= 0``. The grid values ``z_n`` and their derivatives
``f_n`` (the first RK4 stage, computed before the later stages need it) go into a ring buffer
of ``ceil(tau/dt) + 2`` slots. A delayed value at a stage time ``t_n + c dt - tau``
(``c = 0, 1/2, 1``) lies at most at ``t_n`` when ``tau >= dt``, so it is always inside the
buffer, and it is interpolated in its cell ``[t_j, t_j+1]`` either

* ``"hermite"``: the cubic Hermite interpolant of ``z_j, f_j, z_j+1, f_j+1`` (error
  ``O(dt^4)``): the scheme keeps RK4's global order 4, or
* ``"linear"``: ``(1 - theta) z_j + theta z_j+1`` (error ``O(dt^2)``, entering each step with a
  weight dt): global order 2.

Both orders are measured in ``tests/test_delay.py`` against the exact piecewise-polynomial
solution of ``x' = -x(t - 1)`` (method of steps), with tau a multiple of dt so that the
derivative jumps of the solution (at t = 0, tau, 2 tau, ...) fall on the grid.

**The consensus loops** (one coordinate; the coordinates decouple), leader at rest at the origin
so the follower positions are the errors: the realisation of ``C(s)/s`` is the one of
:meth:`leadfollow.consensus.controller.Controller.loop_state_space`,
``z_i = (x_i, xi_i)``, ``z_i' = A_g z_i + B_g w_i``, with

* ``"all"``: ``w = -k H x(t - tau)``;
* ``"neighbors"``: ``w = -k (Delta x(t) - A_f x(t - tau))``, ``Delta = diag(deg_i + a_i0)``.

H and A_f may be ``scipy.sparse`` (the state is an ``(N, order + 1)`` array, one matrix
product per stage).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.consensus.controller import Controller
from numpy.typing import NDArray
from scipy import sparse

__all__ = ["DDERun", "consensus_rhs", "growth_rate", "is_unstable", "simulate_dde"]

Rhs = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]


def _max_abs(v: NDArray[np.float64]) -> float:
    return float(np.abs(v).max())


def _max_abs_states(v: NDArray[np.float64]) -> float:
    return float(np.abs(v[:, 1:]).max())


@dataclass(frozen=True)
class DDERun:
    """Samples of a run: times, the state norm ``max |z|`` and the final state."""

    t: NDArray[np.float64]
    norm: NDArray[np.float64]
    z: NDArray[np.float64]


def simulate_dde(
    rhs: Rhs,
    z0: NDArray[np.float64],
    tau: float,
    dt: float,
    t_end: float,
    *,
    interp: str = "hermite",
    record_every: int = 1,
    observe: Callable[[NDArray[np.float64]], float] | None = None,
) -> DDERun:
    """Integrate ``z' = rhs(z(t), z(t - tau))`` from the constant history ``z0`` to ``t_end``.

    ``observe(z)`` is the recorded norm (default ``max |z|``) every ``record_every`` steps.
    """
    if interp not in ("hermite", "linear"):
        raise ValueError(f"interp: got {interp!r}; expected 'hermite' or 'linear'")
    if tau != 0 and tau < dt * (1 - 1e-12):
        raise ValueError(f"tau: got {tau}; expected 0 or >= dt = {dt}")
    z = np.array(z0, dtype=float)
    steps = round(t_end / dt)
    slots = math.ceil(tau / dt) + 3
    hz = np.empty((slots, *z.shape))
    hf = np.empty((slots, *z.shape))
    hermite = interp == "hermite"

    def delayed(s: float) -> NDArray[np.float64]:
        if tau == 0:
            raise AssertionError("unreachable")  # pragma: no cover
        if s <= 0:
            return z0
        x = s / dt
        j = math.floor(x + 1e-9)
        th = x - j
        if th <= 1e-9:
            return hz[j % slots]
        a, b = hz[j % slots], hz[(j + 1) % slots]
        if not hermite:
            return (1 - th) * a + th * b
        fa, fb = hf[j % slots], hf[(j + 1) % slots]
        h00 = (1 + 2 * th) * (1 - th) ** 2
        h10 = th * (1 - th) ** 2
        h01 = th * th * (3 - 2 * th)
        h11 = th * th * (th - 1)
        return h00 * a + h10 * dt * fa + h01 * b + h11 * dt * fb

    obs = observe if observe is not None else _max_abs
    ts = [0.0]
    norms = [obs(z)]
    for n in range(steps):
        t = n * dt
        hz[n % slots] = z
        if tau == 0:
            k1 = rhs(z, z)
            k2 = rhs(z + 0.5 * dt * k1, z + 0.5 * dt * k1)
            k3 = rhs(z + 0.5 * dt * k2, z + 0.5 * dt * k2)
            k4 = rhs(z + dt * k3, z + dt * k3)
        else:
            k1 = rhs(z, delayed(t - tau))
            hf[n % slots] = k1
            d_half = delayed(t + 0.5 * dt - tau)
            k2 = rhs(z + 0.5 * dt * k1, d_half)
            k3 = rhs(z + 0.5 * dt * k2, d_half)
            k4 = rhs(z + dt * k3, delayed(t + dt - tau))
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (n + 1) % record_every == 0:
            ts.append((n + 1) * dt)
            norms.append(obs(z))
    return DDERun(np.array(ts), np.array(norms), z)


def consensus_rhs(
    controller: Controller,
    k: float,
    adjacency: Any,
    model: str = "all",
) -> Rhs:
    """The right-hand side of one coordinate of the follower loop (module docstring).

    ``adjacency`` is the (N + 1)-node adjacency (node 0 the leader), dense or sparse.
    """
    A = sparse.csr_array(adjacency, dtype=float)
    af = sparse.csr_array(A[1:, 1:])
    pin = np.asarray(A[1:, [0]].todense()).ravel()
    delta = np.asarray(af.sum(axis=1)).ravel() + pin
    ag, bg, _ = controller.loop_state_space()
    agt = ag.T.copy()
    bgt = bg.T.copy()  # (1, order + 1)
    if model == "all":
        H = sparse.csr_array(sparse.diags_array(delta) - af)

        def rhs_all(z: NDArray[np.float64], zd: NDArray[np.float64]) -> NDArray[np.float64]:
            w = -k * (H @ zd[:, 0])
            return z @ agt + w[:, None] * bgt

        return rhs_all
    if model == "neighbors":

        def rhs_nb(z: NDArray[np.float64], zd: NDArray[np.float64]) -> NDArray[np.float64]:
            w = -k * (delta * z[:, 0] - af @ zd[:, 0])
            return z @ agt + w[:, None] * bgt

        return rhs_nb
    raise ValueError(f"model: got {model!r}; expected 'all' or 'neighbors'")


def growth_rate(run: DDERun, start: float = 0.5) -> float:
    """Least-squares slope of ``log max|z|`` per period-free window over ``t >= start t_end``.

    The log-norm is first reduced to its running maximum over windows of 1/20 of the fitted
    span (the envelope of the oscillation), then fitted by a straight line.
    """
    sel = run.t >= start * run.t[-1]
    t, y = run.t[sel], np.log(np.maximum(run.norm[sel], 1e-300))
    n_win = 20
    edges = np.linspace(0, t.size, n_win + 1).astype(int)
    tc = np.array([t[a:b].mean() for a, b in itertools.pairwise(edges)])
    yc = np.array([y[a:b].max() for a, b in itertools.pairwise(edges)])
    return float(np.polyfit(tc, yc, 1)[0])


def is_unstable(
    controller: Controller,
    k: float,
    adjacency: Any,
    tau: float,
    *,
    model: str = "all",
    t_end: float = 40.0,
    steps_per_tau: int = 40,
    dt_max: float = 0.005,
    seed: int = 0,
) -> tuple[bool, float]:
    """``(unstable, growth rate)``: the envelope of the controller states grows.

    The observed norm is ``max |xi|`` over the controller states (a filtered consensus input,
    so a velocity-like quantity): a slowly decaying mode of a small eigenvalue lambda of H
    enters it with a weight ``k lambda``, so it does not mask the near-critical fast modes as
    it would in the positions. A static C(s) (no controller state) observes the positions.

    The step is ``tau / steps_per_tau`` (tau a multiple of it), at most ``dt_max`` (RK4's
    stability region must hold the controller's fast poles).
    """
    n = sparse.csr_array(adjacency).shape[0] - 1
    rng = np.random.default_rng(seed)
    z0 = np.zeros((n, controller.order + 1))
    z0[:, 0] = rng.uniform(-1.0, 1.0, n)
    dt = tau / max(steps_per_tau, math.ceil(tau / dt_max))
    rec = max(1, round(t_end / dt / 2000))
    rhs = consensus_rhs(controller, k, adjacency, model)
    observe = _max_abs_states if controller.order > 0 else _max_abs
    run = simulate_dde(rhs, z0, tau, dt, t_end, record_every=rec, observe=observe)
    rate = growth_rate(run)
    return rate > 0, rate
