"""``robocosim export LOG.mcap --format csv|parquet``: log signals as a table (fmpy's layout).

``-o -`` writes the CSV table to standard output (notes go to standard error then, and no
"wrote" line is printed, so that the output is the table alone).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "export"
HELP = "export log signals to CSV or Parquet"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robocosim export``."""
    parser.add_argument("log", type=Path, help="an MCAP log")
    parser.add_argument("--format", choices=("csv", "parquet"), default="csv",
                        help="output format (default csv)")
    parser.add_argument("--signals", nargs="+", default=None, metavar="GLOB",
                        help="signals to export: names or globs over INSTANCE.VARIABLE "
                        "(plant.q, 'ctrl.*', '*.tau[2]'); default all")
    parser.add_argument("--window", default=None, metavar="A:B",
                        help="time window in seconds, both ends included (e.g. 80:90)")
    parser.add_argument("-o", "--out", default=None,
                        help="output file (default: the log's name with .csv/.parquet); "
                        "'-' writes CSV to standard output")


def run(args: argparse.Namespace) -> int:
    """Export and print what was written."""
    from runner.tools.export import export

    res = export(args.log, args.format, args.signals, args.window, args.out)
    for note in res.notes:  # on stderr when stdout holds the table
        print(f"note: {note}", file=sys.stdout if res.path is not None else sys.stderr)
    if res.path is None:
        return 0
    span = "" if res.t_first is None else f", t = {res.t_first:.9g}..{res.t_last:.9g} s"
    print(f"wrote {res.path}: {res.rows} rows x {len(res.columns)} signals + time{span}")
    return 0
