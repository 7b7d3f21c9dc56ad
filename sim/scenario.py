"""Scenarios: frozen dataclasses loaded from TOML and validated on load.

A scenario is a built-in name (``paper``; see :func:`builtin_names`) or a path to a TOML file.
Unknown keys, wrong types, wrong vector lengths, non-finite numbers and geometric mistakes (a
start inside an obstacle, inverted bounds, ...) raise :class:`leadfollow.sim.errors.ScenarioError`
whose
message names the field, the value and what was expected.

The file format is documented in ``docs/scenarios.md``; every key, its default and meaning is
listed in :data:`SCHEMA`.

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

import copy
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from leadfollow.planner.errors import PlannerInputError
from leadfollow.planner.exact_path import EXACT_PLANNER
from leadfollow.planner.geometry import Workspace
from leadfollow.planner.registry import planner_names
from leadfollow.planner.restarts import MAX_RESTARTS
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.formations import FORMATIONS, formation_offsets
from leadfollow.sim.limits import MAX_FOLLOWERS, MAX_ITERATIONS, MAX_TIME_LIMIT
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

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
    "initial_positions",
    "load_scenario",
    "load_scenario_text",
    "scenario_from_dict",
    "spawn_capacity",
    "with_overrides",
]

_REQUIRED = object()

#: Every key of the format: ``section -> key -> (default or _REQUIRED, description)``.
SCHEMA: dict[str, dict[str, tuple[Any, str]]] = {
    "": {
        "name": ("custom", "scenario name, shown in outputs"),
        "description": ("", "free text"),
    },
    "workspace": {
        "bounds": (_REQUIRED, "[[lo...], [hi...]] box corners; 2 or 3 numbers each (dimension)"),
        "obstacles": ([], "list of {center = [...], radius = r}: circles (2-D) or spheres (3-D)"),
        "walls": (
            False,
            "the box faces repel the followers like obstacle surfaces (mu_c, d_c; eqs. 8, 10)",
        ),
    },
    "leader": {
        "start": (_REQUIRED, "leader start position"),
        "goal": (_REQUIRED, "leader goal position"),
        "gain": (15.0, "leader consensus gain: u_a,0 = gain * (waypoint - x0)"),
        "waypoint_tolerance": (0.5, "distance at which the leader moves on to the next waypoint"),
    },
    "planner": {
        "algorithm": (
            "rrtstar",
            "OMPL planner name (see `leadfollow plan --help`), or 'exact': the tangent-graph "
            "optimum among disks (2-D only), sampled at range",
        ),
        "range": (1.0, "steering step, the paper's epsilon"),
        "iterations": (5000, "RRT* iteration budget, the paper's n (0: use time_limit only)"),
        "time_limit": (
            0.0,
            "wall-clock limit in seconds (0: none; needed for planners without an iteration count)",
        ),
        "seed": (1, "planner seed (OMPL's RNG is reseeded for every plan)"),
        "goal_tolerance": (0.5, "planner goal region radius; the path is then joined to the goal"),
        "simplify": (False, "shortcut and smooth the path with OMPL's PathSimplifier"),
        "clearance": (
            0.0,
            "margin added to every obstacle radius for planning, so the leader's path keeps "
            "out of the obstacle repulsion (the exact optimum is for the same margin)",
        ),
        "neighbors": ("knearest", "RRT* rewiring neighbourhood: 'knearest' or 'radius'"),
        "rewire_factor": (1.1, "OMPL's rewire factor (scales k or the rewiring radius)"),
        "restarts": (
            8,
            "independently seeded runs of the planner (seed, then hashes of seed and run), "
            "hybridized into one path, then simplified when simplify is set; iterations are per "
            "run, a time_limit is shared",
        ),
    },
    "followers": {
        "count": (_REQUIRED, "number of followers N"),
        "seed": (0, "seed of the random spawn"),
        "spawn_box": (None, "[[lo...], [hi...]] uniform random spawn region"),
        "positions": (None, "explicit follower positions [[...], ...] (instead of spawn_box)"),
        "min_separation": (
            None,
            "minimum distance between spawned followers (default d_b / 2: the closest approach "
            "the time-step check assumes)",
        ),
        "spawn_density": (
            None,
            "followers per unit area (2-D) or volume (3-D): the spawn region becomes the square "
            "(cube) of that density for followers.count, centred on spawn_box's centre, so "
            "--followers scales it",
        ),
        "formation": (
            "none",
            "'none' (the paper: all converge on the leader), 'grid', 'ring' or 'wedge': "
            "consensus on x_i - delta_i, followers start near their slots",
        ),
        "spacing": (3.0, "distance between neighbouring slots of a named formation"),
        "offsets": (None, "explicit formation offsets [[...], ...], one per follower"),
    },
    "control": {
        "k": (_REQUIRED, "consensus gain k (Theorem 1: 0 < k < k*)"),
        "controller": (_REQUIRED, "C(s) as {num = [...], den = [...]}, highest power first"),
        "gamma": (0.2, "leader speed factor, 0 < gamma < 1 (eq. 12)"),
        "rho": (6.0, "communication radius of the switching disk graph"),
        "d_b": (2.0, "inter-agent repulsion range (eq. 7, 9)"),
        "d_c": (2.0, "obstacle repulsion range (eq. 8, 10)"),
        "mu_b": (80.0, "inter-agent repulsion gain"),
        "mu_c": (80.0, "obstacle repulsion gain"),
        "obstacle_distance": (
            "surface",
            "'surface' (distance to the obstacle surface) or "
            "'center' (the paper's literal reading)",
        ),
        "leader_repulsion": (
            True,
            "followers are repelled by the leader (eq. 7 over j = 0); false: the paper-literal law",
        ),
    },
    "sim": {
        "dt": (0.01, "fixed integration step (s)"),
        "duration": (60.0, "simulated time (s)"),
        "integrator": ("rk4", "'rk4' or 'euler'"),
        "collision_distance": (
            0.1,
            "followers closer than this count as a collision (agents are points)",
        ),
        "arrival_radius": (
            6.0,
            "the group has arrived when every follower is this close to "
            "the goal and the leader has reached it",
        ),
    },
    "reference": {
        "arrival_time": (
            _REQUIRED,
            "published arrival time (s) to compare the run's arrival time with",
        ),
        "label": ("reference", "short name of the reference shown in outputs, e.g. `'paper'`"),
        "source": ("", "where the reference value comes from (free text)"),
    },
}


@dataclass(frozen=True)
class LeaderSpec:
    """The leader: start, goal, and its waypoint-following law."""

    start: tuple[float, ...]
    goal: tuple[float, ...]
    gain: float
    waypoint_tolerance: float


@dataclass(frozen=True)
class PlannerSpec:
    """Leader path planner settings (mapped onto OMPL in :mod:`leadfollow.planner.ompl_backend`)."""

    algorithm: str
    range: float
    iterations: int
    time_limit: float
    seed: int
    goal_tolerance: float
    simplify: bool
    clearance: float
    neighbors: str
    rewire_factor: float
    restarts: int = 1


@dataclass(frozen=True)
class FollowersSpec:
    """Followers: how many and where they start."""

    count: int
    seed: int
    spawn_box: tuple[tuple[float, ...], tuple[float, ...]] | None
    positions: tuple[tuple[float, ...], ...] | None
    min_separation: float | None
    spawn_density: float | None = None
    formation: str = "none"
    spacing: float = 3.0
    offsets: tuple[tuple[float, ...], ...] | None = None

    @property
    def has_formation(self) -> bool:
        """A named shape or explicit offsets (``formation = "none"`` without offsets: no)."""
        return self.formation != "none" or self.offsets is not None

    def offsets_array(self, dim: int) -> NDArray[np.float64] | None:
        """The ``(count, dim)`` offsets ``delta_i``, or None without a formation (the paper)."""
        if self.offsets is not None:
            return np.array(self.offsets, dtype=float).reshape(self.count, dim)
        if self.formation == "none":
            return None
        return formation_offsets(self.formation, self.count, dim, self.spacing)

    def spawn_region(self) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
        """The box followers are drawn from: ``spawn_box``, or its density-sized version.

        With ``spawn_density`` the region is the square (cube) of measure
        ``count / spawn_density`` centred on ``spawn_box``'s centre.
        """
        if self.spawn_box is None:
            return None
        if self.spawn_density is None:
            return self.spawn_box
        lo, hi = (np.asarray(v, dtype=float) for v in self.spawn_box)
        half = 0.5 * (self.count / self.spawn_density) ** (1.0 / len(lo))
        mid = (lo + hi) / 2
        return tuple((mid - half).tolist()), tuple((mid + half).tolist())


@dataclass(frozen=True)
class ControlSpec:
    """The protocol: consensus gain and C(s), leader factor, graph radius, potential fields."""

    k: float
    num: tuple[float, ...]
    den: tuple[float, ...]
    gamma: float
    rho: float
    d_b: float
    d_c: float
    mu_b: float
    mu_c: float
    obstacle_distance: str
    leader_repulsion: bool = True


@dataclass(frozen=True)
class SimSpec:
    """Fixed-step integration settings."""

    dt: float
    duration: float
    integrator: str
    arrival_radius: float
    collision_distance: float


@dataclass(frozen=True)
class ReferenceSpec:
    """Published values a run is compared with (the optional ``[reference]`` table)."""

    arrival_time: float
    label: str
    source: str


@dataclass(frozen=True, eq=False)
class Scenario:
    """A complete, validated scenario.

    Attributes
    ----------
    name, description : str
        Shown in outputs; free text.
    workspace : leadfollow.planner.geometry.Workspace
        The box and the obstacles (circles in 2-D, spheres in 3-D).
    leader, planner, followers, control, sim : frozen dataclasses
        The sections of the TOML file (``LeaderSpec``, ``PlannerSpec``, ``FollowersSpec``,
        ``ControlSpec``, ``SimSpec``); every key: :doc:`/scenarios`.
    source : str
        Where it was loaded from (built-in name or file path).
    reference : ReferenceSpec or None
        The optional ``[reference]`` table (published values to compare with).

    Examples
    --------
    >>> sc = load_scenario("paper")
    >>> sc.name, sc.dim, sc.followers.count, sc.control.k, sc.workspace.n_obstacles
    ('paper', 2, 4, 1.5, 4)
    """

    name: str
    description: str
    workspace: Workspace
    leader: LeaderSpec
    planner: PlannerSpec
    followers: FollowersSpec
    control: ControlSpec
    sim: SimSpec
    source: str
    reference: ReferenceSpec | None = None
    walls: bool = False

    @property
    def dim(self) -> int:
        """Spatial dimension (2 or 3)."""
        return self.workspace.dim

    def to_dict(self) -> dict[str, Any]:
        """The scenario as a TOML-ready dict (round-trips through
        :func:`~leadfollow.sim.scenario.scenario_from_dict`)."""
        ws = self.workspace
        fol = self.followers
        c = self.control
        followers: dict[str, Any] = {
            "count": fol.count,
            "seed": fol.seed,
        }
        if fol.min_separation is not None:
            followers["min_separation"] = fol.min_separation
        if fol.spawn_box is not None:
            followers["spawn_box"] = [list(fol.spawn_box[0]), list(fol.spawn_box[1])]
        if fol.spawn_density is not None:
            followers["spawn_density"] = fol.spawn_density
        if fol.positions is not None:
            followers["positions"] = [list(p) for p in fol.positions]
        followers["formation"] = fol.formation
        followers["spacing"] = fol.spacing
        if fol.offsets is not None:
            followers["offsets"] = [list(p) for p in fol.offsets]
        return {
            "name": self.name,
            "description": self.description,
            "workspace": {
                "bounds": [list(ws.lower), list(ws.upper)],
                "walls": self.walls,
                "obstacles": [
                    {"center": [float(v) for v in cen], "radius": float(r)}
                    for cen, r in zip(ws.centers, ws.radii, strict=True)
                ],
            },
            "leader": {
                "start": list(self.leader.start),
                "goal": list(self.leader.goal),
                "gain": self.leader.gain,
                "waypoint_tolerance": self.leader.waypoint_tolerance,
            },
            "planner": dict(vars(self.planner)),
            "followers": followers,
            "control": {
                "k": c.k,
                "controller": {"num": list(c.num), "den": list(c.den)},
                "gamma": c.gamma,
                "rho": c.rho,
                "d_b": c.d_b,
                "d_c": c.d_c,
                "mu_b": c.mu_b,
                "mu_c": c.mu_c,
                "obstacle_distance": c.obstacle_distance,
                "leader_repulsion": c.leader_repulsion,
            },
            "sim": dict(vars(self.sim)),
        } | ({"reference": dict(vars(self.reference))} if self.reference is not None else {})


# --------------------------------------------------------------------------- validation helpers


def _fail(field: str, value: object, expected: str) -> NoReturn:
    raise ScenarioError(field, value, expected)


def _number(
    field: str,
    value: object,
    *,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
    hi_open: bool = False,
) -> float:
    rng = ""
    if lo is not None or hi is not None:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_txt = "-inf" if lo is None else f"{lo:g}"
        hi_txt = "inf" if hi is None else f"{hi:g}"
        rng = f" in {left}{lo_txt}, {hi_txt}{right}"
    expected = f"a finite number{rng}"
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(field, value, expected)
    v = float(value)
    if not math.isfinite(v):
        _fail(field, value, expected)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        _fail(field, value, expected)
    if hi is not None and (v > hi or (hi_open and v == hi)):
        _fail(field, value, expected)
    return v


def _integer(field: str, value: object, *, lo: int, hi: int | None = None, cap: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        _fail(field, value, f"an integer >= {lo}")
    if hi is not None and value > hi:
        _fail(field, value, f"an integer in [{lo}, {hi}] (the documented cap {cap})")
    return int(value)


def _choice(field: str, value: object, options: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in options:
        _fail(field, value, "one of " + ", ".join(repr(o) for o in options))
    return value


def _boolean(field: str, value: object) -> bool:
    if not isinstance(value, bool):
        _fail(field, value, "true or false")
    return value


def _vector(field: str, value: object, dim: int | None) -> tuple[float, ...]:
    what = f"a list of {dim} finite numbers" if dim else "a list of 2 or 3 finite numbers"
    if not isinstance(value, list | tuple) or (dim is not None and len(value) != dim):
        _fail(field, value, what)
    if dim is None and len(value) not in (2, 3):
        _fail(field, value, what)
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            _fail(field, value, what)
        out.append(float(v))
    return tuple(out)


def _box(field: str, value: object, dim: int | None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    expected = "[[lo...], [hi...]] with 2 or 3 finite numbers each, lo < hi"
    if not isinstance(value, list | tuple) or len(value) != 2:
        _fail(field, value, expected)
    try:
        lo = _vector(field, value[0], dim)
        hi = _vector(field, value[1], dim if dim else len(lo))
    except ScenarioError:
        _fail(field, value, expected)
    if not all(h > low for low, h in zip(lo, hi, strict=True)):
        _fail(field, value, "lower corner strictly below upper corner in every coordinate")
    return lo, hi


def _coefficients(field: str, value: object) -> tuple[float, ...]:
    expected = "a non-empty list of finite numbers, highest power first"
    if not isinstance(value, list | tuple) or len(value) == 0:
        _fail(field, value, expected)
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            _fail(field, value, expected)
        out.append(float(v))
    return tuple(out)


def _check_keys(section: str, table: Mapping[str, Any]) -> dict[str, Any]:
    """Fill defaults, reject unknown keys and missing required ones."""
    spec = SCHEMA[section]
    where = f"{section}." if section else ""
    for key in table:
        if key not in spec and not (section == "" and key in SCHEMA):
            known = ", ".join(sorted(spec))
            if section == "":
                sections = ", ".join(f"[{s}]" for s in SCHEMA if s)
                _fail(key, table[key], f"a known key: a section ({sections}) or {known}")
            _fail(f"{where}{key}", table[key], f"a known key of [{section}] ({known})")
    out: dict[str, Any] = {}
    for key, (default, _) in spec.items():
        if key in table:
            out[key] = table[key]
        elif default is _REQUIRED:
            _fail(f"{where}{key}", None, "a value (this key is required)")
        else:
            out[key] = copy.deepcopy(default)
    return out


def _point_check(ws: Workspace, field: str, p: tuple[float, ...]) -> None:
    if not ws.in_bounds(p)[0]:
        _fail(field, list(p), f"a point inside the bounds {[list(ws.lower), list(ws.upper)]}")
    if ws.n_obstacles and ws.clearance(p)[0] <= 0:
        i = int(np.argmin(ws.surface_distance(p)[0]))
        _fail(field, list(p), f"a point outside every obstacle (it is inside obstacle {i})")


def _check_positions(
    positions: tuple[tuple[float, ...], ...],
    leader: tuple[float, ...],
    min_separation: float | None,
    collision: float,
) -> None:
    """Explicit followers: apart from each other and from the leader's start."""
    from scipy.spatial import cKDTree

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
        _fail(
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
        _fail(
            f"followers.positions[{b}]",
            list(positions[b]),
            f"a point at least {what} from followers.positions[{a}] "
            f"(it is {math.dist(positions[a], positions[b]):.3g} away)",
        )


# --------------------------------------------------------------------------- loading


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a parsed TOML document and build a :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        The parsed TOML (sections as nested mappings).
    source : str
        Shown in messages and outputs.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        Naming the first offending field.
    """
    if not isinstance(data, Mapping):
        _fail("scenario", data, "a TOML table")
    top = _check_keys("", {k: v for k, v in data.items() if k not in SCHEMA or k == ""})
    sections: dict[str, dict[str, Any]] = {}
    for name in ("workspace", "leader", "planner", "followers", "control", "sim"):
        table = data.get(name, {})
        if not isinstance(table, Mapping):
            _fail(name, table, "a TOML table [" + name + "]")
        if name in ("workspace", "leader", "followers", "control") and name not in data:
            _fail(name, None, f"a [{name}] table (this section is required)")
        sections[name] = _check_keys(name, table)

    w = sections["workspace"]
    lo, hi = _box("workspace.bounds", w["bounds"], None)
    dim = len(lo)
    obstacles = w["obstacles"]
    if not isinstance(obstacles, list):
        _fail("workspace.obstacles", obstacles, "a list of {center = [...], radius = r}")
    centers, radii = [], []
    for i, ob in enumerate(obstacles):
        f = f"workspace.obstacles[{i}]"
        if not isinstance(ob, Mapping) or set(ob) != {"center", "radius"}:
            _fail(f, ob, "a table with exactly the keys center and radius")
        centers.append(_vector(f + ".center", ob["center"], dim))
        radii.append(_number(f + ".radius", ob["radius"], lo=0.0, lo_open=True))
    ws = Workspace(
        lower=lo, upper=hi, centers=np.array(centers).reshape(-1, dim), radii=np.array(radii)
    )

    le = sections["leader"]
    start = _vector("leader.start", le["start"], dim)
    goal = _vector("leader.goal", le["goal"], dim)
    _point_check(ws, "leader.start", start)
    _point_check(ws, "leader.goal", goal)
    if math.dist(start, goal) == 0:
        _fail("leader.goal", list(goal), "a goal different from leader.start (nothing to plan)")
    leader = LeaderSpec(
        start=start,
        goal=goal,
        gain=_number("leader.gain", le["gain"], lo=0.0, lo_open=True),
        waypoint_tolerance=_number(
            "leader.waypoint_tolerance", le["waypoint_tolerance"], lo=0.0, lo_open=True
        ),
    )

    p = sections["planner"]
    names = (*planner_names(), EXACT_PLANNER)
    algorithm = _choice("planner.algorithm", p["algorithm"], names)
    if algorithm == EXACT_PLANNER and dim != 2:
        _fail(
            "planner.algorithm",
            algorithm,
            "an OMPL planner in 3-D ('exact' is the 2-D tangent-graph optimum among disks)",
        )
    planner = PlannerSpec(
        algorithm=algorithm,
        range=_number("planner.range", p["range"], lo=0.0, lo_open=True),
        iterations=_integer(
            "planner.iterations", p["iterations"], lo=0, hi=MAX_ITERATIONS, cap="MAX_ITERATIONS"
        ),
        time_limit=_number("planner.time_limit", p["time_limit"], lo=0.0, hi=MAX_TIME_LIMIT),
        seed=_integer("planner.seed", p["seed"], lo=0),
        goal_tolerance=_number("planner.goal_tolerance", p["goal_tolerance"], lo=0.0, lo_open=True),
        simplify=_boolean("planner.simplify", p["simplify"]),
        clearance=_number("planner.clearance", p["clearance"], lo=0.0),
        neighbors=_choice("planner.neighbors", p["neighbors"], ("knearest", "radius")),
        rewire_factor=_number("planner.rewire_factor", p["rewire_factor"], lo=0.0, lo_open=True),
        restarts=_integer("planner.restarts", p["restarts"], lo=1),
    )
    if planner.restarts > MAX_RESTARTS:
        _fail("planner.restarts", planner.restarts, f"an integer in 1..{MAX_RESTARTS}")
    if planner.iterations == 0 and planner.time_limit == 0:
        _fail("planner.iterations", 0, "a positive iteration budget, or a planner.time_limit > 0")

    walls = _boolean("workspace.walls", w["walls"])
    fo = sections["followers"]
    count = _integer("followers.count", fo["count"], lo=1, hi=MAX_FOLLOWERS, cap="MAX_FOLLOWERS")
    formation = _choice("followers.formation", fo["formation"], FORMATIONS)
    spacing = _number("followers.spacing", fo["spacing"], lo=0.0, lo_open=True)
    offsets = None
    if fo["offsets"] is not None:
        if formation != "none":
            _fail("followers.offsets", "given", f"no offsets with formation = {formation!r}")
        raw = fo["offsets"]
        if not isinstance(raw, list) or len(raw) != count:
            _fail("followers.offsets", raw, f"a list of {count} offsets (followers.count)")
        offsets = tuple(_vector(f"followers.offsets[{i}]", q, dim) for i, q in enumerate(raw))
    shaped = formation != "none" or offsets is not None
    spawn_box = positions = None
    if shaped and fo["spawn_box"] is not None:
        _fail(
            "followers.spawn_box",
            fo["spawn_box"],
            "no spawn_box with a formation (followers start near their slots; or give positions)",
        )
    if shaped and fo["positions"] is None:
        pass  # spawned around the slots (initial_positions)
    elif (fo["spawn_box"] is None) == (fo["positions"] is None):
        _fail(
            "followers",
            sorted(k for k in ("spawn_box", "positions") if fo[k] is not None),
            "exactly one of spawn_box or positions",
        )
    density = None
    if fo["spawn_density"] is not None:
        if fo["spawn_box"] is None:
            _fail("followers.spawn_density", fo["spawn_density"], "a spawn_box to centre it on")
        density = _number("followers.spawn_density", fo["spawn_density"], lo=0.0, lo_open=True)
    if fo["spawn_box"] is not None:
        spawn_box = _box("followers.spawn_box", fo["spawn_box"], dim)
        field = "followers.spawn_box"
        region = FollowersSpec(count, 0, spawn_box, None, None, density).spawn_region()
        assert region is not None
        if density is not None:
            field = "followers.spawn_density"
        if not (ws.in_bounds(region[0])[0] and ws.in_bounds(region[1])[0]):
            _fail(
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
        corners = np.array(np.meshgrid(*zip(*region, strict=True))).reshape(dim, -1).T
        inside = ws.surface_distance(corners) < 0 if ws.n_obstacles else np.zeros((1, 0), bool)
        if ws.n_obstacles and inside.all(axis=0).any():
            _fail(
                field,
                [list(region[0]), list(region[1])],
                "a region not inside an obstacle",
            )
    elif fo["positions"] is not None:
        raw = fo["positions"]
        if not isinstance(raw, list) or len(raw) != count:
            _fail("followers.positions", raw, f"a list of {count} points (followers.count)")
        positions = tuple(_vector(f"followers.positions[{i}]", q, dim) for i, q in enumerate(raw))
        for i, q in enumerate(positions):
            _point_check(ws, f"followers.positions[{i}]", q)
    followers = FollowersSpec(
        count=count,
        seed=_integer("followers.seed", fo["seed"], lo=0),
        spawn_box=spawn_box,
        positions=positions,
        min_separation=None
        if fo["min_separation"] is None
        else _number("followers.min_separation", fo["min_separation"], lo=0.0),
        spawn_density=density,
        formation=formation,
        spacing=spacing,
        offsets=offsets,
    )

    c = sections["control"]
    ctrl = c["controller"]
    if not isinstance(ctrl, Mapping) or set(ctrl) != {"num", "den"}:
        _fail("control.controller", ctrl, "a table {num = [...], den = [...]}")
    control = ControlSpec(
        k=_number("control.k", c["k"], lo=0.0, lo_open=True),
        num=_coefficients("control.controller.num", ctrl["num"]),
        den=_coefficients("control.controller.den", ctrl["den"]),
        gamma=_number("control.gamma", c["gamma"], lo=0.0, lo_open=True, hi=1.0, hi_open=True),
        rho=_number("control.rho", c["rho"], lo=0.0, lo_open=True),
        d_b=_number("control.d_b", c["d_b"], lo=0.0, lo_open=True),
        d_c=_number("control.d_c", c["d_c"], lo=0.0, lo_open=True),
        mu_b=_number("control.mu_b", c["mu_b"], lo=0.0),
        mu_c=_number("control.mu_c", c["mu_c"], lo=0.0),
        obstacle_distance=_choice(
            "control.obstacle_distance", c["obstacle_distance"], ("surface", "center")
        ),
        leader_repulsion=_boolean("control.leader_repulsion", c["leader_repulsion"]),
    )
    if control.den[0] == 0:
        _fail("control.controller.den", list(control.den), "a non-zero leading coefficient")

    s = sections["sim"]
    simspec = SimSpec(
        dt=_number("sim.dt", s["dt"], lo=0.0, lo_open=True),
        duration=_number("sim.duration", s["duration"], lo=0.0, lo_open=True),
        integrator=_choice("leadfollow.sim.integrator", s["integrator"], ("rk4", "euler")),
        arrival_radius=_number("sim.arrival_radius", s["arrival_radius"], lo=0.0, lo_open=True),
        collision_distance=_number("sim.collision_distance", s["collision_distance"], lo=0.0),
    )
    if simspec.dt > simspec.duration:
        _fail("sim.dt", simspec.dt, f"a step no longer than sim.duration ({simspec.duration:g})")
    if positions is not None:
        _check_positions(positions, start, followers.min_separation, simspec.collision_distance)

    reference = None
    if "reference" in data:
        ref = data["reference"]
        if not isinstance(ref, Mapping):
            _fail("reference", ref, "a TOML table [reference]")
        r = _check_keys("reference", ref)
        for key in ("label", "source"):
            if not isinstance(r[key], str) or (key == "label" and not r[key]):
                _fail(
                    f"reference.{key}",
                    r[key],
                    "a non-empty string" if key == "label" else "a string",
                )
        reference = ReferenceSpec(
            arrival_time=_number("reference.arrival_time", r["arrival_time"], lo=0.0, lo_open=True),
            label=r["label"],
            source=r["source"],
        )

    name = top["name"]
    if not isinstance(name, str) or not name:
        _fail("name", name, "a non-empty string")
    if not isinstance(top["description"], str):
        _fail("description", top["description"], "a string")
    return Scenario(
        name=name,
        description=top["description"],
        workspace=ws,
        leader=leader,
        planner=planner,
        followers=followers,
        control=control,
        sim=simspec,
        source=source,
        reference=reference,
        walls=walls,
    )


def load_scenario_text(text: str, source: str = "<text>") -> Scenario:
    """Parse and validate TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "malformed TOML", f"valid TOML ({exc})") from None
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
    ('maze', 'paper', 'swarm', 'swarm10k')
    """
    files = resources.files("leadfollow.sim").joinpath("scenarios").iterdir()
    return tuple(sorted(f.name[:-5] for f in files if f.name.endswith(".toml")))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    if name not in builtin_names():
        _fail("scenario", name, "a built-in name (" + ", ".join(builtin_names()) + ") or a file")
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
        _fail(
            "scenario",
            key,
            "a built-in name (" + ", ".join(builtin_names()) + ") or an existing TOML file",
        )
    try:
        text = path.read_text("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError("scenario", key, f"a readable UTF-8 file ({exc})") from None
    return load_scenario_text(text, source=str(path))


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
    >>> with_overrides(load_scenario("paper"), {"sim.dt": 0.02}).sim.dt
    0.02
    >>> with_overrides(load_scenario("paper"), {"control.k": -1})
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: control.k: got -1...
    """
    data = scenario.to_dict()
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        table: Any = data
        section = parts[0] if len(parts) > 1 else ""
        if section and section not in SCHEMA:
            _fail(
                dotted,
                value,
                "a key of the form section.key (sections: "
                + ", ".join(s for s in SCHEMA if s)
                + ")",
            )
        if len(parts) >= 2 and parts[1] not in SCHEMA.get(section, {}):
            _fail(dotted, value, f"a known key of [{section}] ({', '.join(SCHEMA[section])})")
        for part in parts[:-1]:
            if not isinstance(table, dict) or part not in table:
                table[part] = {}
            table = table[part]
        if not isinstance(table, dict):
            _fail(dotted, value, "a key inside a table")
        table[parts[-1]] = value
        if dotted == "followers.positions":
            table.pop("spawn_box", None)
        if dotted == "followers.spawn_box":
            table.pop("positions", None)
        if dotted in ("followers.formation", "followers.offsets") and value not in ("none", None):
            table.pop("spawn_box", None)  # a formation spawns around its slots
            table.pop("spawn_density", None)
    return scenario_from_dict(data, source=scenario.source)


