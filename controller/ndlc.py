"""NDLC: the paper's constrained neural-disturbance learning controller, eqs (5)-(22).

Per joint i, at sample t_k (Mbar = diag(mbar)):

- (6) ``e = q - q_d``; (7) ``e_lo = q_min - q_d < 0 < e_hi = q_max - q_d``.
- (8) ``sigma = T(e; e_lo, e_hi)`` and its analytic rate (see :mod:`controller.constraint`).
- (9) ``s = de + k0 sigma``.
- (5) ``v_hat_c = w_hat_i^T xi_i(q_i, dq_i, tau_c,i)``: one 729-node RBF network per joint
  (9 Gaussians per input). Reading (DESIGN §5): the network's tau_c input is the continuous
  torque of the *previous* sample, which breaks the algebraic loop tau_c -> xi -> tau_c.
- (12) ``tau_MOD = v_hat_c + ddq_d - k0 dsigma/dt``; (14) ``tau_DRI = -k1 s (p + s^2)``;
  (20) ``tau_ROB = -k2 sgn(s) + delta_hat``; (11) ``tau = Mbar (tau_MOD + tau_DRI + tau_ROB)``.
  Section IV: ``tau_c = Mbar (tau_MOD + tau_DRI + delta_hat)``.
- (22) ``dw_hat_i/dt = -eta1 xi^2 s^2/(1+s^2) w_hat_i - eta2 xi^2 w_hat_i
  - (eps s + beta k3 sgn(s)) xi`` (element-wise ``xi^2``; eta1, eta2 scalar per joint).
- (21) ``ddelta_hat/dt = -alpha delta_hat - (eps/beta) s - k3 sgn(s)``.

Weights and delta_hat start at zero. ``sgn`` is numpy's sign (sgn(0) = 0). Here the adaptive
states are stepped by explicit Euler over [t_k, t_k + h] with the derivatives at t_k.

If the measured error leaves the open interval (e_lo, e_hi), (8) is undefined; the error is then
clamped to just inside the violated bound (a fraction ``1e-9`` of it) so that the torque stays
finite, and ``limit_active`` reports it.
"""

from __future__ import annotations

import numpy as np

from controller.base import SampledController, Vec3
from controller.constraint import transform, transform_rate
from controller.params import NdlcParams
from controller.rbf import GridRbf

_INSIDE = 1.0 - 1e-9


class NdlcController(SampledController):
    """The NDLC of eqs (5)-(22) with an explicit state: weights, delta_hat, previous tau_c.

    Parameters
    ----------
    params
        Gains, limits and network layout (Table 2 by default).
    """

    def __init__(self, params: NdlcParams | None = None) -> None:
        self.params = p = params if params is not None else NdlcParams()
        ranges = np.array([p.rbf_q_range, p.rbf_dq_range, p.rbf_tau_range])
        self.network = GridRbf(-ranges, ranges, p.rbf_centres, 3, p.rbf_width_factor)
        self._x = np.empty((3, 3))
        self._eta1 = np.array(p.eta1)
        self._eta2 = np.array(p.eta2)
        self._eps = np.array(p.eps)
        self._bk3 = np.array(p.beta) * np.array(p.k3)
        self.reset()

    def reset(self) -> None:
        """Zero weights, observer and previous continuous torque."""
        self.weights = np.zeros((3, self.network.n_nodes))
        self.delta_hat = (0.0, 0.0, 0.0)
        self.tau_c_prev = (0.0, 0.0, 0.0)
        self._cache: tuple | None = None
        self._computed = False
        zero = (0.0, 0.0, 0.0)
        self._diag: dict[str, Vec3] = {
            "s": zero, "v_hat": zero, "delta_hat": zero, "sigma": zero, "tau_c": zero,
            "limit_active": zero,
        }  # fmt: skip

    def _state_attrs(self) -> tuple[str, ...]:
        return ("weights", "delta_hat", "tau_c_prev", "_diag")

    def compute(self, q: Vec3, dq: Vec3, qd: Vec3, dqd: Vec3, ddqd: Vec3) -> Vec3:
        """Torque of (11) at t_k (N·m) from the measurements and the current state."""
        p = self.params
        x = self._x
        tcp = self.tau_c_prev
        for i in range(3):
            x[i, 0] = q[i]
            x[i, 1] = dq[i]
            x[i, 2] = tcp[i]
        xi = self.network.regressors(x)
        v_hat = np.einsum("ij,ij->i", self.weights, xi).tolist()
        k0, k1, pp, k2, mbar, dh = p.k0, p.k1, p.p, p.k2, p.mbar, self.delta_hat
        s = [0.0, 0.0, 0.0]
        sg = [0.0, 0.0, 0.0]
        sig = [0.0, 0.0, 0.0]
        tau = [0.0, 0.0, 0.0]
        tau_c = [0.0, 0.0, 0.0]
        active = [0.0, 0.0, 0.0]
        for i in range(3):
            e = q[i] - qd[i]
            de = dq[i] - dqd[i]
            e_lo = p.q_min[i] - qd[i]
            e_hi = p.q_max[i] - qd[i]
            if not e_lo * _INSIDE < e < e_hi * _INSIDE:
                e = min(max(e, e_lo * _INSIDE), e_hi * _INSIDE)
                active[i] = 1.0
            sigma = transform(e, e_lo, e_hi)  # (8)
            si = de + k0[i] * sigma  # (9)
            tau_mod = v_hat[i] + ddqd[i] - k0[i] * transform_rate(e, de, e_lo, e_hi, dqd[i])
            tau_dri = -k1[i] * si * (pp[i] + si * si)  # (14)
            sgn = (si > 0.0) - (si < 0.0)
            cont = tau_mod + tau_dri + dh[i]
            tau[i] = mbar[i] * (cont - k2[i] * sgn)  # (11) with (12), (14), (20)
            tau_c[i] = mbar[i] * cont
            s[i] = si
            sg[i] = float(sgn)
            sig[i] = sigma
        tau_t = (tau[0], tau[1], tau[2])
        self._cache = (xi, s, sg, tuple(tau_c))
        self._diag = {
            "s": tuple(s), "v_hat": tuple(v_hat), "delta_hat": dh, "sigma": tuple(sig),
            "tau_c": tuple(tau_c), "limit_active": tuple(active),
        }  # fmt: skip
        self._computed = True
        return tau_t

    def _advance(self, h: float) -> None:
        xi, s, sg, tau_c = self._cache
        p = self.params
        sv = np.array(s)
        sgv = np.array(sg)
        # (22) by explicit Euler, W <- W - h (a xi^2 W + c xi), a and c per joint; written as
        # W -= xi (a' xi W + c') with h folded into a', c' to keep the 2187-element passes few.
        a = (h * (self._eta1 * sv * sv / (1.0 + sv * sv) + self._eta2))[:, None]
        c = (h * (self._eps * sv + self._bk3 * sgv))[:, None]
        t = xi * self.weights
        t *= a
        t += c
        t *= xi
        self.weights -= t
        # (21) by explicit Euler
        dh = self.delta_hat
        self.delta_hat = tuple(
            dh[i] + h * (-p.alpha[i] * dh[i] - p.eps[i] / p.beta[i] * s[i] - p.k3[i] * sg[i])
            for i in range(3)
        )
        self.tau_c_prev = tau_c

    def diagnostics(self) -> dict[str, Vec3]:
        """Diagnostics: ``s`` (9), ``v_hat`` (5), ``delta_hat`` (21), ``sigma`` (8), ``tau_c``.

        ``limit_active`` is 1 for a joint whose error was clamped inside the bounds of (7).
        """
        return dict(self._diag)
