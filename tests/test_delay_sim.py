"""Issue 20: the delayed closed loop in both step loops, its history and its margins.

* the history's cubic Hermite interpolation is fourth order (the error falls 16x per halving);
* the compiled product loop equals the NumPy reference loop with a delay (both models);
* the "neighbors" model on a ring with every follower pinned, simulated by the product loop,
  is stable below the exact modal margin and unstable above it;
* the runtime guard stops at a graph whose delay margin the delay exceeds.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from leadfollow.consensus.controller import Controller
from leadfollow.consensus.delay import critical_gain_for_delay, neighbors_modal_margin
from leadfollow.consensus.graph import disk_adjacency
from leadfollow.sim.delay_check import graph_delay_margin
from leadfollow.sim.errors import SimulationError
from leadfollow.sim.guard import GainGuard
from leadfollow.sim.history import DelayHistory, history_slots
from leadfollow.sim.scenario import load_scenario, scenario_from_dict, with_overrides
from leadfollow.sim.simulate import simulate

PAPER_C = ([1.0], [0.0025, 0.1, 1.0])


def _interpolation_error(dt: float, tau: float) -> float:
    """Largest error of the history at the RK4 stage times of a smooth 2-D trajectory."""
    steps = round(4.0 / dt)
    h = DelayHistory(dim=2, n=1, delay=tau, dt=dt, steps=steps)

    def traj(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.stack([np.sin(3 * t), np.cos(2 * t), np.exp(-t), t * t * 0.1], axis=-1)
        v = np.stack([3 * np.cos(3 * t), -2 * np.sin(2 * t), -np.exp(-t), 0.2 * t], axis=-1)
        return x, v

    worst = 0.0
    for step in range(steps):
        x, v = traj(np.array(step * dt))
        h.push(step, x, v)
        for frac in (0.0, 0.5, 1.0):
            t_late = (step + frac) * dt - tau
            if t_late <= 0:
                continue  # before the start: the constant history
            x0, xs = h.at(step + frac)
            want, _ = traj(np.array(t_late))
            got = np.concatenate([x0, xs.T.ravel()])
            worst = max(worst, float(np.max(np.abs(got - want))))
    return worst


def test_history_interpolation_is_fourth_order():
    tau = 0.2337  # not a multiple of any dt: every stage interpolates
    errs = [_interpolation_error(dt, tau) for dt in (0.04, 0.02, 0.01)]
    ratios = [errs[i] / errs[i + 1] for i in range(2)]
    assert all(12 < r < 20 for r in ratios), (errs, ratios)  # 2^4 = 16
    assert errs[-1] < 1e-7


def test_history_slots_cover_the_oldest_stage_and_are_capped():
    assert history_slots(0.0, 0.01, 100) == 0
    assert history_slots(0.01, 0.01, 100) == 4  # tau = dt: steps n - 1 .. n and slack
    assert history_slots(5.0, 0.01, 100) == 102  # never more than the run's steps + 2


@pytest.mark.parametrize("model", ["all", "neighbors"])
def test_compiled_loop_equals_the_reference_loop_with_a_delay(model):
    sc = with_overrides(
        load_scenario("paper"),
        {
            "sim.duration": 1.5,
            "planner.iterations": 1000,
            "control.delay": 0.0537,
            "control.delay_model": model,
        },
    )
    a = simulate(sc, loop="compiled")
    b = simulate(sc, loop="python", plan=a.plan)
    assert np.max(np.abs(a.positions - b.positions)) < 1e-12
    assert np.max(np.abs(a.controller_states - b.controller_states)) < 1e-10
    plain = simulate(with_overrides(sc, {"control.delay": 0.0}), loop="compiled", plan=a.plan)
    assert np.max(np.abs(a.positions - plain.positions)) > 1e-3  # the delay acts


def _ring(n: int, k: float, tau: float, model: str, duration: float) -> dict:
    """Followers on a circle of radius 5 around a resting leader, each pinned and linked to
    its two neighbours only (rho = 6), holding their slots (offsets); no repulsion."""
    ang = 2 * np.pi * np.arange(n) / n
    slots = 5.0 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    rng = np.random.default_rng(3)
    start = np.array([50.0, 50.0])
    pos = start + slots + rng.normal(scale=0.05, size=slots.shape)
    return {
        "name": "ring",
        "workspace": {"bounds": [[0.0, 0.0], [100.0, 100.0]]},
        "leader": {"start": start.tolist(), "goal": [50.0, 90.0], "gain": 1e-12},
        "planner": {"algorithm": "exact"},
        "followers": {"count": n, "positions": pos.tolist(), "offsets": slots.tolist()},
        "control": {
            "k": k,
            "controller": {"num": PAPER_C[0], "den": PAPER_C[1]},
            "mu_b": 0.0,
            "mu_c": 0.0,
            "leader_repulsion": False,
            "delay": tau,
            "delay_model": model,
        },
        "sim": {"dt": 0.001, "duration": duration},
    }


def _growth(sc) -> float:
    """The slot error's largest value over the last tenth of the run against the tenth after
    its middle: below 1 when the perturbation decays, above when some mode grows (the
    transient of the fast modes is over by then)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = simulate(sc, allow_unstable_gain=True)
    slots = np.asarray(sc.followers.offsets_array(2))
    dev = np.abs(res.positions[:, 1:] - res.positions[:, :1] - slots).max(axis=(1, 2))
    m = max(1, len(dev) // 10)
    return float(dev[-m:].max() / dev[5 * m : 6 * m].max())


def test_neighbors_model_on_a_pinned_ring_matches_the_modal_margin():
    n, k = 6, 7.0
    sc = scenario_from_dict(_ring(n, k, 0.0, "neighbors", 1.0))
    pts = np.vstack([np.asarray(sc.leader.start), np.asarray(sc.followers.positions)])
    A = disk_adjacency(pts, sc.control.rho)
    assert A[0, 1:].all() and (A[1:, 1:].sum(axis=1) == 2).all()  # a pinned ring
    m = neighbors_modal_margin(PAPER_C, k, A)
    assert 0.001 < m.tau < math.inf and m.mu_binding == pytest.approx(-2.0)
    below = _growth(scenario_from_dict(_ring(n, k, 0.8 * m.tau, "neighbors", 10.0)))
    above = _growth(scenario_from_dict(_ring(n, k, 1.2 * m.tau, "neighbors", 10.0)))
    assert below < 0.9 < 1.1 < above, (m.tau, below, above)


def test_guard_stops_at_a_graph_whose_margin_the_delay_exceeds():
    """A path graph (lambda_max < 4) keeps tau = 0.12 s; six followers all linked and pinned
    (lambda_max = 7, tau* < 0.12) stop the run with one line naming the time and tau*."""
    ctrl = Controller.from_coefficients(*PAPER_C)
    k_tau = critical_gain_for_delay(ctrl, 0.12)
    guard = GainGuard(6, k=1.5, gm=40.0, rho=6.0, allow=False)
    guard.set_delay(0.12, k_tau, ctrl)
    assert guard.limit == pytest.approx(k_tau / 1.5) and guard.limit < 40.0 / 1.5
    path = np.stack([np.arange(1, 7) * 5.0, np.zeros(6)], axis=1)
    guard.check(0.0, path, np.zeros(2), None)  # lambda_max(path) < 4: fine
    tight = np.stack([np.cos(np.arange(6)), np.sin(np.arange(6))], axis=1)
    with pytest.raises(SimulationError) as err:
        guard.check(2.5, tight, np.zeros(2), None)
    text = str(err.value)
    tau, exact = graph_delay_margin(ctrl, 1.5, 7.0)
    assert exact and tau < 0.12
    assert text.startswith("t = 2.5 s: the graph the run reached has lambda_max(H) = 7")
    assert f"delay margin tau* = {tau:.4g} s <= control.delay = 0.12 s" in text
    assert "\n" not in text
    loose = GainGuard(6, k=1.5, gm=40.0, rho=6.0, allow=True)
    loose.set_delay(0.12, k_tau, ctrl)
    with pytest.warns(RuntimeWarning, match="delay margin"):
        loose.check(2.5, tight, np.zeros(2), None)
    assert loose.first_delay_unstable == 2.5


def test_gain_and_scenario_check_print_the_delay_margin(capsys):
    from leadfollow.sim.cli import main

    assert main(["gain", "paper", "--no-switching", "--delay", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "tau* = 0.1367 s on the initial graph at k = 1.5 (exact, lambda = 5 binds)" in out
    assert "tau*(k* = 8) = 0 s on every graph" in out and "k < 1.872 keeps tau = 0.1 s" in out
    assert main(["scenario", "check", "paper"]) == 0
    out = capsys.readouterr().out
    assert "delay      ok: tau = 0 s ('all' model): tau* = 0.1367 s" in out


def _chain_3d(sc):
    """The same chain lifted to 3-D (z = 1 for every agent, an empty box)."""
    data = sc.to_dict()
    data["workspace"] = {"bounds": [[0.0, 0.0, 0.0], [50.0, 50.0, 50.0]], "obstacles": []}
    data["leader"].update(start=[0.0, 0.0, 1.0], goal=[49.0, 49.0, 1.0])
    data["followers"]["positions"] = [[*p, 1.0] for p in data["followers"]["positions"]]
    return scenario_from_dict(data)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("model", ["all", "neighbors"])
@pytest.mark.parametrize("mode", ["observer", "relay"])
def test_compiled_loop_equals_the_reference_loop_with_the_leader_information(mode, model, d):
    """The delayed observer and relay (issue 20's last item) in both step loops: a chain of 4
    followers (hops 1-4), tau = 0.0537 s (Hermite between steps; the relay, a round every 2
    steps, hears what was sent 3 rounds before): positions, controller states and the mode's
    series agree to 1e-12, and the delay changes the run."""
    sc = with_overrides(
        load_scenario("paper"),
        {
            "followers.spawn_box": None,
            "followers.positions": [[1.0, 4.0], [1.0, 9.0], [1.0, 14.0], [1.0, 19.0]],
            "sim.duration": 0.6,
            "planner.iterations": 1000,
            "control.leader_info": mode,
            "control.relay_period": 2,
            "control.delay": 0.0537,
            "control.delay_model": model,
        },
    )
    sc = _chain_3d(sc) if d == 3 else sc
    a = simulate(sc, record_every=1, loop="python")
    b = simulate(sc, record_every=1, loop="compiled", plan=a.plan)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.controller_states, a.controller_states, rtol=0, atol=1e-10)
    series = "estimate_error" if mode == "observer" else "relay_age"
    np.testing.assert_allclose(getattr(b, series), getattr(a, series), rtol=0, atol=1e-12)
    if mode == "relay":  # nothing heard before tau: the first packet at round 3 (t = 0.06)
        assert np.array_equal(a.relay_pinned, b.relay_pinned)
        assert a.relay_pinned[:6].tolist() == [0] * 6 and a.relay_pinned[6] == 1
    plain = simulate(with_overrides(sc, {"control.delay": 0.0}), loop="compiled", plan=a.plan)
    assert np.max(np.abs(b.positions - plain.positions)) > 1e-6  # the delay acts


def test_scenario_check_prints_the_observer_and_relay_delay_lines(tmp_path, capsys):
    """The observer's own margin pi/(2 g_v lambda_max) = pi/20 on the paper's graph, and the
    relay's per-hop delay (5 rounds a hop at tau = 0.05 s, one round a step)."""
    from leadfollow.sim.cli import main
    from leadfollow.sim.scenario import dumps_toml

    for mode, needle in (
        ("observer", "observer tau* = 0.1571 s for |v_hat - u_0|"),
        ("relay", "a hop takes 5 rounds: the farthest is pinned at 0.1 s"),
    ):
        sc = with_overrides(
            load_scenario("paper"), {"control.leader_info": mode, "control.delay": 0.05}
        )
        f = tmp_path / f"{mode}.toml"
        f.write_text(dumps_toml(sc.to_dict()))
        assert main(["scenario", "check", str(f)]) == 0
        out = capsys.readouterr().out
        assert needle in out, out
        assert ("on H_relay = L + D_pinned" in out) == (mode == "relay")


@pytest.mark.parametrize("mode", ["direct", "observer", "relay"])
def test_budget_counts_the_wider_slots_and_the_relay_ring(mode):
    """A slot holds the positions and, outside the direct mode, the leader-information block;
    the relay adds its ring of ceil(tau / (period dt)) + 2 rounds of packets."""
    from leadfollow.sim import budget
    from leadfollow.sim.history import HistoryBuffers, relay_ring_rounds

    n, d, tau, dt, period = 4, 2, 0.05, 0.01, 2
    sc = with_overrides(
        load_scenario("paper"),
        {"control.leader_info": mode, "control.delay": tau, "control.relay_period": period},
    )
    est = budget.check_run(sc, 1)
    blocks = 0 if mode == "direct" else 1
    buf = HistoryBuffers.new(tau, dt, est.steps, n, d, lead=0, nl=blocks)
    slots_bytes = buf.pos.nbytes + buf.vel.nbytes
    rounds = relay_ring_rounds(tau, dt, period) if mode == "relay" else 0
    assert rounds == (5 if mode == "relay" else 0)  # ceil(0.05 / 0.02) + 2
    ring = rounds * (n * (1 + 2 * d) + 2 * d + 1) + (2 * n if rounds else 0)
    assert est.history_bytes == slots_bytes + 8.0 * ring
    assert buf.pos.shape[1] == d * (n + 1) + blocks * d * n


def test_guard_stops_at_a_graph_the_delay_destabilises_the_observer_on():
    """The observer's "all"-model margin pi / (2 gamma_v lambda_max) on every visited graph:
    six followers all linked and pinned (lambda_max = 7) stop at tau = 0.12 s with gamma_v = 2
    (pi / 28 = 0.1122 s), a path of six does not."""
    guard = GainGuard(6, k=1.5, gm=40.0, rho=6.0, allow=False)
    guard.set_observer_delay(0.12, 2.0)
    assert guard.limit == pytest.approx(math.pi / (2 * 2.0 * 0.12))
    path = np.stack([np.arange(1, 7) * 5.0, np.zeros(6)], axis=1)
    guard.check(0.0, path, np.zeros(2), None)
    tight = np.stack([np.cos(np.arange(6)), np.sin(np.arange(6))], axis=1)
    with pytest.raises(SimulationError) as err:
        guard.check(1.5, tight, np.zeros(2), None)
    text = str(err.value)
    assert text.startswith("t = 1.5 s: the graph the run reached has lambda_max(H) = 7")
    assert f"pi/(2 gamma_v lambda_max) = {math.pi / 28:.4g} s <= control.delay = 0.12 s" in text
    assert "\n" not in text
