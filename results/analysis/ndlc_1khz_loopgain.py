"""The sampled loop gain of the NDLC, LND and PID on the 3-DOF plant: why h >= 0.3-0.5 ms fails.

Linearizes the closed loop over one sample, ``x(k+1) = F(x(k))`` with x = (q, dq) of the plant
and the controller's torque low-pass state (``torque_lowpass``), by central finite differences
of the real code (:class:`plant.integrator.RobotPlant` with ZOH torque, the controllers of
:mod:`controller`), with the adaptation switched off (weights, delta_hat, observer at zero:
the state at t = 0). Prints the spectral radius rho of dF/dx (stable iff rho < 1) per step h,
at two points:

- ``s = 0``: at rest on a resting reference (the linear part of the laws);
- ``start``: the start of case 1 (q = dq = 0, reference moving, s(0) = -dq_d(0)), where the
  cubic term of (14) has the incremental gain k1 (p + 3 s^2).

It also prints the continuous-time fastest pole (log(rho)/h at h = 1 us), the
contribution of the sgn-driven adaptation per sample, and, with the adaptation on, the
smallest boundary layer of sgn(s) for which the sampled loop is stable inside the layer
(``relay_layer``, §4.5 of ``ndlc_1khz.md``). Usage (from the repository root, ~20 s)::

    python3 results/analysis/ndlc_1khz_loopgain.py
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from controller import LndController, NdlcController, NdlcParams, PidController
from controller.base import SampledController
from controller.params import LndParams
from controller.signals import paper_reference
from plant.dynamics import mass_matrix
from plant.integrator import RobotPlant
from plant.params import RobotParams

ZERO = (0.0, 0.0, 0.0)
STEPS = (1e-4, 2e-4, 3e-4, 5e-4, 1e-3, 2e-3, 5e-3)
# adaptation off, and the relay -k2 sgn(s) of (20) left out: it has no linearization at s = 0
# (k2 = 0.1 rad/s^2 is small; its sample-rate chattering is the adaptation's problem below)
NO_ADAPT = {"eps": ZERO, "k3": ZERO, "eta1": ZERO, "eta2": ZERO, "k2": ZERO}


def sample_map(make: Callable[[], SampledController], x: np.ndarray, h: float, ref) -> np.ndarray:
    """One sample of the closed loop from the state x = (q, dq[, tau_out]) (9 or 6 entries)."""
    c = make()
    if len(x) == 9:
        c.tau_out = tuple(x[6:9])  # type: ignore[attr-defined]
    p = RobotPlant()
    p.set_state(tuple(x[:6]))
    tau = c.compute(p.q, p.dq, *ref)
    c.advance(h)
    p.step(h, tau)
    out = list(p.get_state())
    if len(x) == 9:
        out += list(c.tau_out)  # type: ignore[attr-defined]
    return np.array(out)


def eigenvalues(make, x0: np.ndarray, h: float, ref, d: float = 1e-6) -> np.ndarray:
    """Eigenvalues of the central-difference Jacobian of :func:`sample_map` at x0."""
    n = len(x0)
    jac = np.empty((n, n))
    for j in range(n):
        xp = x0.copy()
        xm = x0.copy()
        xp[j] += d
        xm[j] -= d
        jac[:, j] = (sample_map(make, xp, h, ref) - sample_map(make, xm, h, ref)) / (2 * d)
    return np.linalg.eigvals(jac)


def spectral_radius(make, x0: np.ndarray, h: float, ref) -> float:
    """rho = max |eigenvalue| of the linearized sample map at x0."""
    return float(np.max(np.abs(eigenvalues(make, x0, h, ref))))


def points() -> dict[str, tuple]:
    """Linearization points: state and reference (qd, dqd, ddqd)."""
    qd, dqd, ddqd = paper_reference(1).evaluate(0.0)
    return {"s = 0": (ZERO, ZERO, ZERO), "start": (qd, dqd, ddqd)}


def controllers() -> dict[str, tuple[Callable[[], SampledController], bool]]:
    """name -> (factory, has a torque low-pass state)."""
    out: dict[str, tuple[Callable[[], SampledController], bool]] = {
        "PID": (PidController, False),
        "LND": (lambda: LndController(LndParams(gamma=ZERO, kc2=ZERO)), False),
        "NDLC": (lambda: NdlcController(NdlcParams(**NO_ADAPT)), False),
    }
    for c in (1.0, 2.0):
        out[f"LND, torque_lowpass = {c:g}"] = (
            lambda c=c: LndController(LndParams(gamma=ZERO, kc2=ZERO, torque_lowpass=c)),
            True,
        )
    for c in (1.0, 2.0, 3.0, 5.0):
        out[f"NDLC, torque_lowpass = {c:g}"] = (
            lambda c=c: NdlcController(NdlcParams(**NO_ADAPT, torque_lowpass=c)),
            True,
        )
    return out


def fmt(r: float) -> str:
    """rho, bold when unstable."""
    return f"**{r:.3g}**" if r >= 1.0 else f"{r:.3g}"


def inertia_table() -> None:
    """Eigenvalues of M(0) and of M(0)^-1 Mbar (Mbar = I): the gain factor of the plant."""
    m = np.array(mass_matrix(ZERO, RobotParams()))
    ev = np.linalg.eigvalsh(m)
    print(f"M(q=0) eigenvalues (kg m^2): {np.round(ev, 4).tolist()}")
    print(f"so M^-1 Mbar multiplies the nominal loop gains by up to {1 / ev.min():.0f}")
    print(f"viscous friction 20 N m s/rad over the smallest inertia: pole {20 / ev.min():.0f} /s")


def main() -> None:
    inertia_table()
    pts = points()
    print("\nSpectral radius of the linearized sample map (adaptation off); bold = unstable\n")
    print("| controller | point | " + " | ".join(f"h = {h * 1e3:g} ms" for h in STEPS) + " |")
    print("|---|---|" + "---|" * len(STEPS))
    for name, (make, filt) in controllers().items():
        for pname, (qd, dqd, ddqd) in pts.items():
            x0 = np.zeros(9 if filt else 6)
            rhos = [spectral_radius(make, x0, h, (qd, dqd, ddqd)) for h in STEPS]
            print(f"| {name} | {pname} | " + " | ".join(fmt(r) for r in rhos) + " |")
    print("\nFastest continuous-time poles (log(eigenvalue)/h at h = 10 us):")
    for name in ("PID", "LND", "NDLC"):
        make, _ = controllers()[name]
        for pname, ref in pts.items():
            lam = np.log(eigenvalues(make, np.zeros(6), 1e-5, ref).astype(complex)) / 1e-5
            fast = lam[np.argmin(lam.real)]
            print(f"- {name}, {pname}: {fast.real:.0f} /s (|pole| h = {abs(fast) * 1e-3:.2f}"
                  f" at 1 ms, {abs(fast) * 2e-3:.2f} at 2 ms)")  # fmt: skip
    # the sgn-driven part of (21), (22): per sample, v_hat + delta_hat move by h (beta k3 |xi|^2
    # + k3) whatever |s| is; through M^-1 this is an acceleration step
    p = NdlcParams()
    c = NdlcController(p)
    xi = c.network.regressors(np.zeros((3, 3)))
    xi2 = float(np.sum(xi[0] ** 2))
    m = np.array(mass_matrix(ZERO, RobotParams()))
    gain = 1.0 / np.linalg.eigvalsh(m).min()
    print(f"\nsgn-driven adaptation, |xi|^2 = {xi2:.2f} at the grid centre:")
    for h in (1e-4, 1e-3, 2e-3):
        dv = h * (p.beta[0] * p.k3[0] * xi2 + p.k3[0])
        print(f"- h = {h * 1e3:g} ms: v_hat + delta_hat step {dv:.3g} rad/s^2 per sample,"
              f" up to {dv * gain:.3g} rad/s^2 of acceleration through M^-1, an s step of"
              f" ~{dv * gain * h:.3g} rad/s per sample")  # fmt: skip


def layer_map(p: NdlcParams, x: np.ndarray, h: float, xi0: np.ndarray) -> np.ndarray:
    """One sample at rest inside the layer, adaptation on: x = (q, dq, applied torque, v_hat,
    delta_hat, pending s), 18 entries.

    At zero weights the weights enter the torque only through v_hat = xi0 . W (xi0: the
    regressors at the point), and (22) moves W along xi0, so (v_hat, delta_hat) carry the whole
    first-order effect of the adaptation; the leakages (<= 20 /s) act on W elementwise and are
    negligible over a sample. The layer's width is that of a run at step h.
    """
    c = NdlcController(p)
    c.compute(ZERO, ZERO, ZERO, ZERO, ZERO)
    c.advance(h)  # the relay layer follows h from the first step on
    c.tau_out = tuple(x[6:9])
    n2 = np.sum(xi0 * xi0, axis=1)
    c.weights = (x[9:12] / n2)[:, None] * xi0
    c.delta_hat = tuple(x[12:15])
    if p.adaptation_update == "interpolated":
        c._pending = (xi0.copy(), list(x[15:18]), h)
    plant = RobotPlant()
    plant.set_state(tuple(x[:6]))
    tau = c.compute(plant.q, plant.dq, ZERO, ZERO, ZERO)
    c.advance(h)
    plant.step(h, tau)
    v = np.einsum("ij,ij->i", c.weights, xi0)
    pending = c._pending[1] if c._pending is not None else ZERO
    return np.array([*plant.get_state(), *c.tau_out, *v, *c.delta_hat, *pending])


def rho_in_layer(p: NdlcParams, h: float, d: float = 1e-7) -> float:
    """Spectral radius of :func:`layer_map` linearized at rest (s = 0, weights 0)."""
    xi0 = NdlcController(p).network.regressors(np.zeros((3, 3)))
    jac = np.empty((18, 18))
    for j in range(18):
        e = np.zeros(18)
        e[j] = d
        jac[:, j] = (layer_map(p, e, h, xi0) - layer_map(p, -e, h, xi0)) / (2 * d)
    return float(np.max(np.abs(np.linalg.eigvals(jac))))


def layer_threshold(h: float, **changes: object) -> float:
    """Smallest relay_layer T (s) with rho_in_layer < 1 at step h (bisection, 1 %)."""
    lo, hi = 1e-4, 10.0
    while hi / lo > 1.01:
        mid = (lo * hi) ** 0.5
        if rho_in_layer(NdlcParams.slow_sampling(relay_layer=mid, **changes), h) < 1.0:
            hi = mid
        else:
            lo = mid
    return hi


def layer_table() -> None:
    """The relay layer that holds the loop at rest, over h: constant in T = w / (h rate)."""
    p = NdlcParams()
    rate = NdlcController(p)._relay_rate[0]
    print(f"\nRelay layer (adaptation on, at rest; relay rate k3 (1 + beta |xi|^2_max) ="
          f" {rate:.0f} rad/s^3): smallest T = relay_layer with rho < 1 inside the layer,"
          " i.e. width w = T h rate\n")  # fmt: skip
    variants = {
        "slow_sampling() (interpolated, torque_lowpass = 3)": {},
        "held update, torque_lowpass = 3": {"adaptation_update": "held"},
        "interpolated, no torque low-pass": {"torque_lowpass": 0.0},
    }
    steps = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3)
    print("| variant | " + " | ".join(f"h = {h * 1e3:g} ms" for h in steps) + " |")
    print("|---|" + "---|" * len(steps))
    for name, changes in variants.items():
        cells = []
        for h in steps:
            t = layer_threshold(h, **changes)
            cells.append(f"T {t:.3g} s (w {t * h * rate:.3g} rad/s)" if t < 9.9 else "none")
        print(f"| {name} | " + " | ".join(cells) + " |")
    print("\nrho inside the layer, slow_sampling() with relay_layer = T:\n")
    print("| T (s) | " + " | ".join(f"h = {h * 1e3:g} ms" for h in steps) + " |")
    print("|---|" + "---|" * len(steps))
    for t in (0.02, 0.04, 0.1):
        rhos = [rho_in_layer(NdlcParams.slow_sampling(relay_layer=t), h) for h in steps]
        print(f"| {t:g} | " + " | ".join(fmt(r) for r in rhos) + " |")


if __name__ == "__main__":
    main()
    layer_table()