def _greedy_separated(
    chosen: NDArray[np.float64], cand: NDArray[np.float64], min_sep: float, need: int
) -> NDArray[np.float64]:
    """The candidates a sequential rejection would accept, in order, at most ``need``.

    Candidate q is accepted iff it is at least ``min_sep`` from every accepted point before it
    (``chosen`` and the accepted earlier candidates): the same draw as testing the candidates
    one by one, but conflicts are found with KD-trees (O(m log m)) and only candidates with an
    earlier neighbour closer than ``min_sep`` are visited in Python.
    """
    if len(cand) == 0 or need <= 0:
        return cand[:0]
    sep2 = min_sep**2
    reach = min_sep * (1 + 1e-9) + 1e-300  # a superset of the pairs; filtered exactly below
    if len(chosen) and min_sep > 0:
        _, nearest = cKDTree(chosen).query(cand, k=1)
        d2 = np.sum((chosen[nearest] - cand) ** 2, axis=1)  # the one-by-one rule's arithmetic
        cand = cand[d2 >= sep2]
    if min_sep > 0 and len(cand) > 1:
        pairs = cKDTree(cand).query_pairs(reach, output_type="ndarray")
        if len(pairs):
            d2 = np.sum((cand[pairs[:, 0]] - cand[pairs[:, 1]]) ** 2, axis=1)
            pairs = pairs[d2 < sep2]
        keep = np.ones(len(cand), bool)
        if len(pairs):
            later = np.maximum(pairs[:, 0], pairs[:, 1])
            earlier = np.minimum(pairs[:, 0], pairs[:, 1])
            order = np.argsort(later, kind="stable")
            later, earlier = later[order], earlier[order]
            starts = np.flatnonzero(np.r_[True, later[1:] != later[:-1]])
            ends = np.r_[starts[1:], len(later)]
            spans = zip(later[starts].tolist(), starts.tolist(), ends.tolist(), strict=True)
            for b, lo, hi in spans:
                if keep[earlier[lo:hi]].any():
                    keep[b] = False
        cand = cand[keep]
    return cand[:need]


