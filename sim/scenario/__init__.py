"""Scenarios: frozen dataclasses loaded from TOML and validated on load.

A scenario is a built-in name (``paper``; see :func:`builtin_names`) or a path to a TOML file.
Unknown keys, wrong types, wrong vector lengths, non-finite numbers, values beyond the documented
caps (:mod:`leadfollow.sim.limits`) and geometric mistakes (a start inside an obstacle, inverted
bounds, ...) raise :class:`leadfollow.sim.errors.ScenarioError` whose message names the field,
the value and what was expected.

The file format is documented in ``docs/scenarios.md``; every key, its default and meaning is
listed in :data:`SCHEMA`. The package is split by job:

* :mod:`~leadfollow.sim.scenario.schema` — the keys and their defaults (one home, read by the
  loader and the dataclasses);
* :mod:`~leadfollow.sim.scenario.model` — the frozen dataclasses;
* :mod:`~leadfollow.sim.scenario.fields` and :mod:`~leadfollow.sim.scenario.loading` — the
  value checks and one loader per section;
* :mod:`~leadfollow.sim.scenario.overrides` — :func:`with_overrides`;
* :mod:`~leadfollow.sim.scenario.spawn` — the followers' initial positions;
* :mod:`~leadfollow.sim.scenario.writer` — :func:`dumps_toml`.

Examples
--------
>>> sc = load_scenario("paper")
>>> sc.dim, sc.followers.count, sc.control.rho
(2, 4, 6.0)
>>> sc2 = with_overrides(sc, {"followers.count": 8, "control.k": 0.25})
>>> sc2.followers.count, sc2.control.k
(8, 0.25)
>>> load_scenario_text('[workspace]\\nbounds = [[0, 0], [1]]')  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
leadfollow.sim.errors.ScenarioError: leader: got None; expected a [leader] table (this section is
required)
"""

from __future__ import annotations

from leadfollow.sim.scenario.loading import (
    builtin_names,
    builtin_text,
    load_scenario,
    load_scenario_text,
    scenario_from_dict,
)
from leadfollow.sim.scenario.model import (
    ControlSpec,
    FollowersSpec,
    LeaderSpec,
    PlannerSpec,
    ReferenceSpec,
    Scenario,
    SimSpec,
)
from leadfollow.sim.scenario.overrides import with_overrides
from leadfollow.sim.scenario.schema import SCHEMA
from leadfollow.sim.scenario.spawn import (
    check_spawn_room,
    initial_headings,
    initial_positions,
    spawn_capacity,
)
from leadfollow.sim.scenario.writer import dumps_toml

__all__ = [
    "SCHEMA",
    "ControlSpec",
    "FollowersSpec",
    "LeaderSpec",
    "PlannerSpec",
    "ReferenceSpec",
    "Scenario",
    "SimSpec",
    "builtin_names",
    "builtin_text",
    "check_spawn_room",
    "dumps_toml",
    "initial_headings",
    "initial_positions",
    "load_scenario",
    "load_scenario_text",
    "scenario_from_dict",
    "spawn_capacity",
    "with_overrides",
]
