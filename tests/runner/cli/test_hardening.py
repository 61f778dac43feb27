"""Hostile and careless input on the command line: a clear one-line error, the documented exit
status, no traceback, and no input or pre-existing file changed (hashed before and after)."""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]
BIG = "9" * 400


def _hashes(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.is_symlink():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def robocosim(*args: str | Path, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "runner.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, errors="replace", timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(REPO)})


def refused(res: subprocess.CompletedProcess, code: int, *words: str) -> None:
    """Exit ``code``, one line on stderr naming ``words``, no traceback."""
    assert res.returncode == code, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def work(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with a short scenario, its FMUs, a finished log and a sweep file."""
    d = tmp_path_factory.mktemp("hardening")
    fmus = d / "fmus"
    fmus.mkdir()
    for p in built_fmus.values():
        shutil.copy(p, fmus / p.name)
    text = (REPO / "scenarios" / "case1_pid.toml").read_text()
    text = text.replace("stop = 90.0", "stop = 0.05").replace('"case1_pid.mcap"', '"log.mcap"')
    (d / "s.toml").write_text(text)
    res = robocosim("run", "s.toml", "--fmu-dir", fmus, cwd=d)
    assert res.returncode == 0, res.stderr
    (d / "sweep.toml").write_text(
        '[sweep]\nname = "w"\nscenario = "s.toml"\n'
        '[[parameter]]\nname = "ctrl.kp[3]"\nvalues = [400.0, 500.0]\n')
    return d


@pytest.fixture
def unchanged(work: Path):
    before = _hashes(work)
    yield work
    after = _hashes(work)
    assert {k: v for k, v in after.items() if k in before} == before, "a file changed"
    extra = set(after) - set(before)
    assert not extra, f"new files: {sorted(extra)}"


FMU = ["--fmu-dir", "fmus"]


# ---------------------------------------------------------------- outputs clobbering inputs
@pytest.mark.parametrize(("args", "words"), [
    (["run", "s.toml", *FMU, "-o", "s.toml"], ["input of this command"]),
    (["run", "s.toml", *FMU, "-o", "fmus/Robot3Dof.fmu"], ["input of this command"]),
    (["run", "s.toml", *FMU, "-o", "link-to-scenario"], ["input of this command"]),
    (["run", "s.toml", *FMU, "-o", "fmus"], ["is a folder"]),
    (["export", "log.mcap", "-o", "log.mcap"], ["input of this command"]),
    (["export", "log.mcap", "-o", "link-to-log"], ["input of this command"]),
    (["export", "log.mcap", "-o", "fmus"], ["is a folder"]),
    (["export", "log.mcap", "-o", "table.mcap"], ["use .csv"]),
    (["plot", "log.mcap", "plant.q", "-o", "fig.mcap"], ["cannot write a .mcap figure"]),
    (["plot", "log.mcap", "plant.q", "-o", "fmus"], ["is a folder"]),
    (["replay", "log.mcap", "--instance", "ctrl", "-o", "log.mcap"], ["input of this command"]),
    (["replay", "log.mcap", "--instance", "ctrl", "-o", "fmus"], ["is a folder"]),
    (["build", "--out", "s.toml"], ["not a folder"]),
    (["reproduce", "--out", "s.toml"], ["not a folder"]),
    (["sweep", "sweep.toml", "--no-build", *FMU, "--out", "sweep.toml"], ["not a folder"]),
])
def test_an_output_never_replaces_an_input_or_a_folder(unchanged: Path, args, words) -> None:
    for name, target in (("link-to-scenario", "s.toml"), ("link-to-log", "log.mcap")):
        if not (unchanged / name).is_symlink():
            (unchanged / name).symlink_to(target)
    refused(robocosim(*args, cwd=unchanged), 2, *words)


@pytest.mark.parametrize(("args", "words"), [
    (["run", "s.toml", *FMU, "-o", "-"], ["-o -", "standard output", "-o run.mcap"]),
    (["replay", "log.mcap", "--instance", "ctrl", "-o", "-"], ["-o -", "-o replay.mcap"]),
    (["plot", "log.mcap", "plant.q", "-o", "-"], ["-o -", "-o fig.png"]),
    (["ssp", "s.toml", *FMU, "-o", "-"], ["-o -", "-o system.ssp"]),
    (["export", "log.mcap", "--format", "parquet", "-o", "-"], ["-o -", "--format csv"]),
    (["build", "--out", "-"], ["--out -", "folder name"]),
    (["reproduce", "--out", "-"], ["--out -", "folder name"]),
    (["reproduce", "--runs", "-"], ["--runs -", "folder name"]),
    (["sweep", "sweep.toml", "--no-build", *FMU, "--out", "-"], ["--out -", "folder name"]),
])
def test_standard_output_where_it_cannot_go_is_refused(unchanged: Path, args, words) -> None:
    """``-`` means standard output: refused, saying what to give, where the output is a log, a
    figure, an archive, a Parquet file or a folder; never a file named ``-``."""
    res = robocosim(*args, cwd=unchanged)
    refused(res, 2, *words)
    assert res.stdout == ""


def test_a_device_is_written_in_place_not_replaced(work: Path) -> None:
    res = robocosim("export", "log.mcap", "-o", "/dev/null", cwd=work)
    assert res.returncode == 0 and "Traceback" not in res.stderr, res.stderr
    assert Path("/dev/null").is_char_device()
    fifo = work / "fifo.csv"
    os.mkfifo(fifo)
    try:
        reader = subprocess.Popen(["cat", str(fifo)], stdout=subprocess.PIPE)
        res = robocosim("export", "log.mcap", "-o", fifo, cwd=work)
        data = reader.communicate(timeout=60)[0]
        assert res.returncode == 0, res.stderr
        assert data.startswith(b"\"time\"") and fifo.is_fifo()
    finally:
        fifo.unlink()


def test_a_log_being_written_is_not_written_by_a_second_run(unchanged: Path) -> None:
    with open(unchanged / "log.mcap", "rb") as held:  # as a running writer holds it
        fcntl.flock(held, fcntl.LOCK_EX)
        res = robocosim("run", "s.toml", *FMU, "-o", "log.mcap", cwd=unchanged)
    refused(res, 2, "another process is writing this file")


def test_reproduce_logs_default_under_its_out_folder(tmp_path: Path, monkeypatch) -> None:
    import runner.study.reproduce as study
    from runner.cli import main

    seen = {}

    def fake(**kw):
        seen.update(kw)
        return {"runs": [], "counts": {}, "timing": "timing.md"}

    monkeypatch.setattr(study, "reproduce", fake)
    assert main(["reproduce", "--stop-time", "2", "--out", str(tmp_path / "smoke")]) == 0
    assert seen["runs_dir"] == tmp_path / "smoke" / "runs"
    assert main(["reproduce", "--out", str(tmp_path / "a"), "--runs", str(tmp_path / "r")]) == 0
    assert seen["runs_dir"] == tmp_path / "r"


# ---------------------------------------------------------------- limits and bad numbers
def test_limits(unchanged: Path) -> None:
    refused(robocosim("run", "/dev/zero", cwd=unchanged), 2, "larger than")
    refused(robocosim("run", "fmus", cwd=unchanged), 2, "is a folder")
    deep = unchanged / "deep.toml"
    deep.write_text("a = " + "[" * 500 + "]" * 500 + "\n")
    try:
        refused(robocosim("run", deep, cwd=unchanged), 2, "nested too deeply")
    finally:
        deep.unlink()


def test_many_problems_are_counted_not_all_printed(unchanged: Path) -> None:
    sets = [a for i in range(60) for a in ("--set", f"nope{i}.x=1")]
    res = robocosim("run", "s.toml", *FMU, *sets, cwd=unchanged)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 21 and lines[-1] == "... and 40 more", lines[-3:]


@pytest.mark.parametrize(("edit", "args", "words"), [
    (("stop = 0.05", f"stop = {BIG}"), [], ["400-digit integer"]),
    (("stop = 0.05", "stop = 1e308"), [], ["int64 nanosecond range"]),
    (("start = 0.0", "start = 1e10"), [], ["int64 nanosecond range"]),
    (None, ["--set", f"plant.q0=[{BIG}, 0, 0]"], ["400-digit integer"]),
    (None, ["--decimation", BIG], ["--decimation", "between 1 and 2^31"]),
    (None, ["--stop-time", "inf"], ["must be finite"]),
    (None, ["--step", "nan"], ["must be finite"]),
    (("[logging]", "[[logging]]"), ["--decimation", "2"], ["[[logging]]"]),
    (("[simulation]", "[[simulation]]"), ["--stop-time", "1"], ["[[simulation]]"]),
    (("[instances.ctrl]", '[instances."ctrl\\n"]'), [], ["ctrl"]),
])
def test_bad_numbers_and_shapes_are_refused(unchanged: Path, edit, args, words) -> None:
    scenario = unchanged / "s.toml"
    target = scenario
    if edit is not None:
        target = unchanged / "bad.toml"
        text = scenario.read_text()
        assert edit[0] in text
        target.write_text(text.replace(edit[0], edit[1]))
    try:
        res = robocosim("run", target, *FMU, "--no-log", *args, cwd=unchanged)
        assert res.returncode == 2, res.stderr
        assert "Traceback" not in res.stderr
        assert all(w in res.stderr for w in words), res.stderr
    finally:
        if target != scenario:
            target.unlink()


@pytest.mark.parametrize(("body", "words"), [
    ('[[parameter]]\nname = "ctrl.kp[3]"\nrange = { start = 1.0, stop = 2.0, num = '
     "100000000000 }\n", ["num must be an integer from 1 to 1,000,000"]),
    ('[[parameter]]\nname = "ctrl.kp[3]"\nvalues = [' + BIG + "]\n", ["400-digit integer"]),
    ('[[parameter]]\nname = "ctrl.kp[3]"\nrange = { start = 1.0, stop = 2.0, num = 1000 }\n'
     '[[parameter]]\nname = "ctrl.kp[2]"\nrange = { start = 1.0, stop = 2.0, num = 1001 }\n',
     ["expands to 1,001,000 cases"]),
])
def test_sweep_sizes_and_numbers_are_limited(unchanged: Path, body, words) -> None:
    f = unchanged / "big_sweep.toml"
    f.write_text('[sweep]\nname = "b"\nscenario = "s.toml"\n' + body)
    try:
        res = robocosim("sweep", f, "--no-build", *FMU, "--dry-run", cwd=unchanged)
        assert res.returncode == 2, res.stderr
        assert "Traceback" not in res.stderr
        assert all(w in res.stderr for w in words), res.stderr
    finally:
        f.unlink()


def test_a_scenario_folder_that_is_not_utf8_works(work: Path, tmp_path: Path) -> None:
    odd = Path(os.fsdecode(bytes(tmp_path) + b"/caf\xe9"))
    odd.mkdir()
    shutil.copy(work / "s.toml", odd / "s.toml")
    res = robocosim("run", odd / "s.toml", "--fmu-dir", work / "fmus", "-o", odd / "x.mcap",
                    cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    info = robocosim("info", odd / "x.mcap", cwd=tmp_path)
    assert info.returncode == 0 and "finished" in info.stdout, info.stdout + info.stderr


# ---------------------------------------------------------------- signals
@pytest.mark.parametrize(("sig", "code", "label"), [
    (signal.SIGTERM, 143, "SIGTERM"),
    (signal.SIGHUP, 129, "SIGHUP"),
    (signal.SIGINT, 130, "Ctrl-C"),
])
def test_a_signal_stops_a_run_with_a_finished_log(work: Path, tmp_path: Path, sig, code,
                                                   label) -> None:
    log = tmp_path / "sig.mcap"
    p = subprocess.Popen([sys.executable, "-m", "runner.cli", "run", "s.toml", *FMU,
                          "--stop-time", "60", "-o", str(log)], cwd=work,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    deadline = time.monotonic() + 60
    while (not log.exists() or log.stat().st_size < 20000) and time.monotonic() < deadline:
        time.sleep(0.1)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    assert "Traceback" not in err and f"interrupted ({label})" in err
    from runner.log.reader import LogReader

    r = LogReader(log)
    assert r.metadata()["robocosim.result"]["status"] == "interrupted"
    assert label in r.metadata()["robocosim.result"]["error"]


def test_sweep_metrics_need_enough_samples_in_the_window(built_fmus, tmp_path: Path) -> None:
    from runner.sweep.case import MIN_WINDOW_SAMPLES, run_case
    from runner.sweep.config import load_sweep

    f = tmp_path / "stops.toml"
    f.write_text(f'[sweep]\nname = "stops"\nscenario = "{REPO / "scenarios" / "case1_pid.toml"}"'
                 '\nstep = 1e-3\nwindow = [0.25, 0.5]\ndecimation = 10\n'
                 '[[parameter]]\nname = "simulation.stop"\nvalues = [0.25, 0.254, 0.5]\n')
    spec = load_sweep(f)
    spec.fmu_dir = next(iter(built_fmus.values())).parent
    recs = {c.stop: run_case(c) for c in spec.cases(tmp_path / "out")}
    assert recs[0.5]["status"] == "ok" and recs[0.5]["samples"] >= MIN_WINDOW_SAMPLES
    for stop in (0.25, 0.254):  # 1 and 5 samples in the window
        assert recs[stop]["status"] == "failed", recs[stop]
        assert "sample(s) in the metrics window" in recs[stop]["error"]
        assert "rms_deg[1]" not in recs[stop]


@pytest.mark.parametrize("window", ["0:inf", "0:1e300", "-1e300:1"])
def test_a_window_out_of_range_is_refused(unchanged: Path, window: str) -> None:
    res = robocosim("metrics", "log.mcap", f"--window={window}", cwd=unchanged)
    refused(res, 2, "--window")
