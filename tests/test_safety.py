"""Safety of the run (issue 11): followers keep clear of each other and of the leader, and
excursions outside the box are counted."""

from __future__ import annotations

import math

import numpy as np
import pytest
from leadfollow.sim.analysis import analyse_scenario
from leadfollow.sim.metrics import box_excursion, leader_distance, tracking_errors
from leadfollow.sim.scenario import with_overrides
from leadfollow.sim.simulate import simulate
from scipy.spatial.distance import cdist

pytestmark = pytest.mark.xdist_group("numba")


def test_metrics_against_brute_force():
    rng = np.random.default_rng(0)
    for d in (2, 3):
        x = rng.uniform(-2, 12, (50, d))
        x0 = rng.uniform(0, 10, d)
        lo, hi = np.zeros(d), np.full(d, 10.0)
        assert leader_distance(x, x0) == pytest.approx(cdist(x, x0[None]).min())
        clipped = np.clip(x, lo, hi)
        assert box_excursion(x, lo, hi) == pytest.approx(np.linalg.norm(x - clipped, axis=1).max())
        assert box_excursion(clipped, lo, hi) == 0.0
        off = rng.normal(size=x.shape)
        np.testing.assert_allclose(
            tracking_errors(x, x0, off), np.linalg.norm(x - off - x0, axis=1)
        )
    assert leader_distance(np.empty((0, 2)), np.zeros(2)) == math.inf


def _run(paper, plan, seed, **overrides):
    sc = with_overrides(paper, {"followers.seed": seed, "sim.duration": 16.0, **overrides})
    if analyse_scenario(sc, switching=False).report.unpinned:
        return None  # refused before the run (k* = 0), not a safety case
    return simulate(sc, plan=plan, record_every=400).summary


@pytest.mark.slow
def test_no_follower_comes_near_another_or_the_leader_over_many_spawns(paper, paper_plan):
    """Over 24 spawn seeds of the paper run (the first 16 s: the spawn, the leader moving off
    through the group, the first obstacle), with the leader's repulsion on (the default)."""
    runs = [s for seed in range(24) if (s := _run(paper, paper_plan, seed)) is not None]
    assert len(runs) >= 12
    coll = paper.sim.collision_distance
    for s in runs:
        assert s.min_agent_distance >= coll, (s.seed, s.min_agent_distance)
        assert s.min_leader_distance >= coll, (s.seed, s.min_leader_distance)
        assert s.collisions == 0 and s.leader_collisions == 0, s.seed
        assert s.min_obstacle_clearance > 0, s.seed
        # excursions are reported consistently: a count iff a distance
        assert (s.excursions > 0) == (s.max_excursion > 0), s.seed


@pytest.mark.slow
def test_walls_keep_the_group_inside(paper, paper_plan):
    """A spawn seed whose group leaves the box through the lower faces, with and without
    walls: the walls count no excursion and keep every follower inside."""
    found = None
    for seed in range(40):
        s = _run(paper, paper_plan, seed)
        if s is not None and s.excursions:
            found = seed, s
            break
    if found is None:
        pytest.skip("no excursion in these seeds")
    seed, open_box = found
    walled = _run(paper, paper_plan, seed, **{"workspace.walls": True})
    assert open_box.max_excursion > 0
    assert walled.excursions == 0 and walled.max_excursion == 0.0
    assert walled.collisions == 0
