"""``robocosim sweep SWEEP.toml``: run a parameter sweep or Monte Carlo study on Dask."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from runner import proc
from runner.errors import InputError, RunError

NAME = "sweep"
HELP = "run a parameter sweep on Dask"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robocosim sweep``."""
    parser.add_argument("sweep", help="sweep file (TOML; see the README, 'Sweeps on Dask')")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="existing Dask scheduler (tcp://host:8786); default: a LocalCluster for this run",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the LocalCluster (default: the CPU count)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="output folder (default: runs/sweeps/<sweep name>); re-running resumes",
    )
    parser.add_argument(
        "--fmu-dir",
        type=Path,
        metavar="DIR",
        help="FMU folder (default: the scenarios' rule, build/fmus); built here if stale",
    )
    parser.add_argument(
        "--no-build", action="store_true", help="do not build the FMUs before dispatch"
    )
    parser.add_argument(
        "--retry-failed", action="store_true", help="re-run the cases recorded as failed"
    )
    parser.add_argument(
        "--recycle-after",
        type=int,
        metavar="N",
        help="cases per worker child process (0: run in the worker; default: sweep file, 50)",
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="check the sweep and list its cases; run nothing"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the sweep; print a summary; 0 all ok, 1 some case failed, 2 bad input, 130 Ctrl-C."""
    from runner.files import check_output_dir, refuse_stdout
    from runner.sweep.bases import uses_fmu_folder
    from runner.sweep.config import load_sweep
    from runner.sweep.dispatch import (
        DONE_STATUSES,
        SweepInterrupted,
        check_sweep,
        fmu_folder,
        run_sweep,
    )

    # before any build: the folder is checked again below, once its default is known
    refuse_stdout(args.out, "--out", "a sweep writes a folder of files", "give a folder name")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be >= 1")
    if args.recycle_after is not None and args.recycle_after < 0:
        raise InputError(f"--recycle-after {args.recycle_after}: must be >= 0")
    if args.scheduler and args.workers is not None:
        raise InputError("--workers applies to the LocalCluster only; not with --scheduler")
    spec = load_sweep(args.sweep)
    # SSP systems bring their FMUs: a sweep of them only builds and copies none
    fmu_dir = (args.fmu_dir or fmu_folder(spec)).resolve() \
        if uses_fmu_folder(spec.scenarios) else None
    if fmu_dir is not None and not args.no_build and not args.dry_run:  # a dry run builds nothing
        _build(fmu_dir)
    out = args.out if args.out is not None else Path("runs") / "sweeps" / spec.name
    check_output_dir(out, [args.sweep])
    if args.dry_run:
        nominals = check_sweep(spec, fmu_dir)
        spec.fmu_dir = fmu_dir
        cases = spec.cases(out.resolve(), nominals)
        for c in cases:
            params = ", ".join(f"{k}={v}" for k, v in c.parameters.items())
            print(f"{c.case_id}  {params}")
        fmus = fmu_dir if fmu_dir is not None else "the SSP systems"
        print(f"{len(cases)} cases; FMUs from {fmus}; output would go to {out}")
        return 0
    # A SIGTERM (a batch system's time limit, ``kill``) or SIGHUP stops the sweep like Ctrl-C
    # (runner.cli installs the handlers): finished cases are saved and the same command resumes.
    try:
        outcome = run_sweep(
            spec,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            fmu_dir=fmu_dir,
            retry_failed=args.retry_failed,
            progress=False if args.no_progress else None,
            recycle_after=args.recycle_after,
            announce=lambda line: print(f"robocosim sweep: {line}", file=sys.stderr),
        )
    except SweepInterrupted as exc:
        o = exc.outcome
        print(
            f"robocosim sweep: interrupted; {o.saved} of {o.total} cases saved in "
            f"{o.out_dir}; run the same command again to finish",
            file=sys.stderr,
        )
        return proc.stop_exit_code()
    print(outcome.summary())
    rows = list(outcome.records.values())
    _list_cases("terminated", [r for r in rows if r.get("status") == "terminated"], _ended)
    failed = [r for r in rows if r.get("status") not in DONE_STATUSES]
    _list_cases("failed", failed, lambda r: str(r.get("error")))
    return 1 if failed else 0  # a case an FMU terminated is a result, not a failure


def _list_cases(what: str, rows: list[dict], say: Callable[[dict], str]) -> None:
    """At most ten cases of one status on stderr, then how many more."""
    for r in rows[:10]:
        print(f"  {what} {r['case_id']}: {say(r)}", file=sys.stderr)
    if len(rows) > 10:
        print(f"  ... and {len(rows) - 10} more (see results.csv)", file=sys.stderr)


def _ended(row: dict) -> str:
    """How a terminated case ended, and whether its metrics window was covered."""
    text = f"by {row.get('terminated_by')!r} at t = {row.get('t_end')} s (fmi2Terminated)"
    if row.get("rms_deg[1]") is None and row.get("window_end") is not None:
        text += f"; no metrics: the run ended before the metrics window's end " \
                f"({row['window_end']} s)"
    return text


def _build(fmu_dir: Path) -> None:
    """Build (only what changed) the FMUs into ``fmu_dir`` once, before any case is sent."""
    # Imported here, as in ``robocosim build``: only the commands that build need the builder.
    from fmus.builder import BuildError, build_all

    try:
        build_all(fmu_dir)
    except BuildError as exc:
        raise RunError(f"building the FMUs into {fmu_dir} failed: {exc}") from exc
