"""Scenario loading and validation: defaults, round trips, and every bad-input case."""

from __future__ import annotations

import math
import re
import tomllib

import numpy as np
import pytest
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.scenario import (
    builtin_names,
    builtin_text,
    dumps_toml,
    initial_positions,
    load_scenario,
    load_scenario_text,
    scenario_from_dict,
    with_overrides,
)


def test_paper_values(paper):
    assert paper.workspace.lower == (0.0, 0.0) and paper.workspace.upper == (50.0, 50.0)
    assert paper.leader.start == (0.0, 0.0) and paper.leader.goal == (49.0, 49.0)
    assert paper.workspace.n_obstacles == 4
    assert len(set(paper.workspace.radii.tolist())) == 4  # "of various sizes"
    assert paper.planner.range == 1.0 and paper.planner.iterations == 5000
    c = paper.control
    assert (c.rho, c.d_b, c.d_c, c.gamma, c.mu_b, c.mu_c) == (6, 2, 2, 0.2, 80, 80)
    assert paper.followers.count == 4
    assert paper.followers.spawn_box == ((0.0, 0.0), (8.0, 8.0))


def test_paper_straight_line_is_blocked(paper):
    assert not paper.workspace.segment_free(paper.leader.start, paper.leader.goal)


def test_every_builtin_loads():
    for name in builtin_names():
        assert load_scenario(name).name == name


def test_round_trip_through_toml(paper):
    text = dumps_toml(paper.to_dict())
    again = load_scenario_text(text)
    assert again.to_dict() == paper.to_dict()


def test_show_text_is_loadable(paper):
    assert load_scenario_text(builtin_text("paper")).to_dict() == paper.to_dict()


def test_overrides_revalidate(paper):
    assert with_overrides(paper, {"control.k": 0.3}).control.k == 0.3
    with pytest.raises(ScenarioError, match="control.k"):
        with_overrides(paper, {"control.k": -1.0})
    with pytest.raises(ScenarioError, match="control.kk"):
        with_overrides(paper, {"control.kk": 1.0})


def test_scenario_is_frozen(paper):
    with pytest.raises(AttributeError):
        paper.control.k = 2.0  # type: ignore[misc]


def test_initial_positions_deterministic_and_free(paper):
    a = initial_positions(paper)
    b = initial_positions(paper)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (4, 2)
    assert (a >= 0).all() and (a <= 8).all()
    assert (paper.workspace.clearance(a) > 0).all()
    d = np.linalg.norm(a[:, None] - a[None], axis=2)[np.triu_indices(4, 1)]
    assert d.min() >= paper.control.d_b / 2  # followers.min_separation defaults to d_b / 2
    other = initial_positions(with_overrides(paper, {"followers.seed": 99}))
    assert not np.array_equal(a, other)


def test_3d_scenario_loads(paper):
    data = paper.to_dict()
    data["workspace"] = {
        "bounds": [[0, 0, 0], [20, 20, 20]],
        "obstacles": [{"center": [10, 10, 10], "radius": 3}],
    }
    data["leader"].update(start=[1, 1, 1], goal=[19, 19, 19])
    data["followers"]["spawn_box"] = [[0, 0, 0], [4, 4, 4]]
    sc = scenario_from_dict(data)
    assert sc.dim == 3 and initial_positions(sc).shape == (4, 3)


def _paper_dict():
    return tomllib.loads(builtin_text("paper"))


def _mutate(path, value):
    data = _paper_dict()
    table = data
    for key in path[:-1]:
        table = table[key]
    if value is _DELETE:
        del table[path[-1]]
    else:
        table[path[-1]] = value
    return data


class _Delete:
    def __repr__(self) -> str:  # a stable test id (xdist workers must collect the same ids)
        return "<deleted>"


_DELETE = _Delete()

