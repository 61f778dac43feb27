"""Properties of the Appendix D dynamics that must hold whatever the code prints."""

import math

import numpy as np
import pytest

from plant import (
    RobotParams,
    acceleration,
    coriolis_matrix,
    coriolis_vector,
    friction_vector,
    gravity_vector,
    lumped_term,
    mass_matrix,
)
from plant.dynamics import make_lumped_term, make_state_derivative

RNG = np.random.default_rng(20210329)
CONSISTENT = RobotParams(coriolis_model="consistent")


def random_states(n=50):
    for _ in range(n):
        q = tuple(RNG.uniform(-math.pi, math.pi, 3))
        dq = tuple(RNG.uniform(-5, 5, 3))
        yield q, dq


def test_mass_matrix_symmetric_positive_definite():
    for q, _ in random_states(200):
        m = np.array(mass_matrix(q, RobotParams()))
        np.testing.assert_array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0


def test_mass_matrix_is_point_mass_inertia():
    # Kinetic energy of point masses at the link ends, from their Cartesian velocities.
    p = RobotParams()
    l1, l2, l3 = p.lengths

    def positions(q):
        r2, z2 = l1, 0.0
        r3, z3 = l1 + l2 * math.cos(q[1]), l2 * math.sin(q[1])
        r4 = r3 + l3 * math.cos(q[1] + q[2])
        z4 = z3 + l3 * math.sin(q[1] + q[2])
        return [
            (r * math.cos(q[0]), r * math.sin(q[0]), z) for r, z in ((r2, z2), (r3, z3), (r4, z4))
        ]

    for q, dq in random_states(20):
        eps = 1e-6
        qp = tuple(a + eps * b for a, b in zip(q, dq, strict=True))
        qm = tuple(a - eps * b for a, b in zip(q, dq, strict=True))
        ke = 0.0
        for m, pp, pm in zip(p.masses, positions(qp), positions(qm), strict=True):
            v = (np.array(pp) - np.array(pm)) / (2 * eps)
            ke += 0.5 * m * v @ v
        m_q = np.array(mass_matrix(q, p))
        assert 0.5 * np.array(dq) @ m_q @ np.array(dq) == pytest.approx(ke, rel=1e-7)


def test_consistent_coriolis_skew_symmetry():
    for q, dq in random_states():
        eps = 1e-6
        qp = tuple(a + eps * b for a, b in zip(q, dq, strict=True))
        qm = tuple(a - eps * b for a, b in zip(q, dq, strict=True))
        mdot = (np.array(mass_matrix(qp, CONSISTENT)) - np.array(mass_matrix(qm, CONSISTENT))) / (
            2 * eps
        )
        n = mdot - 2 * np.array(coriolis_matrix(q, dq, CONSISTENT))
        np.testing.assert_allclose(n, -n.T, atol=1e-7)
        np.testing.assert_allclose(
            np.array(coriolis_matrix(q, dq, CONSISTENT)) @ np.array(dq),
            coriolis_vector(q, dq, CONSISTENT),
            atol=1e-12,
        )


def test_printed_coriolis_differs_only_in_v3():
    printed = RobotParams()
    for q, dq in random_states():
        a = coriolis_vector(q, dq, printed)
        b = coriolis_vector(q, dq, CONSISTENT)
        assert a[0] == b[0] and a[1] == b[1]
        m4, l2, l3 = printed.masses[2], printed.lengths[1], printed.lengths[2]
        extra = 2 * m4 * l2 * l3 * math.sin(q[2]) * dq[1] * dq[2]
        assert a[2] - b[2] == pytest.approx(extra, abs=1e-12)


def test_energy_balance_with_consistent_coriolis():
    # d/dt(1/2 dq^T M dq) = dq^T (tau - g - f - tau_d)
    for q, dq in random_states():
        tau = tuple(RNG.uniform(-50, 50, 3))
        tau_d = tuple(RNG.uniform(-10, 10, 3))
        ddq = np.array(acceleration(q, dq, tau, tau_d, CONSISTENT))
        eps = 1e-6

        def ke(s, q=q, dq=dq, ddq=ddq):
            qs = np.array(q) + s * np.array(dq) + 0.5 * s * s * ddq
            dqs = np.array(dq) + s * ddq
            return 0.5 * dqs @ np.array(mass_matrix(tuple(qs), CONSISTENT)) @ dqs

        power = (ke(eps) - ke(-eps)) / (2 * eps)
        rhs = np.array(dq) @ (
            np.array(tau)
            - np.array(gravity_vector(q, CONSISTENT))
            - np.array(friction_vector(dq, CONSISTENT))
            - np.array(tau_d)
        )
        assert power == pytest.approx(rhs, rel=1e-6, abs=1e-6)


def test_gravity_variants():
    q = (0.3, 0.0, 0.0)
    p = RobotParams()
    l2, l3 = p.lengths[1], p.lengths[2]
    assert gravity_vector(q, p) == pytest.approx((0.0, -9.81 * (2 * l2 + l3), -9.81 * l3))
    phys = RobotParams(gravity_model="physical")
    m3, m4 = phys.masses[1], phys.masses[2]
    assert gravity_vector(q, phys) == pytest.approx(
        (0.0, -9.81 * ((m3 + m4) * l2 + m4 * l3), -9.81 * m4 * l3)
    )


def test_fast_derivative_matches_reference_functions():
    for params in (RobotParams(), CONSISTENT, RobotParams(gravity_model="physical")):
        f = make_state_derivative(params)
        for q, dq in random_states(20):
            tau = tuple(RNG.uniform(-50, 50, 3))
            d = f(*q, *dq, *tau)
            np.testing.assert_allclose(d[3:], acceleration(q, dq, tau, (0, 0, 0), params), 1e-12)
            assert d[:3] == dq


def test_lumped_term_equals_eq3_expression():
    mbar = (1.0, 1.0, 1.0)
    p = RobotParams()
    for q, dq in random_states(20):
        tau = np.array(RNG.uniform(-50, 50, 3))
        tau_d = np.array(RNG.uniform(-10, 10, 3))
        minv = np.linalg.inv(np.array(mass_matrix(q, p)))
        expected = (
            minv
            @ (
                np.array(coriolis_vector(q, dq, p))
                + np.array(gravity_vector(q, p))
                + np.array(friction_vector(dq, p))
                + tau_d
            )
            - (minv - np.diag(1 / np.array(mbar))) @ tau
        )
        got = lumped_term(q, dq, tuple(tau), tuple(tau_d), mbar, p)
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("coriolis", ["printed", "consistent"])
@pytest.mark.parametrize("gravity", ["printed", "physical"])
def test_fast_lumped_term_is_the_reference_to_the_bit(coriolis, gravity):
    # the plant FMU's output v comes from the fast form: logs must not depend on which one ran
    p = RobotParams(
        coriolis_model=coriolis, gravity_model=gravity,
        masses=tuple(RNG.uniform(0.5, 3.0, 3)), friction=tuple(RNG.uniform(0.0, 2.0, 3)),
    )  # fmt: skip
    fast = make_lumped_term(p)
    for q, dq in random_states(500):
        tau = tuple(RNG.uniform(-50, 50, 3))
        tau_d = tuple(RNG.uniform(-10, 10, 3))
        mbar = tuple(RNG.uniform(0.2, 3.0, 3))
        assert fast(q, dq, tau, tau_d, mbar) == lumped_term(q, dq, tau, tau_d, mbar, p)


def test_invalid_model_reading_is_refused():
    with pytest.raises(ValueError, match="gravity_model"):
        RobotParams(gravity_model="nope")
