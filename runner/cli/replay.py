"""``robocosim replay LOG.mcap --instance NAME``: re-drive one FMU open-loop with a log's inputs."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "replay"
HELP = "re-drive one FMU open-loop with a log's inputs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robocosim replay``."""
    parser.add_argument("log", type=Path, help="a full-rate MCAP log of a run")
    parser.add_argument("--instance", required=True, help="the instance to replay (e.g. ctrl)")
    parser.add_argument("--fmu", type=Path, default=None,
                        help="drive this .fmu instead of the recorded one")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="NAME.VAR=VALUE",
                        help="change a parameter (TOML value; repeatable), e.g. ctrl.kp[1]=800")
    parser.add_argument("-o", "--out", type=Path, default=None,
                        help="write recorded, replayed and deviation signals to this MCAP file")
    parser.add_argument("--tolerance", type=float, default=None,
                        help="max abs deviation allowed per output; exit 1 above it (default "
                             "0: bit-exact; with --set the deviation is the result and only "
                             "an explicit --tolerance makes it an error)")


def run(args: argparse.Namespace) -> int:
    """Replay, print the deviation table; exit 1 when an output exceeds the tolerance.

    With ``--set`` and no ``--tolerance`` the user asked for the effect of a change: the
    deviation is reported and the exit status is 0.
    """
    from runner.files import check_output, check_unlocked, refuse_stdout
    from runner.tools.replay import replay

    refuse_stdout(args.out, "-o", "replay prints its deviation table there and writes an MCAP "
                  "file", "give a file name, e.g. -o replay.mcap")
    if args.out is not None:  # never the log read or the FMU driven; never a folder
        check_output(args.out, [p for p in (args.log, args.fmu) if p is not None])
        check_unlocked(args.out)
    what_if = bool(args.overrides) and args.tolerance is None
    tolerance = 0.0 if args.tolerance is None else args.tolerance
    res = replay(args.log, args.instance, fmu=args.fmu, overrides=args.overrides,
                 out=args.out, tolerance=tolerance)
    for note in res.notes:
        print(f"note: {note}")
    order = {"gauss-seidel": "Gauss-Seidel", "jacobi": "Jacobi"}.get(res.algorithm,
                                                                     res.algorithm)
    print(f"replayed {res.instance} ({res.fmu.name}) over {res.steps} steps "
          f"to t = {res.t_end:.9g} s with the recorded {order} call order")
    print(res.table(flag=not what_if))
    if res.out_path is not None:
        print(f"wrote {res.out_path}")
    if what_if:
        print(f"effect of --set: largest deviation {res.max_abs:.6g} (pass --tolerance to "
              "make a deviation above it an error)")
        return 0
    bad = res.exceeded
    if bad:
        print(f"{len(bad)} output(s) deviate by more than the tolerance {tolerance:g} "
              f"(largest {res.max_abs:.6g})")
        return 1
    print(f"all outputs within tolerance {tolerance:g} (largest deviation {res.max_abs:.6g})")
    return 0
