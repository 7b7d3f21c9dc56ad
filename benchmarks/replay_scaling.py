"""Size and speed of the replay page (``leadfollow view``) for 4 ... 10 000 followers.

A synthetic run (random walks in the paper's 50 x 50 map, 60 s recorded every 0.01 s: 6001
frames) stands in for a simulation of that size; the page is written with the default position
budget, so the larger runs are decimated in time. Each row prints the page size, the frames
embedded (and the stride), the time to write it, and, when Debian's ``chromium`` and Playwright
are installed, the time the page takes to load (decode + first draw) and the mean time of one
frame drawn (slider moves, edges on).

Usage: ``.venv/bin/python benchmarks/replay_scaling.py [--sizes 4,1000,10000]``
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from leadfollow.sim.replay import replay_html
from leadfollow.sim.results import SimulationResult
from leadfollow.sim.scenario import load_scenario, with_overrides
from leadfollow.sim.simulate import simulate


def synthetic_run(n_followers: int, frames: int = 6001, seed: int = 0) -> SimulationResult:
    """Random walks of ``n_followers + 1`` agents, in a short paper run's result (its summary)."""
    rng = np.random.default_rng(seed)
    side = 50.0
    x0 = rng.uniform(0, side, size=(n_followers + 1, 2))
    steps = rng.normal(scale=0.02, size=(frames, n_followers + 1, 2)).cumsum(axis=0)
    x = np.clip(x0 + steps, 0, side)
    t = np.arange(frames) * 0.01
    m = np.full(frames, 1.0)
    count = np.zeros(frames, dtype=np.intp)
    base = simulate(with_overrides(load_scenario("paper"), {"sim.duration": 0.1}))
    return replace(
        base,
        t=t,
        positions=x,
        controller_states=np.zeros((frames, n_followers, 2, 1)),
        targets=count,
        edges=count,
        leader_links=count,
        reachable=count,
        min_distance=m,
        min_clearance=m,
        waypoints=x[:, 0][::100],
        summary=replace(base.summary, n_followers=n_followers),
    )


def browser_times(html: Path) -> tuple[float, float] | None:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        return None
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=["--no-sandbox"])
        page = b.new_page(viewport={"width": 1200, "height": 800})
        t0 = time.perf_counter()
        page.goto(html.resolve().as_uri())
        page.wait_for_function("window.replay !== undefined")
        load = time.perf_counter() - t0
        per_frame = page.evaluate(
            """() => { const s = document.getElementById('slider'), n = Number(s.max);
                const t0 = performance.now(), k = 20;
                for (let i = 0; i < k; i++) { s.value = String(Math.floor(i * n / k));
                  s.dispatchEvent(new Event('input')); }
                return (performance.now() - t0) / k; }"""
        )
        b.close()
    return load, per_frame / 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="4,100,1000,10000")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="replay-scaling-"))
    print(
        f"{'followers':>9} {'MB':>6} {'frames':>7} {'stride':>6} {'write s':>8} "
        f"{'load s':>7} {'ms/frame':>9}"
    )
    for n in (int(v) for v in args.sizes.split(",")):
        run = synthetic_run(n)
        t0 = time.perf_counter()
        page = replay_html(run, optimum=False)
        html = out / f"replay-{n}.html"
        html.write_text(page, encoding="utf-8")
        write = time.perf_counter() - t0
        frames = int(page.split('"frames":')[1].split(",")[0])
        stride = int(page.split('"stride":')[1].split(",")[0])
        times = browser_times(html)
        load, frame = ("-", "-") if times is None else (f"{times[0]:.2f}", f"{1e3 * times[1]:.1f}")
        print(
            f"{n:>9} {html.stat().st_size / 1e6:>6.2f} {frames:>7} {stride:>6} {write:>8.2f} "
            f"{load:>7} {frame:>9}"
        )


if __name__ == "__main__":
    main()
