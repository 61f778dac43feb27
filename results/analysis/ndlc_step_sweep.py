"""Largest stable communication step per controller over 90 s in both paper cases.

For each controller and case, steps are tried from the largest down; the first step at which
the run completes (``|dq| < 100 rad/s``, finite) and tracks (max |e| over the last 10 s below
``--tol`` deg, default 20) is the largest stable step of that descending grid. Prints a
markdown table with the Table 3 metrics (MA and RMS of e in deg over 80-90 s) of every run.

Usage (from the repository root; about 10-15 minutes on one core)::

    python3 results/analysis/ndlc_step_sweep.py [--stop 90] [--controllers pid lnd ...]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from ndlc_common import HEADER, fmt_row, run_loop

from controller.base import SampledController
from controller.lnd import LndController
from controller.ndlc import NdlcController
from controller.params import NdlcParams
from controller.pid import PidController

CONTROLLERS: dict[str, tuple[str, Callable[[], SampledController]]] = {
    "pid": ("PID", PidController),
    "lnd": ("LND", LndController),
    "ndlc_paper": ("NDLC paper-literal", lambda: NdlcController(NdlcParams.paper_literal())),
    "ndlc": ("NDLC shipped defaults", lambda: NdlcController(NdlcParams())),
}
STEPS = (1e-3, 5e-4, 4e-4, 3e-4, 2e-4, 1e-4, 5e-5)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=90.0, help="horizon (s)")
    ap.add_argument("--tol", type=float, default=20.0, help="max |e| (deg) of bounded tracking")
    ap.add_argument("--cases", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=float, nargs="+", default=list(STEPS))
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    a = ap.parse_args()
    print(HEADER, flush=True)
    largest: list[str] = []
    for name in a.controllers:
        label, make = CONTROLLERS[name]
        for case in a.cases:
            found = "none of the grid"
            for h in sorted(a.steps, reverse=True):
                r = run_loop(make(), case, h, a.stop, window=10.0)
                print(fmt_row(label, case, h, r), flush=True)
                if not r.diverged and max(r.ma) < a.tol:
                    found = f"{h * 1e3:g} ms"
                    break
            largest.append(f"| {label} | {case} | {found} |")
    print("\n| controller | case | largest stable step |\n|---|---|---|")
    print("\n".join(largest))


if __name__ == "__main__":
    main()
