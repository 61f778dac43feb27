"""Sweep cases that an FMU ends early (FMI 2.0 section 4.2.3): status ``terminated``.

A terminated run is no failure (``robocosim run`` exits 0) and did not reach its stop time
either, so a sweep counts it apart from both. The paper's case 1 runs with one more instance,
``RcsCTerminate`` (``fmu_sources/c``): asked to step past its ``stop_at`` it returns
fmi2Discard and, with ``terminate`` true, fmi2Terminated; with ``terminate`` false the Discard
is a failure.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

from runner.sweep.report import read_results, summary, summary_markdown

REPO = Path(__file__).resolve().parents[3]
STOP_AT = (1.0, 0.15, 0.07)  # past the stop time; after the metrics window; inside it


def test_terminated_cases_are_counted_apart_from_ok_and_failed(
        built_fmus: dict[str, Path], c_fmus: dict[str, Path], tmp_path: Path) -> None:
    fmu_dir = next(iter(built_fmus.values())).parent
    scen = tmp_path / "case1_pid_stop.toml"
    scen.write_text((REPO / "scenarios" / "case1_pid.toml").read_text()
                    + f'\n[instances.t]\nfmu = "{c_fmus["RcsCTerminate"].as_posix()}"\n')
    sweep = tmp_path / "stop.toml"
    sweep.write_text(f"""\
[sweep]
scenario = "{scen.as_posix()}"
stop = 0.2
step = 1e-3
window = [0.05, 0.1]

[[parameter]]
name = "t.stop_at"
values = {list(STOP_AT)}

[[parameter]]
name = "t.terminate"
values = [true, false]
""")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "runner.cli", "sweep", str(sweep), "--no-build", "--fmu-dir",
           str(fmu_dir), "--workers", "1", "--out", str(out), "--no-progress"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    # some case failed: exit 1 (README: 0 all ok, 1 some case failed); terminated ones did not
    assert res.returncode == 1, res.stderr
    assert "6 cases: 2 ok, 2 terminated, 2 failed (6 run now, 0 already done)" in res.stdout
    assert res.stderr.count("  terminated case") == 2 and res.stderr.count("  failed case") == 2
    with (out / "results.csv").open(newline="") as f:
        rows = {(float(r["param:t.stop_at"]), r["param:t.terminate"]): r
                for r in csv.DictReader(f)}
    for terminate in ("True", "False"):
        assert rows[(1.0, terminate)]["status"] == "ok"
        assert float(rows[(1.0, terminate)]["rms_deg[1]"]) > 0
    for stop_at in STOP_AT[1:]:
        ended = rows[(stop_at, "True")]
        assert ended["status"] == "terminated" and ended["terminated_by"] == "t"
        assert ended["error"] == ""
        # the run ends at the last communication point the FMU did not refuse to pass
        assert stop_at - 1e-3 < float(ended["t_end"]) <= stop_at + 1e-12  # h = 1 ms
        assert float(ended["last_successful_time"]) == stop_at
        refused = rows[(stop_at, "False")]
        assert refused["status"] == "failed" and "did not terminate" in refused["error"]
    # metrics only over a whole window: the run that ended after it has them, the same as the
    # run that reached its stop time (the plant is the same up to there); inside it, none
    after, inside = rows[(0.15, "True")], rows[(0.07, "True")]
    for m in ("ma_deg[1]", "rms_deg[3]"):
        assert after[m] == rows[(1.0, "True")][m] and inside[m] == ""
    assert "no metrics: the run ended before the metrics window's end" in res.stderr

    # --retry-failed re-runs the failed cases only: a terminated case is a result
    again = subprocess.run([*cmd, "--retry-failed"], capture_output=True, text=True,
                           cwd=tmp_path, timeout=300)
    assert "(2 run now, 4 already done)" in again.stdout, again.stderr

    # the report counts them too
    table = summary(read_results(out / "results.csv"))
    assert [(t["ok"], t["terminated"], t["failed"]) for t in table] == [(2, 2, 2)] * 3
    assert "| ok / terminated / failed |" in summary_markdown(table)
    assert "| 2 / 2 / 2 |" in summary_markdown(table)
