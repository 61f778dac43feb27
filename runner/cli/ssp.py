"""``robocosim ssp SCENARIO -o system.ssp``: export a scenario's system as an SSP archive.

The scenario is resolved first (every check of ``robocosim run``), with the same overrides
(``--set``, ``--stop-time``, ``--step``, ``--algorithm``, ``--decimation``, ``--fmu-dir``), so
the archive holds exactly the system that ``robocosim run`` would run. ``robocosim run
system.ssp`` runs it again; libcosim and other SSP tools read it too (see docs/ssp.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from runner.errors import InputError

NAME = "ssp"
HELP = "export a scenario's system as an SSP archive (.ssp)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``robocosim ssp``."""
    parser.add_argument("scenario", help="scenario file (TOML, or an .ssp/.ssd to re-export)")
    parser.add_argument("-o", "--output", metavar="SYSTEM.ssp", required=True,
                        help="the SSP archive to write")
    parser.add_argument("--name", help="the system's name (default: the output file's stem)")
    parser.add_argument("--set", dest="sets", action="append", default=[],
                        metavar="INST.VAR=VALUE",
                        help="override a parameter or start value (TOML value; repeatable)")
    parser.add_argument("--stop-time", type=float, metavar="T", help="stop time (s)")
    parser.add_argument("--step", type=float, metavar="H", help="communication step (s)")
    parser.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"],
                        help="co-simulation algorithm")
    parser.add_argument("--decimation", type=int, metavar="N", help="log every N-th step")
    parser.add_argument("--fmu-dir", metavar="DIR",
                        help="folder where FMU names (fmu = \"Robot3Dof\") are looked up")


def run(args: argparse.Namespace) -> int:
    """Resolve, export, print what was written; 0 ok, 2 bad input."""
    from runner.cli.scenario_options import apply_scenario_options
    from runner.files import refuse_stdout
    from runner.log.header import package_version
    from runner.system.scenario import load_scenario
    from runner.system.ssp_export import export_ssp

    refuse_stdout(args.output, "-o", "an SSP archive is a zip file, which needs a file",
                  "give a file name, e.g. -o system.ssp")
    out = Path(args.output)
    if out.suffix.lower() != ".ssp":
        raise InputError(f"{out}: the output must be an .ssp file")
    sc = load_scenario(args.scenario)
    problems = apply_scenario_options(sc, args)
    sc.log_file = None  # an SSP carries no log file name
    try:
        system = sc.resolve()
    except InputError as exc:
        raise InputError(problems + exc.problems) from None
    if problems:
        raise InputError(problems)
    description = sc.data.get("description")
    res = export_ssp(system, out, name=args.name,
                     description=description if isinstance(description, str) else None,
                     generator=f"robocosim {package_version('robocosim')}")
    print(f"wrote {res.path}: {res.components} components, {res.connections} connections, "
          f"{res.parameters} parameter values, FMUs {', '.join(res.fmus)}")
    return 0
