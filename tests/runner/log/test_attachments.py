"""The scenario attached to a log: the file that was read, under a media type that says what it
is (MCAP attachments carry a ``media_type``): TOML as ``application/toml``, an SSD (XML) as
``application/xml``, the resolved scenario as ``application/json``.

Read with the ``mcap`` library's own reader, independently of robocosim's.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from runner.api import run

from ..conftest import cli
from .conftest import RUN_SYSTEM

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"


def attachments(log: Path) -> dict[str, tuple[str, bytes]]:
    from mcap.reader import make_reader

    with open(log, "rb") as f:
        return {a.name: (a.media_type, bytes(a.data))
                for a in make_reader(f).iter_attachments()}


@pytest.fixture
def toml_scenario(test_fmus: dict[str, Path], tmp_path: Path) -> Path:
    text = RUN_SYSTEM.replace("stop = 4.0", "stop = 0.1")
    for name, path in test_fmus.items():
        text = text.replace("{" + name + "}", path.as_posix())
    scen = tmp_path / "ramp.toml"
    scen.write_text(text)
    return scen


def _resolved_is_json(att: dict[str, tuple[str, bytes]]) -> None:
    media, data = att["resolved_scenario.json"]
    assert media == "application/json" and isinstance(json.loads(data), dict)


def test_a_toml_scenario_is_attached_as_toml(toml_scenario: Path, tmp_path: Path) -> None:
    r = run(toml_scenario, log=tmp_path / "t.mcap")
    assert r.ok, r.error
    att = attachments(tmp_path / "t.mcap")
    assert att["ramp.toml"] == ("application/toml", toml_scenario.read_bytes())
    _resolved_is_json(att)


def test_an_ssp_run_attaches_its_ssd_as_xml(toml_scenario: Path, tmp_path: Path) -> None:
    archive = tmp_path / "ramp.ssp"
    res = cli("ssp", str(toml_scenario), "-o", str(archive))
    assert res.returncode == 0, res.stderr
    with zipfile.ZipFile(archive) as zf:
        ssd = zf.read("SystemStructure.ssd")
        zf.extractall(tmp_path / "unpacked")
    for system, name in ((archive, "SystemStructure.ssd"),
                         (tmp_path / "unpacked" / "SystemStructure.ssd", "SystemStructure.ssd")):
        log = tmp_path / f"{system.suffix[1:]}.mcap"
        r = run(system, log=log)
        assert r.ok, r.error
        att = attachments(log)
        assert set(att) == {name, "resolved_scenario.json"}  # the SSD, not the archive
        media, data = att[name]
        assert media == "application/xml"
        assert ET.fromstring(data).tag == f"{{{SSD_NS}}}SystemStructureDescription"
        assert data == ssd  # the bytes that were read
        _resolved_is_json(att)
