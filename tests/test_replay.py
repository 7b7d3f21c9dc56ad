"""The interactive replay (``leadfollow view``): the embedded data, the CLI, and the page itself
in a real headless Chromium (Playwright driving Debian's ``chromium``).

The browser tests open the replay of a 12 s paper run, check that it loads with no console
error and no network request, move the slider to t = 10 s, and compare the positions the page
drew (read back through ``window.replay`` and its canvas transform, and by the pixel colour
under the leader) with the run read back by ``load_results`` (``positions.npy``). They skip
with one line when no browser is installed (``apt-get install chromium``; ``make test``
installs it when run as root).

``LEADFOLLOW_UPDATE_SCREENSHOT=1`` also copies the screenshot to ``docs/_static/replay.png``.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from leadfollow.sim.cli import main
from leadfollow.sim.commands.simulate import write_outputs
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.replay import replay_html, replay_payload, write_replay
from leadfollow.sim.results import SimulationResult, load_results
from leadfollow.sim.scenario import scenario_from_dict, with_overrides
from leadfollow.sim.simulate import simulate

pytestmark = pytest.mark.xdist_group("replay")

ROOT = Path(__file__).resolve().parents[1]
T_CHECK = 10.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, paper, paper_plan) -> Path:
    """A 12 s paper run (full planner budget), written as ``leadfollow simulate`` writes it."""
    out = tmp_path_factory.mktemp("replay_run")
    sc = with_overrides(paper, {"sim.duration": 12.0})
    write_outputs(sc, simulate(sc, plan=paper_plan), out, figures=False)
    return out


@pytest.fixture(scope="module")
def tiny(paper) -> SimulationResult:
    """A 0.2 s paper run in memory (its summary is the template of the synthetic runs)."""
    return simulate(with_overrides(paper, {"sim.duration": 0.2, "planner.iterations": 1500}))


def _synthetic_3d(paper, tiny, frames: int = 7, followers: int = 3) -> SimulationResult:
    data = paper.to_dict()
    data["workspace"] = {
        "bounds": [[0, 0, 0], [20, 20, 20]],
        "obstacles": [{"center": [10, 10, 10], "radius": 2.5}],
    }
    data["leader"].update(start=[1, 1, 1], goal=[19, 19, 19])
    data["followers"]["spawn_box"] = [[0, 0, 0], [4, 4, 4]]
    data["followers"]["count"] = followers
    sc = scenario_from_dict(data)
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 20, size=(frames, followers + 1, 3))
    t = np.linspace(0.0, 1.0, frames)
    count, dist = np.zeros(frames, dtype=np.intp), np.ones(frames)
    summary = replace(tiny.summary, dim=3, n_followers=followers, gap=None, gap_exact=False)
    return replace(
        tiny,
        t=t,
        positions=x,
        controller_states=np.zeros((frames, followers, 3, 1)),
        targets=count,
        edges=count,
        leader_links=count,
        reachable=count,
        min_distance=dist,
        min_clearance=dist,
        waypoints=x[:, 0],
        summary=summary,
        plan=None,
        gain=None,
        scenario=sc,
        optimal_path=None,
    )


def _decoded_positions(payload) -> np.ndarray:
    m = payload["meta"]
    q = np.frombuffer(base64.b64decode(payload["series"]["positions"]), dtype="<u2")
    q = q.reshape(m["frames"], m["agents"], m["dim"]).astype(float)
    return np.asarray(m["origin"]) + q * np.asarray(m["quantum"])


# ---- the data ---------------------------------------------------------------------------------


def test_payload_round_trip_within_half_a_quantum(run_dir):
    run = load_results(run_dir)
    p = replay_payload(run, optimum=False)
    assert p["meta"]["stride"] == 1 and p["meta"]["frames"] == len(run.t)
    back = _decoded_positions(p)
    err = np.abs(back - run.positions).max(axis=(0, 1))
    assert (err <= np.asarray(p["meta"]["quantum"]) / 2 + 1e-12).all()
    t = np.frombuffer(base64.b64decode(p["series"]["t"]), dtype="<f8")
    np.testing.assert_array_equal(t, run.t)


def test_decimation_keeps_the_last_frame_and_says_so(run_dir):
    run = load_results(run_dir)
    n_t, n, d = run.positions.shape
    p = replay_payload(run, max_bytes=100 * n * d * 2, optimum=False)
    m = p["meta"]
    assert m["stride"] == -(-n_t // 100) and m["recorded"] == n_t
    t = np.frombuffer(base64.b64decode(p["series"]["t"]), dtype="<f8")
    assert t[-1] == run.t[-1] and t[0] == run.t[0] and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(_decoded_positions(p)[-1], run.positions[-1], atol=1e-3)
    assert "decimated in time" in replay_html(run, max_bytes=100 * n * d * 2, optimum=False)


def test_paper_page_is_self_contained_and_small(run_dir):
    rep = write_replay(run_dir)
    page = rep.path.read_text("utf-8")
    assert rep.path == run_dir / "replay.html" and rep.bytes == len(page.encode())
    assert rep.bytes < 2_000_000
    # no external resource: no src/href to another file or host, no fetch/XHR, no imports
    assert not re.search(r"""(src|href)\s*=\s*["'](?!data:|#)""", page)
    assert not re.search(r"https?://|fetch\(|XMLHttpRequest|import\(", page)
    data = re.search(r'<script id="replay-data" type="application/json">(.*?)</script>', page, re.S)
    payload = json.loads(data.group(1))
    assert payload["scene"]["optimum"] is not None  # 2-D: the exact optimum is drawn
    assert payload["summary"]["scenario"] == "paper"


