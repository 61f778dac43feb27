"""The step study's write-up from given outcomes: notes per setting, the precision table, the
summary, the figure's continuous-time lines, REPORT.md's section (no co-simulation runs)."""

import json
import math

import pytest

from runner.study.ct_reference import CtReference
from runner.study.report import write_all
from runner.study.reproduce import RunOutcome, count_outcomes
from runner.study.stability_figure import draw_stability
from runner.study.stability_report import (
    precision_cells,
    precision_md,
    stability_md,
    stability_summary,
    step_notes,
)
from runner.study.stability_rows import stability_rows

ROWS = {r.label: r for r in stability_rows()}


def run(setting: str, case: int, h: float, rms=None, diverged_at: float | None = 0.01,
        status: str = "failed") -> RunOutcome:  # fmt: skip
    """A step-study outcome: bounded with per-joint ``rms`` (deg), else stopped."""
    ok = rms is not None
    return RunOutcome(
        case=case, controller=ROWS[setting].controller if setting in ROWS else "lnd",
        scenario=f"case{case}.toml", log_path=None, status="ok" if ok else status,
        error=None if ok else "boom", steps=10, sim_time=90.0 if ok else 0.01, wall_time=1.0,
        step=h, online=([2 * v for v in rms], list(rms)) if ok else None,
        diverged_at=None if ok else diverged_at, setting=setting, phase="step study",
    )  # fmt: skip


def refs(
    ndlc_case2: tuple[float, float, float] = (1e-5, 3e-6, 8e-5),
) -> dict[tuple[str, int], CtReference]:
    def ref(ctrl: str, case: int, rms: tuple[float, float, float]) -> CtReference:
        return CtReference(ctrl, case, f"{ctrl} ct", (10.0, 20.0), rms)

    return {("lnd", 1): ref("lnd", 1, (0.001, 0.001, 0.02)),
            ("lnd", 2): ref("lnd", 2, (0.09, 0.002, 0.23)),
            ("ndlc", 1): ref("ndlc", 1, (1e-6, 3e-6, 3e-5)),
            ("ndlc", 2): ref("ndlc", 2, ndlc_case2)}  # fmt: skip


def study() -> list[RunOutcome]:
    """PID bounded everywhere; NDLC bounded at 0.1 ms only; slow-sampling NDLC bounded to 2 ms
    in case 1 and to 1 ms in case 2."""
    out = []
    for case, pid in ((1, (0.6, 1.5, 4.4)), (2, (6.5, 1.5, 6.9))):
        for h in (1e-4, 1e-3, 2e-3):
            out.append(run("PID", case, h, pid))
        out += [run("NDLC", case, 1e-4, (1e-4, 3e-4, 2e-3 * case)),
                run("NDLC", case, 1e-3), run("NDLC", case, 2e-3)]
        out += [run("NDLC slow-sampling", case, 1e-4, (2e-4, 5e-4, 5e-3)),
                run("NDLC slow-sampling", case, 1e-3, (0.05 if case == 2 else 7e-4, 8e-3, 0.03)),
                run("NDLC slow-sampling", case, 2e-3, (0.015, 0.02, 0.11)) if case == 1
                else run("NDLC slow-sampling", case, 2e-3, diverged_at=14.96)]  # fmt: skip
    return out


def test_step_notes_are_per_setting_and_case():
    # the same controller and case: the shipped NDLC stops above 0.2 ms, the option row holds
    # 1 ms; its own row's 0.3 ms run stopping while 0.5 ms stayed bounded is not expected
    runs = [run("NDLC", 2, 2e-4, (1e-3,) * 3), run("NDLC", 2, 1e-3, diverged_at=0.003),
            run("NDLC slow-sampling", 2, 1e-3, (0.05,) * 3),
            run("NDLC slow-sampling", 2, 3e-4, diverged_at=None, status="failed"),
            run("NDLC slow-sampling", 2, 5e-4, (0.01,) * 3),
            run("NDLC slow-sampling", 2, 2e-3, diverged_at=14.96)]  # fmt: skip
    notes = step_notes(runs)
    assert notes[id(runs[1])] == ("diverged at t = 0.003 s, as expected for h > 0.2 ms", True)
    text, expected = notes[id(runs[3])]
    assert not expected and "failed at t = 0.01 s (boom)" in text
    assert "unexpected: h = 1 ms stayed bounded" in text
    assert notes[id(runs[5])] == ("diverged at t = 14.96 s, as expected for h > 1 ms", True)
    assert all(id(o) not in notes for o in (runs[0], runs[2], runs[4]))


