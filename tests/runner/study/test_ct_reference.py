"""The continuous-time reference of the step study: which rows of the file it takes, and what
happens when the file or its rows are missing."""

import pytest

from runner.errors import InputError
from runner.study.ct_reference import (
    CT_REFERENCE_CSV,
    ct_reference_or_note,
    read_ct_reference,
)

HEADER = "controller,case,setting,bounded,window,rtol,rms_deg_j1,rms_deg_j2,rms_deg_j3\n"


def _csv(tmp_path, *lines: str):
    path = tmp_path / "ct.csv"
    path.write_text(HEADER + "".join(line + "\n" for line in lines))
    return path


LND = ['LND,{c},LND (C.1)-(C.4),yes,10-20,1e-06,0.1,0.2,0.3',
       'LND,{c},LND (C.1)-(C.4),yes,10-20,1e-08,0.1,0.2,0.25']  # fmt: skip
NDLC = ['NDLC,{c},"NDLC tau_f, T = 0.005 s, sgn ~ tanh(s/0.01)",yes,10-20,1e-06,1,1,1',
        'NDLC,{c},"NDLC tau_f, T = 0.005 s, sgn ~ tanh(s/0.001)",yes,10-20,1e-06,1e-5,2e-5,4e-5',
        'NDLC,{c},"NDLC tau_c loop solved, sgn ~ tanh(s/0.0001)",yes,1-2,1e-06,9,9,9',
        'NDLC,{c},"NDLC tau_f, T = 0.002 s, sgn ~ tanh(s/0.0001)",yes,10-20,1e-06,8,8,8',
        'NDLC,{c},"NDLC tau_f, T = 0.005 s, sgn ~ tanh(s/0.0001)",no,10-20,1e-6,7,7,7']  # fmt: skip


def test_takes_the_smallest_width_with_the_shipped_filter_and_the_tightest_lnd(tmp_path):
    path = _csv(tmp_path, *(ln.format(c=c) for c in (1, 2) for ln in LND + NDLC))
    refs = read_ct_reference(path)
    nd = refs[("ndlc", 2)]
    # not the loop-solved row, nor another filter, nor an unbounded run, though narrower
    assert nd.setting.endswith("tanh(s/0.001)") and nd.worst_rms_deg == 4e-5
    assert nd.window == (10.0, 20.0) and nd.worst_joint == 3 and nd.window_text == "[10, 20] s"
    assert refs[("lnd", 1)].rms_deg == (0.1, 0.2, 0.25)  # rtol 1e-8 over 1e-6


def test_a_file_without_the_ndlc_row_is_a_clear_error(tmp_path):
    path = _csv(tmp_path, *(ln.format(c=c) for c in (1, 2) for ln in LND + NDLC[2:]))
    with pytest.raises(InputError, match=r'an NDLC row of case 1 with "tau_f, T = 0.005 s"'):
        read_ct_reference(path)
    with pytest.raises(InputError, match="line 2"):
        read_ct_reference(_csv(tmp_path, "LND,one,x,yes,10-20,1e-6,1,1,1"))


def test_a_missing_file_is_a_note_not_an_error(tmp_path):
    refs, note = ct_reference_or_note(tmp_path / "absent.csv")
    assert refs == {} and "results/analysis/ct_reference.csv" in note
    assert str(tmp_path) not in note


def test_the_committed_file_has_the_reference():
    if not CT_REFERENCE_CSV.is_file():
        pytest.skip("not a checkout of the repository")
    refs, note = ct_reference_or_note()
    assert note is None and set(refs) == {(k, c) for k in ("lnd", "ndlc") for c in (1, 2)}
    assert all(r.worst_rms_deg > 0 for r in refs.values())
