"""The gain-analysis figure: Nyquist plot of the per-agent loop, closed-loop poles against k, and
the delay margin against k.

Four panels for one :class:`leadfollow.sim.analysis.GainAnalysis`:

(a) the Nyquist curve of ``G(jw) = C(jw)/(jw)`` (solid w > 0, dashed w < 0) with the points
    ``-1/(k lambda_m)`` for the nonzero eigenvalues of the grounded Laplacian H and the phase
    crossover ``-1/GM``: mode m is stable iff its point lies left of ``-1/GM`` (k lambda_m < GM),
    with an inset around the crossover when the points are far apart;
(b) the closed-loop poles (mode by mode, :func:`leadfollow.consensus.closed_loop.modal_poles`:
    the eigenvalues of the dense closed-loop matrix; the two extreme modes for a large graph)
    for k on a grid up to ~1.5 k*, coloured by k, with the poles at k* and at k marked;
(c) the largest real part of those poles against k, with k*, the all-graphs bound, the
    certified switching k and k marked;
(d) the delay margin tau* of the "all" delay model (every position in the consensus term
    delayed by tau) against k, :func:`leadfollow.consensus.delay.delay_margin` over the
    eigenvalues of H (a guaranteed lower bound from lambda_max alone,
    :func:`leadfollow.consensus.delay.delay_margin_bound`, when only the extremes are known),
    with the static-gain value ``pi / (2 k lambda_max)`` for comparison; tau* falls to 0 at k*.
    Over it, when given, the simulated onsets of instability with their brackets
    (:func:`delay_onsets`: bisection over tau through the product loop,
    :func:`leadfollow.sim.delay_onset.delay_onset`, on the scenario's initial graph).

Without a k the points of (a) use :func:`leadfollow.sim.analysis.reference_k`.

Examples
--------
>>> from leadfollow.sim.analysis import analyse_edges
>>> fig = gain_figure(analyse_edges([1], [1, 2, 1], "0-1,1-2,2-3,3-4", k=0.5, switching=False))
>>> len(fig.axes) >= 4
True
"""

from __future__ import annotations

import math

import numpy as np
from leadfollow.consensus.delay import delay_margin, delay_margin_bound
from leadfollow.sim.analysis import GainAnalysis, pole_loci, reference_k
from leadfollow.sim.delay_onset import DelayOnset, FollowerLayout, delay_onset
from leadfollow.sim.figures.common import new_figure
from matplotlib.axes import Axes
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure

__all__ = [
    "delay_margin_curve",
    "delay_onsets",
    "draw_delay_margin",
    "draw_nyquist",
    "draw_pole_loci",
    "draw_stability_vs_k",
    "gain_figure",
    "onset_gains",
]


def _frequencies(analysis: GainAnalysis, n: int = 4000) -> np.ndarray:
    c = analysis.controller
    scales = [abs(z) for z in np.concatenate([np.roots(c.den), np.roots(c.num)]) if abs(z) > 0]
    wc = analysis.report.crossover_frequency
    if wc:
        scales.append(wc)
    lo, hi = (min(scales), max(scales)) if scales else (1.0, 1.0)
    return np.logspace(math.log10(lo) - 3, math.log10(hi) + 3, n)


def _k_used(analysis: GainAnalysis) -> tuple[float, str]:
    if analysis.k is not None:
        return analysis.k, f"k = {analysis.k:g}"
    kr = reference_k(analysis.report)
    return kr, f"k = {kr:.3g} (no k given)"


