"""Sampled errors over h next to the continuous-time reference (RMS of e over [10, 20] s, deg).

Reads ``ndlc_1khz_sweep_20s.csv`` (from ``ndlc_1khz_sweep.py --stop 20``),
``ndlc_1khz_sweep_layer.csv`` (90 s runs of ``slow_sampling()``; their [10, 20] s errors are
those of a 20 s run, the loop being causal) and ``ct_reference.csv`` (from
``ct_reference.py``) beside this script and prints a markdown table: one row per setting and
case, one column per step h, and the reference's value.
Usage (from the repository root, instant)::

    python3 results/analysis/ndlc_1khz_convergence.py
"""

from __future__ import annotations

import csv
from pathlib import Path

HERE = Path(__file__).resolve().parent

# sweep setting -> (ct_reference controller, setting text of the matching CT row)
REFERENCE = {
    "NDLC slow_sampling()": ("NDLC", "NDLC tau_f, T = 0.005 s, sgn ~ tanh(s/0.001)"),
    "NDLC slow_sampling(relay_layer = 0)": (
        "NDLC", "NDLC tau_f, T = 0.005 s, sgn ~ tanh(s/0.001)"
    ),
    "NDLC shipped": ("NDLC", "NDLC tau_f, T = 0.005 s, sgn ~ tanh(s/0.001)"),
    "LND, torque_lowpass = 2": ("LND", "LND (C.1)-(C.4)"),
    "LND": ("LND", "LND (C.1)-(C.4)"),
}


def _tri(row: dict, prefix: str) -> str:
    return "/".join(f"{float(row[f'{prefix}{j}']):.2g}" for j in (1, 2, 3))


def main() -> None:
    sweep: list[dict] = []
    for name in ("ndlc_1khz_sweep_20s.csv", "ndlc_1khz_sweep_layer.csv"):
        with (HERE / name).open() as fh:
            sweep.extend(csv.DictReader(fh))
    with (HERE / "ct_reference.csv").open() as fh:
        ct = list(csv.DictReader(fh))
    steps = sorted({float(r["h_ms"]) for r in sweep})
    head = " | ".join(f"h = {h:g} ms" for h in steps)
    print(f"| setting | case | {head} | continuous time |")
    print("|---|---|" + "---|" * (len(steps) + 1))
    for setting, (ctl, ct_setting) in REFERENCE.items():
        for case in ("1", "2"):
            cells = []
            for h in steps:
                rows = [r for r in sweep if r["setting"] == setting and r["case"] == case
                        and float(r["h_ms"]) == h]  # fmt: skip
                if not rows:
                    cells.append("")
                elif rows[0]["bounded"] != "yes":
                    cells.append(f"diverged ({float(rows[0]['t_end']):.3g} s)")
                else:
                    cells.append(_tri(rows[0], "rms10_j"))
            refs = [r for r in ct if r["controller"] == ctl and r["case"] == case
                    and r["setting"] == ct_setting and r["window"] == "10-20"]  # fmt: skip
            ref = _tri(refs[0], "rms_deg_j") if refs else ""
            if any(cells):
                print(f"| {setting} | {case} | " + " | ".join(cells) + f" | {ref} |")


if __name__ == "__main__":
    main()
