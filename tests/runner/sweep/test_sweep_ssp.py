"""Sweeps whose base scenario is an SSP system (an ``.ssp`` archive or an ``.ssd`` file).

The archive is written by ``robocosim ssp`` from a paper scenario; running it gives the same
values as running the TOML, bit for bit (README, "SSP"), so a sweep case of the archive, of its
SSD and of the TOML must give the same metrics for the same overrides.
"""

from __future__ import annotations

import csv
import subprocess
import sys
import zipfile
from pathlib import Path

from runner.sweep.config import load_sweep

REPO = Path(__file__).resolve().parents[3]
SCENARIO = REPO / "scenarios" / "case1_pid.toml"
GAINS = (400.0, 500.0)


def robocosim(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "runner.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)


def sweep_text(*scenarios: Path) -> str:
    names = ", ".join(f'"{s.as_posix()}"' for s in scenarios)
    return f"""\
[sweep]
scenario = [{names}]
stop = 0.2
step = 1e-3
window = [0.1, 0.2]

[[parameter]]
name = "ctrl.kp[3]"
values = {list(GAINS)}
"""


def export_ssp(fmu_dir: Path, out: Path, *sets: str) -> None:
    extra = [a for s in sets for a in ("--set", s)]
    res = robocosim("ssp", SCENARIO, "--fmu-dir", fmu_dir, *extra, "-o", out, cwd=out.parent)
    assert res.returncode == 0, res.stderr


def metrics(row: dict[str, str]) -> list[str]:
    return [row[f"{m}_deg[{j}]"] for m in ("ma", "rms") for j in (1, 2, 3)]


def test_a_sweep_runs_an_ssp_archive_and_an_ssd_as_its_toml(built_fmus: dict[str, Path],
                                                            tmp_path: Path) -> None:
    fmu_dir = next(iter(built_fmus.values())).parent
    archive = tmp_path / "case1.ssp"
    export_ssp(fmu_dir, archive)
    unpacked = tmp_path / "unpacked"
    with zipfile.ZipFile(archive) as zf:
        zf.extractall(unpacked)
    ssd = unpacked / "SystemStructure.ssd"
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(sweep_text(SCENARIO, archive, ssd))
    out = tmp_path / "out"
    cmd = ["sweep", sweep, "--no-build", "--fmu-dir", fmu_dir, "--workers", "1", "--out", out,
           "--no-progress"]
    res = robocosim(*cmd, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "6 cases: 6 ok, 0 failed (6 run now, 0 already done)" in res.stdout
    with (out / "results.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    by = {(r["scenario"], float(r["param:ctrl.kp[3]"])): r for r in rows}
    for kp in GAINS:
        toml, ssp, from_ssd = (by[(name, kp)] for name in ("case1_pid", "case1",
                                                          "SystemStructure"))
        assert toml["status"] == ssp["status"] == from_ssd["status"] == "ok"
        assert metrics(ssp) == metrics(toml) == metrics(from_ssd)  # bit for bit
        assert ssp["fmus"] == toml["fmus"]  # the same FMUs (by hash), from inside the archive
    assert metrics(by[("case1", GAINS[0])]) != metrics(by[("case1", GAINS[1])])
    # the archive is unpacked once, in the output folder; the same command resumes
    assert [p.name for p in (out / "ssp").iterdir()] == [f"case1-{_sha12(archive)}"]
    again = robocosim(*cmd, cwd=tmp_path)
    assert again.returncode == 0 and "(0 run now, 6 already done)" in again.stdout


def test_a_changed_archive_gets_new_cases_the_toml_keeps_its_own(built_fmus: dict[str, Path],
                                                                 tmp_path: Path) -> None:
    fmu_dir = next(iter(built_fmus.values())).parent
    archive = tmp_path / "case1.ssp"
    export_ssp(fmu_dir, archive)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(sweep_text(SCENARIO, archive))
    before = load_sweep(sweep).cases(tmp_path / "out")
    export_ssp(fmu_dir, archive, "plant.q0=[0.1, 0.0, 0.0]")
    after = load_sweep(sweep).cases(tmp_path / "out")
    for b, a in zip(before, after, strict=True):
        if b.scenario == str(SCENARIO):
            assert a.case_id == b.case_id and not a.load_from
        else:
            assert a.case_id != b.case_id and a.load_from != b.load_from
    assert not (tmp_path / "out").exists()  # expanding the cases writes nothing


def _sha12(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]
