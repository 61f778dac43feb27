"""The write-up of the communication-step study: ``stability.md`` and its precision table.

Every table and sentence is computed from the runs' outcomes (:class:`RunOutcome
<runner.study.reproduce.RunOutcome>`: ``setting``, ``controller``, ``case``, ``step``,
``status``, ``online`` = (MA, RMS) per joint in degrees, ``diverged_at``); the rows and their
order are those of :mod:`runner.study.stability_rows`. Steps are in seconds inside and in
milliseconds in the text; errors are in degrees, as Table 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runner.study.ct_reference import CT_REFERENCE_NAME, CtReference
from runner.study.markdown import fmt_number, md_cell
from runner.study.paper import CASES
from runner.study.stability_rows import StabilityRow, stability_rows


def _ms(h: float) -> str:
    return f"{h * 1e3:g}"


def step_notes(outcomes) -> dict[int, tuple[str, bool]]:
    """A note per run of the step study that did not reach its stop time, by ``id``.

    Each note comes with whether that stop was expected.

    A run that stopped at an ``h`` above the largest bounded step of its setting and case
    (every larger step stopped too) is an expected result of the study; any other is flagged.
    """
    notes: dict[int, tuple[str, bool]] = {}
    by_cell: dict[tuple[str, int], list] = {}
    for o in outcomes:
        by_cell.setdefault((o.setting, o.case), []).append(o)
    for runs in by_cell.values():
        bounded = [o.step for o in runs if o.status == "ok"]
        largest = max(bounded, default=None)
        for o in runs:
            if o.status == "ok":
                continue
            if o.diverged_at is not None:
                what = f"diverged at t = {o.diverged_at:.6g} s"
            else:
                what = f"{o.status} at t = {o.sim_time:.6g} s ({o.error})"
            if largest is None:
                why, expected = ", as at every step tried", True
            elif o.step > largest:
                why, expected = f", as expected for h > {_ms(largest)} ms", True
            else:
                why, expected = f"; unexpected: h = {_ms(largest)} ms stayed bounded", False
            notes[id(o)] = (what + why, expected)
    return notes


def settings_in_order(outcomes, rows: tuple[StabilityRow, ...] | None = None) -> list[str]:
    """The settings of ``outcomes``: those of ``rows`` in their order, then any other."""
    present = list(dict.fromkeys(o.setting for o in outcomes))
    known = [r.label for r in (rows if rows is not None else stability_rows())]
    return [s for s in known if s in present] + [s for s in present if s not in known]


def largest_bounded(outcomes) -> dict[tuple[str, int], float]:
    """The largest bounded step (s) per ``(setting, case)`` that has one."""
    out: dict[tuple[str, int], float] = {}
    for o in outcomes:
        if o.status == "ok":
            key = (o.setting, o.case)
            out[key] = max(out.get(key, 0.0), o.step)
    return out


def _rms(o) -> list[float] | None:
    """The per-joint RMS (deg) of a bounded run that measured it, else None."""
    if o is None or o.status != "ok" or o.online is None:
        return None
    return [float(v) for v in o.online[1]]


@dataclass(frozen=True)
class Precision:
    """One cell of "which sampling rate for which precision": a setting at a step h.

    Attributes
    ----------
    setting, step
        The row label and h (s).
    worst_rms_deg
        The largest RMS over the joints and the cases, degrees; NaN if not bounded in each.
    where
        ``(case, joint)`` of ``worst_rms_deg``.
    unbounded
        The cases in which the run did not stay bounded (or was not run).
    vs_pid
        PID's RMS over this setting's RMS at the same h, smallest over the joints and the
        cases (how many times better than PID on its least improved joint); NaN if PID was not
        bounded at that h in both cases.
    """

    setting: str
    step: float
    worst_rms_deg: float
    where: tuple[int, int] | None
    unbounded: tuple[int, ...]
    vs_pid: float


def precision_cells(outcomes, pid_setting: str | None = "PID") -> list[Precision]:
    """A :class:`Precision` per setting and step of ``outcomes``, in table order."""
    by = {(o.setting, o.case, o.step): o for o in outcomes}
    steps_of: dict[str, list[float]] = {}
    for o in outcomes:
        steps_of.setdefault(o.setting, []).append(o.step)
    cells = []
    for setting in settings_in_order(outcomes):
        for h in sorted(set(steps_of[setting])):
            rms = {c: _rms(by.get((setting, c, h))) for c in CASES}
            unbounded = tuple(c for c in CASES if rms[c] is None)
            worst, where = math.nan, None
            if not unbounded:
                worst, where = max((v, (c, j + 1)) for c in CASES for j, v in enumerate(rms[c]))
            ratio = math.nan
            pid = {c: _rms(by.get((pid_setting, c, h))) for c in CASES}
            if setting != pid_setting and not unbounded and all(pid.values()):
                pairs = [(p, r) for c in CASES for p, r in zip(pid[c], rms[c], strict=True)]
                ratio = min(p / r if r > 0 else math.inf for p, r in pairs)
            cells.append(Precision(setting=setting, step=h, worst_rms_deg=worst, where=where,
                                   unbounded=unbounded, vs_pid=ratio))  # fmt: skip
    return cells


def _ratio(x: float) -> str:
    if not math.isfinite(x):
        return "—"
    return f"{x:.3g}x" if x < 1e3 else f"{x:.2e}x"


def precision_md(
    outcomes,
    refs: dict[tuple[str, int], CtReference],
    window: tuple[float, float],
    rows: tuple[StabilityRow, ...] | None = None,
) -> str:
    """The table "which sampling rate for which precision" and one sentence per setting.

    Per setting and h: the worst joint's RMS over both cases (or the cases where the run was
    unbounded) and how many times better than PID that is at the same h; then the setting's
    continuous-time reference (``refs``, worst joint over both cases), if its controller has
    one.
    """
    rows = rows if rows is not None else stability_rows()
    controller_of = {r.label: r.controller for r in rows}
    controller_of.update({o.setting: o.controller for o in outcomes})
    pid = next((r.label for r in rows if r.controller == "pid" and r.shipped), None)
    cells = precision_cells(outcomes, pid)
    span = f"[{window[0]:g}, {window[1]:g}] s"
    lines = [
        f"Worst joint's RMS of e = q - q_d over {span}, both cases, per setting and "
        "communication step h; *vs PID*: PID's RMS over the setting's at the same h, the "
        "smallest over joints and cases (how many times better than PID on its least improved "
        "joint)."
        + (" The last line of a setting is its continuous-time reference (nothing sampled, "
           f"`{CT_REFERENCE_NAME}`), over that run's own window." if refs else "")
        + "\n",
        f"| setting | h (ms) | worst RMS e, {span}, both cases (deg) | case, joint | vs PID |",
        "|---|---|---|---|---|",
    ]
    sentences = []
    for setting in settings_in_order(outcomes, rows):
        mine = [c for c in cells if c.setting == setting]
        for c in mine:
            if c.unbounded:
                which = ", ".join(str(n) for n in c.unbounded)
                lines.append(f"| {setting} | {_ms(c.step)} | unbounded (case {which}) | | |")
            else:
                lines.append(f"| {setting} | {_ms(c.step)} | {fmt_number(c.worst_rms_deg)} | "
                             f"case {c.where[0]}, joint {c.where[1]} | {_ratio(c.vs_pid)} |")
        ref = _worst_ref(refs, controller_of.get(setting, ""))
        if ref is not None:
            lines.append(f"| {setting} | continuous time, {ref.window_text} | "
                         f"{fmt_number(ref.worst_rms_deg)} | case {ref.case}, joint "
                         f"{ref.worst_joint} | |")  # fmt: skip
        sentences.append(_sentence(setting, mine, ref))
    return "\n".join(lines) + "\n\n" + "\n".join(sentences) + "\n"


def _worst_ref(refs: dict[tuple[str, int], CtReference], controller: str) -> CtReference | None:
    mine = [refs[(controller, c)] for c in CASES if (controller, c) in refs]
    return max(mine, key=lambda r: r.worst_rms_deg) if mine else None


def _sentence(setting: str, cells: list[Precision], ref: CtReference | None) -> str:
    both = [c for c in cells if not c.unbounded]
    if not both:
        text = f"- **{setting}**: not bounded in both cases at any h tried"
    else:
        best = max(both, key=lambda c: c.step)
        text = (f"- **{setting}**: bounded in both cases up to h = {_ms(best.step)} ms"
                f"{' (every h tried)' if len(both) == len(cells) else ''}; worst RMS there "
                f"{fmt_number(best.worst_rms_deg)} deg (case {best.where[0]}, joint "
                f"{best.where[1]})")  # fmt: skip
        if math.isfinite(best.vs_pid) and best.vs_pid >= 1.0:
            text += f", {_ratio(best.vs_pid)} better than PID at that h"
        elif math.isfinite(best.vs_pid):
            text += (f", worse than PID there on a joint (PID's RMS is {best.vs_pid:.3g}x"
                     " its)")  # fmt: skip
            better = [c for c in both if math.isfinite(c.vs_pid) and c.vs_pid >= 1.0]
            if better:
                use = max(better, key=lambda c: c.step)
                text += (f"; better than PID on every joint up to h = {_ms(use.step)} ms"
                         f" (worst RMS {fmt_number(use.worst_rms_deg)} deg,"
                         f" {_ratio(use.vs_pid)} better)")  # fmt: skip
        below = [c for c in cells if c.unbounded and c.step < best.step]
        if below:
            text += (", though unbounded at h = " + ", ".join(
                f"{_ms(c.step)} ms (case {', '.join(map(str, c.unbounded))})" for c in below))
    if ref is not None:
        text += (f"; continuous time: {fmt_number(ref.worst_rms_deg)} deg over "
                 f"{ref.window_text}")  # fmt: skip
    return text + "."


def stability_md(
    outcomes,
    figure: Path,
    window: tuple[float, float],
    sampling: str,
    refs: dict[tuple[str, int], CtReference],
    figure_notes: list[str],
    rows: tuple[StabilityRow, ...] | None = None,
) -> str:
    """``stability.md``: the settings, every run, the largest bounded step, the precision table.

    ``figure`` is the figure's file (drawn by :func:`runner.study.stability_figure.plot_stability`),
    ``figure_notes`` what it could not draw.
    """
    rows = rows if rows is not None else stability_rows()
    notes = step_notes(outcomes)
    order = settings_in_order(outcomes, rows)
    by_label = {r.label: r for r in rows}
    lines = [
        "# Communication-step study: largest bounded step per setting\n",
        "Each setting, both cases, at each communication step h: bounded means the run "
        "reached its stop time with |q| <= 2 pi rad and |dq| <= 1000 rad/s throughout; a run "
        "that left that region was stopped there. "
        f"Errors: RMS and MA of e = q - q_d over [{window[0]:g}, {window[1]:g}] s in degrees, "
        f"joints 1/2/3, {sampling}: the same samples and formula as Table 3 "
        "(`table3.md`, from the logs), measured online during each run (the shipped settings "
        "at the scenarios' own step are the main runs).\n",
        "| setting | controller FMU | parameters set on its instance |",
        "|---|---|---|",
    ]
    for s in order:
        row = by_label.get(s)
        what = row.describe() if row is not None else "—"
        ctrl = row.controller if row is not None else next(o.controller for o in outcomes
                                                           if o.setting == s)  # fmt: skip
        lines.append(f"| {s} | {ctrl.upper()} | {md_cell(what)} |")
    lines += [
        "",
        "| setting | case | h (ms) | bounded | RMS e (deg) | MA e (deg) | note |",
        "|---|---|---|---|---|---|---|",
    ]
    rank = {s: i for i, s in enumerate(order)}
    for o in sorted(outcomes, key=lambda o: (rank[o.setting], o.case, o.step)):
        bounded = o.status == "ok"
        rms = ma = "—"
        if bounded and o.online is not None:
            rms = "/".join(fmt_number(v) for v in o.online[1])
            ma = "/".join(fmt_number(v) for v in o.online[0])
        note = md_cell(notes.get(id(o), ("", True))[0])
        lines.append(f"| {o.setting} | {o.case} | {_ms(o.step)} | "
                     f"{'yes' if bounded else 'no'} | {rms} | {ma} | {note} |")  # fmt: skip
    largest = largest_bounded(outcomes)
    lines += ["", "| setting | case 1: largest bounded h (ms) | case 2 |", "|---|---|---|"]
    for s in order:
        cells = [_ms(largest[(s, c)]) if (s, c) in largest else "none" for c in CASES]
        lines.append(f"| {s} | {' | '.join(cells)} |")
    lines += ["", "## Which sampling rate for which precision\n",
              precision_md(outcomes, refs, window, rows)]  # fmt: skip
    lines.append(f"![errors versus step]({figure.name})\n")
    span = f"[{window[0]:g}, {window[1]:g}] s"
    caption = (f"Worst-joint RMS error over {span} versus h, one curve per setting (option "
               "settings dashed, in their controller's colour); runs that did not stay bounded "
               "are marked along the top, one line of markers per setting.")  # fmt: skip
    if refs:
        caption += (" Dotted horizontal lines: the continuous-time reference of each "
                    "controller, worst joint, over that run's own window (given in the "
                    f"legend), not over {span}.")  # fmt: skip
    lines.append(caption + "".join(f" {n}" for n in figure_notes) + "\n")
    return "\n".join(lines)


def stability_summary(outcomes) -> dict[str, Any]:
    """What ``summary.json`` records of the step study: every run and the largest bounded h."""
    largest = largest_bounded(outcomes)
    order = settings_in_order(outcomes)
    runs = [
        {"setting": o.setting, "controller": o.controller, "case": o.case, "step": o.step,
         "overrides": dict(o.overrides), "status": o.status, "diverged_at": o.diverged_at,
         "rms_deg": _rms(o)}
        for o in outcomes
    ]  # fmt: skip
    return {
        "runs": runs,
        "largest_bounded_step": {s: {str(c): largest.get((s, c)) for c in CASES} for s in order},
    }
