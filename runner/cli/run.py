"""``robocosim run SCENARIO``: run a co-simulation scenario and log it to MCAP."""

from __future__ import annotations

import argparse
import sys

from runner import proc
from runner.errors import InputError, RunError

NAME = "run"
HELP = "run a co-simulation scenario and log it to MCAP"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robocosim run``."""
    parser.add_argument("scenario", help="scenario file (TOML), or an SSP system (.ssp, .ssd)")
    parser.add_argument("-o", "--output", metavar="FILE",
                        help="MCAP log file (default: the scenario's [logging] file); a name "
                        "ending in .csv or .parquet writes the result table instead of a log")
    parser.add_argument("--no-log", action="store_true", help="do not write a log")
    parser.add_argument("--set", dest="sets", action="append", default=[],
                        metavar="INST.VAR=VALUE",
                        help="override a parameter or start value (TOML value; repeatable)")
    parser.add_argument("--start-time", type=float, metavar="T", help="start time (s)")
    parser.add_argument("--stop-time", type=float, metavar="T", help="stop time (s)")
    parser.add_argument("--step", type=float, metavar="H", help="communication step (s)")
    parser.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"],
                        help="co-simulation algorithm")
    parser.add_argument("--decimation", type=int, metavar="N", help="log every N-th step")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="folder where FMU names (fmu = \"Robot3Dof\") are looked up")
    parser.add_argument("--in-process-writer", action="store_true",
                        help="write the log from the master process (debugging)")


def run(args: argparse.Namespace) -> int:
    """Run; print a one-line summary; 0 ok, 1 failed mid-way, 2 bad input, 130 Ctrl-C."""
    from pathlib import Path

    from runner.api import run as run_scenario
    from runner.cli.scenario_options import apply_scenario_options
    from runner.files import check_output, check_unlocked, refuse_stdout
    from runner.system.scenario import load_scenario
    from runner.tools.table_run import TableRecorder, table_format

    # the summary line is printed on standard output: a log or table there would be mixed
    # with it (and an MCAP log is written in place, under a lock)
    refuse_stdout(args.output, "-o", "robocosim run prints its summary there",
                  "give a file name (-o run.mcap, or -o run.csv for the result table), then "
                  "robocosim export run.mcap -o - writes the log's signals as CSV to standard "
                  "output")
    sc = load_scenario(args.scenario)
    problems = apply_scenario_options(sc, args)
    table = args.output if args.output is not None and table_format(args.output) else None
    if args.no_log or table:
        sc.log_file = None
    elif args.output is not None:
        sc.log_file = args.output
    if problems:
        try:
            sc.resolve()
        except InputError as exc:
            problems.extend(exc.problems)
        raise InputError(problems)
    system = sc.resolve()
    inputs = [args.scenario, *(spec.fmu.path for spec in system.instances.values())]
    if system.log.path is not None:  # never the scenario or an FMU of this run
        option = "-o" if args.output else "[logging] file"
        check_output(system.log.path, inputs, option)
        check_unlocked(system.log.path, option)
    if table:
        check_output(Path(table), inputs, "-o")
    recorder = TableRecorder(system, table) if table else None
    result = run_scenario(system, progress=None, writer_process=not args.in_process_writer,
                          observers=[recorder] if recorder else None)
    print(result.summary())
    if recorder is not None:
        print(f"table: {recorder.file} ({recorder.rows} rows, {len(recorder.columns) + 1} "
              "columns)")
    if result.status == "failed":
        raise RunError(result.error or "run failed")
    if result.status == "interrupted":
        print(f"robocosim run: {result.error}; the log is complete up to "
              f"t = {result.t_end:.9g} s", file=sys.stderr)
        return proc.stop_exit_code()
    return 0
