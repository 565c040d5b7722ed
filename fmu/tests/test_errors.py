"""Wrong-state calls, bad value references, NaN inputs and a missing resource file each give
an error status and a clear log line through the importer's callback, and never bring the
host (this pytest process) down."""

from __future__ import annotations

import math
import shutil
import struct
from pathlib import Path

import pytest
from conftest import fresh_copy
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Slave
from fmpy.logging import addLoggerProxy


class Fmi2Log:
    """FMI 2 callbacks whose logger collects the messages (fmpy's native proxy formats the
    variadic arguments before they reach Python)."""

    def __init__(self):
        import ctypes

        self.lines: list[tuple[int, str]] = []
        self.callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.logger = self._logger
        libc = ctypes.CDLL(None)
        self._alloc = fmi2CallbackAllocateMemoryTYPE(libc.calloc)
        self._free = fmi2CallbackFreeMemoryTYPE(libc.free)
        self.callbacks.allocateMemory = self._alloc
        self.callbacks.freeMemory = self._free
        addLoggerProxy(ctypes.byref(self.callbacks))

    def _log(self, env, name, status, category, message):
        self.lines.append((status, message.decode()))

    def text(self) -> str:
        return "\n".join(m for _, m in self.lines)


class Fmi3Log:
    def __init__(self):
        self.lines: list[tuple[int, str]] = []

    def __call__(self, env, status, category, message):
        self.lines.append((status, message.decode()))

    def text(self) -> str:
        return "\n".join(m for _, m in self.lines)


def slave2(unzip_dir: str, fmu2: Path, log: Fmi2Log) -> FMU2Slave:
    md = read_model_description(str(fmu2))
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=unzip_dir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="err2",
    )
    s.instantiate(callbacks=log.callbacks)
    return s


def slave3(unzip_dir: str, fmu3: Path, log: Fmi3Log) -> FMU3Slave:
    md = read_model_description(str(fmu3))
    s = FMU3Slave(
        guid=md.guid,
        unzipDirectory=unzip_dir,
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="err3",
    )
    s.instantiate(logMessage=log)
    return s


def vr2(fmu2: Path, name: str) -> int:
    return next(
        v.valueReference
        for v in read_model_description(str(fmu2)).modelVariables
        if v.name == name
    )


def test_fmi2_errors_give_error_status_and_a_log_line(unzipped, fmu2):
    log = Fmi2Log()
    s = slave2(unzipped[2], fmu2, log)
    try:
        with pytest.raises(FMICallException, match="status 3"):
            s.doStep(0.0, 1e-3)
        assert "fmi2DoStep: not allowed in state Instantiated" in log.text()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()

        q3 = vr2(fmu2, "q[3]")
        with pytest.raises(FMICallException, match="status 3"):
            s.setReal([q3], [math.nan])
        assert "fmi2SetReal: q[3]: must be finite, got NaN" in log.text()
        with pytest.raises(FMICallException):
            s.setReal([vr2(fmu2, "obstacle[2].radius")], [-1.0])
        assert "obstacle[2].radius: -1 is below the minimum 0" in log.text()
        with pytest.raises(FMICallException):
            s.getReal([99999])
        assert "fmi2GetReal: unknown Float value reference 99999" in log.text()
        with pytest.raises(FMICallException):
            s.setReal([vr2(fmu2, "qdot[1]")], [1.0])
        assert "qdot[1]: cannot be set: its causality is Output" in log.text()
        with pytest.raises(FMICallException):
            s.cancelStep()
        assert "fmi2CancelStep: not supported" in log.text()
        # Refused calls changed nothing: the instance steps on, with finite outputs.
        s.doStep(0.0, 1e-3)
        qdot = s.getReal([vr2(fmu2, f"qdot[{i + 1}]") for i in range(7)])
        assert all(math.isfinite(x) for x in qdot)
        # Every error came with a message at error status.
        assert all(status == 3 for status, _ in log.lines)
        s.terminate()
    finally:
        s.freeInstance()


def test_fmi3_errors_give_error_status_and_a_log_line(unzipped, fmu3):
    log = Fmi3Log()
    s = slave3(unzipped[3], fmu3, log)
    md = read_model_description(str(fmu3))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    try:
        with pytest.raises(FMICallException):
            s.enterConfigurationMode()
        assert "no structural parameters" in log.text()
        s.enterInitializationMode(startTime=0.0)
        s.exitInitializationMode()
        with pytest.raises(FMICallException):
            s.setFloat64([vr["q"]], [0.0, 0.1, math.nan, 0, 0, 0, 0])
        assert "fmi3SetFloat64: q[3]: must be finite, got NaN" in log.text()
        with pytest.raises(FMICallException):
            s.setFloat64([4242], [1.0])
        assert "unknown Float value reference 4242" in log.text()
        with pytest.raises(FMICallException):
            s.getFloat64([vr["n_obstacles"]])
        assert "is n_obstacles of type Int, not Float" in log.text()
        with pytest.raises(FMICallException):
            s.setInt32([vr["n_obstacles"]], [17])
        assert "n_obstacles: 17 is above the maximum 16" in log.text()
        s.doStep(0.0, 1e-3)
        assert all(math.isfinite(x) for x in s.getFloat64([vr["qdot"]], 7))
        s.terminate()
    finally:
        s.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
