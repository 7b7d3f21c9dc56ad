"""The ``leadfollow gain`` text: inputs, bounds and one verdict line per bound
(:func:`format_report` of a :class:`leadfollow.sim.analysis.GainAnalysis`).

Examples
--------
>>> from leadfollow.sim.analysis import analyse_edges
>>> a = analyse_edges([1], [1, 2, 1], "0-1,1-2,2-3,3-4", k=0.5, switching=False)
>>> print(format_report(a).splitlines()[0])
analysis       edge list: leader 0, followers 1..4
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from leadfollow.consensus.graph import DENSE_LIMIT
from leadfollow.sim.analysis import GainAnalysis, stable_k_intervals

__all__ = ["format_report"]

#: ``row(label, text)``: one line of the report.
Row = Callable[[str, str], None]


def _g(v: float | None) -> str:
    if v is None:
        return "-"
    if v == math.inf:
        return "inf"
    return f"{v:.6g}"


def _pct(k: float, bound: float, name: str) -> str:
    if not (0 < bound < math.inf):
        return ""
    return f" (k/{name} = {100 * k / bound:.0f} %)"


def _ids(nodes: Sequence[int], limit: int = 12) -> str:
    if not nodes:
        return "none"
    text = ", ".join(str(i) for i in nodes[:limit])
    return text + (f", ... ({len(nodes)} in all)" if len(nodes) > limit else "")


def _intervals_text(intervals: tuple[tuple[float, float], ...]) -> str:
    if not intervals:
        return "none"
    return ", ".join(f"({_g(lo)}, {_g(hi)})" for lo, hi in intervals)


def _edge_text(a: GainAnalysis, limit: int = 12) -> str:
    if not a.edges:
        return "no edges"
    unit = all(w == 1.0 for w in a.weights)
    items = [
        f"{i}-{j}" if unit else f"{i}-{j}:{w:g}"
        for (i, j), w in zip(a.edges, a.weights, strict=True)
    ]
    more = f", ... ({len(items)} in all)" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


def _inputs(a: GainAnalysis, row: Row) -> None:
    """What was analysed: the source, C(s) and its SNI verdict, the graph and its spectrum."""
    r = a.report
    if a.source == "scenario":
        row(
            "analysis",
            f"scenario {a.scenario}: C(s) and k from [control], initial disk graph "
            f"(rho = {_g(a.rho)}), {r.n_followers} followers",
        )
    else:
        row("analysis", f"edge list: leader 0, followers 1..{r.n_followers}")
    row("controller", str(a.controller))
    row("SNI", ("yes, " + r.sni_reason.removeprefix("SNI: ")) if r.sni else "NO: " + r.sni_reason)
    row("graph", _edge_text(a))
    row("", f"pinned (hear the leader): {_ids(a.pinned)}")
    if a.source == "scenario" and not a.pinned and a.leader_nearest is not None:
        row("", f"the leader's nearest follower is {_g(a.leader_nearest)} away > rho = {_g(a.rho)}")
    if a.spectrum_complete:
        eig = [f"{v:.6g}" for v in a.eigenvalues]
        if len(eig) > 12:
            eig = [*eig[:6], "...", *eig[-6:]]
        row("", "eig H = " + ", ".join(eig))
    else:
        row(
            "",
            f"eig H in [{a.eigenvalues[0]:.6g}, {a.eigenvalues[-1]:.6g}] (extremes only: sparse, "
            f"N > {DENSE_LIMIT}"
            + ("" if a.report.lambda_min_exact else "; the lower end a bound: its solve failed")
            + ")",
        )


def _lambda_and_loop(a: GainAnalysis, row: Row) -> None:
    """lambda_max (and how it was computed) and the loop's gain margin."""
    r = a.report
    how = {
        "dense": "exact, dense eigvalsh",
        "lanczos": f"exact to {r.lambda_residual:.1g} (sparse Lanczos eigsh); Gershgorin bound "
        f"{_g(r.lambda_gershgorin)}",
        "gershgorin": "an upper BOUND (Gershgorin: max 2 deg_i + a_i0; Lanczos did not converge)",
    }[r.lambda_method]
    row(
        "lambda_max", f"{r.lambda_max:.6g}  (largest eigenvalue of the grounded Laplacian H; {how})"
    )
    if r.gain_margin == math.inf:
        row("loop C(s)/s", "GM = inf: the loop never loses stability")
    elif r.gain_margin == 0:
        row("loop C(s)/s", "GM = 0: not stable for small gains")
    else:
        row(
            "loop C(s)/s",
            f"GM = {_g(r.gain_margin)}, phase crossover at w = {_g(r.crossover_frequency)} rad/s "
            "(exact: Sturm sequences and Routh tests in rationals)",
        )


