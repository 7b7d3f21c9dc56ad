"""Summary statistics of a benchmark: per planner and budget, the success rate and the median
and quartiles of solve time, path length and optimality gap.

Time statistics are over all runs; length and gap over the solved runs. Quartiles are NumPy's
``percentile`` (linear interpolation) of the finite values.

Examples
--------
>>> summarise([])
()
>>> quartiles([1.0, 2.0, 3.0, None])
(2.0, 1.5, 2.5)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from leadfollow.sim.bench.records import RunRecord, SummaryRow, group_records

__all__ = ["quartiles", "summarise"]


def quartiles(values: Sequence[float | None]) -> tuple[float | None, float | None, float | None]:
    """``(median, q1, q3)`` of the finite values; ``(None, None, None)`` when there are none."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not len(v):
        return None, None, None
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return float(med), float(q1), float(q3)


def summarise(records: Iterable[RunRecord], planners: Sequence[str] = ()) -> tuple[SummaryRow, ...]:
    """One :class:`~leadfollow.sim.bench.records.SummaryRow` per planner and budget (planners
    in the given order, else in order of appearance).

    Examples
    --------
    >>> summarise([], ["rrtstar"])
    ()
    """
    records = list(records)
    order = tuple(planners) or tuple(dict.fromkeys(r.planner for r in records))
    rows = []
    for name, tlim, budget, recs in group_records(records, order):
        ok = [r for r in recs if r.solved]
        stats: dict[str, float | None] = {}
        for key, values in (
            ("time", [r.seconds for r in recs]),
            ("length", [r.length for r in ok]),
            ("gap", [r.gap for r in ok]),
        ):
            med, q1, q3 = quartiles(values)
            stats.update(
                {
                    f"{key}_median": med,
                    f"{key}_q1": q1,
                    f"{key}_q3": q3,
                    f"{key}_iqr": None if q1 is None or q3 is None else q3 - q1,
                }
            )
        rows.append(
            SummaryRow(
                planner=name,
                time_limit=tlim,
                budget=budget,
                runs=len(recs),
                solved=len(ok),
                success_rate=len(ok) / len(recs),
                seeds=tuple(r.seed for r in recs),
                **stats,
            )
        )
    return tuple(rows)
