"""PID, LND and NDLC (shipped and with the slow-sampling options) over the sampling step h.

Every run is :func:`runner.study.direct.run_direct` (ZOH torque, plant RK4 with 50 us substeps, no
FMI) over 90 s of a paper case, recording every sample. Per run: whether it stayed bounded
(|dq| < 100 rad/s, finite), Table 3's MA and RMS of e over [80, 90] s and the RMS over
[10, 20] s (the window of the continuous-time reference, ``ct_reference.py``), in degrees;
max |q| (deg) and max |tau| after the first second (N·m). Writes a CSV and a markdown table.

Usage (from the repository root; ~15 min on one core for the full grid)::

    python3 results/analysis/ndlc_1khz_sweep.py --out results/analysis/ndlc_1khz_sweep
    python3 results/analysis/ndlc_1khz_sweep.py --settings ndlc_1khz --steps 1e-3 --cases 1
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from controller import LndController, NdlcController, NdlcParams, PidController
from controller.base import SampledController
from controller.params import LndParams
from controller.signals import paper_disturbance, paper_reference
from plant.integrator import RobotPlant
from runner.study.direct import run_direct

SETTINGS: dict[str, tuple[str, Callable[[], SampledController]]] = {
    "pid": ("PID", PidController),
    "lnd": ("LND", LndController),
    "lnd_1khz": ("LND, torque_lowpass = 2", lambda: LndController(LndParams(torque_lowpass=2.0))),
    "ndlc": ("NDLC shipped", NdlcController),
    "ndlc_1khz": ("NDLC slow_sampling()", lambda: NdlcController(NdlcParams.slow_sampling())),
    # one option at a time (ablation)
    "ndlc_lowpass_only": (
        "NDLC, torque_lowpass = 3 only", lambda: NdlcController(NdlcParams(torque_lowpass=3.0))
    ),
    "ndlc_interpolated_only": (
        "NDLC, interpolated only",
        lambda: NdlcController(NdlcParams(adaptation_update="interpolated")),
    ),
    "ndlc_no_adaptation": (
        "NDLC, adaptation off (eps = k3 = 0)",
        lambda: NdlcController(NdlcParams(eps=(0.0,) * 3, k3=(0.0,) * 3)),
    ),
    "ndlc_2ms_lowpass4": (
        "NDLC slow_sampling(relay_layer = 0, torque_lowpass = 4)",
        lambda: NdlcController(NdlcParams.slow_sampling(relay_layer=0.0, torque_lowpass=4.0)),
    ),
    "ndlc_2ms_lowpass5_filter10": (
        "NDLC slow_sampling(relay_layer = 0, torque_lowpass = 5, tau_c_filter = 0.01)",
        lambda: NdlcController(
            NdlcParams.slow_sampling(relay_layer=0.0, torque_lowpass=5.0, tau_c_filter=0.01)
        ),
    ),
    # the relay layer (relay_layer, part of slow_sampling()): without it, and with one of the
    # other two options left out
    "ndlc_1khz_no_layer": (
        "NDLC slow_sampling(relay_layer = 0)",
        lambda: NdlcController(NdlcParams.slow_sampling(relay_layer=0.0)),
    ),
    "ndlc_layer_held": (
        "NDLC slow_sampling(adaptation_update = held)",
        lambda: NdlcController(NdlcParams.slow_sampling(adaptation_update="held")),
    ),
    "ndlc_layer_no_lowpass": (
        "NDLC slow_sampling(torque_lowpass = 0)",
        lambda: NdlcController(NdlcParams.slow_sampling(torque_lowpass=0.0)),
    ),
    "ndlc_layer_only": (
        "NDLC, relay_layer = 0.1 only", lambda: NdlcController(NdlcParams(relay_layer=0.1))
    ),
    "ndlc_layer_0.04": (
        "NDLC slow_sampling(relay_layer = 0.04)",
        lambda: NdlcController(NdlcParams.slow_sampling(relay_layer=0.04)),
    ),
    "ndlc_1khz_lowpass2": (
        "NDLC slow_sampling(relay_layer = 0, torque_lowpass = 2)",
        lambda: NdlcController(NdlcParams.slow_sampling(relay_layer=0.0, torque_lowpass=2.0)),
    ),
}
STEPS = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3)
FIELDS = (
    "setting", "case", "h_ms", "bounded", "t_end", *(f"rms80_j{j}" for j in (1, 2, 3)),
    *(f"ma80_j{j}" for j in (1, 2, 3)), *(f"rms10_j{j}" for j in (1, 2, 3)),
    *(f"qmax_j{j}" for j in (1, 2, 3)), *(f"taumax_j{j}" for j in (1, 2, 3)), "wall_s",
)  # fmt: skip


def one_run(make: Callable[[], SampledController], case: int, h: float, stop: float) -> dict:
    """One 90 s run and its metrics (deg, N·m)."""
    w0 = time.perf_counter()
    res = run_direct(
        make(), RobotPlant(), paper_reference(case), paper_disturbance(case), h=h,
        stop_time=stop, max_speed=100.0,
    )  # fmt: skip
    out: dict = {"bounded": "no" if res.diverged else "yes", "t_end": f"{res.t[-1]:.4f}"}
    e = np.degrees(res.error())
    for name, (a, b) in (("rms80", (stop - 10.0, stop)), ("rms10", (10.0, 20.0))):
        sel = (res.t >= a - 1e-9) & (res.t <= b + 1e-9)
        ok = not res.diverged and sel.any()
        rms = np.sqrt(np.mean(e[sel] ** 2, axis=0)) if ok else np.full(3, np.nan)
        for j in range(3):
            out[f"{name}_j{j + 1}"] = f"{rms[j]:.4g}"
        if name == "rms80":
            ma = np.max(np.abs(e[sel]), axis=0) if ok else np.full(3, np.nan)
            for j in range(3):
                out[f"ma80_j{j + 1}"] = f"{ma[j]:.4g}"
    later = res.t >= 1.0
    qmax = np.degrees(np.nanmax(np.abs(res.q), axis=0))
    taumax = np.nanmax(np.abs(res.tau[later]), axis=0) if later.any() else np.full(3, np.nan)
    for j in range(3):
        out[f"qmax_j{j + 1}"] = f"{qmax[j]:.4g}"
        out[f"taumax_j{j + 1}"] = f"{taumax[j]:.4g}"
    out["wall_s"] = f"{time.perf_counter() - w0:.0f}"
    return out


def markdown(rows: list[dict], stop: float = 90.0) -> str:
    """The table, with each setting's RMS over PID's at the same case and h (min over joints)."""
    pid = {(r["case"], r["h_ms"]): r for r in rows if r["setting"] == SETTINGS["pid"][0]}
    w = f"[{stop - 10:g}, {stop:g}] s"
    lines = [
        f"| setting | case | h (ms) | bounded | RMS e {w} (deg) j1/j2/j3 | MA e {w}"
        " (deg) | PID RMS / RMS, worst joint | RMS e [10, 20] s (deg) | max abs q (deg) |"
        " max abs tau, t > 1 s (N·m) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        tri = "/".join(r[f"{{}}_j{j}".format("rms80")] for j in (1, 2, 3))
        ratio = ""
        ref = pid.get((r["case"], r["h_ms"]))
        if ref is not None and r["bounded"] == "yes" and r["setting"] != SETTINGS["pid"][0]:
            rs = [float(ref[f"rms80_j{j}"]) / float(r[f"rms80_j{j}"]) for j in (1, 2, 3)]
            ratio = f"{min(rs):.3g}x"
        lines.append(
            f"| {r['setting']} | {r['case']} | {r['h_ms']} | {r['bounded']}"
            f"{'' if r['bounded'] == 'yes' else ' (t = ' + r['t_end'] + ' s)'} | {tri} | "
            + "/".join(r[f"ma80_j{j}"] for j in (1, 2, 3))
            + f" | {ratio} | "
            + "/".join(r[f"rms10_j{j}"] for j in (1, 2, 3))
            + " | "
            + "/".join(r[f"qmax_j{j}"] for j in (1, 2, 3))
            + " | "
            + "/".join(r[f"taumax_j{j}"] for j in (1, 2, 3))
            + " |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=SETTINGS)
    ap.add_argument("--steps", type=float, nargs="+", default=list(STEPS))
    ap.add_argument("--cases", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--stop", type=float, default=90.0)
    ap.add_argument("--out", help="write OUT.csv and OUT.md")
    ap.add_argument("--from-csv", nargs="+", help="no runs: merge these CSVs into --out")
    a = ap.parse_args()
    rows: list[dict] = []
    if a.from_csv:
        for name in a.from_csv:
            with Path(name).open() as fh:
                rows.extend(csv.DictReader(fh))
        a.settings = []
    for key in a.settings:
        label, make = SETTINGS[key]
        for case in a.cases:
            for h in a.steps:
                r = {"setting": label, "case": case, "h_ms": f"{h * 1e3:g}", **one_run(
                    make, case, h, a.stop)}  # fmt: skip
                rows.append(r)
                print(", ".join(f"{k}={v}" for k, v in r.items()), flush=True)
    if a.out:
        with Path(a.out + ".csv").open("w", newline="") as fh:
            wr = csv.DictWriter(fh, fieldnames=FIELDS)
            wr.writeheader()
            for r in rows:
                wr.writerow({k: r[k] for k in FIELDS})
        Path(a.out + ".md").write_text(markdown(rows, a.stop))
    else:
        print(markdown(rows, a.stop))


if __name__ == "__main__":
    main()
