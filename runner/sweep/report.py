"""Figures and tables of a robustness sweep: RMS error distributions per controller and joint.

Usage (after ``robocosim sweep``)::

    python -m runner.sweep.report runs/sweeps/robustness_case2 results/robustness

writes ``rms_distributions.png``, ``summary.md`` / ``summary.csv`` and a copy of
``results.csv`` into the second folder.
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

JOINTS = (1, 2, 3)
CONTROLLER_ORDER = ("pid", "lnd", "ndlc")


def _label(scenario: str) -> str:
    """``case2_ndlc`` -> ``NDLC``."""
    return scenario.rsplit("_", 1)[-1].upper()


def read_results(path: Path) -> list[dict[str, Any]]:
    """The rows of a sweep's ``results.csv``, numbers parsed."""
    with Path(path).open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            try:
                r[k] = float(v) if v not in ("", None) else None
            except (TypeError, ValueError):
                pass
    return rows


def _groups(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(str(r["scenario"]), []).append(r)

    def order(name: str) -> tuple[int, str]:
        tail = name.rsplit("_", 1)[-1]
        return (CONTROLLER_ORDER.index(tail) if tail in CONTROLLER_ORDER else 99, name)

    return {k: groups[k] for k in sorted(groups, key=order)}


def _counts(rs: list[dict[str, Any]]) -> tuple[int, int, int]:
    """Cases ok, terminated (an FMU ended the run early: neither ok nor failed), failed."""
    ok = sum(1 for r in rs if r["status"] == "ok")
    terminated = sum(1 for r in rs if r["status"] == "terminated")
    return ok, terminated, len(rs) - ok - terminated


def summary(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per scenario and joint: cases ok / terminated / failed, RMS median, 5 % / 95 % quantiles,
    max; MA max. The statistics are of the ok cases (a terminated run did not reach its stop
    time, so it is not one of the plants the distribution describes)."""
    out = []
    for scen, rs in _groups(rows).items():
        ok = [r for r in rs if r["status"] == "ok"]
        _, terminated, failed = _counts(rs)
        for j in JOINTS:
            rms = np.array([r[f"rms_deg[{j}]"] for r in ok], dtype=float)
            ma = np.array([r[f"ma_deg[{j}]"] for r in ok], dtype=float)
            q = np.quantile(rms, [0.05, 0.5, 0.95]) if rms.size else [math.nan] * 3
            out.append(
                {
                    "controller": _label(scen),
                    "joint": j,
                    "ok": len(ok),
                    "terminated": terminated,
                    "failed": failed,
                    "rms_p05_deg": float(q[0]),
                    "rms_median_deg": float(q[1]),
                    "rms_p95_deg": float(q[2]),
                    "rms_max_deg": float(rms.max()) if rms.size else math.nan,
                    "rms_spread": float(q[2] / q[0]) if rms.size and q[0] > 0 else math.nan,
                    "ma_max_deg": float(ma.max()) if ma.size else math.nan,
                }
            )
    return out


def summary_markdown(table: list[dict[str, Any]]) -> str:
    """The summary as a Markdown table (a terminated count only when some case was)."""
    with_t = any(t.get("terminated") for t in table)
    counts = "ok / terminated / failed" if with_t else "ok / failed"
    head = (
        f"| controller | joint | {counts} | RMS median (deg) | RMS 5-95 % (deg) | "
        "RMS max (deg) | MA max (deg) |\n|---|---|---|---|---|---|---|\n"
    )

    def count(t: dict[str, Any]) -> str:
        return (f"{t['ok']} / {t.get('terminated', 0)} / {t['failed']}" if with_t
                else f"{t['ok']} / {t['failed']}")

    lines = [
        f"| {t['controller']} | {t['joint']} | {count(t)} | "
        f"{t['rms_median_deg']:.4g} | {t['rms_p05_deg']:.4g} - {t['rms_p95_deg']:.4g} | "
        f"{t['rms_max_deg']:.4g} | {t['ma_max_deg']:.4g} |"
        for t in table
    ]
    return head + "\n".join(lines) + "\n"


def plot_rms(rows: list[dict[str, Any]], png: Path, title: str) -> Path:
    """Box plots (with every case as a dot) of the RMS error per controller, one panel per joint.

    The y axis is logarithmic: the controllers' errors differ by orders of magnitude.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _groups(rows)
    fig, axes = plt.subplots(1, len(JOINTS), figsize=(12, 4.2), constrained_layout=True)
    rng = np.random.default_rng(0)
    window = ""
    if rows and rows[0].get("window_start") is not None:
        window = f" over t in [{rows[0]['window_start']:g}, {rows[0]['window_end']:g}] s"
    for ax, j in zip(axes, JOINTS, strict=True):
        data, labels = [], []
        for scen, rs in groups.items():
            vals = [r[f"rms_deg[{j}]"] for r in rs if r["status"] == "ok"]
            _, terminated, failed = _counts(rs)
            data.append(vals)
            labels.append(
                f"{_label(scen)}\n(n={len(vals)}"
                + (f", {terminated} terminated" if terminated else "")
                + (f", {failed} failed)" if failed else ")")
            )
        ax.boxplot(data, showfliers=False, widths=0.5)
        for i, vals in enumerate(data, start=1):
            x = i + rng.uniform(-0.12, 0.12, len(vals))
            ax.plot(x, vals, "o", ms=3, alpha=0.6)
        ax.set_xticks(range(1, len(labels) + 1), labels)
        ax.set_yscale("log")
        ax.set_title(f"joint {j}")
        ax.set_ylabel(f"RMS of e = q - q_d (deg){window}" if j == 1 else "RMS error (deg)")
        ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.suptitle(title)
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return png


def main(argv: list[str] | None = None) -> int:
    """Write the figure, the summary and a copy of the results into the output folder."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep_dir", type=Path, help="the sweep's output folder (has results.csv)")
    ap.add_argument("out", type=Path, help="folder for the figure and tables")
    ap.add_argument("--title", default="Case 2 with +-20 % mass and friction error (30 plants)")
    args = ap.parse_args(argv)
    rows = read_results(args.sweep_dir / "results.csv")
    args.out.mkdir(parents=True, exist_ok=True)
    png = plot_rms(rows, args.out / "rms_distributions.png", args.title)
    table = summary(rows)
    (args.out / "summary.md").write_text(summary_markdown(table), encoding="utf-8")
    with (args.out / "summary.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    # The per-case table, without machine-specific columns (log paths, host, pid).
    with (args.sweep_dir / "results.csv").open(newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        keep = [c for c in reader.fieldnames or [] if c not in ("log", "host", "pid")]
        with (args.out / "results.csv").open("w", newline="", encoding="utf-8") as g:
            w2 = csv.DictWriter(g, fieldnames=keep, extrasaction="ignore")
            w2.writeheader()
            w2.writerows(reader)
    shutil.copyfile(args.sweep_dir / "sweep.toml", args.out / "sweep.toml")
    print(f"wrote {png}, {args.out / 'summary.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