BAD = [
    # (mutation path, value, field named in the message, expected-text fragment)
    (("leader", "start"), [60.0, 0.0], "leader.start", "inside the bounds"),
    (("leader", "goal"), [16.0, 12.0], "leader.goal", "outside every obstacle"),
    (("leader", "start"), [0.0], "leader.start", "2 finite numbers"),
    (("leader", "goal"), [float("nan"), 1.0], "leader.goal", "finite"),
    (("leader", "goal"), [float("inf"), 1.0], "leader.goal", "finite"),
    (("workspace", "bounds"), [[50, 50], [0, 0]], "workspace.bounds", "strictly below"),
    (("workspace", "bounds"), [[0, 0], [50]], "workspace.bounds", "[[lo...], [hi...]]"),
    (
        ("workspace", "obstacles"),
        [{"center": [5, 5], "radius": 0}],
        "workspace.obstacles[0].radius",
        "[1e-09, 1e+09]",
    ),
    (
        ("workspace", "obstacles"),
        [{"center": [5, 5], "radius": -1.0}],
        "workspace.obstacles[0].radius",
        "[1e-09, 1e+09]",
    ),
    (
        ("workspace", "obstacles"),
        [{"center": [5, 5, 5], "radius": 1.0}],
        "workspace.obstacles[0].center",
        "2 finite numbers",
    ),
    (
        ("workspace", "obstacles"),
        [{"centre": [5, 5], "radius": 1.0}],
        "workspace.obstacles[0]",
        "center and radius",
    ),
    (("planner", "algorithm"), "astar", "planner.algorithm", "'rrtstar'"),
    (("planner", "range"), 0.0, "planner.range", "[1e-09, 1e+09]"),
    (("planner", "iterations"), 1.5, "planner.iterations", "integer"),
    (("planner", "simplify"), "yes", "planner.simplify", "true or false"),
    (("planner", "colour"), "red", "planner.colour", "known key"),
    (("followers", "count"), 0, "followers.count", "integer >= 1"),
    (("followers", "spawn_box"), [[0, 0], [80, 8]], "followers.spawn_box", "inside the workspace"),
    (("followers", "positions"), [[1, 1]], "followers", "exactly one of"),
    (("control", "k"), 0.0, "control.k", "[1e-12, 1e+12]"),
    (("control", "k"), -1.0, "control.k", "[1e-12, 1e+12]"),
    (("control", "gamma"), 1.0, "control.gamma", "(0, 1)"),
    (("control", "controller"), {"num": [], "den": [1, 1]}, "control.controller.num", "non-empty"),
    (
        ("control", "controller"),
        {"num": ["a"], "den": [1, 1]},
        "control.controller.num",
        "finite numbers",
    ),
    (
        ("control", "controller"),
        {"num": [1], "den": [0, 1]},
        "control.controller.den",
        "non-zero leading",
    ),
    (("control", "obstacle_distance"), "edge", "control.obstacle_distance", "'surface'"),
    (("sim", "dt"), 0.0, "sim.dt", "(0, inf]"),
    (("sim", "dt"), -0.1, "sim.dt", "(0, inf]"),
    (("sim", "duration"), 0.0, "sim.duration", "(0, inf]"),
    (("sim", "integrator"), "rk45", "sim.integrator", "'rk4'"),
    (("reference", "arrival_time"), 0.0, "reference.arrival_time", "(0, inf]"),
    (("reference", "arrival_time"), "35 s", "reference.arrival_time", "finite number"),
    (("reference", "arrival_time"), _DELETE, "reference.arrival_time", "required"),
    (("reference", "label"), "", "reference.label", "non-empty string"),
    (("reference", "source"), 3, "reference.source", "a string"),
    (("reference", "time"), 35.0, "reference.time", "known key"),
    (("reference",), 35.0, "reference", "a TOML table [reference]"),
    (("leader", "DELETE"), None, "leader", "required"),
    (("surprise",), {"a": 1}, "surprise", "known key"),
]


@pytest.mark.parametrize(
    ("path", "value", "field", "expected"),
    BAD,
    ids=[f"{'.'.join(map(str, b[0]))}={b[1]!r}" for b in BAD],
)
def test_bad_scenarios(path, value, field, expected):
    if path[-1] == "DELETE":
        data = _paper_dict()
        del data[path[0]]
    else:
        data = _mutate(path, value)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data)
    msg = str(info.value)
    assert msg.startswith(field + ":"), msg
    assert expected in msg, msg
    assert "\n" not in msg


