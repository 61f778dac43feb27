"""NDLC: the paper's constrained neural-disturbance learning controller, eqs (5)-(22).

Per joint i, at sample t_k (Mbar = diag(mbar)):

- (6) ``e = q - q_d``; (7) ``e_lo = q_min - q_d < 0 < e_hi = q_max - q_d``.
- (8) ``sigma = T(e; e_lo, e_hi)`` and its analytic rate (see :mod:`controller.constraint`).
- (9) ``s = de + k0 sigma``.
- (5) ``v_hat_c = w_hat_i^T xi_i(q_i, dq_i, tau_c,i)``: one 729-node RBF network per joint
  (9 Gaussians per input). Reading (docs/design.md §4): the network's tau_c input is the continuous
  torque of the *previous* sample, which breaks the algebraic loop tau_c -> xi -> tau_c.
- (12) ``tau_MOD = v_hat_c + ddq_d - k0 dsigma/dt``; (14) ``tau_DRI = -k1 s (p + s^2)``;
  (20) ``tau_ROB = -k2 sgn(s) + delta_hat``; (11) ``tau = Mbar (tau_MOD + tau_DRI + tau_ROB)``.
  Section IV: ``tau_c = Mbar (tau_MOD + tau_DRI + delta_hat)``.
- (22) ``dw_hat_i/dt = -eta1 xi^2 s^2/(1+s^2) w_hat_i - eta2 xi^2 w_hat_i
  - (eps s + beta k3 sgn(s)) xi`` (element-wise ``xi^2``; eta1, eta2 scalar per joint).
- (21) ``ddelta_hat/dt = -alpha delta_hat - (eps/beta) s - k3 sgn(s)``.

Weights and delta_hat start at zero. ``sgn`` is the sign function (sgn(0) = 0). The adaptive
states are stepped over [t_k, t_k + h] with s, xi and sgn(s) held at their t_k values.

Discretization options (:class:`controller.params.NdlcParams`; the paper-literal setting is
``NdlcParams.paper_literal()``: ``tau_c_filter = 0``, ``sgn_width = 0``,
``leakage = "explicit"``):

- ``tau_c_filter`` (network input of (5); **default 5 ms**). The network's tau_c input is
  ``tau_f``, a first-order low-pass of tau_c, ``T dtau_f/dt = tau_c - tau_f``, discretized
  exactly for a held input: ``tau_f <- tau_f + (1 - exp(-h/T)) (tau_c(t_k) - tau_f)``. With
  ``T = 0`` it is the last sample's tau_c (paper-literal). Why: with the last sample's tau_c,
  ``tau_c(k+1) = G tau_c(k) + ...`` with ``G = mbar dv_hat/dtau_c``, a one-step iteration that
  diverges once ``G < -1``. The ``beta k3 sgn(s) xi`` term of (22) (2000 per second with Table 2,
  independent of |s|) folds the sample-rate chattering of sgn(s) into the weights along the
  tau_c input and drives G below -1 within 10-20 s at h = 0.1 ms (see
  ``results/analysis/ndlc_stability.md``). With the filter the iteration has the multiplier
  ``1 - g (1 - G)``, ``g = 1 - exp(-h/T)``, stable for ``G > 1 - 2/g`` (about -99 at
  h = 0.1 ms, T = 5 ms). As T -> 0 the paper's law is recovered; in continuous time the filter
  only delays the network's tau_c input by ~T (the algebraic loop of (5), (11) is well posed
  for every G < 1, so the continuous law has no such limit).
- ``sgn_width`` (the sgn of (20), (21), (22); default 0 = paper's sgn). When positive, sgn(s)
  is replaced by ``tanh(s / sgn_width)``, a boundary layer (s in rad/s). A width >= 0.01 cures
  case 1 at h = 0.1 ms but not case 2; not needed with the filter.
- ``leakage`` (the linear leakage terms of (21), (22); default "explicit" = paper-literal
  explicit Euler). "implicit" takes them by backward Euler,
  ``w <- (w - h c xi) / (1 + h a xi^2)``, ``delta_hat <- (delta_hat + h f) / (1 + h alpha)``.
  Their rates are at most eta1 + eta2 = 20 /s and alpha = 2 /s, so explicit Euler is already
  stable by a factor of 1000 at any h <= 1 ms; the option changed nothing in our runs. Because
  every input is held over the sample, sub-stepping the adaptation inside one sample would only
  integrate these same linear terms more finely, so it is not offered separately.

Slow-sampling options (off by default; ``NdlcParams.slow_sampling()`` turns all three on, which
holds the loop at h = 1 and 2 ms with Table 2's gains; derivation and numbers in
``results/analysis/ndlc_1khz.md``). With Mbar = I the plant's smallest inertia (0.019 kg·m² at
q = 0) multiplies the loop gains by up to 52: the law's fastest closed-loop pole is 3e3 /s, and
1.2e4 /s at the start of a paper case (the cubic term of (14)), beyond a 1 kHz sample rate.

- ``torque_lowpass`` = c (samples; default 0 = off). The applied torque is
  ``tau_k = tau_(k-1) + g (tau_law,k - tau_(k-1))``, ``g = 1 - exp(-1/c)``, from 0: a low-pass of
  time constant c h, which divides the loop gain at the sample rate by (2 - g)/g; the law is
  recovered as h -> 0. The adaptive laws and the network's tau_c input use the law's tau_c.
- ``adaptation_update`` = "held" (default: the explicit Euler step above, s and sgn(s) frozen at
  t_k) or "interpolated": (21), (22) over [t_k, t_k+1] with s linear between the two measured
  samples, i.e. ``mean s = (s0 + s1)/2`` and the exact ``mean sgn(s) = (|s1| - |s0|)/(s1 - s0)``,
  xi averaged likewise, leakages explicit. It needs s(t_k+1), so the update of a sample is
  applied at the next :meth:`compute` (before the torque; the state changes only in
  :meth:`advance`). Symmetric sample-rate chattering of s then adds nothing to the weights,
  instead of ``h beta k3 xi`` per sample.
- ``relay_layer`` = T (s; default 0 = off). sgn(s) of (20)-(22) becomes ``tanh(s / w)`` with
  ``w = T h k3 (1 + beta |xi|^2_max)``: the relay terms of (21), (22) move v_hat + delta_hat by
  ``h k3 (1 + beta |xi|^2)`` per sample whatever |s| is, and through the plant that is an s
  step the sampled relay keeps overshooting (a chattering of 2-6 rad/s at h = 2 ms, whose
  cubic gain in (14) then diverges). Inside the layer the relay is a linear integral action
  whose sampled loop is stable once T exceeds a plant-dependent time (0.039 s for the paper's
  plant at every h from 0.1 to 2 ms). h is the last sample's length, so the paper's sgn holds
  until the first step; since w is proportional to h, the paper's sgn is recovered as h -> 0.

If the measured error leaves the open interval (e_lo, e_hi), (8) is undefined; the error is then
clamped to just inside the violated bound (a fraction ``1e-9`` of it) so that the torque stays
finite, and ``limit_active`` reports it.
"""

