"""The runtime gain guard: ``k lambda_max(H(t)) < GM`` on every graph a run reaches.

``leadfollow.sim.simulate``'s module docstring says what it guarantees; :class:`GainGuard` is the
Python side of it (both step loops call it; the compiled loop only when its own fused bound
reaches ``GM / k``), :data:`EXACT_GUARD_N` the number of followers up to which both loops
compute ``lambda_max(H(t))`` exactly at every step.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from leadfollow.consensus.graph import (
    extreme_eigenvalues,
    gershgorin_bound,
    graph_change_bound,
    grounded_from_pairs,
)
from leadfollow.consensus.neighbors import CandidatePairs, leader_links, radius_pairs
from leadfollow.sim.errors import SimulationError
from numpy.typing import NDArray

__all__ = ["EXACT_GUARD_N", "GainGuard"]

#: Up to this many followers the gain guard computes lambda_max(H(t)) exactly each step (both
#: loops: :class:`GainGuard` and the compiled loop of ``leadfollow.sim.stepper``).
EXACT_GUARD_N = 64


class GainGuard:
    """Checks ``k lambda_max(H(t)) < GM`` for each graph the run reaches (module docstring).

    Cheap bounds first (Gershgorin, then the last exact graph plus Weyl's bound on the edge
    changes); an exact lambda_max only when both reach GM / k. Above ``EXACT_GUARD_N``
    followers the first test is Gershgorin on the Verlet candidate graph (every pair within
    ``rho + skin``, a superset of the rho-graph while the list is exact, with ``a_i0 <= 1``),
    computed once per list rebuild: while it stays below GM / k a step costs nothing.
    With the relay (``control.leader_info = "relay"``) the graph checked is
    ``H_relay = L + diag(pinned)`` (every diagonal entry is still at most 1).

    Examples
    --------
    >>> import numpy as np
    >>> g = GainGuard(2, k=1.0, gm=10.0, rho=2.0, allow=False)
    >>> g.check(0.0, np.array([[0.0, 0.0], [1.0, 0.0]]), np.zeros(2), None)
    >>> round(g.worst, 6)  # both pinned, one edge: H = [[2, -1], [-1, 2]], lambda_max = 3
    0.3
    """

    def __init__(self, n: int, k: float, gm: float, rho: float, allow: bool) -> None:
        self.n, self.k, self.gm, self.rho, self.allow = n, k, gm, rho, allow
        self.limit = gm / k if math.isfinite(gm) else math.inf  # lambda_max must stay below
        self.ref: tuple[Any, Any, Any] | None = None
        self.ref_lam = math.inf
        self.worst, self.worst_t = 0.0, 0.0
        self.exact_solves = 0
        self.first_unstable: float | None = None
        self._cand_id: int | None = None
        self._cand_bound = math.inf
        self.delay, self.delay_limit = 0.0, math.inf
        self.controller: Any = None
        self.first_delay_unstable: float | None = None
        self.observer_gain, self.observer_limit = 0.0, math.inf

    def set_observer_delay(self, delay: float, gamma_v: float) -> None:
        """Also stop at a graph on which the observer's error ``e' = -gamma_v H e(t - tau)``
        ("all" model) is unstable: ``lambda_max(H) >= pi / (2 gamma_v tau)``, with the same
        lambda_max bound as the gain; the guard's limit becomes the smaller one."""
        self.delay, self.observer_gain = float(delay), float(gamma_v)
        self.observer_limit = math.pi / (2.0 * gamma_v * delay)
        self.limit = min(self.limit, self.observer_limit)

    def _observer_check(self, t: float, lam: float) -> None:
        """Stop (or warn once with ``allow``) at a graph the delay destabilises the observer on."""
        if self.allow and self.first_delay_unstable is not None:
            return
        tau = math.pi / (2.0 * self.observer_gain * lam)
        why = (
            f"t = {t:.4g} s: the graph the run reached has lambda_max(H) = {lam:.4g}, so the "
            f"observer's delay margin pi/(2 gamma_v lambda_max) = {tau:.4g} s <= control.delay "
            f"= {self.delay:g} s: its estimate is unstable with this delay on that graph"
        )
        if not self.allow:
            raise SimulationError(
                why + "; lower control.delay or control.observer_gain, or pass "
                "--allow-unstable-gain to record it and go on"
            )
        self.first_delay_unstable = t
        warnings.warn(f"running on: {why}", RuntimeWarning, stacklevel=3)
        self.limit = self.gm / self.k if math.isfinite(self.gm) else math.inf  # recorded

    def set_delay(self, delay: float, k_tau: float, controller: Any) -> None:
        """Also stop at a graph whose delay margin ("all" model) is at or below ``delay``:
        ``T`` is non-increasing in ``k lambda`` (``leadfollow.consensus.delay``), so that is
        every graph with ``lambda_max >= K_tau / k`` (``k_tau`` from
        :func:`leadfollow.consensus.delay.critical_gain_for_delay`); the guard's limit
        becomes the smaller of ``GM / k`` and ``K_tau / k``."""
        self.delay, self.controller = float(delay), controller
        self.delay_limit = k_tau / self.k
        self.limit = min(self.limit, self.delay_limit)

    def _delay_check(self, t: float, lam: float) -> None:
        """Stop (or warn once with ``allow``) at a graph the delay destabilises."""
        from leadfollow.sim.delay_check import graph_delay_margin

        if self.allow and self.first_delay_unstable is not None:
            return  # warned already: the margin is not recomputed at every step

        tau, exact = graph_delay_margin(self.controller, self.k, lam)
        why = (
            f"t = {t:.4g} s: the graph the run reached has lambda_max(H) = {lam:.4g}, so its "
            f"delay margin tau* = {tau:.4g} s{'' if exact else ' (a guaranteed lower bound)'} "
            f"<= control.delay = {self.delay:g} s: that graph is unstable with this delay "
            "when frozen"
        )
        if not self.allow:
            raise SimulationError(
                why + "; lower control.delay or control.k, or pass --allow-unstable-gain to "
                "record it and go on"
            )
        if self.first_delay_unstable is None:
            self.first_delay_unstable = t
            warnings.warn(f"running on: {why}", RuntimeWarning, stacklevel=3)
            self.limit = self.gm / self.k if math.isfinite(self.gm) else math.inf  # recorded

    def _candidate_bound(self, cand: CandidatePairs) -> float:
        if id(cand) != self._cand_id:
            self._cand_id = id(cand)
            self._cand_bound = gershgorin_bound(self.n, cand.i, cand.j, np.ones(self.n))
        return self._cand_bound

    def _record(self, ratio: float, t: float) -> None:
        if ratio > self.worst:
            self.worst, self.worst_t = ratio, t

    def check(
        self,
        t: float,
        x: NDArray[np.float64],
        x0: NDArray[np.float64],
        cand: Any,
        pinned: NDArray[np.bool_] | None = None,
    ) -> None:
        """Check the graph of ``x`` (``pinned``: the relay's pinned followers, the diagonal of
        ``H_relay = L + diag(pinned)``; default the leader links ``a_i0`` of ``x0``)."""
        if self.limit == math.inf:
            return
        verlet = isinstance(cand, CandidatePairs) and cand.exact_for(x, self.rho)
        if self.n > EXACT_GUARD_N and verlet:
            lam = self._candidate_bound(cand)
            if lam < self.limit:
                self._record(self.k * lam / self.gm, t)
                return
        pairs = cand.pairs_within(x, self.rho) if verlet else None
        if pairs is None:
            pairs = radius_pairs(x, self.rho)
        diag = leader_links(x, x0, self.rho) if pinned is None else pinned
        graph = (pairs.i, pairs.j, diag)
        lam = gershgorin_bound(self.n, *graph)
        if self.n <= EXACT_GUARD_N:  # a tiny dense eigvalsh: report the exact ratio
            lam = float(np.linalg.eigvalsh(grounded_from_pairs(self.n, *graph, dense=True))[-1])
        if lam >= self.limit and self.ref is not None:
            lam = min(lam, self.ref_lam + graph_change_bound(self.n, self.ref, graph))
        if lam >= self.limit:
            h = grounded_from_pairs(self.n, *graph)
            lam = extreme_eigenvalues(h, smallest=False).lambda_max
            self.ref, self.ref_lam = graph, lam
            self.exact_solves += 1
        if lam >= self.delay_limit:  # exact here (lam >= limit): the delay's own bound
            self._delay_check(t, lam)
        if lam >= self.observer_limit:  # exact here too: the observer's
            self._observer_check(t, lam)
        ratio = self.k * lam / self.gm
        self._record(ratio, t)
        if ratio < 1:
            return
        why = (
            f"t = {t:.4g} s: the graph the run reached has lambda_max(H) = {lam:.4g}, so its "
            f"k* = GM/lambda_max = {self.gm / lam:.4g} <= k = {self.k:g}: that graph is "
            "unstable when frozen"
        )
        if not self.allow:
            raise SimulationError(
                why + "; lower control.k or pass --allow-unstable-gain to record it and go on"
            )
        if self.first_unstable is None:
            self.first_unstable = t
            warnings.warn(f"running on: {why}", RuntimeWarning, stacklevel=3)