def test_a_missing_robot_file_refuses_to_instantiate_with_a_reason(
    unzipped, fmu2, fmu3, version
):
    d = fresh_copy(unzipped[version])
    try:
        (Path(d) / "resources" / "iiwa14.urdf").unlink()
        if version == 2:
            log = Fmi2Log()
            with pytest.raises(Exception, match="Failed to instantiate"):
                slave2(d, fmu2, log)
        else:
            log = Fmi3Log()
            with pytest.raises(Exception, match="Failed to instantiate"):
                slave3(d, fmu3, log)
        text = log.text()
        assert "robot_file:" in text and "iiwa14.urdf" in text, text
        assert "No such file" in text, text
    finally:
        shutil.rmtree(d, ignore_errors=True)


def test_a_resource_path_with_spaces_is_decoded(unzipped, fmu2, tmp):
    """fmpy passes FMI 2 resources as a percent-encoded file URI."""
    d = tmp / "with space"
    shutil.copytree(unzipped[2], d)
    log = Fmi2Log()
    s = slave2(str(d), fmu2, log)
    try:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
    finally:
        s.freeInstance()
    assert log.lines == []


def state_offsets(fmu2: Path) -> dict[str, int]:
    """Byte offsets of a few values in a serialized state: magic, format, table token (the
    FMI 2 GUID), four sizes, then the floats and the ints in storage order, which is the
    FMI 2 value-reference order of each type."""
    md = read_model_description(str(fmu2))
    n_reals = sum(1 for v in md.modelVariables if v.type == "Real")
    header = 4 + 4 + len(md.guid) + 4 * 4
    by_name = {v.name: v for v in md.modelVariables}

    def offset(name: str) -> int:
        v = by_name[name]
        if v.type == "Real":
            return header + 8 * v.valueReference
        return header + 8 * n_reals + 4 * v.valueReference

    return {n: offset(n) for n in ("n_obstacles", "time", "obstacle[2].radius")}


# (FMI 2 name of the value, its tampered bytes, the reason logged by FMI 2 and by FMI 3)
TAMPERED = [
    (
        "n_obstacles",
        struct.pack("<i", 1000),
        {v: "n_obstacles: 1000 is above the maximum 16" for v in (2, 3)},
    ),
    (
        "time",
        struct.pack("<d", math.nan),
        {v: "time: must be finite, got NaN" for v in (2, 3)},
    ),
    (
        "obstacle[2].radius",
        struct.pack("<d", -1.0),
        {
            2: "obstacle[2].radius: -1 is below the minimum 0",
            3: "obstacle_radius[2]: -1 is below the minimum 0",
        },
    ),
]


@pytest.mark.parametrize("version", [2, 3])
def test_a_tampered_but_well_formed_state_is_refused_with_a_reason(
    unzipped, fmu2, fmu3, version
):
    at = state_offsets(fmu2)
    if version == 2:
        log = Fmi2Log()
        s = slave2(unzipped[2], fmu2, log)
        s.setupExperiment(startTime=0.0)
        get_state, serialize = s.getFMUstate, s.serializeFMUstate
        deserialize, call = s.deSerializeFMUstate, "fmi2DeSerializeFMUstate"
    else:
        log = Fmi3Log()
        s = slave3(unzipped[3], fmu3, log)
        get_state, serialize = s.getFMUState, s.serializeFMUState
        deserialize, call = s.deserializeFMUState, "fmi3DeserializeFMUState"
    try:
        s.enterInitializationMode(**({"startTime": 0.0} if version == 3 else {}))
        s.exitInitializationMode()
        s.doStep(0.0, 1e-3)
        good = serialize(get_state())
        deserialize(good)  # the untouched bytes restore
        for name, value, reasons in TAMPERED:
            bad = bytearray(good)
            bad[at[name] : at[name] + len(value)] = value
            log.lines.clear()
            with pytest.raises(FMICallException):
                deserialize(bytes(bad))
            want = f"{call}: bad serialized state: {reasons[version]}"
            assert want in log.text(), log.text()
        s.doStep(1e-3, 1e-3)
        s.terminate()
    finally:
        s.freeInstance()
