"""Fixed-step explicit integrators, run-time sanity checks and an a-priori time-step bound.

The orchestrator (``leadfollow.sim.simulate``) owns the loop; this module provides one step of
explicit
Euler (order 1) or classical Runge-Kutta 4 (order 4) over a packed
:class:`leadfollow.sim.dynamics.State`
(or any float ndarray), :func:`check_finite` to stop a run whose state blew up, and
:func:`max_stable_dt_hint` / :func:`check_dt` to reject a time step that is certainly too large
for the stiff potential fields before the run starts.

Examples
--------
>>> import numpy as np
>>> f = lambda t, y: -y
>>> y = rk4_step(f, 0.0, np.array([1.0]), 0.1)
>>> round(float(y[0]), 8), round(float(np.exp(-0.1)), 8)
(0.9048375, 0.90483742)
>>> try:
...     check_finite(np.array([np.nan]), t=1.5)
... except SimulationError as err:
...     print(err)  # doctest: +NORMALIZE_WHITESPACE
state is not finite at t = 1.5 (1 non-finite entries); the step is likely too large
for the stiff repulsion: retry with a smaller dt
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np
from leadfollow.sim.dynamics import Params, State
from leadfollow.sim.errors import ScenarioError, SimulationError
from numpy.typing import NDArray

__all__ = [
    "EXPLODE_LIMIT",
    "DtHint",
    "check_dt",
    "check_finite",
    "dt_refusal",
    "euler_step",
    "max_stable_dt_hint",
    "rk4_step",
    "stability_limit",
]

Y = TypeVar("Y", State, NDArray[np.float64])

#: A state with a position coordinate beyond this (in absolute value) has exploded: the
#: threshold of :func:`check_finite` and of the compiled loop's test (``leadfollow.sim.stepper``).
EXPLODE_LIMIT = 1e6
Method = Literal["euler", "rk4"]


def _vec(y: State | NDArray[np.float64]) -> NDArray[np.float64]:
    return y.flat if isinstance(y, State) else y


def _wrap(like: Y, v: NDArray[np.float64]) -> Y:
    return like.like(v) if isinstance(like, State) else v


def _axpy(a: float, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a x + y`` in one new array (one allocation instead of two)."""
    out = np.multiply(x, a)
    out += y
    return out


def euler_step(f: Callable[[float, Y], Y], t: float, y: Y, dt: float) -> Y:
    """One explicit Euler step ``y + dt f(t, y)`` (order 1).

    Examples
    --------
    >>> euler_step(lambda t, y: -y, 0.0, np.array([1.0]), 0.1).tolist()
    [0.9]
    """
    return _wrap(y, _axpy(dt, _vec(f(t, y)), _vec(y)))


def rk4_step(f: Callable[[float, Y], Y], t: float, y: Y, dt: float) -> Y:
    """One classical Runge-Kutta step (order 4, four evaluations of ``f``).

    ``f(t, y)`` returns the derivative with ``y``'s type (``State`` or ndarray). Each stage is
    one vector operation on the packed ``flat`` vector; the blocks are views, not copies.

    Examples
    --------
    >>> y = rk4_step(lambda t, y: np.ones_like(y) * t, 0.0, np.zeros(1), 1.0)
    >>> y.tolist()  # integrates t exactly: 1/2
    [0.5]
    """
    y0 = _vec(y)
    h = 0.5 * dt
    k1 = _vec(f(t, y))
    k2 = _vec(f(t + h, _wrap(y, _axpy(h, k1, y0))))
    k3 = _vec(f(t + h, _wrap(y, _axpy(h, k2, y0))))
    k4 = _vec(f(t + dt, _wrap(y, _axpy(dt, k3, y0))))
    acc = k2 + k3
    acc *= 2.0
    acc += k1
    acc += k4
    acc *= dt / 6.0
    acc += y0
    return _wrap(y, acc)


def _positions(y: State | NDArray[np.float64]) -> NDArray[np.float64]:
    """The position part (x0 and x) of a packed state, or the whole array."""
    if isinstance(y, State):
        return y.flat[: y.dim * (1 + y.n)]
    return np.asarray(y, dtype=np.float64).ravel()