def _bounds(a: GainAnalysis, row: Row) -> None:
    """k* of this graph, the bound over every graph, the switching certificate, the summary."""
    r = a.report
    if r.unpinned:
        row("k* this graph", "0: H is singular, consensus to the leader impossible for every k")
    else:
        kind = "a lower bound" if r.lambda_method == "gershgorin" else "exact"
        row("k* this graph", f"{_g(r.k_star)} = GM / lambda_max ({kind})")
    lo, hi = a.switching_interval
    row(
        "k all graphs",
        f"{_g(r.k_star_all_graphs)} = GM / {_g(hi)} (lambda_max <= (N + 1) w_max; exact k* of the "
        "complete graph, a lower bound for every other graph)",
    )
    if r.k_certified_switching is None:
        row("k switching", "not computed")
    elif r.k_certified_switching == 0 and r.switching_search:
        k_floor, k_up = r.switching_search
        row(
            "k switching",
            f"NOTHING certified at N = {r.n_followers}: no common quadratic Lyapunov function "
            f"for k in [{_g(k_floor)}, {_g(k_up)}); lambda_lo = {lo:.3g} (it shrinks like 1/N^2: "
            "for large N the slowest mode leaves no margin)",
        )
    else:
        row(
            "k switching",
            f"{_g(r.k_certified_switching)} certified (common quadratic Lyapunov function for "
            f"every connected pinned graph, lambda in [{lo:.6g}, {hi:.6g}]; a sufficient bound, "
            "to 1e-3 relative)",
        )
    row("summary", r.reason)


def _this_graph(a: GainAnalysis, k: float, intervals: tuple[tuple[float, float], ...]) -> str:
    """The verdict on the initial graph: ``word`` and text, as one padded string."""
    r = a.report
    if r.unpinned:
        return _verdict(
            "this graph",
            "FAILS",
            f"followers {_ids(r.unpinned)} have no path to the leader at t = 0",
        )
    if r.k_ok:
        return _verdict(
            "this graph", "ok", f"k = {_g(k)} < k* = {_g(r.k_star)}{_pct(k, r.k_star, 'k*')}"
        )
    if r.closed_loop_stable:
        return _verdict(
            "this graph",
            "BEYOND k*",
            f"k = {_g(k)} >= k* = {_g(r.k_star)}, outside Theorem 1's bound, yet inside a "
            f"stable interval {_intervals_text(intervals)} of this frozen graph",
        )
    return _verdict("this graph", "EXCEEDED", f"k = {_g(k)} >= k* = {_g(r.k_star)}")


def _all_graphs(a: GainAnalysis, k: float, usual: bool) -> str:
    r = a.report
    if r.k_ok_all_graphs:
        return _verdict(
            "all graphs",
            "ok",
            f"k = {_g(k)} < {_g(r.k_star_all_graphs)}{_pct(k, r.k_star_all_graphs, 'bound')}: "
            "every frozen graph is stable",
        )
    if usual or r.unpinned:
        return _verdict(
            "all graphs",
            "EXCEEDED",
            f"k = {_g(k)} >= {_g(r.k_star_all_graphs)}: some graph on {r.n_followers} followers "
            "is unstable at this k",
        )
    return _verdict(
        "all graphs",
        "EXCEEDED",
        f"k = {_g(k)} >= {_g(r.k_star_all_graphs)} = GM/(N+1): not covered by the bound "
        "(the loop is conditionally stable, so this does not say some graph is unstable)",
    )


