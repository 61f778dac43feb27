"""Print the resolved system of a scenario (``robocosim inspect SCENARIO.toml``)."""

from __future__ import annotations

import os
import sys
from typing import TextIO

from runner.algorithm import feedthrough_outputs


def inspect_scenario(path: str | os.PathLike[str], out: TextIO | None = None) -> int:
    """Resolve a scenario and print instances, connections, order and timing.

    Returns 0; raises :class:`runner.errors.InputError` (exit 2) listing every problem.
    """
    from runner.scenario import load_scenario

    out = out or sys.stdout
    system = load_scenario(path).resolve()
    w = out.write
    w(f"scenario {path}\n")
    w(f"  time      {system.start_ns / 1e9:g} .. {system.stop_ns / 1e9:g} s, "
      f"step {system.step_ns / 1e9:g} s ({system.step_ns} ns), {system.n_steps} steps\n")
    w(f"  algorithm {system.algorithm}, order {' -> '.join(system.order)} "
      f"({system.order_source})\n")
    w("instances\n")
    for name in system.order:
        spec = system.instances[name]
        f = spec.fmu
        ins = [k for k in f.fields if f.fields[k][0].causality == "input"]
        outs = [k for k in f.fields if f.fields[k][0].causality == "output"]
        ft = sorted(feedthrough_outputs(f, name, system.connections))
        w(f"  {name}: {f.model_name}  {f.path}\n")
        w(f"      guid {f.guid}  sha256 {f.sha256[:16]}...\n")
        w(f"      inputs  {', '.join(ins) or '-'}\n")
        w(f"      outputs {', '.join(outs) or '-'}\n")
        if ft:
            w(f"      direct feedthrough (connected): {', '.join(ft)}\n")
        for k, v in spec.start_values.items():
            w(f"      set {k} = {v!r}\n")
    w("connections\n")
    for c in system.connections:
        w(f"  {c}\n")
    log = system.log
    w(f"logging\n  file {log.path or '-'}, every {log.decimation} step(s), {log.compression}\n")
    for inst, fields in log.fields.items():
        w(f"  /{inst}: {', '.join(fields)}\n")
    if system.limit_signals:
        w("events\n  joint limits: "
          + ", ".join(f"{i}.{v.name}" for i, v in system.limit_signals) + "\n")
    return 0
