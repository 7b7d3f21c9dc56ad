"""The simulated onset of instability over the delay through the product loop
(``leadfollow.sim.delay_onset``), its bad-input table, panel (d) of ``figure gain`` drawing it,
and that the notebook and the figure take their onsets from the library, not from ``tests/``."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest
from leadfollow.consensus.delay import delay_margin
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.graph import grounded_laplacian
from leadfollow.sim.analysis import analyse_edges, analyse_scenario, scenario_graph
from leadfollow.sim.cli import main
from leadfollow.sim.delay_onset import (
    FollowerLayout,
    grid_layout,
    onset_duration,
    onset_growth,
    onset_scenario,
    onset_step,
    paper_layout,
)
from leadfollow.sim.errors import ScenarioError, SimulationError
from leadfollow.sim.figures.gain import delay_onsets, gain_figure, onset_gains
from leadfollow.sim.scenario import load_scenario

from leadfollow import DelayOnset, delay_onset

ROOT = Path(__file__).resolve().parents[1]
PAPER_C = ([1.0], [0.0025, 0.1, 1.0])

pytestmark = pytest.mark.xdist_group("delay_onset")


def _lambda_max(layout: FollowerLayout) -> float:
    _, A = scenario_graph(onset_scenario(PAPER_C, 1.5, layout))
    return float(np.linalg.eigvalsh(grounded_laplacian(np.asarray(A)))[-1])


def _check_result(r: DelayOnset, iterations: int, bracket: tuple[float, float]) -> None:
    """The properties every result has, whatever the case."""
    assert 0 < r.tau_lo < r.onset < r.tau_hi
    assert r.onset == pytest.approx(0.5 * (r.tau_lo + r.tau_hi), rel=1e-15)
    assert r.relative_error == pytest.approx(r.onset / r.tau_star - 1.0, abs=1e-15)
    # each bisection step halves the bracket; the half-width is bracket_error tau*
    width = (bracket[1] - bracket[0]) * r.tau_star / 2**iterations
    assert r.tau_hi - r.tau_lo == pytest.approx(width, rel=1e-9)
    assert r.bracket_error == pytest.approx((r.tau_hi - r.tau_lo) / (2 * r.tau_star), rel=1e-9)
    assert r.growth_lo < 1.0 < r.growth_hi
    assert r.runs == 2 + iterations


@pytest.mark.slow
def test_paper_onset_is_within_5_percent_of_tau_star() -> None:
    r = delay_onset(PAPER_C, 1.5, "paper", iterations=3)
    _check_result(r, 3, (0.8, 1.2))
    lam = _lambda_max(paper_layout())
    assert r.lambda_max == pytest.approx(lam, rel=1e-12) and r.n_followers == 4 and r.k == 1.5
    assert r.tau_star == delay_margin(PAPER_C, 1.5, [lam]).tau and r.exact
    assert abs(r.relative_error) < 0.05
    assert r.tau_lo < 1.05 * r.tau_star and r.tau_hi > 0.95 * r.tau_star


def test_static_gain_onset_is_the_classical_margin() -> None:
    """C(s) = 1 (not SNI: the per-mode margin) is pi / (2 k lambda_max), and so is the onset."""
    r = delay_onset(([1.0], [1.0]), 1.5, paper_layout(), iterations=3)
    _check_result(r, 3, (0.8, 1.2))
    assert r.tau_star == pytest.approx(math.pi / (2 * 1.5 * r.lambda_max), rel=1e-12)
    assert abs(r.relative_error) < 0.05


@pytest.mark.slow
def test_small_grid_onset_and_its_own_bracket() -> None:
    """A 3 x 2 lattice (a path-like pinned graph), a narrower bracket, a larger gain."""
    layout = grid_layout(3, 2)
    r = delay_onset(PAPER_C, 3.0, layout, bracket=(0.9, 1.1), iterations=2)
    _check_result(r, 2, (0.9, 1.1))
    assert r.n_followers == 6 and abs(r.relative_error) < 0.05
    assert r.tau_star == delay_margin(PAPER_C, 3.0, [_lambda_max(layout)]).tau


def test_static_gain_on_a_small_grid() -> None:
    """C(s) = 1 on a 3 x 2 lattice: the classical margin of its lambda_max, and the onset."""
    layout = grid_layout(3, 2)
    r = delay_onset(([1.0], [1.0]), 1.0, layout, bracket=(0.9, 1.1), iterations=3)
    _check_result(r, 3, (0.9, 1.1))
    assert r.lambda_max == pytest.approx(_lambda_max(layout), rel=1e-12)
    assert r.tau_star == pytest.approx(math.pi / (2 * r.lambda_max), rel=1e-12)
    assert r.n_followers == 6 and abs(r.relative_error) < 0.05


@pytest.mark.parametrize("bracket", [(1.1, 1.3), (0.5, 0.7)])
def test_a_bracket_that_does_not_bracket_fails_saying_so(bracket) -> None:
    with pytest.raises(SimulationError, match=rf"the bracket failed: growth .* at {bracket[0]}"):
        delay_onset(([1.0], [1.0]), 1.5, bracket=bracket, iterations=0)


def test_growth_separates_stable_and_unstable_delays() -> None:
    sc = onset_scenario(([1.0], [1.0]), 1.5, paper_layout())
    tau_star = math.pi / (2 * 1.5 * _lambda_max(paper_layout()))
    assert onset_growth(sc, 0.5 * tau_star) < 1.0 < onset_growth(sc, 1.5 * tau_star)


def test_onset_scenario_holds_the_layout_fixed() -> None:
    layout = grid_layout(2, 3, spacing=4.0)
    sc = onset_scenario(PAPER_C, 2.0, layout, seed=3, perturbation=0.05, rho=5.0)
    c = sc.control
    assert (c.mu_b, c.mu_c, c.leader_repulsion, c.delay, c.delay_model) == (0, 0, False, 0, "all")
    assert c.rho == 5.0 and c.k == 2.0 and sc.leader.gain == 1e-12
    offsets = np.asarray(sc.followers.offsets_array(sc.dim))
    np.testing.assert_array_equal(offsets, layout.slots)
    start = np.asarray(sc.followers.positions) - np.asarray(sc.leader.start)
    assert 0 < np.abs(start - layout.slots).max() < 0.5  # perturbed, seeded
    again = onset_scenario(PAPER_C, 2.0, layout, seed=3, perturbation=0.05, rho=5.0)
    np.testing.assert_array_equal(again.followers.positions, sc.followers.positions)


@pytest.mark.parametrize(
    ("frequency", "expected"), [(None, 20.0), (10.0, 20.0), (1.0, 76.0), (0.5, 151.0)]
)
def test_default_horizon_holds_12_periods(frequency, expected) -> None:
    got = onset_duration(frequency)
    assert got == expected and got >= 20.0
    if frequency:
        assert got >= 12 * 2 * math.pi / frequency


def test_default_step_resolves_the_delay_and_the_fastest_pole() -> None:
    assert onset_step(PAPER_C, 0.1) == 0.01
    assert onset_step(PAPER_C, 0.01) == 0.005  # two steps per smallest delay
    assert onset_step(([1.0], [1e-4, 1.0]), 1.0) == pytest.approx(0.5e-4)  # pole at 1e4


BAD = [
    ({"k": -1.0}, ScenarioError, "k: got -1.0; expected a positive finite gain"),
    ({"k": math.nan}, ScenarioError, "k: got nan"),
    ({"k": True}, ScenarioError, "k: got True"),
    ({"k": 9.0}, ScenarioError, "k: got 9.0; expected a gain below k*"),
    ({"layout": "nosuch"}, ScenarioError, "layout: got 'nosuch'; expected 'paper', 'grid'"),
    ({"layout": 42}, ScenarioError, "layout: got 42; expected a FollowerLayout"),
    ({"bracket": (1.2, 0.8)}, ScenarioError, "bracket: got (1.2, 0.8); expected two fractions"),
    ({"bracket": (0.0, 1.2)}, ScenarioError, "bracket: got (0.0, 1.2)"),
    ({"bracket": (0.8,)}, ScenarioError, "bracket: got (0.8,)"),
    ({"bracket": (0.8, math.inf)}, ScenarioError, "bracket: got (0.8, inf)"),
    ({"bracket": "ab"}, ScenarioError, "bracket: got 'ab'"),
    ({"bracket": (0.01, 1.2), "dt": 0.01}, ScenarioError, "bracket: got (0.01, 1.2); expected"),
    ({"iterations": -1}, ScenarioError, "iterations: got -1; expected an integer >= 0"),
    ({"iterations": 1.5}, ScenarioError, "iterations: got 1.5"),
    ({"iterations": True}, ScenarioError, "iterations: got True"),
    ({"dt": 0.0}, ScenarioError, "dt: got 0.0; expected a positive finite number of seconds"),
    ({"duration": -1.0}, ScenarioError, "duration: got -1.0; expected a positive"),
    ({"duration": 0.1, "dt": 0.01}, ScenarioError, "duration: got 0.1; expected >= 20 dt"),
    ({"dt": 5.0}, ScenarioError, "dt: got 5.0; expected <= duration / 20"),
    ({"perturbation": 0.0}, ScenarioError, "perturbation: got 0.0; expected a positive"),
    ({"seed": -1}, ScenarioError, "seed: got -1; expected an integer >= 0"),
    ({"rho": -1.0}, ScenarioError, "control.rho: got -1.0"),
    ({"controller": ([1.0], [0.0, 1.0])}, ConsensusInputError, "controller.den: got (0.0, 1.0)"),
    ({"controller": "1/s"}, ConsensusInputError, "controller: got '1/s'"),
]


@pytest.mark.parametrize(("change", "error", "message"), BAD)
def test_bad_input_is_one_line_naming_the_field(change, error, message) -> None:
    args = {"controller": PAPER_C, "k": 1.5, "layout": "paper", **change}
    with pytest.raises(error) as exc:
        delay_onset(**args)
    text = str(exc.value)
    assert "\n" not in text and text.startswith(message), text


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: FollowerLayout("x", np.zeros(4), np.ones((2, 4))), "layout.leader: got"),
        (lambda: FollowerLayout("x", np.zeros(2), np.ones((2, 3))), "layout.slots: got"),
        (lambda: FollowerLayout("x", np.zeros(2), np.ones((0, 2))), "layout.slots: got"),
        (lambda: FollowerLayout("x", np.zeros(2), [[np.nan, 1.0]]), "layout.slots: got"),
        (lambda: grid_layout(0, 2), "grid_layout.nx: got 0"),
        (lambda: grid_layout(2, 2.5), "grid_layout.ny: got 2.5"),
        (lambda: grid_layout(2, 2, spacing=-1.0), "grid_layout.spacing: got -1.0"),
    ],
)
def test_bad_layouts_are_one_line_naming_the_field(make, message) -> None:
    with pytest.raises(ScenarioError) as exc:
        make()
    assert "\n" not in str(exc.value) and str(exc.value).startswith(message)


def test_layout_is_read_only() -> None:
    layout = paper_layout()
    with pytest.raises(ValueError, match="read-only"):
        layout.slots[0, 0] = 1.0


# -- panel (d) of figure gain -------------------------------------------------------------
def test_onset_gains_are_k_and_half_k_star_below_k_star() -> None:
    a = analyse_scenario(load_scenario("paper"), switching=False)
    assert onset_gains(a) == (1.5, 4.0)
    near = analyse_scenario(load_scenario("paper"), 3.9, switching=False)
    assert onset_gains(near) == (3.9,)  # k*/2 = 4 is within 10 % of k
    above = analyse_scenario(load_scenario("paper"), 7.9, switching=False)
    assert onset_gains(above) == (4.0,)  # k above 0.98 k*: only k*/2


def test_edge_list_analysis_has_no_onsets_to_simulate() -> None:
    a = analyse_edges([1], [0.0025, 0.1, 1], "0-1,1-2,2-3,3-4", k=1.5, switching=False)
    assert a.positions is None and delay_onsets(a) == ()


@pytest.mark.slow
def test_figure_gain_draws_the_product_loop_onsets(tmp_path, capsys) -> None:
    a = analyse_scenario(load_scenario("paper"), switching=False)
    onsets = delay_onsets(a, (1.5,))
    (o,) = onsets
    assert o.k == 1.5 and abs(o.relative_error) < 0.05 and o.runs == 4
    assert o.tau_lo < o.tau_star * 1.05 and o.tau_hi > o.tau_star * 0.95
    assert o.tau_star == pytest.approx(delay_margin(a.controller, 1.5, a.eigenvalues).tau)
    fig = gain_figure(a, onsets=onsets)
    labels = fig.axes[3].get_legend_handles_labels()[1]
    assert "simulated onset (bracket), product loop" in labels
    assert (
        "simulated onset (bracket), product loop"
        not in (gain_figure(a).axes[3].get_legend_handles_labels()[1])
    )
    png = tmp_path / "gain.png"
    assert main(["figure", "gain", "paper", "--out", str(png)]) == 0
    out = capsys.readouterr().out
    lines = [x for x in out.splitlines() if "simulated onset in" in x]
    assert [x.split(":")[0] for x in lines] == ["k = 1.5", "k = 4"]
    for x in lines:
        pct = float(x.split("] s (")[1].split("%")[0])
        assert abs(pct) < 5.0, x
    assert main(["figure", "gain", "paper", "--no-onsets", "--out", str(png)]) == 0
    assert "simulated onset" not in capsys.readouterr().out


# -- nothing the product draws comes from tests/ -----------------------------------------
def _imports(source: str) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names.append(node.module or "")
    return names


def _notebook_sources(path: Path) -> list[str]:
    cells = json.loads(path.read_text("utf-8"))["cells"]
    out = []
    for c in cells:
        if c["cell_type"] == "code":
            src = "".join(c["source"])
            out.append(
                "\n".join(x for x in src.splitlines() if not x.lstrip().startswith(("%", "!")))
            )
    return out


def _from_tests(source: str) -> list[str]:
    """What in ``source`` reaches into the test folder: imports of it, sys.path edits."""
    bad = [m for m in _imports(source) if m.split(".")[0] in ("tests", "_dde", "conftest")]
    bad += [m for m in _imports(source) if m.split(".")[0].startswith("_") and m != "__future__"]
    if "sys.path" in source:
        bad.append("sys.path")
    return bad


@pytest.mark.parametrize(
    "path",
    [
        "notebooks/sni_gain_analysis.ipynb",
        "sim/figures/gain.py",
        "sim/commands/gain.py",
        "sim/delay_onset.py",
        "benchmarks/delay_margin.py",
    ],
)
def test_product_onsets_do_not_come_from_tests(path) -> None:
    p = ROOT / path
    sources = _notebook_sources(p) if p.suffix == ".ipynb" else [p.read_text("utf-8")]
    assert sources and all(_from_tests(s) == [] for s in sources), path


@pytest.mark.parametrize(
    "source",
    [
        "from _dde import is_unstable\n",
        "import sys\nsys.path.insert(0, 'tests')\n",
        "from tests._dde import simulate_dde\n",
        "import tests._dde as d\n",
    ],
)
def test_the_import_check_catches_the_old_way(source) -> None:
    assert _from_tests(source)
