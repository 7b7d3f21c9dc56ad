"""Tests for ``leadfollow gain`` and ``leadfollow figure gain`` (leadfollow.sim.analysis, the
command, the
figure): JSON shape and hand-derived values, the human report's verdicts, the bad-input table,
scenario mode for ``paper``."""

from __future__ import annotations

import json
import math

import pytest
from leadfollow.sim.analysis import analyse_edges, analyse_scenario
from leadfollow.sim.cli import main
from leadfollow.sim.commands.gain_report import format_report
from leadfollow.sim.scenario import load_scenario

PATH = ["--edges", "0-1,1-2,2-3,3-4"]  # leader-1-2-3-4, pinned at one end
DOUBLE_LAG = ["--num", "1", "--den", "1,2,1"]  # 1/(s+1)^2: GM = 2
LAMBDA_PATH = 2 + 2 * math.cos(2 * math.pi / 9)  # 3.53209
REQUIRED_KEYS = {
    "sni",
    "sni_reason",
    "lambda_max",
    "gain_margin",
    "k_star",
    "k_star_all_graphs",
    "k_certified_switching",
    "k",
    "k_ok",
}


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``main(argv)`` -> (exit status, stdout, stderr); argparse's exits included."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse usage errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def gain_json(argv: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    code, out, err = run(["gain", *argv, "--json"], capsys)
    assert code == 0, err
    return json.loads(out)


# -- JSON: shape and hand-derived values -----------------------------------------------
def test_json_double_lag_on_the_pinned_path(capsys) -> None:
    d = gain_json([*DOUBLE_LAG, *PATH, "--k", "0.5"], capsys)
    assert REQUIRED_KEYS <= d.keys()
    assert d["sni"] is True and d["sni_reason"].startswith("SNI")
    assert d["lambda_max"] == pytest.approx(3.53209, abs=5e-6)
    assert d["lambda_max"] == pytest.approx(LAMBDA_PATH, rel=1e-12)
    assert d["gain_margin"] == pytest.approx(2.0, rel=1e-12)
    assert d["crossover_frequency"] == pytest.approx(1.0, rel=1e-12)
    assert d["k_star"] == pytest.approx(0.566237, abs=5e-7)
    assert d["k_star_all_graphs"] == pytest.approx(0.4)
    assert d["k_certified_switching"] == pytest.approx(0.1248, rel=1e-2)
    assert d["k"] == 0.5 and d["k_ok"] is True
    assert d["k_ok_all_graphs"] is False and d["k_ok_switching"] is False
    assert d["closed_loop_stable"] is True and d["max_real_pole"] < 0
    assert d["n_followers"] == 4 and d["unpinned"] == [] and d["pinned"] == [1]
    assert d["edges"] == [[0, 1], [1, 2], [2, 3], [3, 4]]
    assert d["source"] == "edges" and d["scenario"] is None
    assert d["controller"] == "C(s) = 1 / (s^2 + 2 s + 1)"


def test_json_k_star_is_the_boundary(capsys) -> None:
    ks = 2 / LAMBDA_PATH
    below = gain_json([*DOUBLE_LAG, *PATH, "--k", repr(0.999 * ks), "--no-switching"], capsys)
    above = gain_json([*DOUBLE_LAG, *PATH, "--k", repr(1.001 * ks), "--no-switching"], capsys)
    assert below["k_ok"] and below["closed_loop_stable"] and below["max_real_pole"] < 0
    assert not above["k_ok"] and not above["closed_loop_stable"] and above["max_real_pole"] > 0
    assert below["k_certified_switching"] is None and below["k_ok_switching"] is None


def test_json_infinite_k_star_is_null(capsys) -> None:
    d = gain_json(["--num", "1", "--den", "1,1", *PATH, "--k", "1000"], capsys)
    assert d["gain_margin"] is None and d["crossover_frequency"] is None
    assert d["k_star"] is None and d["k_star_all_graphs"] is None
    assert d["k_ok"] is True and d["k_ok_all_graphs"] is True
    assert d["k_certified_switching"] > 0 and d["k_ok_switching"] is False
    assert "never loses stability" in d["reason"]


def test_json_without_k_gives_bounds_only(capsys) -> None:
    d = gain_json([*DOUBLE_LAG, *PATH, "--no-switching"], capsys)
    for key in ("k", "k_ok", "k_ok_all_graphs", "k_ok_switching", "closed_loop_stable"):
        assert d[key] is None
    assert d["max_real_pole"] is None
    assert d["k_star"] == pytest.approx(0.566237, abs=5e-7)
    assert "k = " not in d["reason"]


def test_json_second_order_star_and_lightly_damped(capsys) -> None:
    star = gain_json(["--num", "4", "--den", "1,2,4", "--edges", "0-1,0-2,0-3,0-4"], capsys)
    assert star["lambda_max"] == pytest.approx(1.0) and star["k_star"] == pytest.approx(2.0)
    d = gain_json(["--num", "0.1,1", "--den", "1,0.2,1", "--edges", "0-1", "--k", "0.1"], capsys)
    assert d["gain_margin"] == pytest.approx(10 / 49, rel=1e-12)
    assert d["k_star"] == pytest.approx(10 / 49, rel=1e-12) and d["k_ok"]