def test_precision_cells_follow_the_outcomes():
    cells = {(c.setting, c.step): c for c in precision_cells(study())}
    slow1 = cells[("NDLC slow-sampling", 1e-3)]
    assert slow1.worst_rms_deg == 0.05 and slow1.where == (2, 1) and not slow1.unbounded
    # PID over the setting's RMS, smallest over joints and cases: case 2 joint 1, 6.5 / 0.05
    assert slow1.vs_pid == pytest.approx(min(0.6 / 7e-4, 1.5 / 8e-3, 4.4 / 0.03,
                                             6.5 / 0.05, 1.5 / 8e-3, 6.9 / 0.03))  # fmt: skip
    assert cells[("NDLC slow-sampling", 2e-3)].unbounded == (2,)
    assert math.isnan(cells[("NDLC slow-sampling", 2e-3)].worst_rms_deg)
    assert cells[("NDLC", 1e-3)].unbounded == (1, 2)
    assert cells[("NDLC", 1e-4)].where == (2, 3)
    assert math.isnan(cells[("PID", 1e-3)].vs_pid)  # PID against itself: no ratio


def test_precision_md_table_and_sentences():
    text = precision_md(study(), refs(), (80.0, 90.0))
    lines = text.splitlines()
    assert "| NDLC slow-sampling | 2 | unbounded (case 2) | | |" in lines
    assert "| NDLC slow-sampling | 1 | 0.05 | case 2, joint 1 | 130x |" in lines
    # the continuous-time line of each setting: its controller's worst joint over both cases
    assert "| NDLC slow-sampling | continuous time, [10, 20] s | 8e-05 | case 2, joint 3 | |" \
        in lines
    assert "| LND" not in text  # no LND run: no LND line, even with a reference
    sentence = next(ln for ln in lines if ln.startswith("- **NDLC slow-sampling**"))
    assert "up to h = 1 ms;" in sentence and "0.05 deg (case 2, joint 1)" in sentence
    assert "130x better than PID" in sentence and "8e-05 deg over [10, 20] s" in sentence
    pid = next(ln for ln in lines if ln.startswith("- **PID**"))
    assert "up to h = 2 ms (every h tried)" in pid and "6.9 deg" in pid
    nd = next(ln for ln in lines if ln.startswith("- **NDLC**"))
    assert "up to h = 0.1 ms;" in nd
    # bounded but worse than PID on a joint: said as such, not as "0.5x better"
    worse = [run("PID", c, 1e-3, (1.0, 1.0, 1.0)) for c in (1, 2)] + [
        run("NDLC", c, 1e-3, (0.1, 0.1, 2.0)) for c in (1, 2)]
    text = precision_md(worse, {}, (80.0, 90.0))
    nd = next(ln for ln in text.splitlines() if ln.startswith("- **NDLC**"))
    assert "worse than PID there on a joint (PID's RMS is 0.5x its)" in nd
    assert "better than PID" not in nd and "continuous time" not in text
    # bounded further than it is useful: the sentence also gives where it still beats PID
    mixed = worse + [run("PID", c, 1e-4, (1.0, 1.0, 1.0)) for c in (1, 2)] + [
        run("NDLC", c, 1e-4, (0.01, 0.01, 0.1)) for c in (1, 2)]
    text = precision_md(mixed, {}, (80.0, 90.0))
    nd = next(ln for ln in text.splitlines() if ln.startswith("- **NDLC**"))
    assert "up to h = 1 ms" in nd and "worse than PID there on a joint" in nd
    assert "better than PID on every joint up to h = 0.1 ms (worst RMS 0.1 deg, 10x better)" \
        in nd


