"""FMI 2.0 behaviour of the native (C) FMUs: validation, FMU states, errors, logging, memory.

Checked against the FMI 2.0 standard and against the pythonfmu FMU of the same model (same
variables). Every refused call must return fmi2Error with a message naming what was wrong,
and the instance must go on as if the call had not happened.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

NAMES = ("Robot3Dof", "SineSource", "PidController", "LndController", "NdlcController")
CHECK_SOURCE = Path(__file__).parent / "c_host" / "native_check.c"

# model -> (step size, a set of inputs to feed every step)
INPUTS: dict[str, tuple[float, dict[str, float]]] = {
    "Robot3Dof": (1e-3, {"tau[1]": 3.0, "tau[2]": 20.0, "tau[3]": -4.0, "tau_d[3]": 1.5}),
    "SineSource": (1e-3, {}),
    "PidController": (1e-3, {"q[1]": 0.1, "qd[2]": 0.2, "dq[3]": 0.3}),
    "LndController": (1e-4, {"q[1]": 0.05, "qd[2]": 0.1, "dqd[3]": 0.2}),
    "NdlcController": (1e-4, {"q[1]": 0.05, "qd[2]": 0.1, "dqd[3]": 0.2}),
}


def _real_outputs(inst) -> list[str]:
    return [v.name for v in inst.md.modelVariables
            if v.causality == "output" and v.type == "Real"]


def _run(inst, steps: int, values: dict[str, float], h: float) -> list[list[float]]:
    """Set the inputs, read every Real output, doStep; ``steps`` times."""
    outputs = _real_outputs(inst)
    rows = []
    for k in range(steps):
        # inputs that change every step, so that a restored state has to restore the history
        inst.set_values({n: v * (1.0 + 0.01 * k) for n, v in values.items()})
        rows.append(inst.get(*outputs))
        inst.step(h)
    return rows


def _errors(inst) -> list[str]:
    return [message for status, _, message in inst.log if status == 3]


@pytest.mark.parametrize("name", NAMES)
def test_validate_fmu_reports_nothing(native_fmus: dict[str, Path], name: str) -> None:
    assert validate_fmu(str(native_fmus[name])) == []


@pytest.mark.parametrize("name", NAMES)
def test_model_description_is_the_python_fmus_with_native_capabilities(
    native_fmus: dict[str, Path], built_fmus: dict[str, Path], name: str
) -> None:
    native = read_model_description(str(native_fmus[name]))
    python = read_model_description(str(built_fmus[name]))
    cs = native.coSimulation
    assert cs.needsExecutionTool is False
    assert cs.canGetAndSetFMUstate is True and cs.canSerializeFMUstate is True
    assert python.coSimulation.needsExecutionTool is True  # the Python FMU needs a Python

    def variables(md):
        return [(v.name, v.valueReference, v.type, v.causality, v.variability, v.start,
                 v.unit, v.description) for v in md.modelVariables]

    assert variables(native) == variables(python)
    assert [(u.variable.name, [d.name for d in u.dependencies or []])
            for u in native.outputs] == [
        (u.variable.name, [d.name for d in u.dependencies or []]) for u in python.outputs]
    with zipfile.ZipFile(native_fmus[name]) as zf:
        listed = {f"sources/{f}" for f in
                  native.buildConfigurations[0].sourceFileSets[0].sourceFiles}
        assert listed and listed <= set(zf.namelist())
        assert f"binaries/linux64/{name}.so" in zf.namelist()


#: (model, parameters) of the state tests: each model, and the slow-sampling options, whose
#: state (the torque low-pass, the interpolated update's pending sample) must be in the blob
STATE_CASES: list[tuple[str, dict[str, object]]] = [
    *((name, {"q0[2]": 0.1} if name == "Robot3Dof" else {}) for name in NAMES),
    ("NdlcController", {"adaptation_update": "interpolated", "torque_lowpass": 3.0,
                        "relay_layer": 0.1}),
    ("NdlcController", {"adaptation_update": "interpolated", "leakage": "implicit",
                        "sgn_width": 0.02}),
    ("LndController", {"torque_lowpass": 2.0}),
]


@pytest.mark.parametrize(("name", "params"), STATE_CASES,
                         ids=[f"{n}-{'-'.join(map(str, p.values())) or 'defaults'}"
                              for n, p in STATE_CASES])
def test_state_restored_mid_run_repeats_the_run_bit_for_bit(
    open_native, name: str, params: dict[str, object]
) -> None:
    """The run after a restored state is the uninterrupted run, in this instance and, from the
    serialized blob, in another one built with the default parameters."""
    h, values = INPUTS[name]
    inst = open_native(name)
    inst.initialize(**params)
    _run(inst, 30, values, h)
    state = inst.slave.getFMUstate()
    blob = inst.slave.serializeFMUstate(state)
    t_saved = inst.time
    first = _run(inst, 40, values, h)

    inst.slave.setFMUstate(state)
    inst.time = t_saved
    assert _run(inst, 40, values, h) == first

    # the serialized state, into another instance that has run elsewhere meanwhile
    other = open_native(name, "other")
    other.initialize()
    _run(other, 7, values, h)
    restored = other.slave.deSerializeFMUstate(blob)
    other.slave.setFMUstate(restored)
    other.time = t_saved
    assert _run(other, 40, values, h) == first
    inst.slave.freeFMUstate(state)
    other.slave.freeFMUstate(restored)
    assert not _errors(inst) and not _errors(other)
    changed = any(a != b for a, b in zip(first[0], first[-1], strict=True))
    assert changed, f"{name}: outputs did not evolve, the comparison shows nothing"


def test_foreign_truncated_or_damaged_blobs_are_refused(open_native) -> None:
    h, values = INPUTS["NdlcController"]
    pid = open_native("PidController", "pid")
    pid.initialize()
    pid_blob = pid.slave.serializeFMUstate(pid.slave.getFMUstate())
    inst = open_native("NdlcController")
    inst.initialize()
    _run(inst, 10, values, h)
    blob = inst.slave.serializeFMUstate(inst.slave.getFMUstate())
    t_saved = inst.time
    reference = _run(inst, 20, values, h)
    inst.slave.setFMUstate(inst.slave.deSerializeFMUstate(blob))
    inst.time = t_saved

    damaged = bytearray(blob)
    damaged[len(blob) // 2] ^= 0x10
    cases = {
        "another model": pid_blob,
        "truncated": blob[: len(blob) - 100],
        "damaged": bytes(damaged),
        "not a robocosim FMU state": b"\0" * 64,
    }
    for words, bad in cases.items():
        inst.log.clear()
        with pytest.raises(FMICallException) as info:
            inst.slave.deSerializeFMUstate(bad)
        assert info.value.status == 3
        assert any(words in m for m in _errors(inst)), (words, inst.log)
    # the instance went on where it was
    assert _run(inst, 20, values, h) == reference


def test_bad_values_are_errors_naming_the_variable(open_native) -> None:
    h, values = INPUTS["NdlcController"]
    inst = open_native("NdlcController")
    vr = inst.vr
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    calls = [
        (lambda: inst.slave.setReal([vr["q[1]"]], [math.nan]), "'q[1]'"),
        (lambda: inst.slave.setReal([vr["k0[2]"]], [math.inf]), "'k0[2]'"),
        (lambda: inst.slave.setReal([123456], [1.0]), "unknown value reference 123456"),
        (lambda: inst.slave.getReal([123456]), "unknown value reference 123456"),
        (lambda: inst.slave.setReal([vr["rbf_centres"]], [9.0]), "'rbf_centres'"),
        (lambda: inst.slave.setInteger([vr["k0[1]"]], [1]), "'k0[1]'"),
        (lambda: inst.slave.setString([vr["leakage"]], ["sometimes"]), "'leakage'"),
        (lambda: inst.slave.setReal([vr["tau[1]"]], [1.0]), "'tau[1]'"),
        (lambda: inst.slave.getBoolean([vr["tau[1]"]]), "'tau[1]'"),
    ]
    for call, words in calls:
        inst.log.clear()
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == 3
        assert any(words in m for m in _errors(inst)), (words, inst.log)
    inst.slave.exitInitializationMode()
    inst.log.clear()
    with pytest.raises(FMICallException):
        inst.slave.setReal([vr["k0[1]"]], [50.0])
    assert any("parameter 'k0[1]' is fixed" in m for m in _errors(inst)), inst.log
    with pytest.raises(FMICallException):
        inst.slave.setupExperiment(startTime=1.0)

    # nothing of that reached the model: it runs as a fresh instance
    fresh = open_native("NdlcController", "fresh")
    fresh.initialize()
    assert _run(inst, 20, values, h) == _run(fresh, 20, values, h)


def test_invalid_parameters_fail_initialization_with_a_message(open_native) -> None:
    inst = open_native("LndController")
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    inst.set_values({"rbf_centres": 1})
    with pytest.raises(FMICallException):
        inst.slave.exitInitializationMode()
    assert any("rbf_centres=1" in m for m in _errors(inst)), inst.log
    inst.set_values({"rbf_centres": 5})  # still in initialization mode: fix it and go on
    inst.slave.exitInitializationMode()
    plant = open_native("Robot3Dof", "plant")
    plant.slave.setupExperiment(startTime=0.0)
    plant.slave.enterInitializationMode()
    plant.set_values({"masses[2]": -3.0})
    with pytest.raises(FMICallException):
        plant.slave.exitInitializationMode()
    assert any("masses and lengths must be positive" in m for m in _errors(plant)), plant.log
    ndlc = open_native("NdlcController", "ndlc")
    ndlc.slave.setupExperiment(startTime=0.0)
    ndlc.slave.enterInitializationMode()
    ndlc.set_values({"p[3]": 0.5})
    with pytest.raises(FMICallException):
        ndlc.slave.exitInitializationMode()
    assert any("p[3]" in m for m in _errors(ndlc)), ndlc.log


@pytest.mark.parametrize("name", ["NdlcController", "LndController"])
def test_a_negative_torque_lowpass_fails_initialization_as_in_the_python_fmu(
    open_native, open_fmu, name: str
) -> None:
    for kind, opener in (("native", open_native), ("python", open_fmu)):
        inst = opener(name, kind)
        inst.slave.setupExperiment(startTime=0.0)
        inst.slave.enterInitializationMode()
        inst.set_values({"torque_lowpass": -1.0})
        with pytest.raises(FMICallException) as info:
            inst.slave.exitInitializationMode()
        assert info.value.status == 3, kind
        assert any("torque_lowpass" in m and "invalid parameters" in m
                   for m in _errors(inst)), (kind, inst.log)
        inst.set_values({"torque_lowpass": 2.0})  # fixed in initialization mode: it goes on
        inst.slave.exitInitializationMode()
        inst.step(INPUTS[name][0])


def test_an_unknown_adaptation_update_is_refused_naming_it(open_native) -> None:
    inst = open_native("NdlcController")
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        inst.set_values({"adaptation_update": "linear"})
    assert any("'adaptation_update'" in m and "held, interpolated" in m
               for m in _errors(inst)), inst.log


def test_wrong_call_order_is_an_error_and_reset_starts_over(open_native) -> None:
    h, values = INPUTS["PidController"]
    inst = open_native("PidController")
    with pytest.raises(FMICallException):
        inst.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=h)
    assert any("doStep before" in m for m in _errors(inst))
    inst.initialize(**{"kp[1]": 900.0})
    with pytest.raises(FMICallException):
        inst.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=-h)
    first = _run(inst, 10, values, h)
    inst.slave.terminate()
    with pytest.raises(FMICallException):
        inst.slave.doStep(currentCommunicationPoint=inst.time, communicationStepSize=h)
    inst.slave.reset()  # back to the start values (kp[1] too) and time 0
    assert inst.slave.getReal([inst.vr["kp[1]"]]) == [read_start(inst, "kp[1]")]
    inst.initialize(**{"kp[1]": 900.0})
    assert _run(inst, 10, values, h) == first


def read_start(inst, name: str) -> float:
    """The start value of a Real variable in the model description."""
    return float(next(v.start for v in inst.md.modelVariables if v.name == name))


def test_logging_categories(open_native) -> None:
    inst = open_native("PidController")
    with pytest.raises(FMICallException):
        inst.slave.setDebugLogging(True, ["logStatusError", "noSuchCategory"])
    assert any("unknown log category 'noSuchCategory'" in m for m in _errors(inst))
    inst.slave.setDebugLogging(False, ["logStatusError", "logAll"])
    inst.log.clear()
    with pytest.raises(FMICallException):  # still an error, but not logged
        inst.slave.setReal([inst.vr["q[1]"]], [math.nan])
    assert inst.log == []
    inst.slave.setDebugLogging(True, ["logStatusError"])
    with pytest.raises(FMICallException):
        inst.slave.setReal([inst.vr["q[1]"]], [math.nan])
    assert [(s, c) for s, c, _ in inst.log] == [(3, "logStatusError")]
    quiet = open_native("PidController", "quiet", logging=False)
    with pytest.raises(FMICallException):
        quiet.slave.setReal([quiet.vr["q[1]"]], [math.nan])
    assert quiet.log == []


def test_instances_share_nothing(open_native) -> None:
    """Two instances stepped in turns give what each gives alone (no global state)."""
    h, values = INPUTS["NdlcController"]
    other_values = {n: -2.0 * v for n, v in values.items()}
    alone_a = _run(_initialized(open_native, "a"), 15, values, h)
    alone_b = _run(_initialized(open_native, "b"), 15, other_values, h)
    a, b = _initialized(open_native, "a2"), _initialized(open_native, "b2")
    rows_a, rows_b = [], []
    for k in range(15):
        for inst, vals, rows in ((a, values, rows_a), (b, other_values, rows_b)):
            inst.set_values({n: v * (1.0 + 0.01 * k) for n, v in vals.items()})
            rows.append(inst.get(*_real_outputs(inst)))
            inst.step(h)
    assert rows_a == alone_a and rows_b == alone_b and alone_a != alone_b


def _initialized(open_native, instance_name: str):
    inst = open_native("NdlcController", instance_name)
    inst.initialize()
    return inst


def _sanitizer_command(cc: str, sources: Path, name: str, out: Path) -> list[str]:
    return [cc, "-std=c99", "-g", "-O1", "-Wall", "-Wextra", "-Werror",
            "-fsanitize=address,undefined", "-fno-sanitize-recover=all", f"-I{sources}",
            f'-DRCS_VARS_HEADER="{name}_vars.h"', str(CHECK_SOURCE),
            *(str(p) for p in sorted(sources.glob("*.c"))), "-lm", "-o", str(out)]


def _with_start_values(sources: Path, name: str, starts: dict[str, object], out: Path) -> Path:
    """A copy of the FMU's sources whose generated table has other start values (a String
    by its choice), so that native_check.c runs those code paths."""
    shutil.copytree(sources, out)
    header = out / f"{name}_vars.h"
    text = header.read_text()
    for var, value in starts.items():
        name_field = r'(\{"' + re.escape(var) + '", '
        row = re.compile(name_field + r"RCS_(\w+), RCS_PARAMETER, )([^,]+), (\d+), ")
        match = row.search(text)
        assert match is not None, f"{var} not in {header.name}"
        if match.group(2) == "STRING":
            choices = re.search(r"CHOICES_" + re.escape(var) + r"\[\] = \{(.*?), NULL\}", text)
            assert choices is not None
            index = [c.strip().strip('"') for c in choices.group(1).split(",")].index(value)
            new = f"{match.group(1)}{match.group(3)}, {index}, "
        else:
            new = f"{match.group(1)}{float(value)!r}, {match.group(4)}, "  # type: ignore[arg-type]
        text = text[: match.start()] + new + text[match.end():]
    header.write_text(text)
    return out


#: (model, start values): every model, and the slow-sampling options' code paths
SANITIZER_CASES: list[tuple[str, dict[str, object]]] = [
    *((name, {}) for name in NAMES),
    ("NdlcController", {"adaptation_update": "interpolated", "torque_lowpass": 3.0,
                        "relay_layer": 0.1}),
    ("NdlcController", {"adaptation_update": "interpolated", "leakage": "implicit"}),
    ("LndController", {"torque_lowpass": 2.0}),
]


@pytest.mark.parametrize(("name", "starts"), SANITIZER_CASES,
                         ids=[f"{n}-{'-'.join(map(str, p.values())) or 'defaults'}"
                              for n, p in SANITIZER_CASES])
def test_every_call_under_address_and_undefined_sanitizers(
    unzipped_native: dict[str, Path], tmp_path: Path, name: str, starts: dict[str, object]
) -> None:
    """native_check.c runs every fmi2 call, bad values and states, compiled with the FMU's
    shipped sources under -fsanitize=address,undefined (or under valgrind if the compiler
    cannot link the sanitizers)."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc/gcc/clang) for the sanitizer build")
    sources = unzipped_native[name] / "sources"
    if starts:
        sources = _with_start_values(sources, name, starts, tmp_path / "sources")
    exe = tmp_path / "native_check"
    built = subprocess.run(_sanitizer_command(cc, sources, name, exe), capture_output=True,
                           text=True, check=False)
    if built.returncode == 0:
        command = [str(exe)]
    else:
        valgrind = shutil.which("valgrind")
        if valgrind is None:
            pytest.skip(f"{cc} cannot link -fsanitize=address,undefined and valgrind is not "
                        f"installed:\n{built.stderr[-500:]}")
        plain = [a for a in _sanitizer_command(cc, sources, name, exe)
                 if not a.startswith("-fsanitize") and a != "-fno-sanitize-recover=all"]
        subprocess.run(plain, check=True)
        command = [valgrind, "--error-exitcode=99", "--leak-check=full", str(exe)]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr[-4000:]}"
    assert proc.stdout.startswith(f"ok {name}")