def _slot_spawn(scenario: Scenario) -> NDArray[np.float64]:
    """Followers near their formation slots around the leader's start (seeded jitter).

    Follower ``i`` starts at ``leader.start + delta_i + u_i``, ``u_i`` uniform in the cube of
    half-side ``0.2 s`` with ``s`` the smallest distance between two slots or a slot and the
    leader (drawn from ``followers.seed``), so followers start at least
    ``s (1 - 0.4 sqrt(d))`` apart and from the leader (``0.43 s`` in 2-D, ``0.31 s`` in 3-D).
    Every start must be in the box and outside the obstacles, or the error names the first
    follower that is not.
    """
    fol = scenario.followers
    off = fol.offsets_array(scenario.dim)
    assert off is not None
    pts = np.vstack([np.zeros((1, scenario.dim)), off])
    if len(pts) > 1:
        dist, _ = cKDTree(pts).query(pts, k=2)
        sep = float(dist[:, 1].min())
    else:
        sep = 0.0
    if not sep > 0:
        _fail("followers.offsets", "coincident slots", "distinct offsets, none at the leader (0)")
    rng = np.random.default_rng(fol.seed)
    x = np.asarray(scenario.leader.start, dtype=float) + off
    x += rng.uniform(-0.2 * sep, 0.2 * sep, size=x.shape)
    ws = scenario.workspace
    bad = ~ws.in_bounds(x)
    if ws.n_obstacles:
        bad |= ws.clearance(x) <= 0
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        _fail(
            "followers.formation",
            fol.formation if fol.offsets is None else "offsets",
            f"every slot start inside the box and outside the obstacles (follower {i} would "
            f"start at {np.round(x[i], 3).tolist()}; {int(bad.sum())} in all): move "
            "leader.start, shrink followers.spacing or lower followers.count",
        )
    return x


