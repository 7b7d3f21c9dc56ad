"""The animation: blitted Agg frames encoded straight to GIF, at any group size."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from leadfollow.sim.figures.run import animation_frames, save_animation
from leadfollow.sim.scenario import with_overrides
from leadfollow.sim.simulate import simulate
from PIL import Image


@pytest.mark.parametrize(
    ("rows", "dt", "fps", "sps", "expected_len"),
    [
        (601, 0.01, 20, 4.0, 31),
        (10, 1.0, 20, 4.0, 10),
        (1, 0.01, 20, 4.0, 1),
        (602, 0.01, 20, 4.0, 32),
    ],
)
def test_frames_cover_the_run_and_end_on_the_last_row(rows, dt, fps, sps, expected_len):
    t = np.arange(rows) * dt
    frames = animation_frames(rows, t, fps, sps)
    assert frames[0] == 0 and frames[-1] == rows - 1
    assert len(frames) == expected_len
    assert np.all(np.diff(frames) > 0)


def test_paper_animation_shows_the_agents_moving(paper, tmp_path):
    sc = with_overrides(paper, {"sim.duration": 3.0, "planner.iterations": 1500})
    res = simulate(sc)
    written = save_animation(sc, res, tmp_path / "animation.gif")
    assert tmp_path / "animation.gif" in written
    with Image.open(tmp_path / "animation.gif") as im:
        assert im.n_frames == len(animation_frames(len(res.t), res.t, 20, 4.0))
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=int)
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"), dtype=int)
    assert first.shape == last.shape == (360, 360, 3)
    assert np.abs(first - last).sum() > 0  # the group moved between the first and last frame
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_ten_thousand_followers_draw_as_points(paper, tmp_path):
    rng = np.random.default_rng(0)
    steps, n = 12, 10_000
    start = rng.uniform(5, 45, size=(1, n + 1, 2))
    positions = start + np.cumsum(rng.normal(0, 0.1, size=(steps, n + 1, 2)), axis=0)
    res = SimpleNamespace(
        t=np.arange(steps) * 0.2, positions=positions, waypoints=np.array([[0.0, 0.0], [49, 49]])
    )
    written = save_animation(paper, res, tmp_path / "swarm.gif", fps=5, seconds_per_second=1.0)
    with Image.open(written[0]) as im:
        assert im.n_frames == steps