def test_reference_is_optional_scenario_data(paper):
    ref = paper.reference
    assert ref is not None and (ref.arrival_time, ref.label) == (35.0, "paper")
    assert load_scenario("maze").reference is None
    assert "reference" not in load_scenario("maze").to_dict()
    assert paper.to_dict()["reference"]["arrival_time"] == 35.0
    # a scenario without one round-trips without one; an override adds one
    data = _paper_dict()
    del data["reference"]
    bare = scenario_from_dict(data)
    assert bare.reference is None
    assert load_scenario_text(dumps_toml(bare.to_dict())).reference is None
    added = with_overrides(bare, {"reference.arrival_time": 20.0})
    assert added.reference is not None
    assert (added.reference.arrival_time, added.reference.label) == (20.0, "reference")


def test_spawn_box_inside_obstacle():
    data = _mutate(("followers", "spawn_box"), [[15, 11], [16, 12]])
    with pytest.raises(ScenarioError, match="followers.spawn_box.*not inside an obstacle"):
        scenario_from_dict(data)


def test_spawn_box_too_small_for_count():
    data = _mutate(("followers", "spawn_box"), [[0, 0], [0.1, 0.1]])
    sc = scenario_from_dict(data)
    with pytest.raises(ScenarioError, match="followers.count.*at most about 1 followers"):
        initial_positions(sc)


def test_malformed_toml_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="malformed TOML"):
        load_scenario_text("[workspace\nbounds = 1")
    with pytest.raises(ScenarioError, match="scenario: got .*nope.toml"):
        load_scenario(tmp_path / "nope.toml")


def test_nan_in_toml_text():
    text = re.sub(r"(?m)^k = .*$", "k = nan", builtin_text("paper"))
    with pytest.raises(ScenarioError, match="control.k"):
        load_scenario_text(text)
    assert math.isnan(tomllib.loads(text)["control"]["k"])


def test_every_key_is_documented():
    from pathlib import Path

    from leadfollow.sim.scenario import SCHEMA

    doc = (Path(__file__).parents[1] / "docs" / "scenarios.md").read_text()
    for section, keys in SCHEMA.items():
        if section:
            assert f"## [{section}]" in doc
        for key in keys:
            assert f"| `{key}` |" in doc, (section, key)


# --------------------------------------------------------------------------- load-time bugs


