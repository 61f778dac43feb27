"""One NDLC sample against eqs (5)-(22) written out by hand on fixed numbers."""

import math

import numpy as np
import pytest

from controller import NdlcController, NdlcParams

# NdlcParams keywords that select the paper-literal discretization
PAPER_LITERAL = {"tau_c_filter": 0.0, "sgn_width": 0.0}


def literal_params(**kw):
    return NdlcParams(rbf_centres=2, **PAPER_LITERAL, **kw)


def gaussian_nodes(x, lows, highs):
    """xi_j for the 2x2x2 grid by the direct formula; node index a0 + 2 a1 + 4 a2."""
    xi = np.empty(8)
    width = [hi - lo for lo, hi in zip(lows, highs, strict=True)]  # spacing with 2 centres
    for j in range(8):
        idx = (j % 2, (j // 2) % 2, j // 4)
        c = [lows[d] if idx[d] == 0 else highs[d] for d in range(3)]
        xi[j] = math.exp(-sum((x[d] - c[d]) ** 2 / (2 * width[d] ** 2) for d in range(3)))
    return xi


def test_one_update_matches_equations_by_hand():
    p = literal_params(mbar=(1.5, 1.0, 0.5))
    c = NdlcController(p)
    rng = np.random.default_rng(7)
    w0 = rng.normal(size=(3, 8))
    c.weights = w0.copy()
    c.delta_hat = (0.3, -0.2, 0.1)
    c.tau_c_prev = (10.0, -20.0, 5.0)
    q, dq = (0.2, -0.1, 0.4), (0.5, 1.0, -0.3)
    qd, dqd, ddqd = (0.1, 0.0, 0.3), (0.4, 0.9, -0.2), (1.0, -2.0, 0.5)
    h = 1e-4

    tau = c.compute(q, dq, qd, dqd, ddqd)
    c.advance(h)

    ranges = (p.rbf_q_range, p.rbf_dq_range, p.rbf_tau_range)
    for i in range(3):
        e = q[i] - qd[i]
        de = dq[i] - dqd[i]
        e_lo, e_hi = p.q_min[i] - qd[i], p.q_max[i] - qd[i]
        b = e_hi if e >= 0 else e_lo
        sigma = b * e / (b - e)  # (8)
        dsigma = (b * b * de + e * e * dqd[i]) / (b - e) ** 2  # d/dt of (8), db/dt = -dqd
        s = de + p.k0[i] * sigma  # (9)
        xi = gaussian_nodes((q[i], dq[i], [10.0, -20.0, 5.0][i]),
                            [-r for r in ranges], list(ranges))  # fmt: skip
        v_hat = w0[i] @ xi  # (5)
        tau_mod = v_hat + ddqd[i] - p.k0[i] * dsigma  # (12)
        tau_dri = -p.k1[i] * s * (p.p[i] + s * s)  # (14)
        tau_rob = -p.k2[i] * np.sign(s) + [0.3, -0.2, 0.1][i]  # (20)
        assert tau[i] == pytest.approx(p.mbar[i] * (tau_mod + tau_dri + tau_rob), rel=1e-12)
        # (22), explicit Euler over h
        dw = (
            -p.eta1[i] * xi**2 * s * s / (1 + s * s) * w0[i]
            - p.eta2[i] * xi**2 * w0[i]
            - (p.eps[i] * s + p.beta[i] * p.k3[i] * np.sign(s)) * xi
        )
        np.testing.assert_allclose(c.weights[i], w0[i] + h * dw, rtol=1e-12, atol=1e-15)
        # (21), explicit Euler over h
        dh0 = [0.3, -0.2, 0.1][i]
        ddh = -p.alpha[i] * dh0 - p.eps[i] / p.beta[i] * s - p.k3[i] * np.sign(s)
        assert c.delta_hat[i] == pytest.approx(dh0 + h * ddh, rel=1e-12)
        # the continuous torque of Section IV feeds the network at the next sample
        assert c.tau_c_prev[i] == pytest.approx(p.mbar[i] * (tau_mod + tau_dri + dh0), rel=1e-12)


def test_state_round_trip_reproduces_the_future():
    c = NdlcController(literal_params())
    meas = ((0.1, 0.2, 0.3), (0.0, 0.1, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for _ in range(5):
        c.sample(1e-4, *meas)
    saved = c.get_state()
    a = [c.sample(1e-4, *meas) for _ in range(5)]
    c.set_state(saved)
    b = [c.sample(1e-4, *meas) for _ in range(5)]
    assert a == b


def test_error_outside_bounds_stays_finite_and_flags():
    c = NdlcController(literal_params())
    tau = c.compute((2.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert all(math.isfinite(v) for v in tau)
    assert c.diagnostics()["limit_active"] == (1.0, 0.0, 0.0)


def test_paper_network_has_729_nodes():
    assert NdlcController().network.n_nodes == 729