def initial_positions(scenario: Scenario) -> NDArray[np.float64]:
    """Follower start positions ``(N, dim)``: explicit, or drawn from the spawn region.

    Spawned points are uniform in the spawn region (``followers.spawn_box``, or the box of
    ``followers.spawn_density`` for ``followers.count``, :meth:`FollowersSpec.spawn_region`),
    drawn in batches, rejected when inside an obstacle's repulsion-free
    clearance (closer than ``min(d_c, ...)`` to a surface is allowed but inside is not) or
    closer than ``followers.min_separation`` to an earlier follower or to the leader's start,
    or (with ``workspace.walls``) closer than ``d_c / 2`` to a face (sequential rejection,
    evaluated with KD-trees: O(N log N), 10 000 followers in well under a second). The draw
    depends only on ``followers.seed``.

    Raises
    ------
    leadfollow.sim.errors.ScenarioError
        When the spawn box cannot hold that many followers.

    Examples
    --------
    >>> x = initial_positions(load_scenario("paper"))
    >>> x.shape
    (4, 2)
    """
    fol = scenario.followers
    if fol.positions is not None:
        return np.array(fol.positions, dtype=float)
    if fol.has_formation:
        return _slot_spawn(scenario)
    region = fol.spawn_region()
    assert region is not None
    lo, hi = (np.asarray(v, dtype=float) for v in region)
    rng = np.random.default_rng(fol.seed)
    ws = scenario.workspace
    # the leader's start counts as an earlier point: no follower starts within min_sep of it
    # (the leader repels followers within d_b, so the time-step check assumes that distance)
    chosen = np.asarray(scenario.leader.start, dtype=float)[None, :]
    min_sep = check_spawn_room(scenario)
    attempts = 0
    batch = max(64, 4 * fol.count)
    while len(chosen) < fol.count + 1:
        attempts += batch
        if attempts > 200 * fol.count + 10_000:
            _fail(
                "followers.spawn_box",
                [lo.tolist(), hi.tolist()],
                f"room for {fol.count} followers at least {min_sep:g} apart "
                "outside the obstacles (enlarge the box or lower followers.min_separation)",
            )
        cand = rng.uniform(lo, hi, size=(batch, scenario.dim))
        cand = cand[ws.clearance(cand) > 0] if ws.n_obstacles else cand
        if scenario.walls:  # repelling faces: start at least d_c / 2 inside (the dt check's)
            face = np.minimum(cand - ws.lower, ws.upper - cand).min(axis=1)
            cand = cand[face >= scenario.control.d_c / 2]
        new = _greedy_separated(chosen, cand, min_sep, fol.count + 1 - len(chosen))
        chosen = np.vstack([chosen, new])
    return chosen[1:]


