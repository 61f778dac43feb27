"""PID against a hand computation."""

import pytest

from controller import PidController, PidParams


def test_pid_matches_hand_computation():
    c = PidController(PidParams(kp=(2.0, 3.0, 4.0), ki=(0.5, 1.0, 2.0), kd=(0.1, 0.2, 0.3)))
    q, dq, qd, dqd = (0.1, 0.2, -0.3), (1.0, 0.0, -1.0), (0.0, 0.25, -0.1), (0.5, 0.5, 0.5)
    h = 0.01
    tau0 = c.sample(h, q, dq, qd, dqd, (0, 0, 0))
    # integral is zero at the first sample
    assert tau0 == pytest.approx((-(2 * 0.1 + 0.1 * 0.5), -(3 * -0.05 + 0.2 * -0.5),
                                  -(4 * -0.2 + 0.3 * -1.5)))  # fmt: skip
    tau1 = c.compute(q, dq, qd, dqd, (0, 0, 0))
    # after one step, integral = h * e
    assert tau1[0] == pytest.approx(tau0[0] - 0.5 * h * 0.1)
    assert tau1[1] == pytest.approx(tau0[1] - 1.0 * h * -0.05)
    assert tau1[2] == pytest.approx(tau0[2] - 2.0 * h * -0.2)


def test_compute_does_not_change_state_and_advance_needs_compute():
    c = PidController()
    a = c.compute((0.1, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    b = c.compute((0.1, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert a == b
    c.advance(0.1)
    with pytest.raises(RuntimeError, match="compute"):
        c.advance(0.1)