def draw_nyquist(ax: Axes, analysis: GainAnalysis) -> None:
    """Panel (a): ``C(jw)/(jw)`` with ``-1/(k lambda_m)`` and ``-1/GM`` marked."""
    w = _frequencies(analysis)
    g = analysis.controller.evaluate(1j * w) / (1j * w)
    k, klabel = _k_used(analysis)
    lams = analysis.eigenvalues[analysis.eigenvalues > 0]
    pts = -1.0 / (k * lams)
    gm = analysis.report.gain_margin
    xc = -1.0 / gm if 0 < gm < math.inf else None

    def draw(a: Axes, *, legend: bool) -> None:
        a.plot(g.real, g.imag, "-", color="tab:blue", lw=1.4, label="C(jw)/(jw), w > 0")
        a.plot(g.real, -g.imag, "--", color="tab:blue", lw=0.8, alpha=0.6, label="w < 0")
        a.axhline(0, color="0.6", lw=0.6)
        a.axvline(0, color="0.6", lw=0.6)
        if xc is not None:
            a.plot([xc], [0], "o", mfc="none", mec="tab:red", ms=9, mew=1.5, label="-1/GM")
        if len(pts):
            stable = k * lams < gm
            a.plot(
                pts[stable],
                np.zeros(stable.sum()),
                "x",
                color="tab:green",
                ms=8,
                mew=2,
                label=f"-1/(k lambda), {klabel}: stable",
            )
            if (~stable).any():
                a.plot(
                    pts[~stable],
                    np.zeros((~stable).sum()),
                    "x",
                    color="tab:red",
                    ms=8,
                    mew=2,
                    label="-1/(k lambda): unstable",
                )
        if legend:
            a.legend(loc="lower left", fontsize=7)

    draw(ax, legend=True)
    span_pts = [abs(v) for v in pts] + ([abs(xc)] if xc is not None else [])
    span = 1.3 * max(span_pts) if span_pts else 2.0
    ax.set_xlim(-span, 0.35 * span)
    ax.set_ylim(-1.1 * span, 1.1 * span)  # the upper half holds the inset
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_title("(a) Nyquist of C(s)/s; mode m stable iff k lambda_m < GM", fontsize=9)
    if xc is not None and span > 8 * abs(xc):
        zoom = 3.0 * max(abs(xc), min((abs(v) for v in pts), default=abs(xc)))
        zoom = min(zoom, 0.5 * span)
        ins = ax.inset_axes((0.14, 0.62, 0.4, 0.35))
        draw(ins, legend=False)
        ins.set_xlim(-zoom, 0.35 * zoom)
        ins.set_ylim(-0.8 * zoom, 0.5 * zoom)
        ins.tick_params(labelsize=6)
        ins.text(0.03, 0.95, "near -1/GM", transform=ins.transAxes, fontsize=7, va="top")


def draw_pole_loci(
    ax: Axes, analysis: GainAnalysis, ks: np.ndarray, poles: np.ndarray
) -> PathCollection:
    """Panel (b): closed-loop poles over the k grid, coloured by k; returns the scatter."""
    kk = np.repeat(ks, poles.shape[1])
    sc = ax.scatter(poles.real.ravel(), poles.imag.ravel(), c=kk, s=4, cmap="viridis", lw=0)
    r = analysis.report
    from leadfollow.consensus.closed_loop import modal_poles

    lams = np.maximum(analysis.eigenvalues, 0.0)
    if 0 < r.k_star < math.inf:
        at = modal_poles(analysis.controller, r.k_star, lams).ravel()
        ax.plot(
            at.real,
            at.imag,
            "x",
            color="tab:red",
            ms=7,
            mew=1.8,
            label=f"poles at k* = {r.k_star:.4g}",
        )
    if analysis.k is not None:
        at = modal_poles(analysis.controller, analysis.k, lams).ravel()
        ax.plot(
            at.real, at.imag, "o", mfc="none", mec="k", ms=6, label=f"poles at k = {analysis.k:g}"
        )
    ax.axvline(0, color="0.4", lw=0.8)
    ax.axhline(0, color="0.8", lw=0.5)
    ax.set_xlabel("Re s")
    ax.set_ylabel("Im s")
    ax.set_title(f"(b) closed-loop poles, 0 < k <= {ks[-1]:.3g}", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=7)
    return sc


def draw_stability_vs_k(
    ax: Axes, analysis: GainAnalysis, ks: np.ndarray, poles: np.ndarray
) -> None:
    """Panel (c): max Re(pole) against k with the bounds marked."""
    r = analysis.report
    ax.plot(ks, poles.real.max(axis=1), "-", color="tab:blue", lw=1.5, label="max Re(pole)")
    ax.axhline(0, color="0.4", lw=0.8)
    marks = [
        (r.k_star, "tab:red", "-", "k* (this graph)"),
        (r.k_star_all_graphs, "tab:orange", "--", "GM/(N+1) (all graphs)"),
        (r.k_certified_switching, "tab:green", ":", "certified switching k"),
        (analysis.k, "k", "-.", "k"),
    ]
    for value, color, style, label in marks:
        if value is not None and 0 < value <= ks[-1]:
            ax.axvline(value, color=color, ls=style, lw=1.2, label=f"{label} = {value:.4g}")
    ax.set_xlim(0, ks[-1])
    ax.set_xlabel("k")
    ax.set_ylabel("max Re(pole)")
    title = "(c) stability against k"
    if r.unpinned:
        title += " (H singular: a pole stays at 0)"
    ax.set_title(title, fontsize=9)
    ax.legend(loc="best", fontsize=7)