def test_replay_of_the_run_in_memory_is_the_replay_of_its_folder(tiny, tmp_path):
    """The same page from the result ``simulate`` returned and from its directory read back."""
    write_outputs(tiny.scenario, tiny, tmp_path, figures=False)
    mem = write_replay(tiny, tmp_path / "memory.html")
    disk = write_replay(tmp_path)
    assert disk.path == tmp_path / "replay.html" and mem.frames == disk.frames == len(tiny.t)
    assert mem.path.read_text("utf-8") == disk.path.read_text("utf-8")
    optimum = replay_payload(tiny)["scene"]["optimum"]
    np.testing.assert_array_equal(optimum, np.round(tiny.plan.optimal_path, 4))


def test_replay_in_memory_reads_nothing_and_recomputes_no_optimum(tiny, tmp_path, monkeypatch):
    import leadfollow.planner.optimal as optimal
    import leadfollow.sim.replay as replay_mod

    def refuse(*args, **kwargs):
        raise AssertionError("called")

    monkeypatch.setattr(replay_mod, "load_results", refuse)
    monkeypatch.setattr(optimal, "shortest_path", refuse)
    rep = write_replay(tiny, tmp_path / "r.html")
    assert rep.frames == len(tiny.t) and rep.path.is_file()


def test_replay_in_memory_needs_a_file(tiny):
    with pytest.raises(ScenarioError, match=r"^out: got None; expected the replay's file \("):
        write_replay(tiny)


def test_simulate_view_uses_the_run_in_memory(tmp_path, monkeypatch, capsys):
    """``simulate --view``: the optimum is the plan's (one shortest-path solve in all), and the
    run is not read back from its directory."""
    import leadfollow.planner.optimal as optimal
    import leadfollow.sim.replay as replay_mod

    calls = []
    real = optimal.shortest_path

    def counted(*args, **kwargs):
        calls.append(args)
        return real(*args, **kwargs)

    def refuse(*args, **kwargs):
        raise AssertionError("load_results called")

    monkeypatch.setattr(optimal, "shortest_path", counted)
    monkeypatch.setattr(replay_mod, "load_results", refuse)
    argv = ["simulate", "paper", "--duration", "0.3", "--no-figures", "--view"]
    assert main([*argv, "--out", str(tmp_path), "--json"]) == 0
    capsys.readouterr()
    assert len(calls) == 1  # the plan's optimum, reused by the page
    payload = re.search(
        r'<script id="replay-data" type="application/json">(.*?)</script>',
        (tmp_path / "replay.html").read_text("utf-8"),
        re.S,
    )
    assert json.loads(payload.group(1))["scene"]["optimum"] is not None


def test_3d_is_projected_onto_xy_and_keeps_z(paper, tiny):
    run = _synthetic_3d(paper, tiny)
    p = replay_payload(run)
    assert p["meta"]["dim"] == 3 and p["meta"]["projection"] == "x-y"
    assert p["scene"]["optimum"] is None
    np.testing.assert_allclose(_decoded_positions(p), run.positions, atol=20 / 65535)
    assert "orthographic projection onto the x" in replay_html(run)