def check_finite(
    state: State | NDArray[np.float64],
    t: float,
    limit: float = EXPLODE_LIMIT,
    *,
    previous: State | NDArray[np.float64] | None = None,
    max_step: float | None = None,
    dt: float | None = None,
) -> None:
    """Raise :class:`SimulationError` if the state is non-finite or has exploded.

    Checks, in order: every entry finite; every position coordinate ``|x| <= limit``; and, if
    ``previous`` and ``max_step`` are given, no position moved more than ``max_step`` in the
    step (a jump larger than the repulsion cut-off ``d_b`` can tunnel through a neighbour or an
    obstacle, so ``max_step = d_b`` is a sane choice). The message names ``t`` and, when ``dt``
    is given, suggests half of it.

    Examples
    --------
    >>> check_finite(np.array([1.0, 2.0]), t=0.0)
    >>> try:
    ...     check_finite(np.array([3e6]), t=2.0, dt=0.01)
    ... except SimulationError as err:
    ...     print(err)  # doctest: +NORMALIZE_WHITESPACE
    state exploded at t = 2 (max |x| = 3e+06 > 1e+06); the step is likely too large for the
    stiff repulsion: retry with a smaller dt (e.g. 0.005 instead of 0.01)
    """
    hint = "the step is likely too large for the stiff repulsion: retry with a smaller dt"
    if dt is not None:
        hint += f" (e.g. {dt / 2:.3g} instead of {dt:.3g})"
    flat = state.flat if isinstance(state, State) else np.asarray(state, dtype=np.float64)
    if not np.all(np.isfinite(flat)):
        bad = int(np.count_nonzero(~np.isfinite(flat)))
        what = f"state is not finite at t = {t:.6g} ({bad} non-finite entries)"
        raise SimulationError(f"{what}; {hint}", what=what)
    pos = _positions(state)
    top = float(np.max(np.abs(pos))) if pos.size else 0.0
    if top > limit:
        what = f"state exploded at t = {t:.6g} (max |x| = {top:.3g} > {limit:.3g})"
        raise SimulationError(f"{what}; {hint}", what=what)
    if previous is not None and max_step is not None:
        old = _positions(previous)
        if old.shape != pos.shape:
            raise SimulationError(f"state changed shape at t = {t:.6g}: {old.shape} -> {pos.shape}")
        if isinstance(state, State):  # axis-major blocks: (d, 1 + N) with the leader first
            delta = (state.flat[: state.dim * (1 + state.n)] - old)[state.dim :]
            moved = delta.reshape(state.dim, state.n)
            lead = state.x0 - previous.x0  # type: ignore[union-attr]
            jump = max(float(np.sqrt((lead * lead).sum())), _max_norm(moved))
        else:  # a plain vector: each entry is its own coordinate
            jump = float(np.abs(pos - old).max(initial=0.0))
        if jump > max_step:
            what = f"an agent jumped {jump:.3g} > {max_step:.3g} in one step at t = {t:.6g}"
            raise SimulationError(f"{what}; {hint}", what=what)


def _max_norm(cols: NDArray[np.float64]) -> float:
    """Largest Euclidean norm over the columns of a (d, N) array (0 for N = 0)."""
    if cols.shape[1] == 0:
        return 0.0
    sq = cols[0] * cols[0]
    for a in range(1, cols.shape[0]):
        sq += cols[a] * cols[a]
    return float(np.sqrt(sq.max()))


def _rk_poly(z: NDArray[np.complex128], method: Method) -> NDArray[np.complex128]:
    if method == "euler":
        return 1 + z
    return 1 + z * (1 + z / 2 * (1 + z / 3 * (1 + z / 4)))


def stability_limit(lam: complex, method: Method = "rk4") -> float:
    """Largest ``h`` with ``|R(h' lam)| <= 1`` for all ``0 < h' <= h`` (explicit method ``R``).

    ``inf`` for ``Re lam >= 0`` (not a stiffness limit: a marginal or growing physical mode).
    On the negative real axis this is ``2/|lam|`` (Euler) and ``2.785/|lam|`` (RK4).

    Examples
    --------
    >>> round(stability_limit(-1.0, "euler"), 6), round(stability_limit(-1.0, "rk4"), 3)
    (2.0, 2.785)
    >>> round(stability_limit(-1 + 10j, "euler"), 5)  # 2 sigma / |lam|^2
    0.0198
    """
    return float(_stability_limits(np.array([lam]), method)[0])


def _stability_limits(lams: NDArray[np.complex128], method: Method) -> NDArray[np.float64]:
    """Vectorised :func:`stability_limit`: grid search along each ray, then bisection."""
    lams = np.asarray(lams, dtype=np.complex128)
    out = np.full(lams.shape, np.inf)
    neg = lams.real < 0
    if not neg.any():
        return out
    lv = lams[neg]
    u = lv / np.abs(lv)  # ray directions; |z| = h |lam|
    grid = np.linspace(0.0, 4.0, 2001)[1:]  # both regions lie within |z| < 3
    tol = 1.0 + 1e-13
    bad = np.abs(_rk_poly(grid[None, :] * u[:, None], method)) > tol
    has = bad.any(axis=1)
    k = np.argmax(bad, axis=1)
    hi = np.where(has, grid[k], grid[-1])
    lo = np.where(has, np.where(k > 0, grid[np.maximum(k - 1, 0)], 0.0), grid[-1])
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        b = np.abs(_rk_poly(mid * u, method)) > tol
        hi = np.where(b, mid, hi)
        lo = np.where(b, lo, mid)
    out[neg] = lo / np.abs(lv)
    return out