def delay_margin_curve(analysis: GainAnalysis, n: int = 40) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(ks, taus, exact)``: tau* of the "all" model on a log grid of k up to 0.98 k*.

    Exact over the spectrum when it is complete (``exact`` True), else the guaranteed bound
    from lambda_max. Up to 4 k (or 4, without k) when k* is infinite.

    Examples
    --------
    >>> from leadfollow.sim.analysis import analyse_edges
    >>> a = analyse_edges([1], [0.0025, 0.1, 1], "0-1,1-2,2-3,3-4", k=1.5, switching=False)
    >>> ks, taus, exact = delay_margin_curve(a, n=5)
    >>> exact, bool(np.all(np.diff(taus) < 0))
    (True, True)
    """
    r = analysis.report
    k_used, _ = _k_used(analysis)
    top = 0.98 * r.k_star if 0 < r.k_star < math.inf else 4.0 * k_used
    ks = np.geomspace(top * 1e-2, top, n)
    lams = analysis.eigenvalues[analysis.eigenvalues > 0]
    exact = analysis.spectrum_complete
    if exact:
        taus = [delay_margin(analysis.controller, float(k), lams).tau for k in ks]
    else:
        taus = [
            delay_margin_bound(analysis.controller, float(k), r.lambda_max).tau_bound for k in ks
        ]
    return ks, np.array(taus), exact


def onset_gains(analysis: GainAnalysis) -> tuple[float, ...]:
    """The gains :func:`delay_onsets` simulates by default: the analysis's k and k*/2 (those
    below 0.98 k*, at least 10 % apart), none without a finite k*.

    Examples
    --------
    >>> from leadfollow.sim.analysis import analyse_scenario
    >>> from leadfollow.sim.scenario import load_scenario
    >>> onset_gains(analyse_scenario(load_scenario("paper"), switching=False))
    (1.5, 4.0)
    """
    r = analysis.report
    if not (0 < r.k_star < math.inf):
        return ()
    out: list[float] = []
    for k in (analysis.k, 0.5 * r.k_star):
        if k is not None and 0 < k < 0.98 * r.k_star and all(abs(k / g - 1) > 0.1 for g in out):
            out.append(float(k))
    return tuple(out)


def delay_onsets(
    analysis: GainAnalysis,
    ks: tuple[float, ...] | None = None,
    *,
    iterations: int = 2,
    bracket: tuple[float, float] = (0.9, 1.1),
) -> tuple[DelayOnset, ...]:
    """Simulated onsets of instability for panel (d), one per gain in ``ks``
    (default :func:`onset_gains`), through the product loop.

    The followers are held at the analysis's initial positions (its graph) with the leader at
    rest, no repulsion (:func:`leadfollow.sim.delay_onset.delay_onset`, whose ``bracket`` and
    ``iterations`` these are: by default 4 runs per gain, a final bracket of +-2.5 %). Empty
    for an edge-list analysis (no positions to simulate), an unpinned graph or a C(s) that is
    not SNI.

    Examples
    --------
    >>> from leadfollow.sim.analysis import analyse_edges
    >>> delay_onsets(analyse_edges([1], [0.0025, 0.1, 1], "0-1,1-2,2-3,3-4", k=1.5))
    ()

    With a scenario, ``delay_onsets(analyse_scenario(load_scenario("paper")))`` gives two
    (k = 1.5 and k*/2 = 4), each within 5 % of tau* (``tests/test_delay_onset.py``).
    """
    r = analysis.report
    x = analysis.positions
    if x is None or r.unpinned or not r.sni:
        return ()
    layout = FollowerLayout(analysis.scenario or "scenario", x[0], x[1:] - x[0])
    gains = onset_gains(analysis) if ks is None else ks
    return tuple(
        delay_onset(
            analysis.controller,
            k,
            layout,
            bracket=bracket,
            iterations=iterations,
            rho=analysis.rho,
        )
        for k in gains
    )


def _draw_onsets(ax: Axes, onsets: tuple[DelayOnset, ...]) -> None:
    for i, o in enumerate(onsets):
        ax.errorbar(
            [o.k],
            [o.onset],
            yerr=[[o.onset - o.tau_lo], [o.tau_hi - o.onset]],
            fmt="s",
            color="tab:green",
            ms=4,
            capsize=3,
            label="simulated onset (bracket), product loop" if i == 0 else None,
        )


def draw_delay_margin(
    ax: Axes, analysis: GainAnalysis, n: int = 40, onsets: tuple[DelayOnset, ...] = ()
) -> None:
    """Panel (d): tau* against k (log-log), k* and k marked, the simulated ``onsets``
    (:func:`delay_onsets`) over it; a note when undefined."""
    r = analysis.report
    ax.set_title("(d) delay margin tau* ('all' model: every position delayed)", fontsize=9)
    ax.set_xlabel("k")
    ax.set_ylabel("tau* (s)")
    why = None
    if r.unpinned:
        why = "H singular: no delay margin (a pole stays at 0)"
    elif not r.sni:
        why = "C(s) not SNI: no delay margin computed"
    elif not r.gain_margin > 0:
        why = "the loop is not stable for small k"
    if why is not None:
        ax.text(0.5, 0.5, why, transform=ax.transAxes, ha="center", va="center", fontsize=8)
        return
    ks, taus, exact = delay_margin_curve(analysis, n)
    label = "tau*(k), exact over the spectrum" if exact else "tau*(k) >= bound from lambda_max"
    ax.loglog(ks, taus, "-", color="tab:purple", lw=1.5, label=label)
    ax.loglog(
        ks,
        math.pi / (2 * ks * r.lambda_max),
        "--",
        color="0.5",
        lw=1.0,
        label="pi / (2 k lambda_max) (C = 1)",
    )
    if 0 < r.k_star < math.inf:
        ax.axvline(r.k_star, color="tab:red", lw=1.2, label=f"k* = {r.k_star:.4g} (tau* = 0)")
    if analysis.k is not None and analysis.k < ks[-1]:
        lams = analysis.eigenvalues[analysis.eigenvalues > 0]
        if exact:
            t_k = delay_margin(analysis.controller, analysis.k, lams).tau
        else:
            t_k = delay_margin_bound(analysis.controller, analysis.k, r.lambda_max).tau_bound
        ax.plot(
            [analysis.k], [t_k], "o", color="k", label=f"k = {analysis.k:g}: tau* = {t_k:.4g} s"
        )
    _draw_onsets(ax, onsets)
    ax.legend(loc="lower left", fontsize=7)


def gain_figure(
    analysis: GainAnalysis,
    *,
    k_max: float | None = None,
    n_k: int = 200,
    n_delay: int = 40,
    onsets: tuple[DelayOnset, ...] = (),
) -> Figure:
    """The four panels for one analysis (see the module docstring).

    Parameters
    ----------
    analysis : GainAnalysis
    k_max : float, optional
        Right end of the k grid (default :func:`leadfollow.sim.analysis.pole_loci`'s, ~1.5 k*).
    n_k : int
        Grid size.
    n_delay : int
        Grid size of the delay-margin panel (d).
    onsets : tuple of DelayOnset
        Simulated onsets drawn in panel (d) (:func:`delay_onsets`; none by default).
    """
    fig, axes = new_figure(ncols=4, size=(4.6, 4.4))
    ks, poles = pole_loci(analysis, k_max=k_max, n=n_k)
    draw_nyquist(axes[0], analysis)
    sc = draw_pole_loci(axes[1], analysis, ks, poles)
    fig.colorbar(sc, ax=axes[1], label="k", shrink=0.8)
    draw_stability_vs_k(axes[2], analysis, ks, poles)
    draw_delay_margin(axes[3], analysis, n_delay, onsets)
    r = analysis.report
    where = f"scenario {analysis.scenario}" if analysis.scenario else "edge list"
    fig.suptitle(
        f"{analysis.controller} ({'SNI' if r.sni else 'not SNI'}), {where}, "
        f"N = {r.n_followers}, lambda_max = {r.lambda_max:.4g}, GM = {r.gain_margin:.4g}, "
        f"k* = {r.k_star:.4g}",
        fontsize=10,
    )
    return fig
