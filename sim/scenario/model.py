"""The scenario's frozen dataclasses: one per section of the file, and :class:`Scenario`.

A field with a default reads it from :data:`leadfollow.sim.scenario.schema.SCHEMA` (the loader's
defaults), so a spec built in code and one loaded from a file without that key agree.

Examples
--------
>>> PlannerSpec("rrtstar", 1.0, 5000, 0.0, 1, 0.5, False, 0.0, "knearest", 1.1).restarts
8
>>> FollowersSpec(4, 0, ((0.0, 0.0), (8.0, 8.0)), None, None).spawn_region()
((0.0, 0.0), (8.0, 8.0))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from leadfollow.planner.geometry import Workspace
from leadfollow.sim.formations import formation_offsets
from leadfollow.sim.scenario.schema import BODY_KEYS, default
from numpy.typing import NDArray

__all__ = [
    "ControlSpec",
    "FollowersSpec",
    "LeaderSpec",
    "PlannerSpec",
    "ReferenceSpec",
    "Scenario",
    "SimSpec",
]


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
    restarts: int = default("planner", "restarts")


@dataclass(frozen=True)
class FollowersSpec:
    """Followers: how many and where they start."""

    count: int
    seed: int
    spawn_box: tuple[tuple[float, ...], tuple[float, ...]] | None
    positions: tuple[tuple[float, ...], ...] | None
    min_separation: float | None
    spawn_density: float | None = default("followers", "spawn_density")
    formation: str = default("followers", "formation")
    spacing: float = default("followers", "spacing")
    offsets: tuple[tuple[float, ...], ...] | None = default("followers", "offsets")
    model: str = default("followers", "model")
    lookahead: float = default("followers", "lookahead")
    max_speed: float | None = default("followers", "max_speed")
    max_turn_rate: float | None = default("followers", "max_turn_rate")
    headings: float | tuple[float, ...] | None = default("followers", "headings")

    @property
    def nh(self) -> int:
        """Headings per follower in the state and in every recorded row: 1 for unicycles."""
        return 1 if self.model == "unicycle" else 0

    @property
    def body_margin(self) -> float:
        """What the CBF filter adds to ``D_s`` between look-ahead points: ``2 lookahead`` for
        unicycles (each body within ``lookahead`` of its point), else 0 (as
        ``ProtocolParams.body_margin``)."""
        return 2.0 * self.lookahead if self.model == "unicycle" else 0.0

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
    leader_repulsion: bool = default("control", "leader_repulsion")
    leader_info: str = default("control", "leader_info")
    observer_gain: float = default("control", "observer_gain")
    relay_period: int = default("control", "relay_period")
    delay: float = default("control", "delay")
    delay_model: str = default("control", "delay_model")
    safety: str = default("control", "safety")
    safety_distance: float = default("control", "safety_distance")
    cbf_alpha: float = default("control", "cbf_alpha")
    cbf_radius: float | None = default("control", "cbf_radius")
    max_speed: float | None = default("control", "max_speed")
    cbf_update: str = default("control", "cbf_update")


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
    >>> from leadfollow.sim.scenario import load_scenario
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
    walls: bool = default("workspace", "walls")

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
            "followers": followers | _body_keys(fol),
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
                "leader_info": c.leader_info,
                "observer_gain": c.observer_gain,
                "relay_period": c.relay_period,
            }
            | _delay_keys(c)
            | _safety_keys(c),
            "sim": dict(vars(self.sim)),
        } | ({"reference": dict(vars(self.reference))} if self.reference is not None else {})


def _body_keys(fol: FollowersSpec) -> dict[str, Any]:
    """The body model's keys that differ from their defaults: a scenario of point followers
    writes (and hashes) as before the keys existed."""
    out = {}
    for k in ("model", *BODY_KEYS):
        v = getattr(fol, k)
        if v != default("followers", k):
            out[k] = list(v) if isinstance(v, tuple) else v
    return out


_SAFETY_KEYS = (
    "safety",
    "safety_distance",
    "cbf_alpha",
    "cbf_radius",
    "max_speed",
    "cbf_update",
)


def _safety_keys(c: ControlSpec) -> dict[str, Any]:
    """The safety filter's keys that differ from their defaults (absent ones stay absent): a
    scenario with the paper's potential fields writes (and hashes) as before the keys existed."""
    return {k: getattr(c, k) for k in _SAFETY_KEYS if getattr(c, k) != default("control", k)}


def _delay_keys(c: ControlSpec) -> dict[str, Any]:
    """``control.delay`` and ``control.delay_model`` when not the defaults (no delay): a
    scenario without a delay writes (and hashes) exactly as before the keys existed."""
    if c.delay == default("control", "delay") and c.delay_model == default(
        "control", "delay_model"
    ):
        return {}
    return {"delay": c.delay, "delay_model": c.delay_model}
