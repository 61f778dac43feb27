"""Isolate what drives the NDLC's divergence in discrete time: one suspect changed at a time.

Every variant starts from the paper-literal discretization (network tau_c input = last sample's
tau_c, sgn, explicit Euler; ``NdlcParams.paper_literal()``) with Table 2's gains, at the same
communication step, and changes one thing. Prints a markdown table; ``G`` is the slope
``mbar dv_hat/dtau_c`` of the learned network along its own tau_c input (the one-step
iteration tau_c(k) -> tau_c(k+1) diverges once G < -1).

Usage (from the repository root)::

    python3 results/analysis/ndlc_diagnose.py [--h 1e-4] [--stop 30] [--cases 1 2]
        [--variants paper no_sgn_22 ...]
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable

from ndlc_common import HEADER, fmt_row, run_loop

from controller.base import SampledController
from controller.lnd import LndController
from controller.ndlc import NdlcController
from controller.params import LndParams, NdlcParams
from plant.dynamics import mass_matrix
from plant.params import RobotParams


class _ZeroTauInput(NdlcController):
    """Suspect 'tau_c as network input': the network's tau_c input held at 0."""

    def _advance(self, h: float) -> None:
        super()._advance(h)
        self.tau_c_prev = (0.0, 0.0, 0.0)


def _paper(**changes: object) -> NdlcParams:
    return dataclasses.replace(NdlcParams.paper_literal(), **changes)


def _no_sgn_22() -> NdlcController:
    c = NdlcController(_paper())
    c._bk3 = (0.0, 0.0, 0.0)  # drop beta k3 sgn(s) xi from (22) only; (20), (21) unchanged
    return c


def _m_diag() -> tuple[float, float, float]:
    m = mass_matrix((0.0, 0.0, 0.0), RobotParams())
    return (m[0][0], m[1][1], m[2][2])


def _mbar_true() -> NdlcController:
    return NdlcController(_paper(mbar=_m_diag()))


VARIANTS: dict[str, tuple[str, Callable[[], SampledController]]] = {
    "paper": ("paper-literal", lambda: NdlcController(_paper())),
    "no_sgn_22": ("(22) without beta k3 sgn(s) xi", _no_sgn_22),
    "tau_zero": ("network tau_c input = 0", lambda: _ZeroTauInput(_paper())),
    "mbar_true": ("Mbar = diag M(q=0)", _mbar_true),
    "implicit": ("implicit leakage (21), (22)", lambda: NdlcController(_paper(leakage="implicit"))),
    "tanh_0.001": ("sgn -> tanh(s/0.001)", lambda: NdlcController(_paper(sgn_width=0.001))),
    "tanh_0.01": ("sgn -> tanh(s/0.01)", lambda: NdlcController(_paper(sgn_width=0.01))),
    "lp_1ms": ("tau_c low-pass 1 ms", lambda: NdlcController(_paper(tau_c_filter=0.001))),
    "lp_5ms": ("tau_c low-pass 5 ms", lambda: NdlcController(_paper(tau_c_filter=0.005))),
    "tau_range_300": (
        "tau_c centres +-300 N.m",
        lambda: NdlcController(_paper(rbf_tau_range=300.0)),
    ),
    "tau_range_75": ("tau_c centres +-75 N.m", lambda: NdlcController(_paper(rbf_tau_range=75.0))),
    "shipped": ("shipped defaults", lambda: NdlcController(NdlcParams())),
    # the static-gain limit above ~0.3 ms: the same controllers with Mbar = diag M(q=0)
    "shipped_mbar_true": (
        "shipped defaults, Mbar = diag M(q=0)",
        lambda: NdlcController(NdlcParams(mbar=_m_diag())),
    ),
    "lnd": ("LND (Table 2)", lambda: LndController()),
    "lnd_mbar_true": ("LND, Mbar = diag M(q=0)", lambda: LndController(LndParams(mbar=_m_diag()))),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--h", type=float, default=1e-4, help="communication step (s)")
    ap.add_argument("--stop", type=float, default=30.0, help="horizon (s)")
    ap.add_argument("--window", type=float, default=5.0, help="error window at the end (s)")
    ap.add_argument("--cases", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    a = ap.parse_args()
    print(HEADER, flush=True)
    for name in a.variants:
        label, make = VARIANTS[name]
        for case in a.cases:
            r = run_loop(make(), case, a.h, a.stop, window=a.window)
            print(fmt_row(label, case, a.h, r), flush=True)


if __name__ == "__main__":
    main()
