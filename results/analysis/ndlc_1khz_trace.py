"""Per second of a slow-sampling NDLC run: min G, sgn(s) flips per sample, max |s|, max |e|.

G = mbar dv_hat/dtau_c is sampled every 10th sample. Same closed loop as ``runner.study.direct``
(ZOH, plant RK4 with 50 us substeps). Usage (from the repository root)::

    python3 results/analysis/ndlc_1khz_trace.py --h 2e-3 --case 2 --stop 20 [--lowpass 3]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from controller import NdlcController, NdlcParams
from controller.signals import paper_disturbance, paper_reference
from plant.integrator import RobotPlant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--h", type=float, default=1e-3)
    ap.add_argument("--case", type=int, default=2)
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--lowpass", type=float, default=3.0, help="torque_lowpass (samples)")
    ap.add_argument("--tau-c-filter", type=float, default=0.005)
    ap.add_argument("--relay-layer", type=float, default=0.1, help="relay_layer (s); 0 = off")
    a = ap.parse_args()
    ctl = NdlcController(
        NdlcParams.slow_sampling(
            torque_lowpass=a.lowpass, tau_c_filter=a.tau_c_filter, relay_layer=a.relay_layer
        )
    )
    plant = RobotPlant()
    ref, dist = paper_reference(a.case), paper_disturbance(a.case)
    per_second = round(1.0 / a.h)
    g_min = np.full(3, np.inf)
    flips = np.zeros(3)
    s_max = np.zeros(3)
    e_max = np.zeros(3)
    s_prev = None
    print("| t (s) | min G j1/j2/j3 | sgn flips per sample | max abs s (rad/s) | max abs e (deg) |")
    print("|---|---|---|---|---|")
    for k in range(round(a.stop / a.h) + 1):
        t = k * a.h
        qd, dqd, ddqd = ref.evaluate(t)
        tau = ctl.compute(plant.q, plant.dq, qd, dqd, ddqd)
        if not all(math.isfinite(v) for v in tau) or max(map(abs, plant.dq)) > 100.0:
            print(f"diverged at t = {t:.4f} s")
            return
        s = np.array(ctl.diagnostics()["s"])
        s_max = np.maximum(s_max, np.abs(s))
        if s_prev is not None:
            flips += np.sign(s) != np.sign(s_prev)
        s_prev = s
        e_max = np.maximum(e_max, np.degrees(np.abs(np.array(plant.q) - np.array(qd))))
        if k % 10 == 0:
            g_min = np.minimum(g_min, ctl.network_tau_slope())
        if k and k % per_second == 0:
            def tri(v, f):
                return "/".join(f"{x:{f}}" for x in v)

            print(f"| {t:.0f} | {tri(g_min, '.2f')} | {tri(flips / per_second, '.2f')} |"
                  f" {tri(s_max, '.3g')} | {tri(e_max, '.3g')} |", flush=True)  # fmt: skip
            g_min[:] = np.inf
            flips[:] = 0
            s_max[:] = 0
            e_max[:] = 0
        ctl.advance(a.h)
        plant.step(a.h, tau, dist.evaluate(t)[0])


if __name__ == "__main__":
    main()
