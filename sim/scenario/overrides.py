"""Overrides: a scenario with dotted keys replaced (``--set``, ``--followers``, sweeps).

Examples
--------
>>> from leadfollow.sim.scenario import load_scenario
>>> sc = with_overrides(load_scenario("paper"), {"followers.count": 8, "control.k": 0.25})
>>> sc.followers.count, sc.control.k
(8, 0.25)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from leadfollow.sim.scenario.fields import fail
from leadfollow.sim.scenario.loading import scenario_from_dict
from leadfollow.sim.scenario.model import Scenario
from leadfollow.sim.scenario.schema import BODY_KEYS, SCHEMA

__all__ = ["with_overrides"]


def _check_key(dotted: str, value: object) -> list[str]:
    """The parts of a dotted key naming a known section and key (deeper parts: a table's)."""
    parts = dotted.split(".")
    section = parts[0] if len(parts) > 1 else ""
    if section and section not in SCHEMA:
        sections = ", ".join(s for s in SCHEMA if s)
        fail(dotted, value, f"a key of the form section.key (sections: {sections})")
    if len(parts) >= 2 and parts[1] not in SCHEMA.get(section, {}):
        fail(dotted, value, f"a known key of [{section}] ({', '.join(SCHEMA[section])})")
    return parts


def _drop_conflicts(dotted: str, value: object, table: dict[str, Any]) -> None:
    """Remove the keys the new one replaces (one way to say where the followers start)."""
    if dotted == "followers.positions":
        table.pop("spawn_box", None)
    if dotted == "followers.spawn_box":
        table.pop("positions", None)
    if dotted in ("followers.formation", "followers.offsets") and value not in ("none", None):
        table.pop("spawn_box", None)  # a formation spawns around its slots
        table.pop("spawn_density", None)
    if dotted == "followers.model" and value == "single":  # points have no body keys
        for key in BODY_KEYS:
            table.pop(key, None)


def with_overrides(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """A copy of ``scenario`` with dotted keys replaced, validated again.

    ``control.controller.num`` style keys reach into nested tables. Unknown keys are errors.

    Parameters
    ----------
    scenario : Scenario
        The scenario to start from (unchanged: scenarios are frozen).
    overrides : mapping of str to value
        Dotted keys (``"sim.duration"``, ``"control.k"``, ``"followers.count"``, ...) and
        their new values, as they would be written in the TOML file.

    Returns
    -------
    Scenario
        The new scenario, validated like a loaded one.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        An unknown key, or a value the scenario rejects (one line naming the field).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario
    >>> with_overrides(load_scenario("paper"), {"sim.dt": 0.02}).sim.dt
    0.02
    >>> with_overrides(load_scenario("paper"), {"control.k": -1})
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: control.k: got -1...
    """
    data = scenario.to_dict()
    for dotted, value in overrides.items():
        parts = _check_key(dotted, value)
        table: Any = data
        for part in parts[:-1]:
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                fail(dotted, value, "a key inside a table")
        table[parts[-1]] = value
        _drop_conflicts(dotted, value, table)
    return scenario_from_dict(data, source=scenario.source)
