"""The scenario format: every key, its default and meaning (one home for the defaults).

:data:`SCHEMA` is read by the loader (a missing key takes its default) and by the dataclasses of
:mod:`leadfollow.sim.scenario.model` (a field with a default reads it through :func:`default`),
so the two cannot disagree. The caps on values and list lengths are in
:mod:`leadfollow.sim.limits`; ``docs/scenarios.md`` lists both.

Examples
--------
>>> default("planner", "restarts"), default("sim", "integrator")
(8, 'rk4')
>>> SCHEMA["control"]["k"][0] is REQUIRED
True
"""

from __future__ import annotations

from typing import Any

__all__ = ["BODY_KEYS", "REQUIRED", "SCHEMA", "SECTIONS", "default"]


class _Required:
    """The marker of a key without a default (it must be given)."""

    def __repr__(self) -> str:
        return "REQUIRED"


#: The default of a key that must be given.
REQUIRED: Any = _Required()

#: The followers' keys that only a body model reads (``followers.model = "unicycle"``): refused
#: for points, dropped when an override turns the model back to ``"single"``.
BODY_KEYS = ("lookahead", "max_speed", "max_turn_rate", "headings")

#: Every key of the format: ``section -> key -> (default or REQUIRED, description)``.
SCHEMA: dict[str, dict[str, tuple[Any, str]]] = {
    "": {
        "name": ("custom", "scenario name, shown in outputs"),
        "description": ("", "free text"),
    },
    "workspace": {
        "bounds": (REQUIRED, "[[lo...], [hi...]] box corners; 2 or 3 numbers each (dimension)"),
        "obstacles": ([], "list of {center = [...], radius = r}: circles (2-D) or spheres (3-D)"),
        "walls": (
            False,
            "the box faces repel the followers like obstacle surfaces (mu_c, d_c; eqs. 8, 10)",
        ),
    },
    "leader": {
        "start": (REQUIRED, "leader start position"),
        "goal": (REQUIRED, "leader goal position"),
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
        "count": (REQUIRED, "number of followers N"),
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
        "model": (
            "single",
            "'single' (the paper's points, dx/dt = u) or 'unicycle' (2-D differential drive: "
            "the protocol moves each follower's look-ahead point lookahead ahead of its body)",
        ),
        "lookahead": (0.5, "the unicycle's look-ahead distance d > 0 (model = 'unicycle')"),
        "max_speed": (None, "the unicycle's forward speed limit |v| (absent: none)"),
        "max_turn_rate": (None, "the unicycle's turn rate limit |omega|, rad/s (absent: none)"),
        "headings": (
            None,
            "the unicycles' initial headings, rad: one number for all or one per follower "
            "(absent: uniform in [-pi, pi) from followers.seed)",
        ),
    },
    "control": {
        "k": (REQUIRED, "consensus gain k (Theorem 1: 0 < k < k*)"),
        "controller": (REQUIRED, "C(s) as {num = [...], den = [...]}, highest power first"),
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
        "leader_info": (
            "direct",
            "what the followers know of the leader: 'direct' (the paper: only those within rho "
            "hear it), 'observer' (a distributed leader-velocity observer with feed-forward) or "
            "'relay' (the leader's time-stamped state relayed hop by hop)",
        ),
        "observer_gain": (
            2.0,
            "gain gamma_v of the leader-velocity observer (leader_info = 'observer')",
        ),
        "relay_period": (
            1,
            "steps between two relay rounds (leader_info = 'relay'); 1: every step",
        ),
        "delay": (
            0.0,
            "communication delay tau >= 0 (s) of the consensus term (0: none; else at least "
            "sim.dt); repulsion always uses the current positions",
        ),
        "delay_model": (
            "all",
            "'all' (every position in the consensus term from t - tau, the follower's own and "
            "the leader's too) or 'neighbors' (own position current, neighbours' and the "
            "leader's from t - tau)",
        ),
        "safety": (
            "apf",
            "'apf' (the paper's potential fields), 'cbf' (the decentralised CBF safety filter "
            "in place of the followers' u_b and u_c) or 'apf+cbf' (the paper's input, then the "
            "filter)",
        ),
        "safety_distance": (
            1.0,
            "D_s: the centre distance the CBF filter keeps between agents (the leader "
            "included); D_s / 2 from obstacle surfaces and walls",
        ),
        "cbf_alpha": (2.0, "alpha of the barrier condition dh/dt >= -alpha h (alpha dt <= 1)"),
        "cbf_radius": (
            None,
            "the CBF filter's sensing radius, in (safety_distance, rho] (absent: rho)",
        ),
        "max_speed": (
            None,
            "the CBF filter's speed limit per axis, |u_i|_inf <= max_speed (absent: none)",
        ),
        "cbf_update": (
            "stage",
            "'stage' (the CBF filter at every integrator stage) or 'step' (once per step, its "
            "output held over the step: exact separation, one QP per step)",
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
            REQUIRED,
            "published arrival time (s) to compare the run's arrival time with",
        ),
        "label": ("reference", "short name of the reference shown in outputs, e.g. `'paper'`"),
        "source": ("", "where the reference value comes from (free text)"),
    },
}


#: The sections of a scenario file in loading order (``reference`` is optional).
SECTIONS = ("workspace", "leader", "planner", "followers", "control", "sim", "reference")


def default(section: str, key: str) -> Any:
    """The default of ``section.key`` (``""``: a top-level key); refuses required keys.

    Examples
    --------
    >>> default("followers", "formation")
    'none'
    >>> default("control", "k")
    Traceback (most recent call last):
    ...
    KeyError: 'control.k has no default (it is required)'
    """
    value = SCHEMA[section][key][0]
    if value is REQUIRED:
        raise KeyError(f"{section}.{key} has no default (it is required)")
    return value
