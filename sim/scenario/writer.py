"""Writing a scenario dictionary back as TOML (``scenario show``, a run's ``scenario.toml``).

Examples
--------
>>> print(dumps_toml({"sim": {"integrator": "rk4"}}), end="")
<BLANKLINE>
[sim]
integrator = "rk4"
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["dumps_toml"]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Write a scenario dictionary (top-level scalars, then one table per section) as TOML.

    Examples
    --------
    >>> print(dumps_toml({"name": "x", "sim": {"dt": 0.5}}))
    name = "x"
    <BLANKLINE>
    [sim]
    dt = 0.5
    <BLANKLINE>
    """
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items() if not isinstance(v, Mapping)]
    for key, table in data.items():
        if isinstance(table, Mapping):
            lines += ["", f"[{key}]"]
            for k, v in table.items():
                if v is None:
                    continue
                if k == "obstacles" and v:
                    lines.append("obstacles = [")
                    lines += [f"    {_toml_value(o)}," for o in v]
                    lines.append("]")
                else:
                    lines.append(f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"
