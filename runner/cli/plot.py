"""``robocosim plot LOG.mcap SIGNAL ...``: time plots with units, angles in degrees."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "plot"
HELP = "plot log signals over time"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robocosim plot``."""
    parser.add_argument("log", type=Path, help="an MCAP log")
    parser.add_argument("signals", nargs="+", metavar="SIGNAL",
                        help="INSTANCE.VARIABLE names or globs (plant.q, ctrl.tau[1], 'plant.*')")
    parser.add_argument("--window", default=None, metavar="A:B", help="time window (s)")
    parser.add_argument("--radians", action="store_true", help="keep angles in radians")
    parser.add_argument("-o", "--out", type=Path, default=None,
                        help="figure file (default: LOG stem + .png)")


def run(args: argparse.Namespace) -> int:
    """Plot and print the figure's path."""
    from runner.files import refuse_stdout
    from runner.tools.plot import plot

    refuse_stdout(args.out, "-o", "a figure is written to a file (its suffix says the format)",
                  "give a file name, e.g. -o fig.png")
    res = plot(args.log, args.signals, out=args.out, window=args.window,
               degrees=not args.radians)
    for note in res.notes:
        print(f"note: {note}")
    print(f"wrote {res.path} ({len(res.columns)} signals, {res.rows} samples)")
    return 0
