"""The continuous-time reference of the step study, read from ``results/analysis/ct_reference.csv``.

That file (written by ``results/analysis/ct_reference.py``) holds the tracking errors of the
closed loops with nothing sampled: the limit the sampled errors of the study approach as the
communication step h goes to 0. One entry is taken per controller and case:

- LND: its rows (the law is smooth); the tightest solver tolerance if there are several;
- NDLC: the rows with the shipped low-pass on the network's tau_c input (``tau_f, T = <s>``
  equal to ``NdlcParams().tau_c_filter``) and the smallest boundary layer of sgn
  (``sgn ~ tanh(s/<width>)``), the closest to the discontinuous law.

The file is part of the repository, not of the package: it is looked for next to the
``runner`` package, and an installation without the repository has none (the study then says
so instead of drawing the reference).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

from controller.params import NdlcParams
from runner.errors import InputError

#: Where the committed reference lives in a checkout (the repository root is the parent of the
#: ``runner`` package), whatever ``--out`` the study writes to.
CT_REFERENCE_CSV = Path(__file__).resolve().parents[2] / "results" / "analysis" / "ct_reference.csv"
#: How the study names it in its notes (relative to the repository root).
CT_REFERENCE_NAME = "results/analysis/ct_reference.csv"

_TAU_F = re.compile(r"tau_f, T = ([0-9.eE+-]+) s")
_WIDTH = re.compile(r"tanh\(s/([0-9.eE+-]+)\)")


@dataclass(frozen=True)
class CtReference:
    """One continuous-time run: its errors over its own window.

    Attributes
    ----------
    controller
        ``"lnd"`` or ``"ndlc"``.
    case
        The paper's case (1 or 2).
    setting
        The file's label of the run, e.g. ``"NDLC tau_f, T = 0.005 s, sgn ~ tanh(s/0.001)"``.
    window
        ``(start, end)`` s of its metrics (``[10, 20]`` s: the reference runs 20 s, not 90).
    rms_deg
        RMS of e = q - q_d over ``window`` per joint, degrees.
    """

    controller: str
    case: int
    setting: str
    window: tuple[float, float]
    rms_deg: tuple[float, float, float]

    @property
    def worst_rms_deg(self) -> float:
        """The largest RMS over the joints, degrees."""
        return max(self.rms_deg)

    @property
    def worst_joint(self) -> int:
        """The joint (1-based) of :attr:`worst_rms_deg`."""
        return 1 + self.rms_deg.index(self.worst_rms_deg)

    @property
    def window_text(self) -> str:
        """``[10, 20] s``."""
        return f"[{self.window[0]:g}, {self.window[1]:g}] s"


def _window(text: str, where: str) -> tuple[float, float]:
    a, _, b = text.partition("-")
    try:
        return float(a), float(b)
    except ValueError:
        raise InputError(f"{where}: window {text!r}: expected START-END in s, e.g. 10-20") from None


def _parse(path: Path) -> list[tuple[CtReference, float, float | None, float | None]]:
    """Every bounded row: the reference, its rtol, its tau_f T and its sgn width (if named)."""
    out = []
    with path.open(newline="") as fh:
        for n, rec in enumerate(csv.DictReader(fh), start=2):
            where = f"{CT_REFERENCE_NAME}, line {n}"
            if rec.get("bounded") != "yes":
                continue
            try:
                rms = tuple(float(rec[f"rms_deg_j{j}"]) for j in (1, 2, 3))
                ref = CtReference(controller=rec["controller"].strip().lower(),
                                  case=int(rec["case"]), setting=rec["setting"],
                                  window=_window(rec["window"], where),
                                  rms_deg=rms)  # type: ignore[arg-type]  # fmt: skip
                rtol = float(rec.get("rtol") or "nan")
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"{where}: not a continuous-time reference row ({exc})") from None
            tau_f = _TAU_F.search(ref.setting)
            width = _WIDTH.search(ref.setting)
            out.append((ref, rtol, float(tau_f.group(1)) if tau_f else None,
                        float(width.group(1)) if width else None))  # fmt: skip
    return out


def read_ct_reference(
    path: Path = CT_REFERENCE_CSV, cases: tuple[int, ...] = (1, 2)
) -> dict[tuple[str, int], CtReference]:
    """The reference per ``(controller, case)`` for LND and NDLC, chosen as the module says.

    Raises
    ------
    runner.errors.InputError
        The file lacks an LND row or an NDLC row with the shipped tau_c filter and a sgn
        width for one of ``cases``, or a row does not parse.
    """
    rows = _parse(path)
    shipped_filter = NdlcParams().tau_c_filter
    chosen: dict[tuple[str, int], CtReference] = {}
    missing = []
    for case in cases:
        lnd = [(rtol, r) for r, rtol, _, _ in rows if r.controller == "lnd" and r.case == case]
        ndlc = [(width, rtol, r) for r, rtol, tau_f, width in rows
                if r.controller == "ndlc" and r.case == case and width is not None
                and tau_f is not None and math.isclose(tau_f, shipped_filter)]  # fmt: skip
        if lnd:
            chosen[("lnd", case)] = min(lnd, key=lambda x: _nan_last(x[0]))[1]
        else:
            missing.append(f"an LND row of case {case}")
        if ndlc:
            chosen[("ndlc", case)] = min(ndlc, key=lambda x: (x[0], _nan_last(x[1])))[2]
        else:
            missing.append(f'an NDLC row of case {case} with "tau_f, T = {shipped_filter:g} s"'
                           ' (the shipped tau_c filter) and "sgn ~ tanh(s/WIDTH)"')  # fmt: skip
    if missing:
        raise InputError(f"{CT_REFERENCE_NAME} lacks the continuous-time reference of the step "
                         f"study (a bounded run): {'; '.join(missing)}")  # fmt: skip
    return chosen


def _nan_last(x: float) -> float:
    return math.inf if math.isnan(x) else x


def ct_reference_or_note(
    path: Path = CT_REFERENCE_CSV,
) -> tuple[dict[tuple[str, int], CtReference], str | None]:
    """:func:`read_ct_reference`, or ``({}, note)`` when the file is not there.

    Raises
    ------
    runner.errors.InputError
        As :func:`read_ct_reference`, for a file that is there but lacks the reference.
    """
    if not path.is_file():
        return {}, (f"No continuous-time reference: `{CT_REFERENCE_NAME}` is not in this "
                    "installation (it is part of the repository, not of the package).")  # fmt: skip
    return read_ct_reference(path), None