#: Random sequential packing ("jamming") densities: no rejection sampler places more disks
#: (2-D) or balls (3-D) of diameter s than this fraction of the region's volume.
_JAMMING = {2: 0.547, 3: 0.385}


def check_spawn_room(scenario: Scenario) -> float:
    """Refuse a spawn region that cannot hold ``followers.count`` followers
    ``followers.min_separation`` apart (:func:`spawn_capacity`); return that separation.

    Cheap (no sampling), so callers run it before anything that scales with the group.

    Examples
    --------
    >>> check_spawn_room(load_scenario("paper"))
    1.0
    >>> check_spawn_room(with_overrides(load_scenario("paper"), {"followers.count": 100_000}))
    Traceback (most recent call last):
    ...
    leadfollow.sim.errors.ScenarioError: followers.count: got 100000; expected at most about ...
    """
    fol = scenario.followers
    min_sep = scenario.control.d_b / 2 if fol.min_separation is None else fol.min_separation
    region = fol.spawn_region()
    if fol.positions is not None or region is None:
        return min_sep
    lo, hi = (np.asarray(v, dtype=float) for v in region)
    room = spawn_capacity(lo, hi, min_sep)
    if fol.count > room:
        _fail(
            "followers.count",
            fol.count,
            f"at most about {room:.0f} followers in followers.spawn_box "
            f"{[lo.tolist(), hi.tolist()]} at least {min_sep:g} apart (random packing "
            "limit; enlarge the box or lower followers.min_separation)",
        )
    return min_sep


def spawn_capacity(lo: ArrayLike, hi: ArrayLike, min_separation: float) -> float:
    """Followers a spawn box can hold at ``min_separation`` by random sequential packing
    (an estimate from its volume, no sampling; ``inf`` when the separation is 0).

    Balls of diameter ``min_separation`` around the followers are disjoint and lie in the box
    grown by half that; random packing fills at most ~55 % (2-D) / ~38 % (3-D) of it.

    Examples
    --------
    >>> round(spawn_capacity([0, 0], [8, 8], 1.0))
    56
    """
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    if min_separation <= 0:
        return math.inf
    d = len(lo_a)
    r = min_separation / 2
    volume = float(np.prod(hi_a - lo_a + 2 * r))
    ball = math.pi ** (d / 2) / math.gamma(d / 2 + 1) * r**d
    return _JAMMING.get(d, 0.3) * volume / ball


# --------------------------------------------------------------------------- writing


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