@dataclass(frozen=True)
class DtHint:
    """A-priori step bound and the linearised rates it came from (all in 1/s).

    Honest caveats: this is a linearisation at assumed worst-case distances, not a bound. The
    real minimum separation depends on the run (initial spawn, gains); closer encounters are
    stiffer (the pair rate grows like ``1/s^3``), so a run can still blow up below the hint —
    :func:`check_finite` catches that. Conversely the hint is conservative when agents never
    get that close. Accuracy (not just stability) may need a smaller step. Checked on two
    followers pinned to a static leader, started at their equilibrium separation ``s*`` and
    perturbed, with ``min_separation=s*``: RK4 and Euler were stable at 0.95x the hint and
    unstable at 1.25x for k = 1, 5, 20; at k = 20 already at 1.05x, because the consensus
    stiffness adds to the repulsion's and the hint takes the minimum, not the sum.
    """

    dt: float
    method: str
    limiting: str
    rate_pair: float
    rate_obstacle: float
    rate_consensus: float
    rate_leader: float


def _g_prime(s: float, cutoff: float) -> float:
    """|d/ds| of the repulsion magnitude (1/s - 1/cutoff)/s."""
    return 2.0 / s**3 - 1.0 / (cutoff * s**2)


def max_stable_dt_hint(
    params: Params,
    n_followers: int,
    *,
    method: Method = "rk4",
    max_degree: int | None = None,
    min_separation: float | None = None,
    min_clearance: float | None = None,
    close_neighbours: int = 1,
    max_lambda: float | None = None,
) -> DtHint:
    """Estimate the largest stable step from the stiffest linearised modes of the closed loop.

    The estimate is the minimum of :func:`stability_limit` over four eigenvalue families:

    * pair repulsion at separation ``s = min_separation`` (default ``d_b / 2``): the radial
      rate ``-2 mu_b |g'(s)|``, ``g(s) = (1/s - 1/d_b)/s``, times ``close_neighbours``;
    * obstacle repulsion at clearance ``min_clearance`` (default ``d_c / 2``): ``-mu_c |g'|``,
      from the obstacles' surfaces and, with walls (``params.walls``), the box faces;
    * consensus + controller: the eigenvalues of the per-mode closed loop
      ``[[-k lam D, -k C], [lam B, A]]`` for ``lam`` in ``[0, min(N + 1, 2 max_degree + 1,
      max_lambda)]`` (every graph on N followers; Gershgorin on ``H = L + D0``; what the run's
      gain guard lets through, ``GM / k``, unless the guard is off);
    * the leader: ``-gamma leader_gain``.
    The ``lam`` grid: 17 points and its end; ``Re >= 0`` sets no limit. Promises: :class:`DtHint`.

    Examples
    --------
    >>> p = Params.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0, d_c=2.0,
    ...     mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
    >>> h = max_stable_dt_hint(p, 4)
    >>> h.limiting, round(h.rate_pair, 1), round(h.dt, 5)
    ('pair repulsion', 240.0, 0.01161)
    """
    if n_followers < 0:
        raise ScenarioError("n_followers", n_followers, "a non-negative integer")
    if method not in ("euler", "rk4"):
        raise ScenarioError("method", method, "'euler' or 'rk4'")
    rate_b, rate_c = _repulsion_rates(
        params, n_followers, min_separation, min_clearance, close_neighbours
    )
    rate_l = params.gamma * params.leader_gain
    lam_cap = _lambda_cap(n_followers, max_degree, max_lambda)
    cons_dt, cons_rate = _consensus_limit(params, lam_cap, method)
    limits = {
        "pair repulsion": stability_limit(-rate_b, method) if rate_b > 0 else np.inf,
        "obstacle repulsion": stability_limit(-rate_c, method) if rate_c > 0 else np.inf,
        "leader": stability_limit(-rate_l, method),
        "consensus/controller": cons_dt,
    }
    limiting = min(limits, key=limits.__getitem__)
    return DtHint(
        dt=float(limits[limiting]),
        method=method,
        limiting=limiting,
        rate_pair=rate_b,
        rate_obstacle=rate_c,
        rate_consensus=cons_rate,
        rate_leader=rate_l,
    )


