"""Sweep figure: success rate and arrival time against each swept key, one column per key.

Top row: the fraction of runs that arrived (a run that failed counts as not arrived), pooled
over the seeds and every other key's values. Bottom row: the median arrival time of the runs
that arrived, with the interquartile range as a band (no point where none arrived). Keys with
a single value are left out (nothing varies); non-numeric values are drawn as categories.

Examples
--------
>>> rows = [{"control.k": k, "arrived": a, "arrival_time": t, "error": None}
...         for k, a, t in [(0.5, True, 30.0), (0.5, False, None), (1.0, True, 25.0)]]
>>> fig = sweep_figure(rows, ["control.k"])
>>> len(fig.axes)
2
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from leadfollow.sim.figures.common import new_figure
from matplotlib.figure import Figure

__all__ = ["key_stats", "sweep_figure"]


def _sortable(values: Sequence[Any]) -> tuple[list[Any], bool]:
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
    if numeric:
        return sorted(values), True
    seen: list[Any] = []
    for v in values:
        if v not in seen:
            seen.append(v)
    return seen, False


def _token(v: Any) -> Any:
    return json.dumps(v, sort_keys=True) if isinstance(v, list | dict) else v


def key_stats(rows: Sequence[Mapping[str, Any]], key: str) -> dict[str, Any]:
    """Per value of ``key``: runs, success rate, median and quartiles of the arrival time.

    Returns
    -------
    dict
        ``values`` (sorted when numeric), ``numeric``, ``runs``, ``success``, ``median``,
        ``q1``, ``q3`` (NaN where no run arrived).
    """
    values, numeric = _sortable(list({_token(r.get(key)): r.get(key) for r in rows}.values()))
    out: dict[str, Any] = {"values": values, "numeric": numeric}
    runs, success, med, q1, q3 = [], [], [], [], []
    for v in values:
        group = [r for r in rows if _token(r.get(key)) == _token(v)]
        ok = [bool(r.get("arrived")) and not r.get("error") for r in group]
        times = np.array(
            [float(r["arrival_time"]) for r, a in zip(group, ok, strict=True) if a], dtype=float
        )
        runs.append(len(group))
        success.append(sum(ok) / len(group) if group else math.nan)
        if times.size:
            lo, mid, hi = np.percentile(times, [25, 50, 75])
        else:
            lo = mid = hi = math.nan
        med.append(float(mid))
        q1.append(float(lo))
        q3.append(float(hi))
    out.update(runs=runs, success=success, median=med, q1=q1, q3=q3)
    return out


def sweep_figure(
    rows: Sequence[Mapping[str, Any]], keys: Sequence[str], *, title: str | None = None
) -> Figure:
    """Draw the sweep figure from table rows (dicts with the swept keys, ``arrived``,
    ``arrival_time`` and ``error``)."""
    varying = [k for k in keys if len({_token(r.get(k)) for r in rows}) > 1]
    if not varying:
        varying = list(keys[:1])
    ncols = max(1, len(varying))
    fig, grid = new_figure(ncols=ncols, nrows=2, size=(4.2, 3.0))
    axes = np.asarray(grid, dtype=object).reshape(2, ncols)
    for col in range(ncols):
        top, bottom = axes[0][col], axes[1][col]
        if not varying:
            ok = [bool(r.get("arrived")) and not r.get("error") for r in rows]
            top.bar([0], [sum(ok) / max(1, len(rows))], color="C0")
            top.set_xticks([0], ["all runs"])
            bottom.set_xticks([0], ["all runs"])
            top.set_ylim(0, 1.05)
            top.set_ylabel("success rate")
            bottom.set_ylabel("arrival time (s)")
            continue
        key = varying[col]
        st = key_stats(rows, key)
        x = np.asarray(st["values"], dtype=float) if st["numeric"] else np.arange(len(st["values"]))
        top.plot(x, st["success"], "o-", color="C0")
        top.set_ylim(-0.03, 1.03)
        top.set_ylabel("success rate" if col == 0 else "")
        top.grid(alpha=0.3)
        med, q1, q3 = (np.asarray(st[n], dtype=float) for n in ("median", "q1", "q3"))
        bottom.fill_between(x, q1, q3, color="C1", alpha=0.3, linewidth=0, label="IQR")
        bottom.plot(x, med, "o-", color="C1", label="median")
        bottom.sharex(top)
        arrived_any = bool(np.isfinite(med).any())
        if not arrived_any:
            bottom.set_yticks([])
            bottom.text(
                0.5, 0.5, "no run arrived", transform=bottom.transAxes, ha="center", va="center"
            )
        bottom.set_ylabel("arrival time (s)" if col == 0 else "")
        bottom.set_xlabel(key)
        bottom.grid(alpha=0.3)
        if col == 0 and arrived_any:
            bottom.legend(fontsize=8, loc="best")
        n = sum(st["runs"])
        top.set_title(f"{key} ({len(x)} values, {n} runs)", fontsize=9)
        if not st["numeric"]:
            labels = [str(v) for v in st["values"]]
            for ax in (top, bottom):
                ax.set_xticks(x, labels, rotation=20 if max(map(len, labels)) > 6 else 0)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