def test_json_disconnected_names_unpinned(capsys) -> None:
    d = gain_json([*DOUBLE_LAG, "--edges", "0-1,2-3", "--k", "0.1"], capsys)
    assert d["unpinned"] == [2, 3] and d["k_star"] == 0.0
    assert d["k_ok"] is False and d["closed_loop_stable"] is False
    iso = gain_json([*DOUBLE_LAG, *PATH, "--followers", "5", "--k", "0.1"], capsys)
    assert iso["unpinned"] == [5] and iso["n_followers"] == 5


def test_json_weights_scale_the_spectrum(capsys) -> None:
    d = gain_json([*DOUBLE_LAG, *PATH, "--weights", "2,2,2,2", "--k", "0.2"], capsys)
    assert d["lambda_max"] == pytest.approx(2 * LAMBDA_PATH, rel=1e-12)
    assert d["k_star"] == pytest.approx(1 / LAMBDA_PATH, rel=1e-12)
    assert d["k_star_all_graphs"] == pytest.approx(2 / 10)  # lambda_hi = (N + 1) w_max
    assert d["weights"] == [2.0, 2.0, 2.0, 2.0]


def test_json_touching_zero_is_not_sni(capsys) -> None:
    d = gain_json(["--num", "2,1,1", "--den", "1,3,3,1", *PATH, "--k", "0.1"], capsys)
    assert d["sni"] is False and "touches zero at w = 1" in d["sni_reason"]


# -- human output ------------------------------------------------------------------------
def test_human_report_has_every_verdict(capsys) -> None:
    code, out, err = run(["gain", *DOUBLE_LAG, *PATH, "--k", "0.5"], capsys)
    assert code == 0 and err == ""
    for text in (
        "C(s) = 1 / (s^2 + 2 s + 1)",
        "SNI            yes",
        "lambda_max     3.53209",
        "GM = 2, phase crossover at w = 1 rad/s",
        "k* this graph  0.566237 = GM / lambda_max",
        "k all graphs   0.4 = GM / 5",
        "k switching    0.124",
        "this graph   ok",
        "all graphs   EXCEEDED",
        "switching    UNCERTIFIED",
        "closed loop  stable",
        "verdict        k = 0.5 is outside the bounds of: all graphs, switching; "
        "within: this graph",
    ):
        assert text in out, text


def test_human_report_all_within_and_failures(capsys) -> None:
    code, out, _ = run(["gain", *DOUBLE_LAG, *PATH, "--k", "0.05"], capsys)
    assert code == 0 and "verdict        k = 0.05 is within every bound" in out
    assert "switching    ok" in out
    code, out, _ = run(["gain", *DOUBLE_LAG, *PATH, "--k", "0.6", "--no-switching"], capsys)
    assert code == 0 and "this graph   EXCEEDED" in out and "closed loop  UNSTABLE" in out
    assert "(switching not checked)" in out
    code, out, _ = run(["gain", *DOUBLE_LAG, "--edges", "0-1,2-3", "--k", "0.1"], capsys)
    assert "this graph   FAILS" in out and "followers 2, 3 have no path" in out
    code, out, _ = run(["gain", "--num", "2,1,1", "--den", "1,3,3,1", *PATH], capsys)
    assert "SNI            NO: Im C(jw) touches zero at w = 1" in out
    assert "no k given" in out


# -- bad input: one line on stderr, exit 2 -----------------------------------------------
BAD = [
    (["--num", "a", "--den", "1,2,1", *PATH], "controller.num"),
    (["--num", "", "--den", "1,2,1", *PATH], "controller.num"),
    (["--num", "1", "--den", "1,,1", *PATH], "controller.den"),
    (["--num", "1", "--den", "1,x", *PATH], "controller.den"),
    (["--num", "nan", "--den", "1,1", *PATH], "finite"),
    (["--num", "1", "--den", "0,1,1", *PATH], "nonzero leading"),
    (["--num", "1,0,0", "--den", "1,1", *PATH], "a proper transfer function"),
    (["--num", "0", "--den", "1,1", *PATH], "at least one nonzero"),
    ([*DOUBLE_LAG, "--edges", "0-1,1-7", "--followers", "4"], "node indices in 0..4"),
    ([*DOUBLE_LAG, "--edges", "0-1,1-3"], "node 2 is in none"),
    ([*DOUBLE_LAG, "--edges", "1-2"], "node 0 is in none"),
    ([*DOUBLE_LAG, "--edges", "0-1,1"], "pairs i-j"),
    ([*DOUBLE_LAG, "--edges", "0-1;1-2"], "pairs i-j"),
    ([*DOUBLE_LAG, "--edges", ""], "pairs i-j"),
    ([*DOUBLE_LAG, "--edges=-1-2"], "pairs i-j"),
    ([*DOUBLE_LAG, "--edges", "0-1,1-1"], "no self loops"),
    ([*DOUBLE_LAG, "--edges", "0-1,1-0"], "at most once"),
    ([*DOUBLE_LAG, *PATH, "--weights=1,-1,1,1"], "non-negative"),
    ([*DOUBLE_LAG, *PATH, "--weights", "1,2"], "one per edge"),
    ([*DOUBLE_LAG, *PATH, "--weights", "1,a,1,1"], "weights"),
    ([*DOUBLE_LAG, *PATH, "--followers", "0"], "followers"),
    ([*DOUBLE_LAG, *PATH, "--k", "0"], "argument --k: got '0'; expected a positive number"),
    ([*DOUBLE_LAG, *PATH, "--k", "-1"], "expected a positive number"),
    ([*DOUBLE_LAG, *PATH, "--k", "inf"], "expected a positive number"),
    (["paper", "--num", "1"], "not both"),
    (["paper", *PATH], "not both (got --edges too)"),
    ([], "a scenario, or C(s) and a graph"),
    (["--num", "1"], "missing --den, --edges"),
    (["nosuch-scenario"], "nosuch-scenario"),
]


