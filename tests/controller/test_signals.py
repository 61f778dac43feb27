"""Sine signals: the derivatives are the exact time derivatives."""

import math

import pytest

from controller import SineVector, paper_disturbance, paper_reference


def test_derivatives_match_finite_differences():
    s = SineVector(amplitude=(1.0, 2.0, 0.5), frequency=(0.1, 0.3, 2.0), phase=(0, 1, 2),
                   offset=(0.0, 1.0, -1.0))  # fmt: skip
    t, eps = 1.234, 1e-5
    _, dy, ddy = s.evaluate(t)
    yp, dyp, _ = s.evaluate(t + eps)
    ym, dym, _ = s.evaluate(t - eps)
    for i in range(3):
        assert dy[i] == pytest.approx((yp[i] - ym[i]) / (2 * eps), rel=1e-7)
        assert ddy[i] == pytest.approx((dyp[i] - dym[i]) / (2 * eps), rel=1e-6)


def test_paper_cases():
    ref = paper_reference(2, amplitude=math.radians(50))
    assert ref.frequency == (1.0, 0.3, 0.7)
    dist = paper_disturbance(2)
    t = 0.125  # sin(4 pi t) = 1
    assert dist.evaluate(t)[0] == pytest.approx((0.0, 0.0, 60.0))
    with pytest.raises(ValueError, match="case"):
        paper_reference(3)
