"""The slow-sampling discretizations (``adaptation_update``, ``torque_lowpass``,
``relay_layer``) against their derivation in ``results/analysis/ndlc_1khz.md``.

Fast tests: one sample of the interpolated update of (21), (22) against a fine integration of
the laws with s linear over the sample (the case where held and interpolated differ most: s
crossing zero); the torque low-pass recursion; the relay layer's width against its formula;
the defaults and presets; the spectral radius of the linearized sample map (plant + law) on the
side of 1 that the analysis says, with the adaptation off at the start of a case and with it
on inside the relay layer. Slow: 90 s of both paper cases at h = 1 and 2 ms through
``runner.study.direct``: ``python3 -m pytest -m slow tests/controller/test_slow_sampling.py``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controller import LndController, NdlcController, NdlcParams, PidController
from controller.params import LndParams, changed_fields
from controller.signals import paper_disturbance, paper_reference
from plant.integrator import RobotPlant

ZERO = (0.0, 0.0, 0.0)


def _fine_integral(p: NdlcParams, xi: np.ndarray, s0: np.ndarray, s1: np.ndarray, h: float,
                   w0: np.ndarray, dh0: np.ndarray, n: int = 20000) -> tuple:  # fmt: skip
    """(21), (22) integrated by the midpoint rule with n substeps, s(t) linear from s0 to s1
    and the true sgn(s(t)) at every substep; xi constant (the test keeps q, dq fixed)."""
    w = w0.copy()
    dh = dh0.copy()
    dt = h / n
    eta1, eta2, eps = np.array(p.eta1), np.array(p.eta2), np.array(p.eps)
    beta, k3, alpha = np.array(p.beta), np.array(p.k3), np.array(p.alpha)
    for k in range(n):
        s = s0 + (s1 - s0) * (k + 0.5) / n
        sg = np.sign(s)
        a = (eta1 * s * s / (1 + s * s) + eta2)[:, None]
        w = w + dt * (-a * xi * xi * w - (eps * s + beta * k3 * sg)[:, None] * xi)  # (22)
        dh = dh + dt * (-alpha * dh - eps / beta * s - k3 * sg)  # (21)
    return w, dh


def test_interpolated_update_integrates_the_laws_across_a_sign_change() -> None:
    # a wide tau_c grid: xi does not move with the network's tau_c input; q, dq are held, and
    # the reference velocity makes s cross zero within the sample: s0 = +1e-3, s1 = -3e-3 rad/s
    p = NdlcParams(rbf_centres=3, rbf_tau_range=1e9, adaptation_update="interpolated")
    c = NdlcController(p)
    rng = np.random.default_rng(3)
    c.weights = 1e-3 * rng.normal(size=c.weights.shape)
    c.delta_hat = (0.05, -0.02, 0.01)
    w0, dh0 = c.weights.copy(), np.array(c.delta_hat)
    h = 1e-3
    q = dq = (0.1, -0.2, 0.3)
    s0 = np.array([1e-3, 1e-3, 1e-3])
    s1 = np.array([-3e-3, 2e-3, -1e-3])
    c.compute(q, dq, q, tuple(float(dq[i] - s0[i]) for i in range(3)), ZERO)
    xi = c._cache[0].copy()
    c.advance(h)
    np.testing.assert_array_equal(c.weights, w0)  # held until s(t_k+1) is known
    c.compute(q, dq, q, tuple(float(dq[i] - s1[i]) for i in range(3)), ZERO)
    c.advance(h)
    w_ref, dh_ref = _fine_integral(p, xi, s0, s1, h, w0, dh0)
    dw_ref = w_ref - w0
    dw = c.weights - w0
    # s and sgn(s) are integrated exactly; the leakages -a xi^2 w and -alpha delta_hat stay
    # explicit (first order): relative error up to h (eta1 + eta2) / 2 = 1 % for w, and
    # alpha k3 h^2 / 2 = 2e-4 for delta_hat (which moves by up to k3 h = 0.2 in the sample)
    assert np.max(np.abs(dw - dw_ref)) < 1.2e-2 * np.max(np.abs(dw_ref))
    np.testing.assert_allclose(np.array(c.delta_hat) - dh0, dh_ref - dh0, rtol=0, atol=3e-4)
    # joint 3 crosses symmetrically (s0 = -s1): no net sgn contribution, as in the integral
    assert abs(c.delta_hat[2] - dh0[2]) < 1e-3 < p.k3[2] * h
    # the held update (sgn(s0) over the whole sample) is far from the integral when s crosses 0
    held = NdlcController(dataclasses.replace(p, adaptation_update="held"))
    held.weights = w0.copy()
    held.delta_hat = tuple(dh0)
    held.compute(q, dq, q, tuple(float(dq[i] - s0[i]) for i in range(3)), ZERO)
    held.advance(h)
    err_held = np.max(np.abs(held.weights - w0 - dw_ref), axis=1)
    assert err_held[0] > 0.5 * np.max(np.abs(dw_ref[0]))


def test_mean_sgn_is_exact_for_linear_s() -> None:
    # (|s1| - |s0|) / (s1 - s0) is the average of sgn(s(t)) over a linear s(t)
    for s0, s1 in ((1.0, 3.0), (-2.0, -0.5), (1.0, -3.0), (-0.2, 0.6)):
        t = (np.arange(200000) + 0.5) / 200000
        exact = float(np.mean(np.sign(s0 + (s1 - s0) * t)))
        assert (abs(s1) - abs(s0)) / (s1 - s0) == pytest.approx(exact, abs=1e-5)


@pytest.mark.parametrize("cls, params", [
    (NdlcController, NdlcParams(rbf_centres=3, torque_lowpass=3.0)),
    (LndController, LndParams(rbf_centres=3, torque_lowpass=3.0)),
])  # fmt: skip
def test_torque_lowpass_is_a_first_order_recursion_from_zero(cls, params) -> None:
    filt = cls(params)
    law = cls(dataclasses.replace(params, torque_lowpass=0.0))
    g = 1.0 - math.exp(-1.0 / 3.0)
    y = np.zeros(3)
    args = [((0.1, 0.2, -0.1), (0.3, -0.2, 0.1), (0.0, 0.1, 0.0), (0.2, 0.0, 0.1), (1.0, 0.0, 0.0)),
            ((0.12, 0.18, -0.09), (0.2, -0.1, 0.2), (0.01, 0.1, 0.0), (0.2, 0.0, 0.1), ZERO)]
    for a in args:
        tau_law = np.array(law.compute(*a))
        tau = np.array(filt.compute(*a))
        y = y + g * (tau_law - y)
        np.testing.assert_allclose(tau, y, rtol=1e-12, atol=1e-12)
        # the adaptive states follow the law's torque: both controllers stay in the same state
        law.advance(1e-3)
        filt.advance(1e-3)
        np.testing.assert_array_equal(law.weights, filt.weights)


def test_defaults_unchanged_and_presets() -> None:
    d = NdlcParams()
    assert (d.adaptation_update, d.torque_lowpass) == ("held", 0.0)
    assert LndParams().torque_lowpass == 0.0
    assert d.relay_layer == 0.0
    slow = NdlcParams.slow_sampling()
    assert dataclasses.replace(
        slow, adaptation_update="held", torque_lowpass=0.0, relay_layer=0.0) == d
    assert (slow.adaptation_update, slow.torque_lowpass, slow.relay_layer) == (
        "interpolated", 3.0, 0.1)
    lit = NdlcParams.paper_literal()
    assert (lit.adaptation_update, lit.torque_lowpass, lit.relay_layer) == ("held", 0.0, 0.0)
    with pytest.raises(ValueError, match="relay_layer"):
        NdlcParams(relay_layer=-0.1)
    with pytest.raises(ValueError, match="set one of them to 0"):
        NdlcParams(relay_layer=0.1, sgn_width=0.01)
    with pytest.raises(ValueError):
        NdlcParams(adaptation_update="rk4")
    with pytest.raises(ValueError):
        NdlcParams(torque_lowpass=-1.0)
    with pytest.raises(ValueError):
        LndParams(torque_lowpass=-1.0)


# ---- relay_layer: the boundary layer that follows h ---------------------------------------------
def _grid_centre_xi2(p: NdlcParams) -> float:
    """|xi|^2 at the centre of the grid, from the Gaussians' formula: per input, centres j
    spacings from 0 with a width of rbf_width_factor spacings, so
    sum_j exp(-j^2 / width_factor^2), and the three inputs multiply."""
    half = (p.rbf_centres - 1) // 2
    per_input = sum(math.exp(-(j / p.rbf_width_factor) ** 2) for j in range(-half, half + 1))
    return per_input**3


def test_relay_layer_is_tanh_of_s_over_the_width_that_follows_the_last_sample() -> None:
    p = NdlcParams(relay_layer=0.1)
    c = NdlcController(p)
    qd = (0.0, 0.0, 0.0)
    s_probe = (0.3, -0.05, 0.01)  # s = dq with e = 0 and a resting reference
    first = c.compute(qd, s_probe, qd, qd, qd)
    # before the first step the paper's sgn: the relay -mbar k2 sgn(s) in full
    bare = NdlcController(NdlcParams())
    assert first == bare.compute(qd, s_probe, qd, qd, qd)
    xi2 = _grid_centre_xi2(p)
    assert xi2 == pytest.approx(5.570, abs=1e-3)
    for h in (1e-3, 2e-3):
        c.advance(h)
        c.compute(qd, s_probe, qd, qd, qd)
        sg = c._cache[2]  # the sgn(s) values the law used
        for i in range(3):
            w = p.relay_layer * h * p.k3[i] * (1.0 + p.beta[i] * xi2)
            assert sg[i] == pytest.approx(math.tanh(s_probe[i] / w), rel=1e-9)
    # the width bounds the relay terms' rate everywhere inside the grid, not only at its centre
    rng = np.random.default_rng(7)
    x = rng.uniform(-1.0, 1.0, (2000, 3)) * [p.rbf_q_range, p.rbf_dq_range, p.rbf_tau_range]
    norms = [float(np.sum(c.network.regressors(np.tile(row, (3, 1)))[0] ** 2)) for row in x]
    assert max(norms) <= xi2 * (1.0 + 1e-9) and min(norms) > 0.5 * xi2


def _rho_in_layer(p: NdlcParams, h: float) -> float:
    """Spectral radius of the sample map linearized inside the layer, adaptation on.

    At rest on a resting reference (s = 0, weights 0) the weights enter the torque only as
    v_hat = xi0 . W (xi0 the regressors there), so the state is x = (q, dq, applied torque,
    v_hat, delta_hat, the pending sample's s): 18 entries.
    """
    xi0 = NdlcController(p).network.regressors(np.zeros((3, 3)))
    n2 = np.sum(xi0 * xi0, axis=1)

    def step(x: np.ndarray) -> np.ndarray:
        c = NdlcController(p)
        c.compute(ZERO, ZERO, ZERO, ZERO, ZERO)
        c.advance(h)  # the layer follows h from here; the state is set below
        c.tau_out = tuple(x[6:9])
        c.weights = (x[9:12] / n2)[:, None] * xi0
        c.delta_hat = tuple(x[12:15])
        c._pending = (xi0.copy(), list(x[15:18]), h)
        plant = RobotPlant()
        plant.set_state(tuple(x[:6]))
        tau = c.compute(plant.q, plant.dq, ZERO, ZERO, ZERO)
        c.advance(h)
        plant.step(h, tau)
        v = np.einsum("ij,ij->i", c.weights, xi0)
        return np.array([*plant.get_state(), *c.tau_out, *v, *c.delta_hat, *c._pending[1]])

    jac = np.empty((18, 18))
    for j in range(18):
        d = np.zeros(18)
        d[j] = 1e-7
        jac[:, j] = (step(d) - step(-d)) / 2e-7
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


def test_sampled_loop_inside_the_layer_stable_where_the_analysis_says() -> None:
    """ndlc_1khz.md §4.5: the layer holds the relay loop from 0.039 s at every h; below it
    the loop inside the layer is unstable (the sample-rate chattering of the sgn remains)."""
    for h in (1e-3, 2e-3):
        assert _rho_in_layer(NdlcParams.slow_sampling(), h) < 1.0
        assert _rho_in_layer(NdlcParams.slow_sampling(relay_layer=0.02), h) > 1.0


# ---- the linearized sample map (results/analysis/ndlc_1khz_loopgain.py, written again) ----
NO_ADAPT = {"eps": ZERO, "k3": ZERO, "eta1": ZERO, "eta2": ZERO, "k2": ZERO}


def _rho(make, h: float, filtered: bool) -> float:
    """Spectral radius of d x(k+1) / d x(k), x = (q, dq[, applied torque]), at the start of
    case 1 (q = dq = 0, the reference moving), adaptation off."""
    ref = paper_reference(1).evaluate(0.0)

    def step(x: np.ndarray) -> np.ndarray:
        c = make()
        if filtered:
            c.tau_out = tuple(x[6:])
        plant = RobotPlant()
        plant.set_state(tuple(x[:6]))
        tau = c.compute(plant.q, plant.dq, *ref)
        c.advance(h)
        plant.step(h, tau)
        return np.array([*plant.get_state(), *(c.tau_out if filtered else ())])

    n = 9 if filtered else 6
    jac = np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = 1e-6
        jac[:, j] = (step(d) - step(-d)) / 2e-6
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


def test_sampled_loop_gain_on_the_side_of_one_the_analysis_says() -> None:
    def ndlc(c: float):
        return lambda: NdlcController(NdlcParams(**NO_ADAPT, torque_lowpass=c))

    def lnd(c: float):
        return lambda: LndController(LndParams(gamma=ZERO, kc2=ZERO, torque_lowpass=c))

    # the law as printed: the start transient is unstable from 0.2 ms (NDLC), LND at 1 ms
    assert _rho(ndlc(0.0), 1e-4, False) < 1.0
    assert _rho(ndlc(0.0), 2e-4, False) > 1.0
    assert _rho(ndlc(0.0), 1e-3, False) > 5.0
    assert _rho(lnd(0.0), 5e-4, False) < 1.0 < _rho(lnd(0.0), 1e-3, False)
    # the low-pass of slow_sampling() holds 1 ms (3 samples), 2 ms needs 5
    assert _rho(ndlc(3.0), 1e-3, True) < 1.0
    assert _rho(ndlc(2.0), 1e-3, True) > 1.0
    assert _rho(ndlc(3.0), 2e-3, True) > 1.0 > _rho(ndlc(5.0), 2e-3, True)
    assert _rho(lnd(2.0), 1e-3, True) < 1.0
    assert _rho(lnd(2.0), 2e-3, True) < 1.0


# ---- slow: the 90 s runs at 1 ms ---------------------------------------------------------------
def _run(controller, case: int, h: float = 1e-3):
    from runner.study.direct import run_direct

    return run_direct(
        controller, RobotPlant(), paper_reference(case), paper_disturbance(case), h=h,
        stop_time=90.0, max_speed=100.0,
    )  # fmt: skip


def test_lnd_preset_and_changed_fields() -> None:
    lnd = LndParams.slow_sampling()
    assert dataclasses.replace(lnd, torque_lowpass=0.0) == LndParams()
    assert changed_fields(lnd) == {"torque_lowpass": 2.0}
    assert changed_fields(NdlcParams(torque_lowpass=3.0, adaptation_update="interpolated")) == {
        "adaptation_update": "interpolated", "torque_lowpass": 3.0}  # in field order
    assert changed_fields(NdlcParams()) == {}
    # against another base, and a vector field as one list (an FMU vector parameter)
    base = NdlcParams(adaptation_update="interpolated")
    assert changed_fields(NdlcParams(k0=(1.0, 2.0, 3.0)), base) == {
        "k0": [1.0, 2.0, 3.0], "adaptation_update": "held"}


def _rms80(res) -> np.ndarray:
    e = np.degrees(res.error()[res.t >= 80.0])
    return np.sqrt(np.mean(e * e, axis=0))


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2])
@pytest.mark.parametrize("name", ["ndlc", "lnd"])
@pytest.mark.parametrize("h", [1e-3, 2e-3])
def test_90_s_bounded_at_1_and_2_ms_and_10x_better_than_pid_at_1_ms(
    case: int, name: str, h: float
) -> None:
    ctl = (NdlcController(NdlcParams.slow_sampling()) if name == "ndlc"
           else LndController(LndParams(torque_lowpass=2.0)))  # fmt: skip
    res = _run(ctl, case, h)
    assert not res.diverged, res.stop_reason
    assert np.max(np.abs(res.q)) < math.pi / 2  # the joint limits of (2)
    assert np.max(np.abs(res.tau[res.t >= 1.0])) < 1e3  # the 0.1 ms runs: < 774 N·m after 1 s
    if h == 1e-3:
        pid = _run(PidController(), case, h)
        assert not pid.diverged
        assert np.all(_rms80(res) * 10.0 < _rms80(pid)), (_rms80(res), _rms80(pid))
