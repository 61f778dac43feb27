"""LND (Appendix C) against its equations by hand, and its observer's convergence."""

import numpy as np
import pytest

from controller import LndController, LndParams


def test_one_update_matches_equations_by_hand():
    p = LndParams(rbf_centres=2, mbar=(2.0, 1.0, 0.5))
    c = LndController(p)
    rng = np.random.default_rng(3)
    w0 = rng.normal(size=(3, 8))
    c.weights = w0.copy()
    c.theta = (0.5, -1.0, 2.0)
    q, dq = (0.2, -0.1, 0.4), (0.5, 1.0, -0.3)
    qd, dqd, ddqd = (0.1, 0.0, 0.3), (0.4, 0.9, -0.2), (1.0, -2.0, 0.5)
    h = 1e-4
    psi = c.network.regressors(
        np.array([[q[i], dq[i], -p.kc0[i] * (dq[i] - dqd[i]) + ddqd[i]] for i in range(3)])
    )
    tau = c.compute(q, dq, qd, dqd, ddqd)
    c.advance(h)
    for i in range(3):
        e = q[i] - qd[i]
        r = -p.kc0[i] * e + dqd[i]  # (C.1)
        z = dq[i] - r
        dr = -p.kc0[i] * (dq[i] - dqd[i]) + ddqd[i]
        phi = (0.5, -1.0, 2.0)[i] + p.kc2[i] * z  # (C.4)
        expected = p.mbar[i] * (-e - p.kc1[i] * z - phi + dr + w0[i] @ psi[i])  # (C.2)
        assert tau[i] == pytest.approx(expected, rel=1e-12)
        np.testing.assert_allclose(
            c.weights[i], w0[i] - h * p.gamma[i] * (psi[i] * z + p.mu[i] * w0[i]), rtol=1e-12
        )  # (C.3)
        theta1 = (0.5, -1.0, 2.0)[i] - h * p.kc2[i] * (tau[i] / p.mbar[i] - dr + phi)
        assert c.theta[i] == pytest.approx(theta1, rel=1e-12)


def test_observer_tracks_a_constant_disturbance():
    # Open loop on the model dz/dt = tau/mbar - dr + phi with constant phi: phi_hat -> phi.
    c = LndController(LndParams(gamma=(0.0, 0.0, 0.0)))
    phi_true = np.array([3.0, -2.0, 1.0])
    h = 1e-4
    q = np.zeros(3)
    dq = np.zeros(3)
    for _ in range(20000):  # 2 s, kc2 = 30/s: 60 time constants
        tau = np.array(c.compute(tuple(q), tuple(dq), (0, 0, 0), (0, 0, 0), (0, 0, 0)))
        c.advance(h)
        ddq = tau + phi_true  # mbar = 1, dr = -kc0 dq
        q += h * dq
        dq += h * ddq
    np.testing.assert_allclose(c.diagnostics()["phi_hat"], phi_true, rtol=1e-3)
