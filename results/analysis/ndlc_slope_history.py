"""History of G = mbar dv_hat/dtau_c and of the sample-rate chattering, paper-literal vs shipped.

Per second of the run: the smallest G per joint, and the fraction of samples at which sgn(s)
changes sign (joint 3), for the paper-literal setting and the shipped defaults at one step.
Usage (from the repository root; ~1 min)::

    python3 results/analysis/ndlc_slope_history.py [--h 1e-4] [--stop 20] [--case 1]
"""

from __future__ import annotations

import argparse

import numpy as np
from ndlc_common import run_loop

from controller.ndlc import NdlcController
from controller.params import NdlcParams


def history(params: NdlcParams, case: int, h: float, stop: float) -> list[str]:
    """Rows ``t | min G j1/j2/j3 | sign-flip fraction j1/j2/j3`` per second."""
    c = NdlcController(params)
    per_s = round(1.0 / h)
    g_min = np.full(3, np.inf)
    flips = np.zeros(3)
    last = np.zeros(3)
    rows: list[str] = []

    def on_sample(k: int, t: float) -> None:
        nonlocal g_min, flips, last
        sg = np.sign(c.diagnostics()["s"])
        flips += sg != last
        last = sg
        if k % 20 == 0:
            g_min = np.minimum(g_min, c.network_tau_slope())
        if k % per_s == 0 and k > 0:
            g = "/".join(f"{v:.2f}" for v in g_min)
            f = "/".join(f"{v / per_s:.2f}" for v in flips)
            rows.append(f"| {t:.0f} | {g} | {f} |")
            g_min = np.full(3, np.inf)
            flips[:] = 0.0

    r = run_loop(c, case, h, stop, window=1.0, on_sample=on_sample)
    if r.diverged:
        rows.append(f"| diverged at {r.t_end:.3f} s | | |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--h", type=float, default=1e-4)
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--case", type=int, default=1)
    a = ap.parse_args()
    for label, params in (("paper-literal", NdlcParams.paper_literal()), ("shipped", NdlcParams())):
        print(f"\n{label}, case {a.case}, h = {a.h * 1e3:g} ms")
        print("| t (s) | min G in the last second j1/j2/j3 | sgn(s) flips per sample |")
        print("|---|---|---|")
        print("\n".join(history(params, a.case, a.h, a.stop)), flush=True)


if __name__ == "__main__":
    main()
