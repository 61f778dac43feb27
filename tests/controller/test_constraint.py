"""Transform (8): ≈ e near 0, monotone, unbounded at the bounds, exact analytic rate."""

import math

import numpy as np
import pytest

from controller.constraint import transform, transform_rate, transform_slope


def test_identity_near_zero():
    for e in (-1e-6, 1e-6, 0.0):
        assert transform(e, -1.0, 2.0) == pytest.approx(e, rel=1e-5, abs=1e-15)


def test_monotone_and_unbounded():
    e_lo, e_hi = -0.7, 1.3
    es = np.linspace(e_lo + 1e-9, e_hi - 1e-9, 2001)
    sig = np.array([transform(e, e_lo, e_hi) for e in es])
    assert np.all(np.diff(sig) > 0)
    assert sig[0] < -1e8 and sig[-1] > 1e8
    assert transform(e_lo, e_lo, e_hi) == -math.inf
    assert transform(e_hi + 0.1, e_lo, e_hi) == math.inf


def test_slope_matches_finite_difference():
    for e in (-0.5, -0.01, 0.01, 0.9):
        eps = 1e-7
        fd = (transform(e + eps, -0.7, 1.3) - transform(e - eps, -0.7, 1.3)) / (2 * eps)
        assert transform_slope(e, -0.7, 1.3) == pytest.approx(fd, rel=1e-6)


def test_time_derivative_with_moving_bounds_matches_finite_difference():
    # q(t), q_d(t) smooth; limits fixed at ±pi/2 so the bounds move with q_d.
    q_lo, q_hi = -math.pi / 2, math.pi / 2

    def sigma(t):
        q = 0.8 * math.sin(1.3 * t) + 0.1
        qd = 0.9 * math.sin(1.1 * t)
        return transform(q - qd, q_lo - qd, q_hi - qd)

    for t in (0.3, 1.0, 2.2, 4.0):
        q = 0.8 * math.sin(1.3 * t) + 0.1
        dq = 0.8 * 1.3 * math.cos(1.3 * t)
        qd = 0.9 * math.sin(1.1 * t)
        dqd = 0.9 * 1.1 * math.cos(1.1 * t)
        analytic = transform_rate(q - qd, dq - dqd, q_lo - qd, q_hi - qd, dqd)
        eps = 1e-6
        fd = (sigma(t + eps) - sigma(t - eps)) / (2 * eps)
        assert analytic == pytest.approx(fd, rel=1e-6, abs=1e-9)
