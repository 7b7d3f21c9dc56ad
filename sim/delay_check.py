"""The delay margin of a scenario: ``tau*`` on its initial graph, next to k*.

:func:`delay_report` composes :mod:`leadfollow.consensus.delay` for ``scenario check``,
``leadfollow gain``, ``simulate``'s gain line, the admission (a delay at or above the initial
graph's ``tau*`` is refused like a gain at or above k*) and the runtime guard
(:class:`leadfollow.sim.guard.GainGuard`).

What each model's figure is:

* ``"all"`` (:func:`~leadfollow.consensus.delay.delay_margin`): ``tau*(graph)``, the minimum
  over the eigenvalues of H of the delay margin of ``k lambda C(s) e^{-s tau} / s``, exact
  from the crossover polynomial (``exact`` False: a guaranteed lower bound, when only the
  extremes of the spectrum are known and the margin is not monotone in lambda). At
  ``k = k*`` it is 0 for every graph (the lambda_max mode is on the axis already at
  ``tau = 0``); the graph-independent figure is the margin at ``k = k*/2``, ``T(GM/2)``, the
  same for every graph and N. ``k_max`` is the largest k for which the scenario's delay is
  stable on the initial graph, ``K_tau / lambda_max`` with ``K_tau`` from
  :func:`~leadfollow.consensus.delay.critical_gain_for_delay` (guaranteed whatever the shape
  of the margin in lambda): the runtime guard stops a run on any visited graph with
  ``k lambda_max >= K_tau``.
* ``"neighbors"``: a regular follower graph with every follower pinned alike separates into
  modes (:func:`~leadfollow.consensus.delay.neighbors_modal_margin`, exact); any other graph
  gets the sufficient condition of
  :func:`~leadfollow.consensus.delay.neighbors_delay_independent` (stable for every delay),
  a *bound*: failing it certifies nothing, so such a delay is reported, not refused, and the
  runtime guard does not check this model.

Examples
--------
>>> from leadfollow.consensus.controller import Controller
>>> from leadfollow.consensus.graph import adjacency_from_edges
>>> A = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])
>>> r = delay_report(Controller([1.0], [0.0025, 0.1, 1.0]), 1.5, A, 0.1, "all")
>>> round(r.tau_star, 5), r.exact, r.ok, round(r.k_max, 4)
(0.21692, True, True, 2.6494)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.delay import (
    critical_gain_for_delay,
    delay_margin,
    delay_margin_bound,
    graph_independent_margin,
    neighbors_delay_independent,
    neighbors_modal_margin,
)
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.gain import gain_margin
from leadfollow.consensus.graph import grounded_laplacian, grounded_laplacian_sparse
from leadfollow.consensus.sni import sni_test
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse import csgraph

__all__ = [
    "DelayReport",
    "delay_lines",
    "delay_report",
    "graph_delay_margin",
    "observer_delay_margin",
    "relay_adjacency",
]


@dataclass(frozen=True)
class DelayReport:
    """The delay analysis of one C(s), k, graph and delay (module docstring).

    Attributes
    ----------
    delay : float
        The scenario's ``tau``.
    model : {"all", "neighbors"}
    k : float
    tau_star : float
        ``"all"``: tau*(graph) at k; ``"neighbors"``: the exact modal margin (regular pinned
        graph) or the certified bound (``inf`` when stable for every delay, 0 when nothing is
        certified).
    exact : bool
        ``tau_star`` is exact (else a guaranteed lower bound).
    lambda_max : float
    k_star : float
        ``GM / lambda_max``.
    tau_at_k_star : float
        0.0 ("all"): the margin at k = k*, for every graph.
    tau_half_k_star : float
        The margin at ``k = k*/2`` on every graph and N: ``T(GM/2)``, C(s) only.
    k_tau : float
        ``K_tau``: every mode with ``k lambda < K_tau`` keeps the delay stable (GM for tau = 0).
    k_max : float
        ``K_tau / lambda_max``: the largest k for which the delay is stable on this graph.
    ok : bool
        ``delay < tau_star``.
    note : str
        How ``tau_star`` was obtained.
    leader_info : str
        ``"direct"``, ``"observer"`` or ``"relay"``; with the relay every figure above is of
        ``H_relay = L + D_pinned`` (:func:`relay_adjacency`).
    observer_tau : float or None
        The observer's delay margin (None outside the observer): "all",
        ``pi / (2 gamma_v lambda_max(H))`` (exact on the fixed graph); "neighbors", ``inf``
        when every follower has a path to the leader (stable for every delay, exact), 0 when
        not (the unreachable estimates never converge to ``u_0``).
    observer_ok : bool
        ``delay < observer_tau`` (True outside the observer).
    observer_note : str
    """

    delay: float
    model: str
    k: float
    tau_star: float
    exact: bool
    lambda_max: float
    k_star: float
    tau_at_k_star: float
    tau_half_k_star: float
    k_tau: float
    k_max: float
    ok: bool
    note: str
    leader_info: str = "direct"
    observer_tau: float | None = None
    observer_ok: bool = True
    observer_note: str = ""


def _neighbors(c: Controller, k: float, A: Any) -> tuple[float, bool, str]:
    if sparse.issparse(A):
        return 0.0, False, "not computed above the dense limit (a bound would need every delta_i)"
    try:
        m = neighbors_modal_margin(c, k, A)
        return m.tau, True, "exact: a regular graph with every follower pinned (modes separate)"
    except ConsensusInputError:
        pass
    cert = neighbors_delay_independent(c, k, A)
    if cert.certified:
        return math.inf, False, "a bound: " + cert.reason
    return 0.0, False, f"a bound: nothing certified ({cert.reason})"


def delay_report(
    controller: Controller,
    k: float,
    adjacency: Any,
    delay: float,
    model: str,
    *,
    leader_info: str = "direct",
    observer_gain: float = 1.0,
) -> DelayReport | None:
    """The :class:`DelayReport` of an SNI ``controller`` (None otherwise, or for an infinite
    gain margin or an unpinned graph: the gain check refuses those first).

    ``adjacency`` is the (N + 1)-node adjacency, leader first (dense, or ``scipy.sparse``
    above the dense limit: only the extremes of H's spectrum are used). ``"relay"``: the
    figures are H_relay's; ``"observer"``: its margin (gain ``observer_gain``) is added."""
    if leader_info == "relay":
        adjacency = relay_adjacency(adjacency)
    if not sni_test(controller).is_sni:
        return None
    gm = gain_margin(controller).gm
    H = _grounded(adjacency)
    if not math.isfinite(gm) or H.shape[0] == 0:
        return None
    dm = delay_margin(controller, k, H)
    if dm.k_star <= 0:
        return None
    half = graph_independent_margin(controller, 0.5).tau_bound
    k_tau = gm if delay == 0 else critical_gain_for_delay(controller, delay, rtol=1e-7)
    if model == "all":
        tau, exact = dm.tau, dm.exact
        note = (
            f"exact, lambda = {dm.lambda_binding:.6g} binds"
            if exact and dm.lambda_binding is not None
            else "a guaranteed lower bound (only the extremes of H's spectrum are known)"
        )
    else:
        tau, exact, note = _neighbors(controller, k, adjacency)
    return DelayReport(
        delay=float(delay),
        model=model,
        k=float(k),
        tau_star=float(tau),
        exact=bool(exact),
        lambda_max=float(dm.lambda_max),
        k_star=float(dm.k_star),
        tau_at_k_star=float(dm.tau_at_k_star),
        tau_half_k_star=float(half),
        k_tau=float(k_tau),
        k_max=float(k_tau / dm.lambda_max),
        ok=bool(delay < tau),
        note=note,
        leader_info=leader_info,
        **(
            _observer(adjacency, dm.lambda_max, delay, model, observer_gain)
            if leader_info == "observer"
            else {}
        ),
    )


def _grounded(adjacency: Any) -> Any:
    """H of the (N + 1)-node adjacency (sparse in, sparse out)."""
    if sparse.issparse(adjacency):
        return grounded_laplacian_sparse(adjacency)
    return grounded_laplacian(np.asarray(adjacency, dtype=float))


def _reachable(adjacency: Any) -> NDArray[np.bool_]:
    """Followers with a path to the leader (node 0) in the (N + 1)-node adjacency."""
    a = sparse.csr_array(adjacency)
    _, lab = csgraph.connected_components(a, directed=False)
    return np.asarray(lab[1:] == lab[0])


def relay_adjacency(adjacency: Any) -> Any:
    """The relay's graph as an (N + 1)-node adjacency: the leader linked to every follower
    with a path to it, so that its grounded Laplacian is ``H_relay = L + D_pinned``
    (dense in, dense out; sparse in, sparse out).

    Examples
    --------
    >>> from leadfollow.consensus.graph import adjacency_from_edges
    >>> relay_adjacency(adjacency_from_edges(4, [(0, 1), (1, 2)]))[0].tolist()
    [0.0, 1.0, 1.0, 0.0]
    """
    pin = _reachable(adjacency).astype(float)
    if sparse.issparse(adjacency):
        a = sparse.lil_array(adjacency, dtype=float)
        a[0, 1:] = pin
        a[1:, 0] = pin
        return sparse.csr_array(a)
    a = np.array(adjacency, dtype=float)
    a[0, 1:] = pin
    a[1:, 0] = pin
    return a


def observer_delay_margin(gamma_v: float, lambda_max: float) -> float:
    """The observer's delay margin, "all" model: ``e' = -gamma_v H e(t - tau)`` is stable iff
    ``tau < pi / (2 gamma_v lambda_max(H))`` (Olfati-Saber & Murray 2004; exact on a fixed
    graph, every mode ``s + gamma_v lambda e^{-s tau}`` loses stability at
    ``tau = pi / (2 gamma_v lambda)``, the largest ``lambda`` first).

    Examples
    --------
    >>> round(observer_delay_margin(2.0, math.pi), 6)
    0.25
    """
    return math.pi / (2.0 * gamma_v * lambda_max) if lambda_max > 0 else math.inf


def _observer(adjacency: Any, lam: float, delay: float, model: str, g: float) -> dict[str, Any]:
    """The observer's fields of :class:`DelayReport` (module docstring)."""
    if model == "all":
        tau = observer_delay_margin(g, lam)
        note = (
            f"e' = -gamma_v H e(t - tau): stable iff tau < pi/(2 gamma_v lambda_max) = "
            f"pi/(2 x {g:g} x {lam:.4g}) (exact on the fixed graph)"
        )
    else:
        cut = int(np.count_nonzero(~_reachable(adjacency)))
        tau = math.inf if cut == 0 else 0.0
        note = (
            "e' = -gamma_v[(D + P) e - A e(t - tau)], a positive delay system: stable for "
            "every tau since -H is Hurwitz (every follower has a path; exact)"
            if cut == 0
            else f"{cut} followers have no path to the leader: their estimates never "
            "converge to u_0 (bounded, not asymptotically stable)"
        )
    return {"observer_tau": tau, "observer_ok": bool(delay < tau), "observer_note": note}


def graph_delay_margin(controller: Controller, k: float, lam: float) -> tuple[float, bool]:
    """``(tau*, exact)`` of a graph known by ``lambda_max <= lam`` ("all" model): the
    guaranteed ``T(k lam)``, exact (the lambda_max mode binds) when the margin is monotone."""
    b = delay_margin_bound(controller, k, lam)
    return (b.tau_at_bound, True) if b.monotone else (b.tau_bound, False)


def _g(v: float) -> str:
    return "inf" if v == math.inf else f"{v:.4g}"


def delay_lines(r: DelayReport) -> list[tuple[str, str]]:
    """``(label, text)`` lines for the reports (``scenario check``, ``gain``)."""
    kind = "" if r.exact else " (a bound)"
    if r.model == "all":
        head = (
            f"tau = {r.delay:g} s ('all' model): tau* = {_g(r.tau_star)} s{kind} on the "
            f"initial graph at k = {r.k:g} ({r.note})"
        )
    else:
        head = (
            f"tau = {r.delay:g} s ('neighbors' model): tau* >= {_g(r.tau_star)} s "
            f"({r.note}); the 'all' model's figures below are for comparison"
        )
    if r.leader_info == "relay":
        head += "; relay: on H_relay = L + D_pinned (every follower with a path pinned)"
    extra = []
    if r.observer_tau is not None:
        extra.append(
            (
                "  observer",
                f"tau* = {_g(r.observer_tau)} s for |v_hat - u_0| ({r.observer_note}); the "
                "position loop's tau* above is unchanged (the observer's error is a decaying "
                "input)",
            )
        )
    return [
        ("delay", head),
        *extra,
        (
            "  at k*",
            f"tau*(k* = {r.k_star:.4g}) = {r.tau_at_k_star:g} s on every graph (the lambda_max "
            f"mode is marginal at tau = 0); at k = k*/2: tau* = {r.tau_half_k_star:.4g} s, "
            "the same for every graph and N (C(s) only)",
        ),
        (
            "  max k",
            f"k < {r.k_max:.4g} keeps tau = {r.delay:g} s stable on the initial graph "
            f"('all': k lambda_max < K_tau = {r.k_tau:.4g})",
        ),
    ]
