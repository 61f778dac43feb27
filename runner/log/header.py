"""The log's description: channels and their fields, the run and FMU metadata records."""

from __future__ import annotations

import functools
import json
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np

from runner.log.writer import channel_schema
from runner.master.observers import ExecutionView
from runner.system.model import System
from runner.system.scenario import is_ssp
from runner.system.ssp_import import SSD_NAME

#: Media types of the scenario file attached to a log. TOML has its registered type; an SSD
#: is XML (RFC 7303: ``application/xml``, which every viewer shows as text). The SSP
#: standard's ``application/x-ssp-definition`` names an SSD as a component's type, not as a
#: file's content type.
TOML_MEDIA_TYPE = "application/toml"
SSD_MEDIA_TYPE = "application/xml"
JSON_MEDIA_TYPE = "application/json"


def scenario_attachment(sysm: System) -> tuple[str, str, bytes] | None:
    """The scenario file as it was read: ``(name, media type, bytes)``, or ``None`` if none.

    A TOML scenario is attached under its file name; an SSP system as its SSD, the XML text
    that was read (an ``.ssp`` archive's ``SystemStructure.ssd``, not the archive itself).
    """
    if not sysm.scenario_text:
        return None
    data = sysm.scenario_text.encode()
    path = sysm.scenario_path
    if path is None:
        return "scenario.toml", TOML_MEDIA_TYPE, data
    if path.suffix.lower() == ".ssp":
        return SSD_NAME, SSD_MEDIA_TYPE, data
    if is_ssp(path):
        return path.name, SSD_MEDIA_TYPE, data
    return path.name, TOML_MEDIA_TYPE, data


def log_header(ex: ExecutionView, path: Path, compression: str) -> dict[str, Any]:
    """Everything the MCAP writer needs: channels, fields and their slots, metadata."""
    sysm = ex.system
    channels = []
    for name in sysm.order:
        if name not in sysm.log.fields:
            continue
        spec = sysm.instances[name]
        iface = spec.fmu
        fields = []
        for key in sysm.log.fields[name]:
            vs = iface.lookup(key) or []
            vs = [v for v in vs if v.name in ex.layout.slots[name]]
            if not vs:
                continue
            json_type = {"Real": "number", "Boolean": "boolean"}.get(vs[0].type, "integer")
            fields.append({
                "key": key,
                "n": len(vs),
                "vector": len(vs) > 1 or vs[0].index is not None,
                "json": json_type,
                "causality": vs[0].causality,
                "unit": vs[0].unit,
                "description": vs[0].description,
                "slots": [ex.layout.slots[name][v.name] for v in vs],
            })
        channels.append({
            "topic": f"/{name}",
            "instance": name,
            "model": iface.model_name,
            "fields": fields,
            "schema": channel_schema(name, iface.model_name, fields),
        })
    metadata = [("robocosim.run", run_metadata(sysm)),
                ("robocosim.scenario", {"resolved": ex.resolved_json(),
                                        "path": str(sysm.scenario_path or "")})]
    for name in sysm.order:
        spec = sysm.instances[name]
        metadata.append((f"robocosim.fmu.{name}", {
            "instance": name,
            "path": str(spec.fmu.path),
            "model_name": spec.fmu.model_name,
            "guid": spec.fmu.guid,
            "sha256": spec.fmu.sha256,
            "generation_tool": spec.fmu.generation_tool or "",
            "start_values": json.dumps(spec.start_values),
        }))
    return {
        "path": str(path),
        "compression": compression,
        "rows_channel": sysm.log.rows_channel,
        "library": f"robocosim {package_version('robocosim')}",
        "n_state": len(ex.layout),
        "channels": channels,
        "metadata": metadata,
    }

def run_metadata(s: System) -> dict[str, str]:
    """The ``robocosim.run`` metadata record: versions, time grid, order, parameters, FMUs."""
    return {
        "robocosim_version": package_version("robocosim"),
        "fmpy_version": package_version("fmpy"),
        "mcap_version": package_version("mcap"),
        "numpy_version": np.__version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "algorithm": s.algorithm,
        "order": json.dumps(s.order),
        "order_source": s.order_source,
        "start": repr(s.start_ns / 1e9),
        "stop": repr(s.stop_ns / 1e9),
        "step": repr(s.step_ns / 1e9),
        "step_ns": str(s.step_ns),
        "decimation": str(s.log.decimation),
        "connections": json.dumps([str(c) for c in s.connections]),
        "parameters": json.dumps({n: i.start_values for n, i in s.instances.items()}),
        "guids": json.dumps({n: i.fmu.guid for n, i in s.instances.items()}),
        "sha256": json.dumps({n: i.fmu.sha256 for n, i in s.instances.items()}),
        **({"strings": json.dumps([f"{n}.{v}" for n, vs in s.log.strings.items() for v in vs])}
           if s.log.strings else {}),
    }


@functools.cache
def package_version(dist: str) -> str:
    """The installed version of distribution ``dist`` (``"unknown"`` if it is not installed);
    read once per process, since every run's log header names them."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"
