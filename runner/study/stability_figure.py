"""``stability.png``: the step study's worst-joint RMS error versus the communication step.

One panel per case, one curve per setting (its controller's colour; option settings dashed),
the runs that did not stay bounded marked along the top (one line of markers per setting), and
the continuous-time reference of each controller as a dotted horizontal line.
"""

from __future__ import annotations

import math
from pathlib import Path

from runner.study.ct_reference import CtReference
from runner.study.figures import COLORS
from runner.study.paper import CASES
from runner.study.stability_rows import StabilityRow

#: Markers of the settings, in table order (a curve is told apart without its colour).
MARKERS = ("o", "s", "D", "^", "v", "P", "X", "*")
#: Height (axes fraction) of the top line of unbounded markers, and the gap between lines.
TOP, GAP = 0.97, 0.045


def _headroom(ax, n_lines: int) -> None:
    """Raise the top of the (shared, log) y axis so that the lines of unbounded markers sit
    above every curve instead of on them."""
    lo, hi = ax.get_ylim()
    if not (0 < lo < hi):
        return
    band = 1.0 - (TOP - GAP * n_lines)  # axes fraction the markers take, from the top
    decades = math.log10(hi / lo)
    ax.set_ylim(lo, hi * 10 ** (decades * band / (1.0 - band)))


def plot_stability(
    outcomes,
    settings: list[str],
    rows: dict[str, StabilityRow],
    refs: dict[tuple[str, int], CtReference],
    window: tuple[float, float],
    path: Path,
) -> list[str]:
    """Draw the figure (:func:`draw_stability`) into ``path``; return its notes."""
    import matplotlib.pyplot as plt

    fig, notes = draw_stability(outcomes, settings, rows, refs, window)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return notes


def draw_stability(
    outcomes,
    settings: list[str],
    rows: dict[str, StabilityRow],
    refs: dict[tuple[str, int], CtReference],
    window: tuple[float, float],
):
    """The figure, and a note per reference line it could not draw.

    Parameters
    ----------
    outcomes
        The step study's runs (``setting``, ``controller``, ``case``, ``step``, ``status``,
        ``online``).
    settings
        The settings to draw, in legend order.
    rows
        Their definitions by label (a setting without one is drawn as a shipped one).
    refs
        The continuous-time reference per ``(controller, case)``; empty: none is drawn and
        none is noted (the caller says why there is none).
    window
        The window (s) of the sampled errors, for the axis label.

    Returns
    -------
    tuple
        The :class:`matplotlib.figure.Figure` (one axes per case) and the notes.
    """
    import matplotlib.pyplot as plt

    notes: list[str] = []
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), sharey=True)
    controller_of = {o.setting: o.controller for o in outcomes}
    controllers = list(dict.fromkeys(controller_of[s] for s in settings if s in controller_of))
    for ax, case in zip(axes, CASES, strict=True):
        for i, s in enumerate(settings):
            ctrl = controller_of.get(s)
            if ctrl is None:
                continue
            row = rows.get(s)
            style = {"color": COLORS.get(ctrl, "k"), "marker": MARKERS[i % len(MARKERS)]}
            runs = [o for o in outcomes if o.setting == s and o.case == case]
            pts = sorted((o.step, max(o.online[1])) for o in runs
                         if o.status == "ok" and o.online)  # fmt: skip
            if pts:
                ax.plot([p[0] * 1e3 for p in pts], [p[1] for p in pts], label=s,
                        linestyle="--" if row is not None and not row.shipped else "-",
                        **style)  # fmt: skip
            gone = sorted(o.step for o in runs if o.status != "ok")
            if gone:
                # unbounded runs have no error: marked along the top edge, one line of markers
                # per setting, hollow, in the setting's colour and marker
                ax.scatter([h * 1e3 for h in gone], [TOP - GAP * i] * len(gone),
                           marker=style["marker"], s=40, facecolors="none",
                           edgecolors=style["color"], clip_on=False,
                           transform=ax.get_xaxis_transform(), zorder=3)  # fmt: skip
        for ctrl in controllers:
            ref = refs.get((ctrl, case))
            if ref is None:
                if refs and case == CASES[0]:
                    notes.append(f"{ctrl.upper()}: no continuous-time reference (none in the "
                                 "file), no line.")  # fmt: skip
                continue
            y = ref.worst_rms_deg
            if not (math.isfinite(y) and y > 0):
                # a log axis cannot show it
                notes.append(f"{ctrl.upper()} case {case}: continuous-time reference "
                             f"{y:g} deg not drawn (not positive).")  # fmt: skip
                continue
            ax.axhline(y, color=COLORS.get(ctrl, "k"), linestyle=":", linewidth=1.6,
                       label=f"{ctrl.upper()} continuous time, RMS over {ref.window_text}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        # the steps tried as the ticks, written as numbers (a log axis over less than a decade
        # would write 2 x 10^0)
        ticks = sorted({o.step * 1e3 for o in outcomes})
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.set_xticks([], minor=True)
        ax.set(xlabel="communication step h (ms)", title=f"case {case}")
        ax.grid(alpha=0.3, which="both")
    _headroom(axes[0], len(settings))
    axes[0].set_ylabel(f"worst-joint RMS error over [{window[0]:g}, {window[1]:g}] s (deg)")
    # every setting in table order (one that was bounded nowhere has only its markers along
    # the top, and needs its entry all the same), then the reference lines, each once
    handles, labels = [], []
    for i, s in enumerate(settings):
        if s in controller_of:
            row = rows.get(s)
            handles.append(plt.Line2D([], [], color=COLORS.get(controller_of[s], "k"),
                                      marker=MARKERS[i % len(MARKERS)],
                                      linestyle="--" if row is not None and not row.shipped
                                      else "-"))  # fmt: skip
            labels.append(s)
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    handles.append(plt.Line2D([], [], color="gray", marker="o", markerfacecolor="none",
                              linestyle="none"))  # fmt: skip
    labels.append("diverged or failed (hollow, along the top)")
    fig.legend(handles, labels, loc="center right", frameon=False, fontsize="small")
    fig.tight_layout(rect=(0, 0, 0.72, 1))
    return fig, notes