def _repulsion_rates(
    params: Params,
    n_followers: int,
    min_separation: float | None,
    min_clearance: float | None,
    close_neighbours: int,
) -> tuple[float, float]:
    """The linearised pair and obstacle (or wall) repulsion rates at the closest approach.

    Pair repulsion is 0 for fewer than two followers, ``mu_b = 0`` or ``safety = "cbf"`` (the
    filter in place of the followers' potential fields), obstacle repulsion without obstacles
    and walls or with ``mu_c = 0`` (kept under ``"cbf"``: the leader's ``u_c,0``).
    """
    s = params.d_b / 2 if min_separation is None else float(min_separation)
    c = params.d_c / 2 if min_clearance is None else float(min_clearance)
    if not s > 0:
        raise ScenarioError("min_separation", min_separation, "a positive number")
    if not c > 0:
        raise ScenarioError("min_clearance", min_clearance, "a positive number")
    rate_b = 2.0 * params.mu_b * max(_g_prime(s, params.d_b), 0.0) * max(close_neighbours, 1)
    if n_followers < 2 or not getattr(params, "follower_apf", True):
        rate_b = 0.0  # no pair to repel (or the CBF filter alone: no pair repulsion)
    surfaces = len(params.centers) > 0 or params.walls is not None
    rate_c = params.mu_c * max(_g_prime(c, params.d_c), 0.0) if surfaces else 0.0
    return rate_b, rate_c


def _lambda_cap(n_followers: int, max_degree: int | None, max_lambda: float | None) -> float:
    """The largest lambda_max(H) the consensus modes are checked up to."""
    lam_max = float(n_followers + 1)
    if max_degree is not None:
        lam_max = min(lam_max, 2.0 * max_degree + 1.0)
    if max_lambda is not None:
        if not max_lambda > 0:
            raise ScenarioError("max_lambda", max_lambda, "a positive number")
        lam_max = min(lam_max, float(max_lambda))
    return lam_max


def _consensus_limit(params: Params, lam_max: float, method: Method) -> tuple[float, float]:
    """``(dt, |rate|)`` of the stiffest per-mode closed-loop eigenvalue, lambda in [0, lam_max]."""
    nc = params.nc
    lams = np.unique(np.r_[np.linspace(0.0, lam_max, 17), lam_max])
    m = np.zeros((len(lams), nc + 1, nc + 1))
    m[:, 0, 0] = -params.k * lams * params.D[0, 0]
    m[:, 0, 1:] = -params.k * params.C[0]
    m[:, 1:, 0] = lams[:, None] * params.B[:, 0]
    m[:, 1:, 1:] = params.A
    evs = np.asarray(np.linalg.eigvals(m).ravel(), dtype=np.complex128)
    hs = _stability_limits(evs, method)
    best = int(np.argmin(hs))
    return float(hs[best]), float(abs(evs[best]))


def dt_refusal(
    dt: float,
    hint: DtHint,
    min_separation: float | None = None,
    min_clearance: float | None = None,
) -> str | None:
    """What a ``dt`` above ``hint.dt`` is refused with (the ``expected`` text), or None.

    Examples
    --------
    >>> h = DtHint(0.01, "rk4", "leader", 0.0, 0.0, 0.0, 3.0)
    >>> dt_refusal(0.005, h) is None, dt_refusal(0.1, h)
    (True, 'at most 0.01 for rk4 (leader has rate 3/s)')
    """
    if not dt > hint.dt:
        return None
    rate = {
        "pair repulsion": hint.rate_pair,
        "obstacle repulsion": hint.rate_obstacle,
        "consensus/controller": hint.rate_consensus,
        "leader": hint.rate_leader,
    }[hint.limiting]
    where = {
        "pair repulsion": " at separation "
        + ("d_b/2" if min_separation is None else f"{min_separation:g}"),
        "obstacle repulsion": " at clearance "
        + ("d_c/2" if min_clearance is None else f"{min_clearance:g}"),
    }.get(hint.limiting, "")
    return f"at most {hint.dt:.3g} for {hint.method} ({hint.limiting}{where} has rate {rate:.3g}/s)"


def check_dt(dt: float, params: Params, n_followers: int, **kwargs: object) -> DtHint:
    """Reject ``dt`` above :func:`max_stable_dt_hint` with a one-line :class:`ScenarioError`.

    Examples
    --------
    >>> p = Params.from_transfer_function([1.0], [1.0, 1.0], k=1.0, rho=6.0, d_b=2.0, d_c=2.0,
    ...     mu_b=80.0, mu_c=80.0, gamma=0.2, leader_gain=1.0)
    >>> try:
    ...     check_dt(0.1, p, 4)
    ... except ScenarioError as err:
    ...     print(err)  # doctest: +NORMALIZE_WHITESPACE
    dt: got 0.1; expected at most 0.0116 for rk4 (pair repulsion at separation d_b/2 has
    rate 240/s)
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ScenarioError("dt", dt, "a positive finite number")
    hint = max_stable_dt_hint(params, n_followers, **kwargs)  # type: ignore[arg-type]
    why = dt_refusal(
        dt,
        hint,
        kwargs.get("min_separation"),  # type: ignore[arg-type]
        kwargs.get("min_clearance"),  # type: ignore[arg-type]
    )
    if why is not None:
        raise ScenarioError("dt", dt, why)
    return hint
