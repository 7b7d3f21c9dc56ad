"""JSON-ready values: the one conversion of NumPy scalars and arrays, and of non-finite floats
(``inf``, ``-inf``, ``NaN``) to ``None`` (JSON ``null``), used by every writer of JSON in the
package (``summary.json``, ``--json`` output, the replay page, sweep and benchmark records).

It lives outside the three sub-packages so that each of them may import it (``planner`` and
``consensus`` never import ``sim``).

Examples
--------
>>> import numpy as np
>>> json_safe({"a": float("inf"), "b": np.float32(1.5), "c": (np.int64(2), float("nan"))})
{'a': None, 'b': 1.5, 'c': [2, None]}
>>> json_safe(np.array([1.0, -np.inf])), json_safe(np.bool_(True)), json_safe("x")
([1.0, None], True, 'x')
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["json_safe"]


def json_safe(value: Any) -> Any:
    """``value`` with NumPy types made plain and non-finite floats made ``None``.

    Parameters
    ----------
    value : object
        Dicts (keys become strings), lists and tuples (become lists) and ndarrays (become
        nested lists) are converted recursively; anything else is returned as it is.

    Returns
    -------
    object
        Something :func:`json.dumps` writes with ``allow_nan=False``.

    Examples
    --------
    >>> json_safe([1, 2.5, -float("inf")])
    [1, 2.5, None]
    """
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        v = float(value)
        return v if math.isfinite(v) else None
    return value
