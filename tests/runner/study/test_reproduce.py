"""End-to-end ``robocosim reproduce --stability`` on a short horizon, through FMUs and master."""

import contextlib
import csv
import io
import json
import math

import pytest

from controller.params import NdlcParams, changed_fields
from runner.cli import main
from runner.study.stability_rows import stability_rows


@pytest.fixture(scope="module")
def short_study(built_fmus, tmp_path_factory):
    out = tmp_path_factory.mktemp("results")
    runs = out / "runs"
    fmu_dir = next(iter(built_fmus.values())).parent
    # the step study on two steps: the scenarios' own (the shipped settings' entries are the
    # main runs) and one at which the shipped LND and NDLC diverge within milliseconds
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main([
            "reproduce", "--stop-time", "1", "--window", "0.5:1", "--out", str(out),
            "--runs", str(runs), "--fmu-dir", str(fmu_dir), "--jobs", "2",
            "--stability", "--steps", "1e-4,2e-3",
        ])  # fmt: skip
    (out / "printed.txt").write_text(printed.getvalue())
    return code, out, runs


def test_reproduce_writes_every_result(short_study):
    code, out, runs = short_study
    assert code == 0
    for name in ("table3.md", "table3.csv", "REPORT.md", "amplitude.md",
                 "fig_errors_case1.png", "fig_outputs_case2.png",
                 "fig_ndlc_estimates_case2.png", "fig_torques_case2.png"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert len(list(runs.glob("*.mcap"))) == 6
    # machine-dependent timing goes next to the logs, not among the results (no --record-timing)
    assert (runs / "timing.md").stat().st_size > 0
    assert not (out / "timing.md").exists()
    report = (out / "REPORT.md").read_text()
    assert "NDLC has the best RMS error" in report and "decreases over time" in report


def test_table_matches_metrics_command_on_the_logs(short_study, capsys):
    _, out, runs = short_study
    with (out / "table3.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * 3 * 3 * 2
    cell = {(r["case"], r["controller"], r["metric"], r["joint"]): float(r["ours_deg"])
            for r in rows}  # fmt: skip
    capsys.readouterr()
    assert main(["metrics", str(runs / "case2_ndlc.mcap"), "--window", "0.5:1", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    for j in range(3):
        assert m["rms_deg"][j] == cell[("2", "ndlc", "RMS", str(j + 1))]
        assert m["ma_deg"][j] == cell[("2", "ndlc", "MA", str(j + 1))]
        paper = float(next(r for r in rows if r["case"] == "2" and r["controller"] == "ndlc"
                           and r["metric"] == "MA" and r["joint"] == str(j + 1))["paper_deg"])
        assert math.isfinite(paper)


def test_window_beyond_horizon_is_bad_input(tmp_path):
    assert main(["reproduce", "--stop-time", "1", "--window", "80:90", "--out",
                 str(tmp_path)]) == 2  # fmt: skip


def test_step_study_rows_and_counts(short_study):
    _, out, _ = short_study
    stab = json.loads((out / "summary.json").read_text())["stability"]
    rows = [r.label for r in stability_rows()]
    # every row, case and step once; the option rows carry their parameters
    cells = [(r["setting"], r["case"], r["step"]) for r in stab["runs"]]
    assert sorted(cells) == sorted((s, c, h) for s in rows for c in (1, 2) for h in (1e-4, 2e-3))
    slow = [r for r in stab["runs"] if r["setting"] == "NDLC slow-sampling"]
    preset = changed_fields(NdlcParams.slow_sampling())
    assert all(r["overrides"] == {f"ctrl.{k}": v for k, v in preset.items()} for r in slow)
    largest = stab["largest_bounded_step"]
    assert largest["NDLC"] == {"1": 1e-4, "2": 1e-4}
    assert largest["NDLC slow-sampling"] == {"1": 2e-3, "2": 2e-3}
    text = (out / "stability.md").read_text()
    assert "| NDLC slow-sampling | 2 | 2 |" in text.splitlines()
    assert "continuous time, [10, 20] s" in text
    assert "## Which sampling rate for which precision" in (out / "REPORT.md").read_text()
    # the count line: the runs the step study ran itself (20 cells less the 6 main runs); the
    # shipped LND and NDLC stop at 2 ms in both cases, as expected
    last = (out / "printed.txt").read_text().strip().splitlines()[-1]
    assert "step study: 10 bounded, 4 unbounded (as expected for larger h)" in last, last