BAD = [
    (["view", "/nonexistent/run"], "results: got '/nonexistent/run'"),
    (["view", "."], "expected a complete run directory"),
    (["view", "x", "--max-bytes", "0"], "expected a positive integer"),
]


@pytest.mark.parametrize(("argv", "message"), BAD)
def test_view_bad_input_is_one_line_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_view_command_and_simulate_view(run_dir, tmp_path, capsys):
    assert main(["view", str(run_dir), "--out", str(tmp_path / "r.html")]) == 0
    out = capsys.readouterr().out
    assert "r.html" in out and "1201 frames" in out
    assert (tmp_path / "r.html").stat().st_size > 10_000
    argv = ["simulate", "paper", "--duration", "0.3", "--no-figures", "--view", "--json"]
    assert main([*argv, "--out", str(tmp_path / "s")]) == 0
    assert (tmp_path / "s" / "replay.html").read_text("utf-8").startswith("<!DOCTYPE html>")


# ---- the page in a real browser ------------------------------------------------------------------


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    return None


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright not installed")
    exe = _chromium()
    if exe is None:
        pytest.skip("no chromium installed (apt-get install chromium)")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=["--no-sandbox"])
        yield b
        b.close()


def _open(browser, html: Path):
    page = browser.new_page(viewport={"width": 1200, "height": 800})
    url = html.resolve().as_uri()
    log = {"console": [], "requests": []}
    page.on(
        "console", lambda m: log["console"].append(m.text) if m.type in ("error", "warning") else 0
    )
    page.on("pageerror", lambda e: log["console"].append(str(e)))

    def route(r):
        log["requests"].append(r.request.url)
        if r.request.url == url:
            r.continue_()
        else:
            r.abort()

    page.route("**/*", route)
    page.goto(url)
    page.wait_for_function("window.replay !== undefined")
    return page, url, log


def test_replay_in_browser_matches_results(browser, run_dir, tmp_path):
    write_replay(run_dir)
    run = load_results(run_dir)
    page, url, log = _open(browser, run_dir / "replay.html")

    # move the slider (as the input event a drag fires) to the frame of t = 10 s
    i = int(np.argmin(np.abs(run.t - T_CHECK)))
    page.evaluate(
        "i => { const s = document.getElementById('slider'); s.value = String(i);"
        " s.dispatchEvent(new Event('input')); }",
        i,
    )
    state = page.evaluate("window.replay.frame()")
    assert state["index"] == i and state["t"] == pytest.approx(T_CHECK)
    assert page.inner_text("#clock").startswith("t = 10.00 s")
    quantum = np.asarray(page.evaluate("window.replay.meta.quantum"))
    np.testing.assert_allclose(state["positions"], run.positions[i], rtol=0, atol=quantum.max())
    np.testing.assert_allclose(
        page.evaluate("window.replay.positionsAt(10)"), state["positions"], atol=0
    )

    # what was drawn: canvas coordinates back through the transform, and against results.npz
    drawn = np.asarray(page.evaluate("window.replay.drawn()"))
    expected_px = np.asarray(
        page.evaluate("ps => ps.map(p => window.replay.toCanvas(p))", run.positions[i].tolist())
    )
    scale = page.evaluate("window.replay.toCanvas([1, 0])[0] - window.replay.toCanvas([0, 0])[0]")
    assert np.abs(drawn - expected_px).max() <= max(0.5, quantum.max() * scale)
    back = np.asarray(
        page.evaluate("ps => ps.map(p => window.replay.fromCanvas(p))", drawn.tolist())
    )
    np.testing.assert_allclose(back, run.positions[i], atol=quantum.max())
    rgba = page.evaluate(
        "p => Array.from(document.getElementById('canvas').getContext('2d')"
        ".getImageData(Math.round(p[0] * devicePixelRatio), Math.round(p[1] * devicePixelRatio),"
        " 1, 1).data)",
        drawn[0].tolist(),
    )
    assert rgba[0] > 180 and rgba[1] < 80 and rgba[2] < 80  # the leader's red dot is there

    # the edges drawn are the rho-graph's: same count as results.npz records for that frame
    edges = page.evaluate("window.replay.edges()")
    followers = [e for e in edges if e[0] > 0]
    assert len(followers) == int(run.arrays["edges"][i])
    assert len(edges) - len(followers) == int(run.arrays["leader_links"][i])

    # hover a follower: tooltip with its id and distance to the leader
    box = page.locator("#canvas").bounding_box()
    at = (box["x"] + drawn[2, 0], box["y"] + drawn[2, 1])
    page.mouse.move(*at)
    tip = page.inner_text("#tip")
    assert "follower 2" in tip
    d_leader = float(re.search(r"distance to leader\s+([\d.]+)", tip).group(1))
    assert d_leader == pytest.approx(
        np.linalg.norm(run.positions[i, 2] - run.positions[i, 0]), abs=2e-3
    )
    page.mouse.click(*at)
    assert "follower 2" in page.inner_text("#agent")

    # the summary panel: the run's arrival beside the scenario's reference, the gain guard
    summary = page.inner_text("#summary")
    ref = run.summary.reference
    assert f"arrival ({ref.label})\t{ref.arrival_time:.2f} s" in summary
    assert f"{run.summary.worst_gain_ratio:.3f} (t = " in summary

    # play / pause: time moves on
    page.click("#play")
    page.wait_for_function(f"window.replay.frame().index > {i + 5}", timeout=5000)
    page.click("#play")
    assert not page.evaluate("window.replay.playing()")
    page.evaluate("window.replay.seek(10)")
    page.mouse.move(0, 0)

    shot = tmp_path / "replay.png"
    page.screenshot(path=str(shot))
    assert shot.read_bytes()[:4] == b"\x89PNG"
    if os.environ.get("LEADFOLLOW_UPDATE_SCREENSHOT"):
        shutil.copy(shot, ROOT / "docs" / "_static" / "replay.png")
    page.close()
    assert log["console"] == []
    assert log["requests"] == [url]