def _set(text: str, section: str, key: str, value: str) -> str:
    """``text`` with ``section.key = value`` (raw TOML), replacing the key or adding it."""
    lines = text.splitlines()
    current, header = "", None
    for i, line in enumerate(lines):
        head = re.match(r"\s*\[([^\]]+)\]", line)
        if head:
            current = head.group(1).strip()
            header = i if current == section else header
        elif current == section and re.match(rf"\s*{re.escape(key)}\s*=", line):
            end = i  # a multi-line array: up to the line that closes its brackets
            depth = line.split("#")[0].count("[") - line.split("#")[0].count("]")
            while depth > 0:
                end += 1
                depth += lines[end].split("#")[0].count("[") - lines[end].split("#")[0].count("]")
            lines[i : end + 1] = [f"{key} = {value}"]
            return "\n".join(lines) + "\n"
    assert header is not None, section
    lines.insert(header + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


BIG = str(10**400)  # beyond the float range
HUGE = "9" * 5000  # beyond Python's int-str limit (4300 digits): tomllib cannot read it
OBSTACLES_1001 = "[" + ", ".join("{center = [20.0, 30.0], radius = 0.1}" for _ in range(1001)) + "]"

LOAD_BUGS = [
    # (section, key, raw TOML value, field, expected-text fragment); each failed on main with a
    # traceback, a late refusal by another name, or no refusal at all
    (
        "control",
        "controller",
        "{ num = [1.0], den = [1e308, 1e308, 1e308] }",
        "control.controller.den",
        "magnitude in [1e-100, 1e+100]",
    ),
    ("followers", "spacing", "1e308", "followers.spacing", "[1e-09, 1e+09]"),
    ("control", "k", BIG, "control.k", "got '<an integer of 401 digits>'"),
    ("sim", "dt", BIG, "sim.dt", "<an integer of 401 digits>"),
    ("sim", "duration", BIG, "sim.duration", "<an integer of 401 digits>"),
    ("leader", "start", f"[{BIG}, 0]", "leader.start", "<an integer of 401 digits>"),
    (
        "workspace",
        "obstacles",
        f"[{{center = [20, 20], radius = {BIG}}}]",
        "workspace.obstacles[0].radius",
        "<an integer of 401 digits>",
    ),
    ("control", "k", HUGE, "control.k", "more than 4300 digits"),
    ("sim", "duration", HUGE, "sim.duration", "more than 4300 digits"),
    (
        "control",
        "controller",
        "{ num = [1.0], den = [" + ", ".join(["1.0"] * 100) + "] }",
        "control.controller.den",
        "at most 11 finite numbers (C(s) of order at most 10)",
    ),
    ("planner", "seed", str(2**64 - 1), "planner.seed", "[0, 18446744073709551614]"),
    (
        "control",
        "controller",
        "{ num = [0.0], den = [0.0025, 0.1, 1.0] }",
        "control.controller.num",
        "got [0.0]; expected at least one nonzero coefficient",
    ),
    (
        "control",
        "controller",
        "{ num = [1.0, 1.0, 1.0], den = [1.0, 1.0] }",
        "control.controller.num",
        "a proper C(s)",
    ),
    ("sim", "integrator", '"rk5"', "sim.integrator", "got 'rk5'"),
    ("workspace", "obstacles", OBSTACLES_1001, "workspace.obstacles", "at most 1000"),
    ("control", "mu_b", "1e308", "control.mu_b", "0 or a finite number in [1e-12, 1e+12]"),
    ("control", "rho", "1e308", "control.rho", "[1e-09, 1e+09]"),
    ("leader", "gain", "1e308", "leader.gain", "[1e-12, 1e+12]"),
    ("planner", "rewire_factor", "1e308", "planner.rewire_factor", "(0, 100]"),
    ("followers", "min_separation", "1e308", "followers.min_separation", "[0, 1e+09]"),
]


@pytest.mark.parametrize(
    ("section", "key", "value", "field", "expected"),
    LOAD_BUGS,
    ids=[f"{b[0]}.{b[1]}={b[2][:30]}" for b in LOAD_BUGS],
)
def test_load_time_refusals(section, key, value, field, expected):
    text = _set(builtin_text("paper"), section, key, value)
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(text)
    msg = str(info.value)
    assert msg.startswith(field + ":"), msg
    assert expected in msg, msg
    assert "\n" not in msg and len(msg) < 1000


def test_huge_offsets_refused_with_the_offset_named(paper):
    offsets = [[1e308, 0.0], [0.0, 3.0], [0.0, -3.0], [3.0, 0.0]]
    with pytest.raises(ScenarioError, match=r"^followers\.offsets\[0\]: got \[1e\+308, 0\.0\]"):
        with_overrides(paper, {"followers.offsets": offsets})


def test_repulsion_gains_may_be_zero(paper):
    """0 switches a repulsion off (decided in issue 17): valid, finite, >= 0."""
    sc = with_overrides(paper, {"control.mu_b": 0.0, "control.mu_c": 0})
    assert (sc.control.mu_b, sc.control.mu_c) == (0.0, 0.0)


def test_dataclass_defaults_are_the_schema_defaults():
    """One home for defaults: a field with a default on a spec reads the schema's."""
    import dataclasses

    from leadfollow.sim.scenario import SCHEMA, FollowersSpec, PlannerSpec, Scenario
    from leadfollow.sim.scenario.model import ControlSpec

    specs = {"planner": PlannerSpec, "followers": FollowersSpec, "control": ControlSpec}
    checked = 0
    for section, cls in specs.items():
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                assert f.default == SCHEMA[section][f.name][0], (section, f.name)
                checked += 1
    walls = next(f for f in dataclasses.fields(Scenario) if f.name == "walls")
    assert walls.default == SCHEMA["workspace"]["walls"][0]
    assert checked >= 6
    # a file without the key and a spec built without it agree
    data = _paper_dict()
    del data["planner"]["restarts"]
    loaded = scenario_from_dict(data).planner
    built = PlannerSpec(**{k: v for k, v in vars(loaded).items() if k != "restarts"})
    assert loaded.restarts == built.restarts == 8


def test_echo_of_huge_integers_fits_on_one_line(paper):
    with pytest.raises(ScenarioError, match=r"^leader\.goal: got \['<an integer of 401 digits>'"):
        with_overrides(paper, {"leader.goal": [10**400, 1.0]})
    with pytest.raises(ScenarioError, match=r"^followers\.seed: got '<an integer of 5001 dig"):
        with_overrides(paper, {"followers.seed": -(10**5000)})
