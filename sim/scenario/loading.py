"""Loading: TOML text or a parsed dict to a validated :class:`~leadfollow.sim.scenario.Scenario`.

:func:`scenario_from_dict` fills the defaults of :data:`~leadfollow.sim.scenario.schema.SCHEMA`,
then checks one section at a time (one function each, in file order) and stops at the first
offending field. Everything the protocol's parameter class or the planner would refuse later
is refused here, with the scenario's field name (``control.mu_b``, not ``mu_b``).

Examples
--------
>>> sc = load_scenario("paper")
>>> sc.dim, sc.followers.count, sc.control.rho
(2, 4, 6.0)
>>> load_scenario_text('[workspace]\\nbounds = [[0, 0], [1]]')  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
leadfollow.sim.errors.ScenarioError: leader: got None; expected a [leader] table (this section is
required)
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from leadfollow.consensus.params import LEADER_INFO, MODELS, SAFETY, SAFETY_UPDATE
from leadfollow.planner.errors import PlannerInputError
from leadfollow.planner.exact_path import EXACT_PLANNER
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.ompl_backend import SEED_MAX
from leadfollow.planner.registry import planner_names
from leadfollow.planner.restarts import MAX_RESTARTS
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.formations import FORMATIONS
from leadfollow.sim.limits import (
    MAX_FOLLOWERS,
    MAX_ITERATIONS,
    MAX_OBSTACLES,
    MAX_RELAY_PERIOD,
    MAX_REWIRE_FACTOR,
    MAX_TIME_LIMIT,
)
from leadfollow.sim.scenario.fields import (
    boolean,
    box,
    check_keys,
    choice,
    coefficients,
    fail,
    gain,
    integer,
    length,
    number,
    point_check,
    table,
    vector,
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
from leadfollow.sim.scenario.schema import BODY_KEYS, SCHEMA, default
from scipy.spatial import cKDTree

__all__ = [
    "builtin_names",
    "builtin_text",
    "load_scenario",
    "load_scenario_text",
    "scenario_from_dict",
]

_REQUIRED_SECTIONS = ("workspace", "leader", "followers", "control")


# --------------------------------------------------------------------------- one per section


def _workspace(w: Mapping[str, Any]) -> tuple[Workspace, bool]:
    lo, hi = box("workspace.bounds", w["bounds"], None)
    dim = len(lo)
    obstacles = w["obstacles"]
    if not isinstance(obstacles, list) or len(obstacles) > MAX_OBSTACLES:
        fail(
            "workspace.obstacles",
            obstacles,
            f"a list of at most {MAX_OBSTACLES} tables {{center = [...], radius = r}}",
        )
    centers, radii = [], []
    for i, ob in enumerate(obstacles):
        f = f"workspace.obstacles[{i}]"
        if not isinstance(ob, Mapping) or set(ob) != {"center", "radius"}:
            fail(f, ob, "a table with exactly the keys center and radius")
        centers.append(vector(f + ".center", ob["center"], dim))
        radii.append(length(f + ".radius", ob["radius"]))
    ws = Workspace(
        lower=lo, upper=hi, centers=np.array(centers).reshape(-1, dim), radii=np.array(radii)
    )
    return ws, boolean("workspace.walls", w["walls"])


def _leader(le: Mapping[str, Any], ws: Workspace) -> LeaderSpec:
    start = vector("leader.start", le["start"], ws.dim)
    goal = vector("leader.goal", le["goal"], ws.dim)
    point_check(ws, "leader.start", start)
    point_check(ws, "leader.goal", goal)
    if math.dist(start, goal) == 0:
        fail("leader.goal", list(goal), "a goal different from leader.start (nothing to plan)")
    return LeaderSpec(
        start=start,
        goal=goal,
        gain=gain("leader.gain", le["gain"]),
        waypoint_tolerance=length("leader.waypoint_tolerance", le["waypoint_tolerance"]),
    )


def _planner(p: Mapping[str, Any], dim: int) -> PlannerSpec:
    algorithm = choice("planner.algorithm", p["algorithm"], (*planner_names(), EXACT_PLANNER))
    if algorithm == EXACT_PLANNER and dim != 2:
        fail(
            "planner.algorithm",
            algorithm,
            "an OMPL planner in 3-D ('exact' is the 2-D tangent-graph optimum among disks)",
        )
    restarts = integer("planner.restarts", p["restarts"], lo=1)
    if restarts > MAX_RESTARTS:
        fail("planner.restarts", restarts, f"an integer in 1..{MAX_RESTARTS}")
    planner = PlannerSpec(
        algorithm=algorithm,
        range=length("planner.range", p["range"]),
        iterations=integer(
            "planner.iterations", p["iterations"], lo=0, hi=MAX_ITERATIONS, cap="MAX_ITERATIONS"
        ),
        time_limit=number("planner.time_limit", p["time_limit"], lo=0.0, hi=MAX_TIME_LIMIT),
        seed=integer(
            "planner.seed", p["seed"], lo=0, hi=SEED_MAX, cap="SEED_MAX: OMPL's seeds are 64-bit"
        ),
        goal_tolerance=length("planner.goal_tolerance", p["goal_tolerance"]),
        simplify=boolean("planner.simplify", p["simplify"]),
        clearance=length("planner.clearance", p["clearance"], positive=False),
        neighbors=choice("planner.neighbors", p["neighbors"], ("knearest", "radius")),
        rewire_factor=number(
            "planner.rewire_factor", p["rewire_factor"], lo=0.0, lo_open=True, hi=MAX_REWIRE_FACTOR
        ),
        restarts=restarts,
    )
    if planner.iterations == 0 and planner.time_limit == 0:
        fail("planner.iterations", 0, "a positive iteration budget, or a planner.time_limit > 0")
    return planner


def _points(
    field: str, raw: object, count: int, dim: int, what: str
) -> tuple[tuple[float, ...], ...]:
    if not isinstance(raw, list) or len(raw) != count:
        fail(field, raw, f"a list of {count} {what} (followers.count)")
    return tuple(vector(f"{field}[{i}]", q, dim) for i, q in enumerate(raw))


def _spawn_box(
    fo: Mapping[str, Any], ws: Workspace, count: int
) -> tuple[tuple[tuple[float, ...], tuple[float, ...]], float | None]:
    """``followers.spawn_box`` and ``spawn_density``: inside the bounds, not in an obstacle."""
    density = None
    if fo["spawn_density"] is not None:
        density = number("followers.spawn_density", fo["spawn_density"], lo=0.0, lo_open=True)
    spawn_box = box("followers.spawn_box", fo["spawn_box"], ws.dim)
    region = FollowersSpec(count, 0, spawn_box, None, None, density).spawn_region()
    assert region is not None
    field = "followers.spawn_box" if density is None else "followers.spawn_density"
    if not (ws.in_bounds(region[0])[0] and ws.in_bounds(region[1])[0]):
        fail(
            field,
            density if density is not None else [list(region[0]), list(region[1])],
            "a spawn box inside the workspace bounds"
            + (
                f" (for {count} followers it spans {[round(v, 3) for v in region[0]]} to "
                f"{[round(v, 3) for v in region[1]]}; raise the density or enlarge the "
                "workspace)"
                if density is not None
                else ""
            ),
        )
    corners = np.array(np.meshgrid(*zip(*region, strict=True))).reshape(ws.dim, -1).T
    if ws.n_obstacles and (ws.surface_distance(corners) < 0).all(axis=0).any():
        fail(field, [list(region[0]), list(region[1])], "a region not inside an obstacle")
    return spawn_box, density


def _where_followers_start(fo: Mapping[str, Any], shaped: bool, formation: str) -> None:
    """Exactly one of spawn_box and positions (a formation spawns around its slots)."""
    if fo["spawn_density"] is not None and fo["spawn_box"] is None:
        fail("followers.spawn_density", fo["spawn_density"], "a spawn_box to centre it on")
    if shaped and fo["spawn_box"] is not None:
        fail(
            "followers.spawn_box",
            fo["spawn_box"],
            "no spawn_box with a formation (followers start near their slots; or give positions)",
        )
    if not shaped and (fo["spawn_box"] is None) == (fo["positions"] is None):
        fail(
            "followers",
            sorted(k for k in ("spawn_box", "positions") if fo[k] is not None),
            "exactly one of spawn_box or positions",
        )


def _followers(fo: Mapping[str, Any], ws: Workspace) -> FollowersSpec:
    count = integer("followers.count", fo["count"], lo=1, hi=MAX_FOLLOWERS, cap="MAX_FOLLOWERS")
    formation = choice("followers.formation", fo["formation"], FORMATIONS)
    spacing = length("followers.spacing", fo["spacing"])
    offsets = None
    if fo["offsets"] is not None:
        if formation != "none":
            fail("followers.offsets", "given", f"no offsets with formation = {formation!r}")
        offsets = _points("followers.offsets", fo["offsets"], count, ws.dim, "offsets")
    _where_followers_start(fo, formation != "none" or offsets is not None, formation)
    spawn_box, density, positions = None, None, None
    if fo["spawn_box"] is not None:
        spawn_box, density = _spawn_box(fo, ws, count)
    elif fo["positions"] is not None:
        positions = _points("followers.positions", fo["positions"], count, ws.dim, "points")
        for i, q in enumerate(positions):
            point_check(ws, f"followers.positions[{i}]", q)
    min_sep = fo["min_separation"]
    body = _body(fo, ws.dim, count)
    return FollowersSpec(
        count=count,
        seed=integer("followers.seed", fo["seed"], lo=0),
        spawn_box=spawn_box,
        positions=positions,
        min_separation=None
        if min_sep is None
        else length("followers.min_separation", min_sep, positive=False),
        spawn_density=density,
        formation=formation,
        spacing=spacing,
        offsets=offsets,
        **body,
    )


def _body(fo: Mapping[str, Any], dim: int, count: int) -> dict[str, Any]:
    """The body model's keys: 'unicycle' is planar; its keys are refused for points (a key
    that would do nothing is a mistake, not a default)."""
    model = choice("followers.model", fo["model"], MODELS)
    given = {k: fo[k].tolist() if isinstance(fo[k], np.ndarray) else fo[k] for k in BODY_KEYS}
    if model == "single":
        for k, v in given.items():
            if v != default("followers", k):
                fail(f"followers.{k}", v, "no value with followers.model = 'single'")
        return {}
    if dim != 2:
        fail("followers.model", model, "'single' in 3-D (the unicycle is planar)")
    out: dict[str, Any] = {
        "model": model,
        "lookahead": length("followers.lookahead", fo["lookahead"]),
    }
    for k in ("max_speed", "max_turn_rate"):
        if fo[k] is not None:
            out[k] = number(f"followers.{k}", fo[k], lo=0.0, lo_open=True)
    h = given["headings"]
    if h is None:
        return out
    if isinstance(h, list | tuple):
        if len(h) != count:
            fail(
                "followers.headings", f"{len(h)} values", f"one number or {count} (followers.count)"
            )
        out["headings"] = tuple(
            number(f"followers.headings[{i}]", v, lo=-1e6, hi=1e6) for i, v in enumerate(h)
        )
    else:
        out["headings"] = number("followers.headings", h, lo=-1e6, hi=1e6)
    return out


def _control(c: Mapping[str, Any]) -> ControlSpec:
    ctrl = c["controller"]
    if not isinstance(ctrl, Mapping) or set(ctrl) != {"num", "den"}:
        fail("control.controller", ctrl, "a table {num = [...], den = [...]}")
    den = coefficients("control.controller.den", ctrl["den"])  # den first: num is divided by it
    if den[0] == 0:
        fail("control.controller.den", list(den), "a non-zero leading coefficient")
    num = coefficients("control.controller.num", ctrl["num"])
    degree = len(num) - 1 - next(i for i, v in enumerate(num) if v != 0)
    if degree > len(den) - 1:
        fail(
            "control.controller.num",
            list(num),
            f"a degree at most that of den ({len(den) - 1}): a proper C(s)",
        )
    return ControlSpec(
        k=gain("control.k", c["k"]),
        num=num,
        den=den,
        gamma=number("control.gamma", c["gamma"], lo=0.0, lo_open=True, hi=1.0, hi_open=True),
        rho=length("control.rho", c["rho"]),
        d_b=length("control.d_b", c["d_b"]),
        d_c=length("control.d_c", c["d_c"]),
        mu_b=gain("control.mu_b", c["mu_b"], zero=True),
        mu_c=gain("control.mu_c", c["mu_c"], zero=True),
        obstacle_distance=choice(
            "control.obstacle_distance", c["obstacle_distance"], ("surface", "center")
        ),
        leader_repulsion=boolean("control.leader_repulsion", c["leader_repulsion"]),
        leader_info=choice("control.leader_info", c["leader_info"], LEADER_INFO),
        observer_gain=gain("control.observer_gain", c["observer_gain"]),
        relay_period=integer(
            "control.relay_period",
            c["relay_period"],
            lo=1,
            hi=MAX_RELAY_PERIOD,
            cap="MAX_RELAY_PERIOD",
        ),
        delay=number("control.delay", c["delay"], lo=0.0),
        delay_model=choice("control.delay_model", c["delay_model"], ("all", "neighbors")),
        safety=choice("control.safety", c["safety"], SAFETY),
        safety_distance=length("control.safety_distance", c["safety_distance"]),
        cbf_alpha=gain("control.cbf_alpha", c["cbf_alpha"]),
        cbf_radius=None
        if c["cbf_radius"] is None
        else length("control.cbf_radius", c["cbf_radius"]),
        max_speed=None
        if c["max_speed"] is None
        else number("control.max_speed", c["max_speed"], lo=0.0, lo_open=True),
        cbf_update=choice("control.cbf_update", c["cbf_update"], SAFETY_UPDATE),
    )


def _sim(s: Mapping[str, Any]) -> SimSpec:
    spec = SimSpec(
        dt=number("sim.dt", s["dt"], lo=0.0, lo_open=True),
        duration=number("sim.duration", s["duration"], lo=0.0, lo_open=True),
        integrator=choice("sim.integrator", s["integrator"], ("rk4", "euler")),
        arrival_radius=length("sim.arrival_radius", s["arrival_radius"]),
        collision_distance=length(
            "sim.collision_distance", s["collision_distance"], positive=False
        ),
    )
    if spec.dt > spec.duration:
        fail("sim.dt", spec.dt, f"a step no longer than sim.duration ({spec.duration:g})")
    return spec


def _reference(data: Mapping[str, Any]) -> ReferenceSpec | None:
    if "reference" not in data:
        return None
    r = check_keys("reference", table("reference", data["reference"]))
    if not isinstance(r["label"], str) or not r["label"]:
        fail("reference.label", r["label"], "a non-empty string")
    if not isinstance(r["source"], str):
        fail("reference.source", r["source"], "a string")
    return ReferenceSpec(
        arrival_time=number("reference.arrival_time", r["arrival_time"], lo=0.0, lo_open=True),
        label=r["label"],
        source=r["source"],
    )


def _check_delay(control: ControlSpec, sim: SimSpec) -> None:
    """A delay is 0 or at least one step: the history is interpolated between stored steps,
    so every delayed time of an RK4 stage must lie in the past (no extrapolation)."""
    if 0 < control.delay < sim.dt:
        fail(
            "control.delay",
            control.delay,
            f"0 or a delay of at least sim.dt = {sim.dt:g} s (the history buffer interpolates "
            "between stored steps)",
        )


def _check_safety(control: ControlSpec, sim: SimSpec, followers: FollowersSpec) -> None:
    """The CBF filter's radius within the graph's (its neighbours are the graph's candidates)
    and beyond ``D_s`` (plus ``2 lookahead`` for unicycles: the filter keeps their look-ahead
    points that far apart); ``alpha dt <= 1`` (the sampled barrier's guarantee,
    ``leadfollow.consensus.cbf``)."""
    if control.safety == "apf":
        return
    radius = control.rho if control.cbf_radius is None else control.cbf_radius
    inner = control.safety_distance + followers.body_margin
    if not inner < radius <= control.rho:
        what = "control.safety_distance" + (" + 2 followers.lookahead" if followers.nh else "")
        fail(
            "control.cbf_radius",
            radius,
            f"a radius in ({what} = {inner:g}, control.rho = {control.rho:g}]",
        )
    if control.cbf_alpha * sim.dt > 1:
        fail(
            "control.cbf_alpha",
            control.cbf_alpha,
            f"alpha * sim.dt <= 1 (sim.dt = {sim.dt:g}): the sampled barrier's guarantee",
        )


def _check_positions(followers: FollowersSpec, leader: tuple[float, ...], collision: float) -> None:
    """Explicit followers: apart from each other and from the leader's start."""
    positions, min_separation = followers.positions, followers.min_separation
    if positions is None:
        return
    pts = np.asarray(positions, dtype=float)
    need = max(collision, min_separation or 0.0)
    what = (
        f"followers.min_separation = {need:g}"
        if min_separation is not None and min_separation >= collision
        else f"sim.collision_distance = {need:g}"
    )
    gap = np.linalg.norm(pts - np.asarray(leader), axis=1)
    if gap.min() < need or gap.min() == 0:
        i = int(np.argmin(gap))
        fail(
            f"followers.positions[{i}]",
            list(positions[i]),
            f"a point at least {what} from leader.start {list(leader)} (it is {gap[i]:.3g} away)",
        )
    if len(pts) < 2:
        return
    close = [
        (a, b)
        for a, b in sorted(cKDTree(pts).query_pairs(need), key=lambda p: (p[1], p[0]))
        if math.dist(positions[a], positions[b]) < need or positions[a] == positions[b]
    ]
    if close:
        a, b = close[0]
        fail(
            f"followers.positions[{b}]",
            list(positions[b]),
            f"a point at least {what} from followers.positions[{a}] "
            f"(it is {math.dist(positions[a], positions[b]):.3g} away)",
        )


# --------------------------------------------------------------------------- the whole file


def _sections(data: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The top-level keys and the six simulation sections, defaults filled in."""
    if not isinstance(data, Mapping):
        fail("scenario", data, "a TOML table")
    top = check_keys("", {k: v for k, v in data.items() if k not in SCHEMA or k == ""})
    sections: dict[str, dict[str, Any]] = {}
    for name in ("workspace", "leader", "planner", "followers", "control", "sim"):
        values = table(name, data.get(name, {}))
        if name in _REQUIRED_SECTIONS and name not in data:
            fail(name, None, f"a [{name}] table (this section is required)")
        sections[name] = check_keys(name, values)
    if not isinstance(top["name"], str) or not top["name"]:
        fail("name", top["name"], "a non-empty string")
    if not isinstance(top["description"], str):
        fail("description", top["description"], "a string")
    return top, sections


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a parsed TOML document and build a :class:`~leadfollow.Scenario`.

    Parameters
    ----------
    data : mapping
        The parsed TOML (sections as nested mappings).
    source : str
        Shown in messages and outputs.

    Returns
    -------
    Scenario
        Every field checked, the defaults of the schema filled in.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        Naming the first offending field.

    Examples
    --------
    >>> data = {"workspace": {"bounds": [[0, 0], [10, 10]]},
    ...         "leader": {"start": [1, 1], "goal": [9, 9]},
    ...         "followers": {"count": 2, "spawn_box": [[0, 0], [3, 3]]},
    ...         "control": {"k": 1.0, "controller": {"num": [1], "den": [1, 1]}}}
    >>> scenario_from_dict(data).planner.restarts
    8
    """
    top, s = _sections(data)
    ws, walls = _workspace(s["workspace"])
    leader = _leader(s["leader"], ws)
    planner = _planner(s["planner"], ws.dim)
    followers = _followers(s["followers"], ws)
    control = _control(s["control"])
    sim = _sim(s["sim"])
    _check_positions(followers, leader.start, sim.collision_distance)
    _check_delay(control, sim)
    _check_safety(control, sim, followers)
    return Scenario(
        name=top["name"],
        description=top["description"],
        workspace=ws,
        leader=leader,
        planner=planner,
        followers=followers,
        control=control,
        sim=sim,
        source=source,
        reference=_reference(data),
        walls=walls,
    )


def _long_integer(text: str, source: str) -> ScenarioError:
    """The refusal of an integer tomllib cannot read (more digits than Python's int-str limit),
    naming its key when the line can be found."""
    field = source
    section = ""
    for line in text.splitlines():
        head = re.match(r"\s*\[\s*([^\]\s]+)\s*\]", line)
        if head:
            section = head.group(1) + "."
        key = re.match(r"\s*([A-Za-z0-9_\-]+)\s*=", line)
        if key and re.search(r"\d[\d_]{4000,}", line):
            field = section + key.group(1)
            break
    return ScenarioError(field, "<an integer of more than 4300 digits>", "a finite number")


def load_scenario_text(text: str, source: str = "<text>") -> Scenario:
    """Parse and validate TOML text.

    Examples
    --------
    >>> load_scenario_text("[sim]\\ndt = " + "9" * 5000)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: sim.dt: got '<an integer of more than 4300 digits>'; ...
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "malformed TOML", f"valid TOML ({exc})") from None
    except ValueError:  # an integer beyond Python's int-str limit (4300 digits)
        raise _long_integer(text, source) from None
    try:
        return scenario_from_dict(data, source)
    except PlannerInputError as exc:  # geometry validation inside Workspace
        raise ScenarioError(exc.field, exc.value, exc.expected) from None


def builtin_names() -> tuple[str, ...]:
    """Names of the scenarios shipped in ``sim/scenarios``.

    Returns
    -------
    tuple of str
        Sorted; each is accepted by :func:`load_scenario` (``leadfollow scenario list``).

    Examples
    --------
    >>> builtin_names()
    ('crowd', 'maze', 'paper', 'swarm', 'swarm10k')
    """
    files = resources.files("leadfollow.sim").joinpath("scenarios").iterdir()
    return tuple(sorted(f.name[:-5] for f in files if f.name.endswith(".toml")))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    if name not in builtin_names():
        fail("scenario", name, "a built-in name (" + ", ".join(builtin_names()) + ") or a file")
    return (
        resources.files("leadfollow.sim").joinpath("scenarios", f"{name}.toml").read_text("utf-8")
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name, or a TOML file by path.

    Parameters
    ----------
    name_or_path : str or path
        A name from :func:`builtin_names`, or the path of a TOML file (every key:
        :doc:`/scenarios`).

    Returns
    -------
    Scenario
        Validated: every field checked, unknown keys rejected.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        Missing file, malformed TOML, or any invalid field.

    Examples
    --------
    >>> load_scenario("paper").leader.goal
    (49.0, 49.0)
    >>> load_scenario("no-such-scenario")
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: scenario: got 'no-such-scenario'; expected a built-in ...
    """
    key = str(name_or_path)
    if key in builtin_names() and not Path(key).is_file():
        return load_scenario_text(builtin_text(key), source=key)
    path = Path(key)
    if not path.is_file():
        fail(
            "scenario",
            key,
            "a built-in name (" + ", ".join(builtin_names()) + ") or an existing TOML file",
        )
    try:
        text = path.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError("scenario", key, f"a readable UTF-8 file ({exc})") from None
    return load_scenario_text(text, source=str(path))
