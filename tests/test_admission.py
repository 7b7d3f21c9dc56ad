"""One admission path: ``scenario check``, ``simulate`` and a one-run ``sweep`` accept and refuse
the same scenarios with the same exit status, field and message (:mod:`leadfollow.sim.admission`).

Each row of :data:`CASES` is ``(name, changes to the paper scenario, field, text the message
must contain, waivable)``. The three commands run in process on the same file. A waivable
refusal (the gain: ``--allow-unstable-gain`` lets it through) is refused by ``check`` and
``simulate`` alike, and admitted by the sweep, whose runs allow unstable gains (documented in
:mod:`leadfollow.sim.sweep`), with the same refusal recorded as waived.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from leadfollow.consensus.gain import analyse
from leadfollow.consensus.graph import adjacency_from_edges
from leadfollow.sim import budget
from leadfollow.sim.admission import admit, spawn_margins
from leadfollow.sim.cli import main
from leadfollow.sim.dynamics import make_params
from leadfollow.sim.errors import ScenarioError
from leadfollow.sim.integrator import max_stable_dt_hint
from leadfollow.sim.scenario import dumps_toml, load_scenario, scenario_from_dict

#: The paper scenario, short: every accepted row runs 0.3 s.
FAST = {"sim__duration": 0.3, "planner__iterations": 1000}

SEALED = [  # two overlapping discs cut the start's corner off the rest of the box
    {"center": [14.0, 0.0], "radius": 11.0},
    {"center": [0.0, 14.0], "radius": 11.0},
]
PAPER_OBSTACLES = load_scenario("paper").to_dict()["workspace"]["obstacles"]
NEAR_SPAWN = {"center": [5.0, 8.0], "radius": 1.8}  # 0.2 from the listed follower (5, 6)


def _listed(*first: list[float]) -> dict:
    """Listed follower positions: ``first`` then the rest of four, well apart."""
    rest = [[3.0, 3.0], [5.0, 5.0], [7.0, 7.0]][: 4 - len(first)]
    return {"followers__spawn_box": None, "followers__positions": [*first, *rest]}


def _with(changes: dict) -> dict:
    data = load_scenario("paper").to_dict()
    for key, value in {**FAST, **changes}.items():
        *path, last = key.split("__")
        table = data
        for part in path:
            table = table.setdefault(part, {})
        if value is None:
            table.pop(last, None)
        else:
            table[last] = value
    return data


CASES = [
    # the gain (waivable)
    ("k_above_k_star", {"control__k": 20.0}, "control.k", "is not below k* = 8", True),
    (
        "unpinned",
        _listed([40.0, 40.0], [42.0, 42.0]),
        "followers",
        "followers 1, 2 have no path to the leader",
        True,
    ),
    (
        "not_sni",
        {"control__controller": {"num": [1.0], "den": [1.0, 0.0, 1.0]}},
        "control.controller",
        "got [[1.0], [1.0, 0.0, 1.0]]; expected a stable gain: C(s) is not SNI",
        True,
    ),
    # the leader
    (
        "sealed_start",
        {"workspace__obstacles": SEALED, "planner__clearance": 0.0},
        "leader.goal",
        "obstacles seal the start or the goal off",
        False,
    ),
    ("start_is_goal", {"leader__goal": [0.0, 0.0]}, "leader.goal", "", False),
    ("clearance_huge", {"planner__clearance": 100.0}, "leader.start", "clearance = 100", False),
    # magnitudes
    (
        "mu_b_huge",
        {"control__mu_b": 1e308},
        "control.mu_b",
        "0 or a finite number in [1e-12",
        False,
    ),
    (
        "mu_c_huge",
        {"control__mu_c": 1e300},
        "control.mu_c",
        "0 or a finite number in [1e-12",
        False,
    ),
    ("k_huge", {"control__k": 1e308}, "control.k", "a finite number in [1e-12, 1e+12]", False),
    (
        "k_num_ratio",
        {"control__k": 1e6, "control__controller": {"num": [1e8], "den": [1.0, 1.0]}},
        "control.k",
        "k * max(1, |num| / |den[0]|)",
        False,
    ),
    (
        "den_tiny",
        {"control__controller": {"num": [1e308], "den": [1e-308, 1.0, 1.0]}},
        "control.controller.den",
        "of magnitude in [1e-100, 1e+100]",
        False,
    ),
    (
        "improper",
        {"control__controller": {"num": [1.0, 1.0, 1.0], "den": [1.0, 1.0]}},
        "control.controller.num",
        "a degree at most that of den (1): a proper C(s)",
        False,
    ),
    # sizes
    ("dt_tiny", {"sim__dt": 1e-12}, "sim.dt", "MAX_STEPS", False),
    ("duration_huge", {"sim__duration": 1e9}, "sim.duration", "MAX_STEPS", False),
    # the time step
    ("dt_large", {"sim__dt": 0.2}, "sim.dt", "at most", False),
    ("dt_euler", {"sim__integrator": "euler", "sim__dt": 0.05}, "sim.dt", "for euler", False),
    (
        "close_to_leader",  # only the leader-repulsion margin refuses it
        _listed([0.3, 0.0]),
        "sim.dt",
        "pair repulsion at separation 0.3",
        False,
    ),
    (
        "close_to_obstacle",
        {"workspace__obstacles": [*PAPER_OBSTACLES, NEAR_SPAWN], **_listed([5.0, 6.0])},
        "sim.dt",
        "obstacle repulsion at clearance 0.2",
        False,
    ),
    (
        "close_to_wall",  # only the wall margin refuses it
        {"workspace__walls": True, **_listed([0.2, 5.0])},
        "sim.dt",
        "obstacle repulsion at clearance 0.2",
        False,
    ),
    (
        "stiff_walls_no_obstacles",
        {"workspace__walls": True, "workspace__obstacles": [], "control__mu_c": 1e6},
        "sim.dt",
        "obstacle repulsion at clearance 1 has rate 1.5e+06/s",
        False,
    ),
    (
        "exact_path_range_tiny",  # 1e9 waypoints: refused before any memory is taken
        {"planner__algorithm": "exact", "planner__range": 1e-7},
        "planner.range",
        "sampled into at most 1000000 waypoints",
        False,
    ),
    ("too_many_followers", {"followers__count": 10**9}, "followers.count", "", False),
    # the leader information (issue 18)
    (
        "leader_info_unknown",
        {"control__leader_info": "gps"},
        "control.leader_info",
        "expected one of 'direct', 'observer', 'relay'",
        False,
    ),
    (
        "observer_gain_negative",
        {"control__leader_info": "observer", "control__observer_gain": -1.0},
        "control.observer_gain",
        "expected a finite number in [1e-12, 1e+12]",
        False,
    ),
    (
        "relay_period_zero",
        {"control__leader_info": "relay", "control__relay_period": 0},
        "control.relay_period",
        "expected an integer >= 1",
        False,
    ),
    (
        "relay_period_huge",
        {"control__leader_info": "relay", "control__relay_period": 10**7},
        "control.relay_period",
        "the documented cap MAX_RELAY_PERIOD",
        False,
    ),
    (
        "relay_k_above_k_star_relay",  # below the direct k* (11.3), not the relay's
        {
            **_listed([1.0, 4.0], [1.0, 9.0], [1.0, 14.0], [1.0, 19.0]),
            "control__leader_info": "relay",
            "control__k": 10.0,
        },
        "control.k",
        "is not below the relay's k*_relay = 9.062 = GM/lambda_max(L + D_pinned)",
        True,
    ),
    (
        "observer_too_stiff",
        {"control__leader_info": "observer", "control__observer_gain": 100.0},
        "sim.dt",
        "the observer's stiffest mode gamma_v lambda_max = 100 x 5 (N + 1",
        False,
    ),
    # the CBF safety filter (issue 19): checked on load
    ("safety_unknown", {"control__safety": "qp"}, "control.safety", "one of 'apf', 'cbf'", False),
    (
        "safety_distance_zero",
        {"control__safety": "cbf", "control__safety_distance": 0},
        "control.safety_distance",
        "a finite number in [",
        False,
    ),
    (
        "cbf_radius_above_rho",
        {"control__safety": "cbf", "control__cbf_radius": 7.0},
        "control.cbf_radius",
        "a radius in (control.safety_distance = 1, control.rho = 6]",
        False,
    ),
    (
        "cbf_radius_below_safety_distance",
        {"control__safety": "apf+cbf", "control__safety_distance": 2.0, "control__cbf_radius": 1.5},
        "control.cbf_radius",
        "a radius in (control.safety_distance = 2, control.rho = 6]",
        False,
    ),
    (
        "cbf_alpha_too_large_for_dt",
        {"control__safety": "cbf", "control__cbf_alpha": 200.0},
        "control.cbf_alpha",
        "alpha * sim.dt <= 1 (sim.dt = 0.01)",
        False,
    ),
    (
        "max_speed_negative",
        {"control__safety": "cbf", "control__max_speed": -1.0},
        "control.max_speed",
        "a finite number in (0",
        False,
    ),
    ("cbf_ok", {"control__safety": "cbf", "control__max_speed": 3.0}, None, "", False),
    (
        "cbf_update_unknown",
        {"control__safety": "cbf", "control__cbf_update": "sample"},
        "control.cbf_update",
        "one of 'stage', 'step'",
        False,
    ),
    (
        "cbf_update_step_ok",
        {"control__safety": "cbf", "control__cbf_update": "step"},
        None,
        "",
        False,
    ),
    # unicycle followers (issue 19): checked on load
    ("model_unknown", {"followers__model": "bicycle"}, "followers.model", "one of 'single'", False),
    (
        "lookahead_zero",
        {"followers__model": "unicycle", "followers__lookahead": 0},
        "followers.lookahead",
        "a finite number in [1e-09",
        False,
    ),
    (
        "unicycle_speed_negative",
        {"followers__model": "unicycle", "followers__max_speed": -1},
        "followers.max_speed",
        "a finite number in (0",
        False,
    ),
    (
        "headings_wrong_count",
        {"followers__model": "unicycle", "followers__headings": [0.0, 1.0]},
        "followers.headings",
        "one number or 4 (followers.count)",
        False,
    ),
    (
        "turn_rate_for_points",
        {"followers__max_turn_rate": 2.0},
        "followers.max_turn_rate",
        "no value with followers.model = 'single'",
        False,
    ),
    (
        "unicycle_cbf_radius_inside_the_bodies",
        {"followers__model": "unicycle", "followers__lookahead": 2.6, "control__safety": "cbf"},
        "control.cbf_radius",
        "a radius in (control.safety_distance + 2 followers.lookahead = 6.2, control.rho = 6]",
        False,
    ),
    (
        "unicycle_ok",
        {"followers__model": "unicycle", "followers__max_speed": 3.0, "followers__headings": 0.5},
        None,
        "",
        False,
    ),
    ("apf_cbf_ok", {"control__safety": "apf+cbf"}, None, "", False),
    # accepted: the observer and the relay on the paper
    ("observer_ok", {"control__leader_info": "observer"}, None, "", False),
    ("relay_ok", {"control__leader_info": "relay", "control__relay_period": 3}, None, "", False),
    # accepted: mu_b = 0 / mu_c = 0 switch a repulsion off
    # the delay (issue 20): on load, and the margin of the initial graph (waivable)
    ("delay_below_dt", {"control__delay": 0.005}, "control.delay", "at least sim.dt = 0.01", False),
    ("delay_negative", {"control__delay": -0.1}, "control.delay", "a finite number in [0", False),
    (
        "delay_model_unknown",
        {"control__delay_model": "leader"},
        "control.delay_model",
        "one of 'all', 'neighbors'",
        False,
    ),
    (
        "delay_above_tau_star",
        {"control__delay": 0.3},
        "control.delay",
        "is not below the delay margin tau* = 0.1367 s of the initial graph",
        True,
    ),
    # the delay with a leader-information mode (issues 18 and 20): the relay's margin is on
    # H_relay, the observer's own pi / (2 gamma_v lambda_max) is refused like tau* (waivable)
    (
        "delay_above_tau_star_relay",
        {"control__leader_info": "relay", "control__delay": 0.3},
        "control.delay",
        "s of the initial graph of H_relay at k = 1.5 (this delay is stable for k < ",
        True,
    ),
    (
        "delay_above_observer_margin",  # the position loop's tau* at k = 0.5 is above 0.2 s
        {"control__leader_info": "observer", "control__delay": 0.2, "control__k": 0.5},
        "control.delay",
        "is not below the observer's delay margin pi/(2 gamma_v lambda_max(H)) = 0.1571 s",
        True,
    ),
    (
        "delay_with_observer_ok",
        {"control__leader_info": "observer", "control__delay": 0.05},
        None,
        "",
        False,
    ),
    (
        "delay_with_relay_ok",
        {
            "control__leader_info": "relay",
            "control__delay": 0.05,
            "control__delay_model": "neighbors",
        },
        None,
        "",
        False,
    ),
    # accepted: mu_b = 0 / mu_c = 0 switch a repulsion off; a delay below tau*
    ("delay_below_tau_star", {"control__delay": 0.05}, None, "", False),
    ("mu_b_zero", {"control__mu_b": 0.0}, None, "", False),
    ("mu_c_zero", {"control__mu_c": 0.0}, None, "", False),
]

ARGV = {
    "check": ["scenario", "check", "{f}"],
    "simulate": ["simulate", "{f}", "--out", "{tmp}/sim", "--no-figures"],
    "sweep": ["sweep", "{f}", "--out", "{tmp}/sweep", "--no-figure", "--workers", "1"],
}
#: The sweep names the run it refuses (here its only one).
WHERE = " (at the base scenario)"


def _run(command: str, f: Path, capsys) -> tuple[int, str]:
    argv = [a.replace("{f}", str(f)).replace("{tmp}", str(f.parent)) for a in ARGV[command]]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    err = capsys.readouterr().err.strip()
    message = err.split(": error: ", 1)[1] if ": error: " in err else err
    return code, message.removesuffix(WHERE)


def test_enough_cases():
    assert len(CASES) >= 20
    assert len({c[0] for c in CASES}) == len(CASES)


@pytest.mark.parametrize(("name", "changes", "field", "needle", "waivable"), CASES)
def test_check_simulate_and_sweep_agree(name, changes, field, needle, waivable, tmp_path, capsys):
    f = tmp_path / f"{name}.toml"
    f.write_text(dumps_toml(_with(changes)))
    check = _run("check", f, capsys)
    simulate = _run("simulate", f, capsys)
    assert check == simulate, (check, simulate)
    code, message = check
    if field is None:
        assert code == 0, message
    else:
        assert code == 2 and message.startswith(f"{field}: got "), message
        assert needle in message and "\n" not in message
    sweep = _run("sweep", f, capsys)
    if not waivable:
        assert sweep == check, (sweep, check)
        return
    assert sweep[0] == 0, sweep
    adm = admit(scenario_from_dict(_with(changes)), allow_unstable_gain=True, switching=False)
    assert adm.waived is not None and adm.waived.field == field
    assert str(adm.waived.error()) == message


def test_memory_refusal_is_the_same_everywhere(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(budget, "available_memory", lambda: 1000)
    f = tmp_path / "small.toml"
    f.write_text(dumps_toml(_with({})))
    results = {cmd: _run(cmd, f, capsys) for cmd in ARGV}
    assert len(set(results.values())) == 1, results
    code, message = results["check"]
    assert code == 2 and message.startswith("followers.count: got 4; expected a size that fits")


def test_delay_history_refusal_is_one_line_naming_the_delay(monkeypatch):
    """The history buffer is counted: a tau / dt whose buffer does not fit is refused as
    control.delay (and the same scenario without the delay fits)."""
    sc = scenario_from_dict(_with({"control__delay": 50.0, "sim__duration": 60.0}))
    est = budget.estimate_run(n_followers=4, dim=2, order=2, dt=0.01, duration=60.0, delay=50.0)
    assert est.history_bytes == 8.0 * 2 * (5000 + 3) * 5 * 2
    room = max(est.working_bytes, est.gain_bytes) + est.history_bytes / 2
    monkeypatch.setattr(budget, "available_memory", lambda: int(room))
    with pytest.raises(ScenarioError) as err:
        budget.check_run(sc, 10**9)
    text = str(err.value)
    assert text.startswith("control.delay: got 50.0; expected a delay whose history fits")
    assert "tau / dt = 5000 steps" in text and "\n" not in text
    budget.check_run(scenario_from_dict(_with({})), 10**9)  # no delay: fits


# --------------------------------------------------------------------------- the pieces


def test_walls_stiffen_the_hint_without_obstacles():
    sc = scenario_from_dict(_with({"workspace__obstacles": [], "control__mu_c": 1e4}))
    walled = scenario_from_dict(
        _with({"workspace__obstacles": [], "control__mu_c": 1e4, "workspace__walls": True})
    )
    open_box = max_stable_dt_hint(make_params(sc), 4)
    boxed = max_stable_dt_hint(make_params(walled), 4)
    assert open_box.rate_obstacle == 0 and boxed.rate_obstacle > 0
    assert boxed.dt < open_box.dt and boxed.limiting == "obstacle repulsion"


@pytest.mark.parametrize("name", ["mu_b", "mu_c"])
def test_zero_repulsion_sets_no_limit(name):
    sc = scenario_from_dict(_with({f"control__{name}": 0.0}))
    hint = max_stable_dt_hint(make_params(sc), 4)
    rate = hint.rate_pair if name == "mu_b" else hint.rate_obstacle
    assert rate == 0 and math.isfinite(hint.dt) and hint.dt > 0
    assert admit(sc, switching=False).dt_hint.dt == hint.dt


def _margins(changes: dict):
    sc = scenario_from_dict(_with(changes))
    return spawn_margins(sc, np.array(sc.followers.positions, dtype=float))


def test_margins_include_the_leader_and_the_walls():
    assert _margins(_listed([0.3, 0.0])).separation == pytest.approx(0.3)  # the leader at 0
    off = _margins({"control__leader_repulsion": False, **_listed([0.3, 0.0])})
    assert off.separation == pytest.approx(1.0)  # d_b / 2: the leader does not repel
    walled = _margins({"workspace__walls": True, **_listed([0.2, 5.0])})
    assert walled.clearance == pytest.approx(0.2) and walled.separation == pytest.approx(1.0)
    assert _margins(_listed([0.2, 5.0])).clearance == pytest.approx(1.0)  # d_c / 2


def test_admission_computes_the_spawn_once(monkeypatch):
    import leadfollow.sim.admission as admission
    import leadfollow.sim.analysis as analysis

    calls = []
    real = admission.initial_positions
    monkeypatch.setattr(admission, "initial_positions", lambda sc: calls.append(1) or real(sc))
    monkeypatch.setattr(analysis, "initial_positions", lambda sc: pytest.fail("second spawn"))
    adm = admit(load_scenario("paper"), switching=False)
    assert calls == [1] and adm.gain.ok


def test_analyse_without_k_has_no_k_verdicts():
    A = adjacency_from_edges(5, [(0, 1), (1, 2), (2, 3), (3, 4)])
    free = analyse(([1], [1, 2, 1]), A, None, switching=False)
    at = analyse(([1], [1, 2, 1]), A, 0.5, switching=False)
    assert free.k is None and free.k_ok is None and free.closed_loop_stable is None
    assert free.k_ok_all_graphs is None and free.k_ok_switching is None
    assert free.k_star == at.k_star and at.reason.startswith(free.reason + "; k = 0.5")
    assert "k = " not in free.reason


def test_refusal_without_allow_names_the_field():
    sc = scenario_from_dict(_with({"control__k": 20.0}))
    with pytest.raises(ScenarioError) as info:
        admit(sc, switching=False)
    assert info.value.field == "control.k"
