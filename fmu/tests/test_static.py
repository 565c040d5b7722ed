"""Static checks of both FMUs: the validators, the archive layout, the model description's
declarations, and that the binary exports every function of the interface (neither
validator looks at the binary)."""

from __future__ import annotations

import ctypes
import math
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest
from conftest import URDF
from fmpy import read_model_description
from fmpy.validation import validate_fmu

HEADERS = Path(fmpy.__file__).parent / "c-code"
BIN = Path(sys.executable).parent


def interface_functions(version: int) -> set[str]:
    """Every function the standard's header declares for a co-simulation FMU: FMI 2.0 the
    common and co-simulation API (2.0.5 2.3), FMI 3.0 all of fmi3Functions.h (3.0.2 2.5)."""
    text = (HEADERS / f"fmi{version}Functions.h").read_text()
    if version == 2:
        me = text.index("Functions for FMI2 for Model Exchange")
        cs = text.index("Functions for FMI2 for Co-Simulation")
        text = text[:me] + text[cs:]
    names = set(
        re.findall(rf"#define\s+(fmi{version}\w+)\s+fmi{version}FullName\(\1\)", text)
    )
    return names


def test_the_headers_give_the_counts_the_standards_give():
    assert len(interface_functions(2)) == 34
    assert len(interface_functions(3)) == 75


@pytest.mark.parametrize("version", [2, 3])
def test_binary_exports_every_function_of_the_interface(unzipped, version):
    folder = {2: "linux64", 3: "x86_64-linux"}[version]
    lib = ctypes.CDLL(
        str(Path(unzipped[version]) / "binaries" / folder / "linkavoid.so")
    )
    missing = sorted(n for n in interface_functions(version) if not hasattr(lib, n))
    assert missing == []


@pytest.mark.parametrize("name", ["fmu2", "fmu3"])
def test_fmpy_validate_finds_no_problem(request, name):
    fmu = request.getfixturevalue(name)
    assert validate_fmu(str(fmu)) == []
    done = subprocess.run(
        [BIN / "fmpy", "validate", str(fmu)],
        check=False,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "No problems found" in done.stdout


@pytest.mark.parametrize("name", ["fmu2", "fmu3"])
def test_fmutool_check_exits_zero(request, name):
    fmu = request.getfixturevalue(name)
    done = subprocess.run(
        [BIN / "fmutool", "-input", str(fmu), "-check"],
        check=False,
        capture_output=True,
        text=True,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    assert "seems to be compliant" in out


@pytest.mark.parametrize(
    ("name", "folder"), [("fmu2", "linux64"), ("fmu3", "x86_64-linux")]
)
def test_archive_layout(request, name, folder):
    fmu = request.getfixturevalue(name)
    with zipfile.ZipFile(fmu) as z:
        infos = z.infolist()
        names = [i.filename for i in infos]
        assert "modelDescription.xml" in names
        assert f"binaries/{folder}/linkavoid.so" in names
        assert z.read("resources/iiwa14.urdf") == URDF.read_bytes()
        assert z.testzip() is None
        for i in infos:
            assert i.compress_type in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
            assert i.extract_version <= 20
            assert not i.filename.startswith(("/", ".")) and "\\" not in i.filename


def test_declarations_units_and_dependencies(fmu2, fmu3):
    md2 = read_model_description(str(fmu2))
    md3 = read_model_description(str(fmu3))
    units = {u.name for u in md2.unitDefinitions}
    assert {"rad", "rad/s", "m", "m/s"} <= units
    by2 = {v.name: v for v in md2.modelVariables}
    by3 = {v.name: v for v in md3.modelVariables}
    assert by2["q[1]"].unit == "rad" and by3["q"].unit == "rad"
    assert by2["qdot[7]"].unit == "rad/s" and by3["qdot"].unit == "rad/s"
    assert by2["obstacle[16].center[3]"].unit == "m"
    assert by2["obstacle[1].velocity[1]"].unit == "m/s"
    assert [d.start for d in by3["obstacle_center"].dimensions] == [16, 3]
    assert by2["robot_file"].start == "iiwa14.urdf"
    # Outputs at a communication point come from the previous point's inputs: no feedthrough.
    for o in md2.outputs + md3.outputs:
        assert o.dependencies == []
    # At initialization they depend on the knowns; the distance not on the task or gains.
    init3 = {
        u.variable.name: {d.name for d in u.dependencies} for u in md3.initialUnknowns
    }
    assert (
        "q" in init3["qdot"] and "goal" in init3["qdot"] and "damping" in init3["qdot"]
    )
    assert "q" in init3["min_distance"] and "goal" not in init3["min_distance"]
    assert "damping" not in init3["min_distance"]
    # One table: the same variables in both, FMI 2 flattening FMI 3's arrays.
    flat = sum(math.prod(int(d.start) for d in v.dimensions) for v in by3.values())
    assert flat == len(by2)
