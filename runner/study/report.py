"""Write the reproduced study: tables, figures, the step and amplitude studies, and REPORT.md.

Every statement of REPORT.md about the paper's claims is computed from the runs here, not
written by hand; the numbers in ``results/`` other than ``timing.md`` depend only on the
scenarios, the FMUs and the step sizes, so a fresh clone reproduces them exactly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from runner.study.ct_reference import CtReference
from runner.study.figures import (
    RunData,
    plot_errors,
    plot_estimates,
    plot_outputs,
    plot_references,
    plot_torques,
)
from runner.study.markdown import fmt_number as _f
from runner.study.markdown import md_cell
from runner.study.metrics import TrackingMetrics, tracking_metrics
from runner.study.paper import CASES, CONTROLLER_LABELS, CONTROLLERS, TABLE3
from runner.study.stability_figure import plot_stability
from runner.study.stability_report import (
    precision_md,
    settings_in_order,
    stability_md,
    stability_summary,
)
from runner.study.stability_rows import stability_rows
from runner.study.tables import table3_markdown, table3_records, write_table3_csv

LIMIT_DEG = 90.0


def _max_abs_deg(d: RunData) -> np.ndarray:
    return np.degrees(np.max(np.abs(d.q), axis=0))


def _trend_rms(d: RunData, t_end: float) -> list[tuple[float, float, list[float]]]:
    """RMS error (deg) per joint over consecutive 10 s windows (fewer for short runs)."""
    width = 10.0 if t_end >= 30 else max(t_end / 4, 1e-3)
    out = []
    a = 0.0
    while a + width <= t_end + 1e-9:
        m = tracking_metrics(d.t, d.q - d.qd, (a, a + width))
        out.append((a, a + width, list(m.rms_deg)))
        a += width
    return out


def _claims(
    data: dict[tuple[int, str], RunData],
    metrics: dict[tuple[int, str], TrackingMetrics | None],
    t_end: float,
) -> list[str]:
    lines = []
    # 1. NDLC has the best RMS everywhere
    best = []
    for case in CASES:
        for j in range(3):
            vals = {k: metrics[(case, k)].rms_deg[j] for k in CONTROLLERS
                    if metrics.get((case, k)) is not None}  # fmt: skip
            if len(vals) == 3:
                winner = min(vals, key=vals.get)
                best.append((case, j + 1, winner, vals))
    n_ndlc = sum(1 for b in best if b[2] == "ndlc")
    verdict = "confirmed" if best and n_ndlc == len(best) else "not confirmed"
    detail = "; ".join(
        f"case {c} joint {j}: best {CONTROLLER_LABELS[w].split()[0]} "
        f"({', '.join(f'{k.upper()} {_f(v)}' for k, v in vals.items())})"
        for c, j, w, vals in best
    )
    lines.append(
        f'- **NDLC has the best RMS error** (paper: "always provided the best RMS error"): '
        f"{verdict}, NDLC best in {n_ndlc} of {len(best)} joint/case cells. {detail}."
    )
    # 2. PID violates the limits in transients; 3. NDLC never does
    for ctrl, claim, want in (
        ("pid", "PID violates the ±90 deg limits in transients", True),
        ("ndlc", "NDLC never violates the ±90 deg limits", False),
    ):
        parts = []
        flags = []
        for case in CASES:
            d = data.get((case, ctrl))
            if d is None:
                continue
            mx = _max_abs_deg(d)
            viol = bool(np.any(mx > LIMIT_DEG))
            flags.append(viol)
            joints = ", ".join(f"{v:.2f}" for v in mx)
            parts.append(f"case {case}: max |q| = {joints} deg")
        ok = flags and (any(flags) if want else not any(flags))
        verdict = "confirmed" if ok else "not confirmed"
        lines.append(f"- **{claim}**: {verdict} ({'; '.join(parts)}).")
    # 4. NDLC error decreasing over time in case 2
    d = data.get((2, "ndlc"))
    if d is not None:
        trend = _trend_rms(d, t_end)
        if len(trend) >= 2:
            # Skip the first window when there are enough: it holds the start-up transient,
            # and the claim is about learning, not about leaving the initial condition.
            first = trend[1][2] if len(trend) >= 3 else trend[0][2]
            last = trend[-1][2]
            dec = [last[j] < first[j] for j in range(3)]
            verdict = "confirmed" if all(dec) else ("partly confirmed" if any(dec) else
                                                    "not confirmed")  # fmt: skip
            rows = ", ".join(
                f"[{a:g}, {b:g}] s: " + "/".join(_f(v, 2) for v in r) for a, b, r in trend
            )
            lines.append(
                f"- **NDLC error decreases over time in case 2**: {verdict}, comparing the "
                f"second window with the last (RMS deg, joints 1/2/3, per window: {rows})."
            )
    return lines


def _amplitude_md(outcomes, amplitudes, window, sampling: str) -> str:
    lines = [
        f"# PID row of Table 3 versus the reference amplitude A\n\n"
        f"The paper does not state A. PID runs of both cases with A = "
        f"{', '.join(f'{a:g}' for a in amplitudes)} deg on every joint; MA / RMS of the "
        f"tracking error in degrees over [{window[0]:g}, {window[1]:g}] s, {sampling} "
        "(no log is written: measured online during each run).\n",
        "| case | A (deg) | J1 MA | J1 RMS | J2 MA | J2 RMS | J3 MA | J3 RMS |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for o, a in zip(outcomes, [a for _ in CASES for a in amplitudes], strict=True):
        if o.online is None or o.status != "ok":
            why = md_cell(f"{o.status}: {o.error}")
            lines.append(f"| {o.case} | {a:g} | {why} | | | | | |")
            continue
        ma, rms = o.online
        cells = " | ".join(f"{_f(ma[j])} | {_f(rms[j])}" for j in range(3))
        lines.append(f"| {o.case} | {a:g} | {cells} |")
    for case in CASES:
        p = TABLE3[(case, "pid")]
        cells = " | ".join(f"{_f(p['ma'][j])} | {_f(p['rms'][j])}" for j in range(3))
        lines.append(f"| {case} | paper | {cells} |")
    return "\n".join(lines) + "\n"


def timing_md(outcomes, main_wall: float, workers: int, machine: str) -> str:
    """Wall time and real-time factor of the main runs (machine-dependent)."""
    timing = [
        "# Timing of the last `robocosim reproduce`\n",
        f"Machine: {machine}; {workers} worker processes. The six main runs took "
        f"{main_wall:.1f} s of wall time together.\n",
        "| run | status | steps | h (ms) | simulated (s) | wall (s) | real-time factor |",
        "|---|---|---|---|---|---|---|",
    ]
    for o in outcomes:
        rtf = f"{o.real_time_factor:.2f}" if o.status == "ok" else "—"
        timing.append(
            f"| {o.scenario} | {o.status} | {o.steps} | {o.step * 1e3:g} | "
            f"{o.sim_time:g} | {o.wall_time:.1f} | {rtf} |"
        )
    return "\n".join(timing) + "\n"


def write_all(
    out_dir: Path,
    outcomes: list,
    data: dict[tuple[int, str], RunData],
    metrics: dict[tuple[int, str], TrackingMetrics | None],
    window: tuple[float, float],
    amplitude_outcomes: list,
    amplitudes: tuple[float, ...],
    stability_outcomes: list | None,
    log_dir: Path,
    log_rate: str = "",
    fmus: str = "the Python (pythonfmu) FMUs of `robocosim build`",
    ct_reference: dict[tuple[str, int], CtReference] | None = None,
    ct_note: str | None = None,
) -> dict[str, Any]:
    """Write every results file (not ``timing.md``: see :func:`timing_md`); return a summary.

    ``log_rate`` says how the main runs were logged (``"1 kHz: every 10th step of h =
    0.1 ms"``); the online measurements of the other studies sample the same grid.
    ``ct_reference`` is the step study's continuous-time reference per ``(controller, case)``
    (:mod:`runner.study.ct_reference`), ``ct_note`` why there is none.
    """
    records = table3_records(metrics)
    write_table3_csv(records, out_dir / "table3.csv")
    source = (f"From the main runs' MCAP logs (`{log_dir.as_posix()}/case<N>_<controller>.mcap`, "
              f"logged at {log_rate}); `robocosim metrics LOG --window {window[0]:g}:{window[1]:g}`"
              " prints the same numbers for one log.")  # fmt: skip
    sampling = f"sampled as the main runs' logs ({log_rate})"
    table = table3_markdown(records, window, source)
    (out_dir / "table3.md").write_text("# Table 3, reproduced\n\n" + table)

    figs = []
    for case in CASES:
        runs = {k: data[(case, k)] for k in CONTROLLERS if (case, k) in data}
        if not runs:
            continue
        first = next(iter(runs.values()))
        figs.append(plot_references(first, out_dir / f"fig_references_case{case}.png"))
        figs.append(plot_outputs(runs, LIMIT_DEG, out_dir / f"fig_outputs_case{case}.png"))
        figs.append(plot_errors(runs, out_dir / f"fig_errors_case{case}.png"))
        nd = runs.get("ndlc")
        if nd is not None and nd.v is not None and nd.v_hat is not None:
            figs.append(plot_estimates(nd, out_dir / f"fig_ndlc_estimates_case{case}.png"))
        figs.append(plot_torques(runs, out_dir / f"fig_torques_case{case}.png"))

    (out_dir / "amplitude.md").write_text(
        _amplitude_md(amplitude_outcomes, amplitudes, window, sampling))
    refs = ct_reference or {}
    precision: list[str] = []
    if stability_outcomes is not None:
        rows = stability_rows()
        figure = out_dir / "stability.png"
        notes = plot_stability(stability_outcomes, settings_in_order(stability_outcomes, rows),
                               {r.label: r for r in rows}, refs, window, figure)  # fmt: skip
        notes = ([ct_note] if ct_note else []) + notes
        (out_dir / "stability.md").write_text(
            stability_md(stability_outcomes, figure, window, sampling, refs, notes, rows))
        precision = [
            "## Which sampling rate for which precision (from `--stability`)\n",
            "From the communication-step study of [`stability.md`](stability.md)."
            + (f" {ct_note}" if ct_note else "") + "\n",
            precision_md(stability_outcomes, refs, window, rows),
        ]

    t_end = max((o.sim_time for o in outcomes), default=0.0)
    steps = ", ".join(sorted({f"{o.controller.upper()} {o.step * 1e3:g} ms" for o in outcomes}))
    failed = [o for o in outcomes if o.status != "ok"]
    report = [
        "# Reproducing the paper's Section IV\n",
        "Generated by `robocosim reproduce`; every number below comes from the MCAP logs of "
        "that command's runs through the FMUs and the master.\n",
        "## Set-up\n",
        f"- Horizon {t_end:g} s, metrics window [{window[0]:g}, {window[1]:g}] s "
        "(Table 3: MA and RMS of e = q - q_d in degrees).",
        f"- Communication steps: {steps}; the plant integrates by RK4 with its own maximum "
        "substep inside each step (see the scenarios).",
        f"- FMUs: {fmus}.",
        "- Plant readings (docs/design.md §4): formula masses m2..m4 = Table 1 m1..m3, "
        "gravity (D.4) and Coriolis (D.3) as printed; friction 20 N·m·s/rad; "
        "limits ±90 deg monitored.",
        "- Reference amplitude (not in the paper): the scenarios' `source.qd_amplitude` "
        "(50 deg on every joint); see `amplitude.md` for PID at 40/50/60 deg.",
        "- Controllers: Table 2 gains, Mbar = I; the NDLC's discretization options are the "
        "NdlcController FMU's defaults (see `analysis/ndlc_stability.md`).",
        "",
        "## Table 3\n",
        table,
        "## The paper's claims\n",
        *_claims(data, metrics, t_end),
        "",
        *precision,
    ]
    if failed:
        report += ["## Failed runs\n", *[f"- {o.scenario}: {o.error}" for o in failed], ""]
    robustness = out_dir / "robustness" / "README.md"
    if robustness.exists():
        # The sweep's write-up (its tables and figure from `robocosim sweep` and
        # `runner.sweep.report`), not this command's: quoted so that the report is one document.
        body = robustness.read_text().split("\n", 1)[1].strip()
        report += [
            "## Robustness to plant error (from `robocosim sweep`)\n",
            "Quoted from [`robustness/README.md`](robustness/README.md), the study's write-up; "
            "its numbers come from the sweep commands given there, which `robocosim reproduce` "
            "does not rerun.\n",
            body.replace("](", "](robustness/").replace("`rms_distributions.png`",
                                                         "`robustness/rms_distributions.png`"),
            "",
        ]  # fmt: skip
    report += [
        "## Files\n",
        "- `table3.md`, `table3.csv`: Table 3 side by side, cell by cell, ratio ours/paper.",
        "- Figures: " + ", ".join(f"`{p.name}`" for p in figs) + ".",
        "- `amplitude.md`: PID versus the reference amplitude.",
        "- `stability.md`, `stability.png`: largest bounded step and precision per controller "
        "setting (with `--stability`).",
        "- `timing.md`: wall time and real-time factor of each run, as recorded on one machine "
        "(`robocosim reproduce --record-timing`; otherwise written next to the logs).",
        "",
    ]
    (out_dir / "REPORT.md").write_text("\n".join(report))
    summary: dict[str, Any] = {
        "window": list(window),
        "runs": [
            {
                "scenario": o.scenario,
                "status": o.status,
                "steps": o.steps,
                "step": o.step,
                "error": o.error,
            }
            for o in outcomes
        ],
        "table3": records,
    }
    if stability_outcomes is not None:
        summary["stability"] = stability_summary(stability_outcomes)
    return summary
