"""Where the followers start: explicit positions, formation slots, or a seeded spawn.

:func:`initial_positions` is the one spawn every command uses; :func:`check_spawn_room` refuses
a spawn region too small for the group before anything is sampled.

Examples
--------
>>> round(spawn_capacity([0, 0], [8, 8], 1.0))
56
"""

from __future__ import annotations

import math

import numpy as np
from leadfollow.sim.scenario.fields import fail
from leadfollow.sim.scenario.model import Scenario
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = ["check_spawn_room", "initial_headings", "initial_positions", "spawn_capacity"]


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
        fail("followers.offsets", "coincident slots", "distinct offsets, none at the leader (0)")
    rng = np.random.default_rng(fol.seed)
    x = np.asarray(scenario.leader.start, dtype=float) + off
    x += rng.uniform(-0.2 * sep, 0.2 * sep, size=x.shape)
    ws = scenario.workspace
    bad = ~ws.in_bounds(x)
    if ws.n_obstacles:
        bad |= ws.clearance(x) <= 0
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        fail(
            "followers.formation",
            fol.formation if fol.offsets is None else "offsets",
            f"every slot start inside the box and outside the obstacles (follower {i} would "
            f"start at {np.round(x[i], 3).tolist()}; {int(bad.sum())} in all): move "
            "leader.start, shrink followers.spacing or lower followers.count",
        )
    return x


def initial_headings(scenario: Scenario) -> NDArray[np.float64] | None:
    """The unicycles' initial headings ``(N,)`` (rad), or None for point followers.

    ``followers.headings`` as given (one number for all, or one per follower), else uniform
    in ``[-pi, pi)`` from ``followers.seed``, on a stream of its own (the positions' draw is
    the same with or without unicycles).

    Examples
    --------
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
    >>> sc = with_overrides(load_scenario("paper"), {"followers.model": "unicycle"})
    >>> initial_headings(sc).round(3).tolist()
    [-2.511, 0.833, 0.181, 2.6]
    >>> initial_headings(load_scenario("paper")) is None
    True
    """
    fol = scenario.followers
    if fol.model != "unicycle":
        return None
    if isinstance(fol.headings, tuple):
        return np.array(fol.headings, dtype=float)
    if fol.headings is not None:
        return np.full(fol.count, float(fol.headings))
    rng = np.random.default_rng(np.random.SeedSequence(fol.seed, spawn_key=(1,)))
    return rng.uniform(-math.pi, math.pi, fol.count)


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
    >>> from leadfollow.sim.scenario import load_scenario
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
            fail(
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
    >>> from leadfollow.sim.scenario import load_scenario, with_overrides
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
        fail(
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
