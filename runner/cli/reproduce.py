"""``robocosim reproduce``: the paper's study through the FMUs and the master, into results/."""

from __future__ import annotations

import argparse
from pathlib import Path

from runner.cli.metrics import parse_window
from runner.errors import InputError
from runner.study.stability_rows import DEFAULT_STABILITY_STEPS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--runs", default=None,
                   help="folder for the MCAP logs (default: OUT/runs, so that a short run "
                   "never overwrites another study's logs)")
    p.add_argument("--fmu-dir", default=None,
                   help="where FMUs are built/taken from (default: build/fmus, with --native "
                   "build/fmus-native)")
    p.add_argument("--native", action="store_true",
                   help="run the study on the native (C) FMUs (robocosim build --native)")
    p.add_argument("--jobs", type=int, default=None, help="parallel runs (default: one per core)")
    p.add_argument(
        "--stop-time",
        type=float,
        default=None,
        help="override every scenario's stop time (s), e.g. 2 for a smoke run",
    )
    p.add_argument("--window", default="80:90", help="metrics window START:END in s (80:90)")
    p.add_argument(
        "--stability", action="store_true", help="also run the communication-step study (slow)"
    )
    p.add_argument(
        "--steps",
        default=None,
        help="comma-separated steps (s) for --stability (default "
        + ",".join(f"{h:g}" for h in DEFAULT_STABILITY_STEPS) + ")",
    )
    p.add_argument(
        "--record-timing",
        action="store_true",
        help="also write the runs' wall times (machine-dependent) to OUT/timing.md; by "
        "default they go to RUNS/timing.md only",
    )


def run(args: argparse.Namespace) -> int:
    from runner.files import check_output_dir
    from runner.study.reproduce import reproduce

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs}: must be at least 1")
    if args.stop_time is not None and not args.stop_time > 0:
        raise InputError(f"--stop-time {args.stop_time}: must be positive")
    steps = None
    if args.steps:
        try:
            steps = tuple(float(s) for s in args.steps.split(","))
        except ValueError:
            raise InputError(f"--steps {args.steps!r}: expected numbers like 1e-4,2e-4") from None
    out = check_output_dir(args.out)
    runs = check_output_dir(args.runs if args.runs is not None else out / "runs", option="--runs")
    summary = reproduce(
        out_dir=out,
        runs_dir=runs,
        fmu_dir=Path(args.fmu_dir or ("build/fmus-native" if args.native else "build/fmus")),
        native=args.native,
        jobs=args.jobs,
        stop_time=args.stop_time,
        window=parse_window(args.window),
        stability=args.stability,
        stability_steps=steps,
        record_timing=args.record_timing,
    )
    failed = [r for r in summary["runs"] if r["status"] != "ok"]
    counts = summary["counts"]
    total = sum(sum(c.values()) for c in counts.values())
    parts = []
    for part, c in counts.items():
        kinds = ", ".join(f"{n} {kind}" for kind, n in sorted(c.items()))
        parts.append(f"{part}: {kinds}")
    print(
        f"results written to {args.out}/ (REPORT.md, table3.md, figures), timing to "
        f"{summary['timing']}; {total} runs: " + "; ".join(parts)
    )
    return 1 if failed else 0
