"""Unicycle followers through the look-ahead map (leadfollow.consensus.unicycle, issue 19):
dp/dt = u exactly while unsaturated, the common saturation factor and its flags, the compiled
twin against the NumPy reference, RK4 tracking of the single integrator, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from leadfollow.consensus.errors import ConsensusInputError
from leadfollow.consensus.unicycle import (
    body_position,
    lookahead_point,
    unicycle_rate,
    unicycle_rate_kernel,
)


def pdot(theta, rate, d):
    """dp/dt = dx/dt + d dtheta/dt [-sin, cos]."""
    return rate.velocity + d * rate.turn_rate[:, None] * np.stack(
        [-np.sin(theta), np.cos(theta)], axis=1
    )


@pytest.mark.parametrize("seed", range(5))
def test_unsaturated_lookahead_moves_with_u(seed):
    rng = np.random.default_rng(seed)
    n = 500
    theta = rng.uniform(-10, 10, n)
    u = rng.normal(size=(n, 2)) * rng.uniform(0.01, 10, (n, 1))
    d = float(rng.uniform(0.05, 2.0))
    r = unicycle_rate(theta, u, d)
    assert not r.saturated.any() and (r.scale == 1.0).all()
    np.testing.assert_allclose(pdot(theta, r, d), u, rtol=0, atol=1e-12 * np.abs(u).max())
    # the body moves along its heading only (no side slip)
    side = -np.sin(theta) * r.velocity[:, 0] + np.cos(theta) * r.velocity[:, 1]
    np.testing.assert_allclose(side, 0.0, atol=1e-12 * np.abs(u).max())


def test_saturation_scales_both_inputs_and_keeps_the_direction():
    rng = np.random.default_rng(11)
    n = 2000
    theta = rng.uniform(-np.pi, np.pi, n)
    u = rng.normal(size=(n, 2)) * 2.0
    d, vmax, wmax = 0.3, 1.0, 2.0
    r = unicycle_rate(theta, u, d, max_speed=vmax, max_turn_rate=wmax)
    free = unicycle_rate(theta, u, d)
    need = (np.abs(free.v) > vmax) | (np.abs(free.omega) > wmax)
    assert 0 < need.sum() < n  # both kinds of agents are present: the test can fail
    assert np.array_equal(r.saturated, need)
    assert (np.abs(r.v) <= vmax * (1 + 1e-15)).all() and (
        np.abs(r.omega) <= wmax * (1 + 1e-15)
    ).all()
    # one factor for both, and one limit reached exactly where saturated
    np.testing.assert_allclose(r.v, r.scale * free.v, rtol=1e-15)
    np.testing.assert_allclose(r.omega, r.scale * free.omega, rtol=1e-15)
    at_limit = np.isclose(np.abs(r.v), vmax, rtol=1e-12) | np.isclose(
        np.abs(r.omega), wmax, rtol=1e-12
    )
    assert at_limit[need].all()
    # the look-ahead point moves with s u: the commanded direction, slower
    np.testing.assert_allclose(pdot(theta, r, d), r.scale[:, None] * u, atol=1e-12)


@pytest.mark.parametrize("limits", [(math.inf, math.inf), (1.0, 2.0), (0.5, math.inf)])
def test_compiled_twin_equals_numpy(limits):
    rng = np.random.default_rng(5)
    n = 300
    theta = rng.uniform(-np.pi, np.pi, n)
    u = rng.normal(size=(n, 2))
    r = unicycle_rate(theta, u, 0.4, *limits)
    out, om, s = np.empty((2, n)), np.empty(n), np.empty(n)
    count = unicycle_rate_kernel(theta, np.ascontiguousarray(u.T), 0.4, *limits, out, om, s)
    np.testing.assert_allclose(out.T, r.velocity, rtol=0, atol=1e-15)
    np.testing.assert_allclose(om, r.turn_rate, rtol=0, atol=1e-15)
    np.testing.assert_allclose(s, r.scale, rtol=0, atol=1e-15)
    assert count == int(r.saturated.sum())


def test_lookahead_and_body_are_inverse():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(50, 2))
    th = rng.uniform(-4, 4, 50)
    p = lookahead_point(x, th, 0.7)
    np.testing.assert_allclose(np.linalg.norm(p - x, axis=1), 0.7, rtol=1e-14)
    np.testing.assert_allclose(body_position(p, th, 0.7), x, atol=1e-14)


def rk4(f, y, dt, steps):
    for k in range(steps):
        t = k * dt
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def test_unicycle_lookahead_tracks_the_single_integrator():
    """Same consensus-like law on p for both models: the unicycle's look-ahead point follows
    the single integrator's trajectory to 1e-9 (RK4, small dt, nothing saturates)."""
    rng = np.random.default_rng(8)
    n, d = 20, 0.5
    p0 = rng.uniform(-3, 3, (n, 2))
    th0 = rng.uniform(-np.pi, np.pi, n)

    def law(t, p):
        target = np.array([np.cos(0.5 * t), np.sin(0.5 * t)]) * 2.0
        return -0.8 * (p - target) - 0.1 * (p - p.mean(0))

    def single(t, y):
        return law(t, y.reshape(n, 2)).reshape(-1)

    def uni(t, y):
        x, th = y[: 2 * n].reshape(n, 2), y[2 * n :]
        r = unicycle_rate(th, law(t, lookahead_point(x, th, d)), d, 100.0, 100.0)
        assert not r.saturated.any()
        return np.concatenate([r.velocity.reshape(-1), r.turn_rate])

    dt, steps = 1e-3, 2000  # 2 s
    p_si = rk4(single, p0.reshape(-1), dt, steps).reshape(n, 2)
    y = rk4(uni, np.concatenate([body_position(p0, th0, d).reshape(-1), th0]), dt, steps)
    p_uni = lookahead_point(y[: 2 * n].reshape(n, 2), y[2 * n :], d)
    assert np.abs(p_si - p0).max() > 0.5  # the agents did move
    np.testing.assert_allclose(p_uni, p_si, rtol=0, atol=1e-9)


BAD = [
    (
        lambda: unicycle_rate([0.0], [[1.0, 0.0, 0.0]], 0.5),
        "u: got 'shape (1, 3)'; expected planar",
    ),
    (lambda: lookahead_point([[0.0, 0.0, 0.0]], [0.0], 0.5), "positions: got 'shape (1, 3)'"),
    (lambda: unicycle_rate([0.0, 1.0], [[1.0, 0.0]], 0.5), "headings: got 'shape (2,)'"),
    (lambda: unicycle_rate([0.0], [[1.0, 0.0]], 0.0), "lookahead: got 0.0; expected a positive"),
    (lambda: unicycle_rate([0.0], [[1.0, 0.0]], math.inf), "lookahead: got inf"),
    (lambda: unicycle_rate([0.0], [[1.0, 0.0]], 0.5, max_speed=-1), "max_speed: got -1"),
    (lambda: unicycle_rate([0.0], [[1.0, 0.0]], 0.5, max_turn_rate=0), "max_turn_rate: got 0"),
    (lambda: unicycle_rate([np.nan], [[1.0, 0.0]], 0.5), "headings: got 'shape (1,)'"),
    (lambda: unicycle_rate([0.0], [[np.inf, 0.0]], 0.5), "u: got 'non-finite entries'"),
]


@pytest.mark.parametrize(("call", "message"), BAD)
def test_bad_input(call, message):
    with pytest.raises(ConsensusInputError) as err:
        call()
    assert message in str(err.value)
    assert "\n" not in str(err.value)