@pytest.mark.parametrize(("argv", "message"), BAD)
def test_bad_input_is_one_line_exit_2(argv, message, capsys) -> None:
    code, out, err = run(["gain", *argv], capsys)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("leadfollow gain: error: ")
    assert message in err


def test_figure_bad_input_is_one_line_exit_2(tmp_path, capsys) -> None:
    png = tmp_path / "g.png"
    argv = ["figure", "gain", "--num", "1", "--den", "0,1", *PATH, "--out", str(png)]
    code, _, err = run(argv, capsys)
    assert code == 2 and err.count("\n") == 1 and "nonzero leading" in err
    assert not png.exists()


# -- scenario mode -----------------------------------------------------------------------
def test_scenario_paper_json(capsys) -> None:
    sc = load_scenario("paper")
    d = gain_json(["paper"], capsys)
    assert REQUIRED_KEYS <= d.keys()
    assert d["source"] == "scenario" and d["scenario"] == "paper" and d["rho"] == sc.control.rho
    assert d["n_followers"] == sc.followers.count == 4
    assert d["k"] == sc.control.k
    assert d["num"] == list(sc.control.num) and d["den"] == list(sc.control.den)
    # the paper's controller is SNI with finite k*, and k sits well inside both bounds
    assert d["sni"] is True and d["gain_margin"] is not None
    assert d["k_ok_all_graphs"] is True and d["k"] <= 0.5 * d["k_star_all_graphs"]
    assert d["k_ok_switching"] is True and d["k"] <= 0.7 * d["k_certified_switching"]
    assert d["k_star_all_graphs"] == pytest.approx(d["gain_margin"] / (d["n_followers"] + 1))
    # k* on the initial graph is consistent with that graph, whatever it is
    if d["unpinned"]:
        assert d["k_star"] == 0.0 and d["k_ok"] is False
    else:
        assert d["k_star"] == pytest.approx(d["gain_margin"] / d["lambda_max"])


def test_scenario_paper_choice() -> None:
    """The chosen C(s) = 1/(0.05 s + 1)^2, k = 1.5 (documented in paper.toml)."""
    a = analyse_scenario(load_scenario("paper"))
    r = a.report
    assert a.controller.den == (0.0025, 0.1, 1.0) and a.k == 1.5
    assert r.gain_margin == pytest.approx(40.0, rel=1e-12)
    assert r.k_star_all_graphs == pytest.approx(8.0)
    assert r.k_certified_switching == pytest.approx(2.496, rel=5e-3)
    on_path = analyse_edges([1], [0.0025, 0.1, 1], "0-1,1-2,2-3,3-4", k=1.5, switching=False)
    assert on_path.report.k_star == pytest.approx(40 / LAMBDA_PATH) and on_path.report.k_ok


def test_scenario_paper_human_and_k_override(capsys) -> None:
    code, out, err = run(["gain", "paper"], capsys)
    assert code == 0 and err == ""
    assert "scenario paper" in out and "initial disk graph (rho = 6)" in out
    assert "k = 1.5" in out and "verdict" in out and "switching    ok" in out
    d = gain_json(["paper", "--k", "5", "--no-switching"], capsys)
    assert d["k"] == 5.0 and d["k_ok_all_graphs"] is True
    d = gain_json(["paper", "--k", "9", "--no-switching"], capsys)
    assert d["k_ok_all_graphs"] is False


def test_format_report_scenario_names_the_gap_to_the_leader() -> None:
    a = analyse_scenario(load_scenario("paper"), switching=False)
    text = format_report(a)
    if not a.pinned:
        assert "the leader's nearest follower is" in text


# -- figure ------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["paper"],
        [*DOUBLE_LAG, *PATH, "--k", "0.5"],
        ["--num", "1", "--den", "1,1", *PATH],  # GM = inf, no k
        [*DOUBLE_LAG, "--edges", "0-1,2-3", "--k", "0.1"],  # H singular
    ],
)
def test_figure_writes_png(argv, tmp_path, capsys) -> None:
    png = tmp_path / "gain.png"
    code, out, err = run(["figure", "gain", *argv, "--out", str(png)], capsys)
    assert code == 0, err
    assert f"wrote {png}" in out
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