def _switching(a: GainAnalysis, k: float) -> str:
    r = a.report
    if r.k_ok_switching is None:
        return _verdict("switching", "-", "not computed")
    if r.k_ok_switching:
        kc = r.k_certified_switching or math.inf
        return _verdict(
            "switching",
            "ok",
            f"k = {_g(k)} certified, largest certified k = {_g(kc)}{_pct(k, kc, 'k_c')}: stable "
            "under arbitrary switching among connected pinned graphs",
        )
    return _verdict(
        "switching",
        "UNCERTIFIED",
        f"no common Lyapunov function at k = {_g(k)} (largest certified "
        f"{_g(r.k_certified_switching)}); sufficient test only, switching may diverge",
    )


def _closed_loop(a: GainAnalysis, k: float) -> str:
    r = a.report
    if r.unpinned:
        return _verdict("closed loop", "marginal", "a pole stays at s = 0 for every k (H singular)")
    stable = "stable" if r.closed_loop_stable else "UNSTABLE"
    modes = "" if a.spectrum_complete else " (modes at lambda_min and lambda_max)"
    where = "" if r.k_ok or not r.closed_loop_stable else " (frozen graph only)"
    return _verdict(
        "closed loop",
        stable,
        f"max Re(pole) = {a.max_real_pole:.4g} on this graph at k = {_g(k)}{where}{modes}",
    )


def _verdict(label: str, word: str, text: str) -> str:
    return f"  {label:<12} {word:<12} {text}"


def _overall(a: GainAnalysis, k: float) -> str:
    """The last line: the bounds k is outside of, and within."""
    r = a.report
    checks = [("this graph", r.k_ok), ("all graphs", r.k_ok_all_graphs)]
    if r.k_ok_switching is not None:
        checks.append(("switching", r.k_ok_switching))
    good = [name for name, ok in checks if ok]
    bad = [name for name, ok in checks if not ok]
    unchecked = "" if r.k_ok_switching is not None else " (switching not checked)"
    if not bad:
        return f"verdict        k = {_g(k)} is within every bound{unchecked}"
    return (
        f"verdict        k = {_g(k)} is outside the bounds of: {', '.join(bad)}"
        + (f"; within: {', '.join(good)}" if good else "")
        + unchecked
    )


def _verdicts(a: GainAnalysis, k: float, row: Row) -> list[str]:
    """The lines about the gain k: its stable set if unusual, then one verdict per bound."""
    r = a.report
    intervals = stable_k_intervals(a) if not r.unpinned else ()
    usual = len(intervals) == 1 and intervals[0][0] == 0 and intervals[0][1] == r.k_star
    if not r.unpinned and not usual:
        row(
            "stable k",
            f"{_intervals_text(intervals)} on this graph: the stable set is not (0, k*) "
            "(conditionally stable loop); Theorem 1's bounds cover (0, k*) only",
        )
    return [
        f"k = {_g(k)}",
        _this_graph(a, k, intervals),
        _all_graphs(a, k, usual),
        _switching(a, k),
        _closed_loop(a, k),
        _overall(a, k),
    ]


def format_report(a: GainAnalysis) -> str:
    """The ``leadfollow gain`` text: inputs, bounds, and one verdict line per bound.

    Examples
    --------
    >>> from leadfollow.sim.analysis import analyse_edges
    >>> a = analyse_edges([1], [1, 2, 1], "0-1,1-2,2-3,3-4", k=0.5, switching=False)
    >>> print(format_report(a))  # doctest: +ELLIPSIS
    analysis       edge list: leader 0, followers 1..4
    ...
    k* this graph  0.566237 = GM / lambda_max
    ...
      this graph   ok           k = 0.5 < k* = 0.566237 (k/k* = 88 %)
      all graphs   EXCEEDED     k = 0.5 >= 0.4: some graph on 4 followers is unstable at this k
    ...
    """
    lines: list[str] = []

    def row(label: str, text: str) -> None:
        lines.append(f"{label:<14} {text}")

    _inputs(a, row)
    _lambda_and_loop(a, row)
    _bounds(a, row)
    if a.k is None:
        lines.append("no k given (pass --k): bounds only")
        return "\n".join(lines)
    lines += _verdicts(a, a.k, row)
    return "\n".join(lines)
