"""The RK4 integrator against scipy's adaptive solver, and its substep rule."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant import RobotParams, RobotPlant, acceleration, substep_count


def torque(t):
    return (5 * math.sin(3 * t), 20 + 10 * math.cos(2 * t), 3 * math.sin(5 * t + 0.4))


def test_matches_solve_ivp_over_one_second():
    params = RobotParams()
    h = 1e-3
    plant = RobotPlant(params, q0=(0.1, -0.2, 0.3), max_step=5e-5)
    times = np.arange(0, 1.0 + h / 2, h)
    for t in times[:-1]:
        plant.step(h, torque(t))

    # The same zero-order-held torque, integrated piecewise with a tight adaptive solver.
    x = np.array([0.1, -0.2, 0.3, 0, 0, 0], dtype=float)
    for t in times[:-1]:
        tau = torque(t)

        def rhs(_s, y, tau=tau):
            return [*y[3:], *acceleration(tuple(y[:3]), tuple(y[3:]), tau, (0, 0, 0), params)]

        x = solve_ivp(rhs, (0, h), x, method="DOP853", rtol=1e-10, atol=1e-12).y[:, -1]
    assert np.max(np.abs(np.array(plant.q) - x[:3])) < 1e-6
    assert np.max(np.abs(np.array(plant.dq) - x[3:])) < 1e-5
    assert np.max(np.abs(x[:3])) > 0.1  # the motion is not trivial


def test_substep_count():
    assert substep_count(1e-3, 1e-4) == 10
    assert substep_count(5e-5, 5e-5) == 1
    assert substep_count(1e-4, 3e-5) == 4
    with pytest.raises(ValueError, match="positive"):
        substep_count(0.0, 1e-4)


def test_state_round_trip_and_limits():
    plant = RobotPlant(q0=(0.0, 2.0, 0.0))
    assert plant.joint_limit_violation() == (False, True, False)
    s = plant.get_state()
    plant.step(1e-3, (1.0, 2.0, 3.0))
    after = plant.get_state()
    plant.set_state(s)
    plant.step(1e-3, (1.0, 2.0, 3.0))
    assert plant.get_state() == after


def test_disturbance_enters_like_negative_torque():
    a = RobotPlant()
    b = RobotPlant()
    a.step(1e-3, (1.0, 2.0, 3.0), (0.5, 0.0, -1.0))
    b.step(1e-3, (0.5, 2.0, 4.0))
    np.testing.assert_allclose(a.get_state(), b.get_state(), rtol=0, atol=1e-15)


def test_lumped_term_is_eq3_at_the_current_state():
    params = RobotParams(coriolis_model="consistent", gravity_model="physical")
    plant = RobotPlant(params, q0=(0.4, -0.7, 1.1), dq0=(0.5, -1.0, 2.0))
    for k in range(5):
        plant.step(1e-3, torque(k * 1e-3))
        tau, tau_d, mbar = torque(k * 1e-3), (0.3, -0.2, 0.1), (0.8, 1.2, 1.5)
        v = plant.lumped_term(tau, tau_d, mbar)
        # (3): q'' + v = Mbar^-1 tau at the state the plant holds
        ddq = acceleration(plant.q, plant.dq, tau, tau_d, params)
        np.testing.assert_allclose(np.add(ddq, v), np.divide(tau, mbar), rtol=1e-12, atol=1e-12)