from __future__ import annotations

import math

import numpy as np

from controller.base import SampledController, Vec3
from controller.constraint import transform, transform_rate
from controller.params import NdlcParams
from controller.rbf import GridRbf

_INSIDE = 1.0 - 1e-9


class NdlcController(SampledController):
    """The NDLC of eqs (5)-(22) with an explicit state: weights, delta_hat, network tau_c input.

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
        self._bk3 = tuple(b * k for b, k in zip(p.beta, p.k3, strict=True))
        self._implicit = p.leakage == "implicit"
        self._interpolated = p.adaptation_update == "interpolated"
        self._lowpass_gain = -math.expm1(-1.0 / p.torque_lowpass) if p.torque_lowpass > 0 else 0.0
        self._gain_h = 0.0
        self._gain = 0.0
        # relay_layer: per joint, the rate k3 (1 + beta |xi|^2_max) at which the relay terms of
        # (21), (22) move v_hat + delta_hat; |xi|^2 is largest (and nearly constant) inside
        # the grid, so the grid centre's value bounds it
        xi2 = [0.0, 0.0, 0.0]
        for i, row in enumerate(self.network.regressors(np.zeros((3, 3))).tolist()):
            for v in row:  # summed in order, as the native FMU does (no pairwise sum)
                xi2[i] += v * v
        self._relay_rate = tuple(
            k * (1.0 + b * x) for k, b, x in zip(p.k3, p.beta, xi2, strict=True)
        )
        self.reset()

    def reset(self) -> None:
        """Zero weights, observer and the network's tau_c input.

        ``tau_c_prev`` is the network's tau_c input: the last sample's tau_c, low-pass filtered
        when ``tau_c_filter > 0``.
        """
        self.weights = np.zeros((3, self.network.n_nodes))
        self.delta_hat = (0.0, 0.0, 0.0)
        self.tau_c_prev = (0.0, 0.0, 0.0)
        # torque_lowpass: the torque applied over the last sample (the filter's state)
        self.tau_out = (0.0, 0.0, 0.0)
        # adaptation_update = "interpolated": (xi, s, h) of the last sample, whose update of
        # (21), (22) over [t_k, t_k+1] waits for s(t_k+1)
        self._pending: tuple | None = None
        # the boundary layer of sgn(s) per joint (0 = sgn); with relay_layer it follows the
        # length of the last sample, so the paper's sgn holds until the first step is known
        w = self.params.sgn_width
        self._widths = (w, w, w)
        self._cache: tuple | None = None
        self._computed = False
        zero = (0.0, 0.0, 0.0)
        self._diag: dict[str, Vec3] = {
            "s": zero, "v_hat": zero, "delta_hat": zero, "sigma": zero, "tau_c": zero,
            "limit_active": zero,
        }  # fmt: skip

    def _state_attrs(self) -> tuple[str, ...]:
        return ("weights", "delta_hat", "tau_c_prev", "tau_out", "_pending", "_widths", "_diag")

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
        weights, dh = self.weights, self.delta_hat
        if self._pending is not None:
            weights, dh = self._interpolated_update(xi, self._sliding(q, dq, qd, dqd))
        v_hat = np.einsum("ij,ij->i", weights, xi).tolist()
        k0, k1, pp, k2, mbar = p.k0, p.k1, p.p, p.k2, p.mbar
        widths = self._widths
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
            width = widths[i]
            sgn = math.tanh(si / width) if width > 0.0 else float((si > 0.0) - (si < 0.0))
            cont = tau_mod + tau_dri + dh[i]
            tau[i] = mbar[i] * (cont - k2[i] * sgn)  # (11) with (12), (14), (20)
            tau_c[i] = mbar[i] * cont
            s[i] = si
            sg[i] = sgn
            sig[i] = sigma
        if self._lowpass_gain > 0.0:
            g = self._lowpass_gain
            y = self.tau_out
            tau = [y[i] + g * (tau[i] - y[i]) for i in range(3)]
        tau_t = (tau[0], tau[1], tau[2])
        self._cache = (xi, s, sg, tuple(tau_c), weights, dh, tau_t)
        self._diag = {
            "s": tuple(s), "v_hat": tuple(v_hat), "delta_hat": dh, "sigma": tuple(sig),
            "tau_c": tuple(tau_c), "limit_active": tuple(active),
        }  # fmt: skip
        self._computed = True
        return tau_t

    def _sliding(self, q: Vec3, dq: Vec3, qd: Vec3, dqd: Vec3) -> list[float]:
        """s of (9) per joint, with the error clamped as in :meth:`compute`."""
        p = self.params
        s = [0.0, 0.0, 0.0]
        for i in range(3):
            e = q[i] - qd[i]
            e_lo = p.q_min[i] - qd[i]
            e_hi = p.q_max[i] - qd[i]
            if not e_lo * _INSIDE < e < e_hi * _INSIDE:
                e = min(max(e, e_lo * _INSIDE), e_hi * _INSIDE)
            s[i] = dq[i] - dqd[i] + p.k0[i] * transform(e, e_lo, e_hi)
        return s

    def _interpolated_update(self, xi1: np.ndarray, s1: list[float]) -> tuple:
        """(21), (22) integrated over the last sample [t_k, t_k+1] with s linear in between.

        With ``s(t)`` linear from ``s0 = s(t_k)`` to ``s1 = s(t_k+1)``, the sample averages are
        ``mean s = (s0 + s1) / 2`` and ``mean sgn(s) = (|s1| - |s0|) / (s1 - s0)`` (exact; it
        is sgn(s0) when s keeps its sign and the signed fraction of the sample on either side
        of s = 0 when it crosses). xi is averaged the same way (trapezoid). The sgn of
        ``sgn_width > 0`` is taken at the mean s. Returns the weights and delta_hat at t_k+1;
        :meth:`advance` commits them.
        """
        xi0, s0, h = self._pending
        p = self.params
        widths = self._widths
        w = self.weights
        dh0 = self.delta_hat
        xb = 0.5 * (xi0 + xi1)
        a = np.empty((3, 1))
        c = np.empty((3, 1))
        msgn = [0.0, 0.0, 0.0]
        sbar = [0.0, 0.0, 0.0]
        for i in range(3):
            u, v = s0[i], s1[i]
            sb = 0.5 * (u + v)
            width = widths[i]
            if width > 0.0:
                mg = math.tanh(sb / width)
            elif u != v:
                mg = (abs(v) - abs(u)) / (v - u)
            else:
                mg = float((u > 0.0) - (u < 0.0))
            sbar[i] = sb
            msgn[i] = mg
            a[i, 0] = h * (p.eta1[i] * sb * sb / (1.0 + sb * sb) + p.eta2[i])
            c[i, 0] = h * (p.eps[i] * sb + self._bk3[i] * mg)
        if self._implicit:
            w_new = (w - c * xb) / (1.0 + a * xb * xb)
            dh = tuple(
                (dh0[i] - h * (p.eps[i] / p.beta[i] * sbar[i] + p.k3[i] * msgn[i]))
                / (1.0 + h * p.alpha[i])
                for i in range(3)
            )
        else:
            w_new = w - xb * (a * xb * w + c)
            dh = tuple(
                dh0[i]
                + h * (-p.alpha[i] * dh0[i] - p.eps[i] / p.beta[i] * sbar[i] - p.k3[i] * msgn[i])
                for i in range(3)
            )
        return w_new, dh

    def _advance(self, h: float) -> None:
        xi, s, sg, tau_c, weights, dh_now, tau_applied = self._cache
        p = self.params
        self.tau_out = tau_applied
        if p.relay_layer > 0.0:
            f = p.relay_layer * h
            r = self._relay_rate
            self._widths = (f * r[0], f * r[1], f * r[2])
        if self._interpolated:
            # commit the update of the sample that just ended; this sample's waits for s(t_k+1)
            self.weights = weights
            self.delta_hat = dh_now
            self._pending = (xi, s, h)
            self._advance_tau_input(h, tau_c)
            return
        # (22), W' = -(a xi^2) W - c xi with a, c per joint, s and xi held over the step.
        # explicit: W <- W - h (a xi^2 W + c xi), computed as W -= xi (a' xi W + c') with h
        # folded into a', c' to keep the 2187-element passes few.
        # implicit (backward Euler on the leakage): W <- (W - c' xi) / (1 + a' xi^2).
        # a', c' in plain floats: numpy on 3-vectors costs ~1 us per operation.
        eta1, eta2, eps, bk3 = p.eta1, p.eta2, p.eps, self._bk3
        a = np.array(
            [[h * (eta1[i] * s[i] * s[i] / (1.0 + s[i] * s[i]) + eta2[i])] for i in range(3)]
        )
        c = np.array([[h * (eps[i] * s[i] + bk3[i] * sg[i])] for i in range(3)])
        dh = self.delta_hat
        if self._implicit:
            t = xi * xi
            t *= a
            t += 1.0
            self.weights -= c * xi
            self.weights /= t
            # (21), leakage -alpha delta_hat by backward Euler
            self.delta_hat = tuple(
                (dh[i] - h * (p.eps[i] / p.beta[i] * s[i] + p.k3[i] * sg[i]))
                / (1.0 + h * p.alpha[i])
                for i in range(3)
            )
        else:
            t = xi * self.weights
            t *= a
            t += c
            t *= xi
            self.weights -= t
            # (21) by explicit Euler
            self.delta_hat = tuple(
                dh[i] + h * (-p.alpha[i] * dh[i] - p.eps[i] / p.beta[i] * s[i] - p.k3[i] * sg[i])
                for i in range(3)
            )
        self._advance_tau_input(h, tau_c)

    def _advance_tau_input(self, h: float, tau_c: tuple) -> None:
        p = self.params
        # The network's tau_c input: first-order low-pass, exact for a held input (ZOH);
        # with tau_c_filter = 0 it is the last sample's tau_c (the paper-literal reading).
        if p.tau_c_filter > 0.0:
            if h != self._gain_h:
                self._gain_h = h
                self._gain = -math.expm1(-h / p.tau_c_filter)
            g = self._gain
            f = self.tau_c_prev
            self.tau_c_prev = (
                f[0] + g * (tau_c[0] - f[0]),
                f[1] + g * (tau_c[1] - f[1]),
                f[2] + g * (tau_c[2] - f[2]),
            )
        else:
            self.tau_c_prev = tau_c

    def network_tau_slope(self) -> Vec3:
        """Per joint, ``G = mbar dv_hat/dtau_c`` at the inputs of the last :meth:`compute`.

        With the network's tau_c input taken from the previous sample, the map
        tau_c(k) -> tau_c(k+1) has slope G: the one-step iteration diverges once ``G < -1``
        (a diagnostic for analyses; not used by the control law).
        """
        net = self.network
        d = self._x[:, :, None] - net.centres
        g = np.exp(d * d * net._neg_half_inv_w2)
        dg_tau = g[:, 2, :] * d[:, 2, :] * (2.0 * net._neg_half_inv_w2[:, 2, :])
        xi01 = (g[:, 1, :, None] * g[:, 0, None, :]).reshape(3, -1)
        dxi = (dg_tau[:, :, None] * xi01[:, None, :]).reshape(3, -1)
        slope = np.einsum("ij,ij->i", self.weights, dxi) * np.array(self.params.mbar)
        return (float(slope[0]), float(slope[1]), float(slope[2]))

    def diagnostics(self) -> dict[str, Vec3]:
        """Diagnostics: ``s`` (9), ``v_hat`` (5), ``delta_hat`` (21), ``sigma`` (8), ``tau_c``.

        ``limit_active`` is 1 for a joint whose error was clamped inside the bounds of (7).
        """
        return dict(self._diag)