def test_3d_page_loads_without_errors(browser, paper, tiny, tmp_path):
    html = tmp_path / "r3.html"
    html.write_text(replay_html(_synthetic_3d(paper, tiny)), encoding="utf-8")
    page, url, log = _open(browser, html)
    page.evaluate("window.replay.seek(0.5)")
    assert len(page.evaluate("window.replay.frame().positions")[0]) == 3
    page.close()
    assert log["console"] == [] and log["requests"] == [url]


@pytest.fixture(scope="module")
def unicycle_dir(tmp_path_factory, paper, paper_plan) -> Path:
    """A 3 s run of the paper's followers as unicycles (their limits bind), written out."""
    out = tmp_path_factory.mktemp("replay_unicycle")
    sc = with_overrides(
        paper,
        {"sim.duration": 3.0, "followers.model": "unicycle", "followers.max_turn_rate": 2.0},
    )
    write_outputs(sc, simulate(sc, plan=paper_plan), out, figures=False)
    return out


def test_unicycle_headings_are_embedded(unicycle_dir):
    run = load_results(unicycle_dir)
    p = replay_payload(run, optimum=False)
    heads = np.frombuffer(base64.b64decode(p["series"]["headings"]), dtype="<f4")
    np.testing.assert_allclose(heads.reshape(run.headings.shape), run.headings, atol=1e-5)
    assert p["meta"]["lookahead"] == 0.5
    assert "headings" not in replay_payload(tiny_run(run), optimum=False)["series"]


def tiny_run(run: SimulationResult) -> SimulationResult:
    """The same run without its headings (a point run's payload)."""
    return replace(run, headings=None)


def test_unicycle_bodies_in_browser(browser, unicycle_dir):
    """The page draws each body at p - d [cos, sin](theta) of the frame shown."""
    from leadfollow.consensus.unicycle import body_position

    write_replay(unicycle_dir)
    run = load_results(unicycle_dir)
    page, _, log = _open(browser, unicycle_dir / "replay.html")
    i = len(run.t) // 2
    page.evaluate(f"window.replay.seek({float(run.t[i])})")
    bodies = np.asarray(page.evaluate("window.replay.bodies()"))
    want = body_position(run.positions[i, 1:], run.headings[i], 0.5)
    quantum = np.asarray(page.evaluate("window.replay.meta.quantum"))
    np.testing.assert_allclose(bodies, want, atol=quantum.max() + 1e-5)
    assert not log["console"]