def test_stability_md_has_settings_summary_and_notes(tmp_path):
    outcomes = study()
    text = stability_md(outcomes, tmp_path / "s.png", (80.0, 90.0), "every step", refs(),
                        ["A figure note."])  # fmt: skip
    slow = ROWS["NDLC slow-sampling"]
    assert f"| NDLC slow-sampling | NDLC | {slow.describe()} |" in text
    assert all(f"{name} = " in slow.describe() for name, _ in slow.params)
    lines = text.splitlines()
    assert "| NDLC slow-sampling | 2 | 1 |" in lines  # largest bounded h, case 1 and case 2
    assert "| NDLC | 0.1 | 0.1 |" in lines
    assert "diverged at t = 14.96 s, as expected for h > 1 ms" in text
    assert "## Which sampling rate for which precision" in text
    assert "A figure note." in text and "![errors versus step](s.png)" in text
    summary = stability_summary(outcomes)
    assert summary["largest_bounded_step"]["NDLC slow-sampling"] == {"1": 2e-3, "2": 1e-3}
    assert len(summary["runs"]) == len(outcomes)


def test_figure_draws_a_reference_per_controller_and_notes_the_rest():
    fig, notes = draw_stability(study(), ["PID", "NDLC", "NDLC slow-sampling"], ROWS,
                                refs(ndlc_case2=(0.0, 0.0, 0.0)), (80.0, 90.0))  # fmt: skip
    ax1, ax2 = fig.axes[:2]

    def reference_lines(ax):
        return {ln.get_label(): ln.get_ydata()[0] for ln in ax.get_lines()
                if "continuous time" in ln.get_label()}  # fmt: skip

    assert reference_lines(ax1) == {"NDLC continuous time, RMS over [10, 20] s": 3e-5}
    assert reference_lines(ax2) == {}  # 0 on a log axis: not drawn, and said so
    assert any("NDLC case 2" in n and "not drawn" in n for n in notes)
    assert any(n.startswith("PID: no continuous-time reference") for n in notes)
    styles = {ln.get_label(): ln.get_linestyle() for ln in ax1.get_lines()}
    assert styles["NDLC"] == "-" and styles["NDLC slow-sampling"] == "--"
    # no reference at all: nothing drawn, nothing noted (the caller says why); a setting
    # bounded nowhere has no curve but keeps its legend entry (its markers along the top)
    gone = [run("NDLC", c, 1e-3) for c in (1, 2)] + [run("PID", 1, 1e-3, (1.0, 1.0, 1.0))]
    fig, notes = draw_stability(gone, ["PID", "NDLC"], ROWS, {}, (80.0, 90.0))
    assert notes == [] and not reference_lines(fig.axes[0])
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend[:2] == ["PID", "NDLC"]


def test_counts_and_report_sections(tmp_path):
    outcomes = study()
    counts = count_outcomes(outcomes, outcomes)["step study"]
    assert counts == {"bounded": 13, "unbounded (as expected for larger h)": 5}
    summary = write_all(out_dir=tmp_path, outcomes=[], data={}, metrics={},
                        window=(80.0, 90.0), amplitude_outcomes=[], amplitudes=(),
                        stability_outcomes=outcomes, log_dir=tmp_path / "runs",
                        ct_reference={}, ct_note="No reference here.")  # fmt: skip
    report = (tmp_path / "REPORT.md").read_text()
    assert "## Which sampling rate for which precision" in report
    assert "| NDLC slow-sampling | 1 | 0.05 | case 2, joint 1 | 130x |" in report
    assert "No reference here." in (tmp_path / "stability.md").read_text()
    assert (tmp_path / "stability.png").stat().st_size > 0
    json.dumps(summary)  # summary.json takes it as it is
    assert summary["stability"]["largest_bounded_step"]["PID"] == {"1": 2e-3, "2": 2e-3}
