"""An FMU runs the Python packages it ships and leaves a Python host's modules as they were.

Each case runs in a fresh interpreter: what matters is what a host process sees before and
after it instantiates an FMU (fmus/native/module_isolation.py, run by the loader).
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

HOST = r"""
import gc, json, sys
import plant as host_plant  # the host's own package, imported before any FMU runs
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

fmu, folder = sys.argv[1], sys.argv[2]
md = read_model_description(fmu)
modules_before = set(sys.modules)
path_before = list(sys.path)


def instance(name):
    s = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName=name,
                  modelIdentifier=md.coSimulation.modelIdentifier)
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s


def slave_object(name):
    return next(o for o in gc.get_objects()
                if type(o).__name__ == "Robot3Dof" and getattr(o, "instance_name", None) == name)


a = instance("a")
b = instance("b")  # the second instantiation re-runs the slave script's imports
a.doStep(0.0, 1e-3)
a.reset()  # pythonfmu builds a new slave object
a.setupExperiment(startTime=0.0)
a.enterInitializationMode()
a.exitInitializationMode()
a.doStep(0.0, 1e-3)
vr = {v.name: v.valueReference for v in md.modelVariables}
q = a.getReal([vr["q[1]"], vr["q[2]"], vr["q[3]"]])
slave = slave_object("b")
shipped = {"plant", "controller", "fmus", "pythonfmu", "robocosim_robot3dof"}
report = {
    "host_plant_kept": sys.modules["plant"] is host_plant,
    "new_shipped_modules": sorted(k for k in set(sys.modules) - modules_before
                                  if k.partition(".")[0] in shipped),
    "path_unchanged": sys.path == path_before,
    "slave_file": type(slave)._step.__code__.co_filename,
    "model_file": type(slave._model).step.__code__.co_filename,
    "q": q,
}
for s in (a, b):
    s.terminate()
    s.freeInstance()
import pythonfmu.builder  # the installed one, with its binaries
report["pythonfmu_builder"] = pythonfmu.builder.__file__
print(json.dumps(report))
"""


@pytest.fixture(scope="module")
def robot_fmu(built_fmus: dict[str, Path], tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("robot3dof")
    with zipfile.ZipFile(built_fmus["Robot3Dof"]) as zf:
        zf.extractall(folder)
    return built_fmus["Robot3Dof"], folder.resolve()


def test_the_fmu_runs_its_own_packages_and_the_host_keeps_its_modules(robot_fmu) -> None:
    fmu, folder = robot_fmu
    out = subprocess.run(
        [sys.executable, "-c", HOST, str(fmu), str(folder)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    resources = folder / "resources"
    # the FMU's code is the code inside the FMU, even with the host's own plant imported first
    assert Path(report["slave_file"]).parent == resources
    assert Path(report["model_file"]) == resources / "plant" / "integrator.py"
    # and the host sees no trace of it: its plant, no new plant/fmus/pythonfmu, same sys.path
    assert report["host_plant_kept"]
    assert report["new_shipped_modules"] == []
    assert report["path_unchanged"]
    assert not Path(report["pythonfmu_builder"]).is_relative_to(folder)
    assert report["q"] != [0.0, 0.0, 0.0]  # the plant moved under gravity: it really ran
