"""The native FMUs enforce FMI's state machine, declare and honour their log categories, and check a
serialized FMU state whole, driven through fmpy's low-level API (FMI 2.0 ``FMU2Slave``, FMI 3.0
``FMU3Slave``) and never through railcosim.cosim.

Each illegal call of issue 24 must return Error with a logged "Illegal call sequence" (or, for a
communication point that is not the FMU's time, a message naming both times) and change nothing;
each legal sequence (our master's communication points over 10,000 steps, rollbacks by FMU state
and by serialized state, Reset, input derivatives) must still return OK.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from railcosim.cosim import Experiment
from railcosim.cosim.stepcontrol import FixedStep
from railcosim.fmus.build import BuildStructure
from railcosim.fmus.native import build_native_fmus, find_compiler
from railcosim.fmus.native.description import LOG_CATEGORIES

from fmi_driver import ERROR, H, OK, Fmu, status_of

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler: native FMUs cannot be built")

DECLARED = [name for name, _ in LOG_CATEGORIES]


@pytest.fixture(scope="module")
def native(tmp_path_factory) -> dict[int, dict[str, Path]]:
    """The native Bogie FMU, FMI 2.0 and 3.0 (every kind runs the same core.c and wrappers; the model
    descriptions of all kinds are validated in test_native_fmus.py)."""
    return {version: build_native_fmus(tmp_path_factory.mktemp(f"fsm{version}"), BuildStructure(), ("Bogie",),
                                       fmi_version=version) for version in (2, 3)}


BOGIE_OUTPUTS = ["displacement", "velocity", "body_force"]


def _bogie(native, version: int, name: str, logging_on: bool = True) -> Fmu:
    fmu = Fmu(native[version]["Bogie"], version, f"{name}{version}", logging_on)
    assert fmu.set_real("track_velocity", 0.05) == OK  # a moving track: every step changes the state
    return fmu


@pytest.mark.parametrize("version", [2, 3])
def test_steps_outside_step_mode_are_illegal_call_sequences(native, version: int) -> None:
    """DoStep before EnterInitializationMode, in initialization mode and after Terminate: Error and
    "Illegal call sequence" naming the state, as the Reference FMUs answer; the state is unchanged."""
    fmu = _bogie(native, version, "order")
    function = f"fmi{version}DoStep"
    try:
        assert fmu.step(0.0) == ERROR
        assert f"{function}: Illegal call sequence: the instance is in Instantiated" in fmu.last_message()
        if version == 2:
            assert fmu.setup() == OK
        assert fmu.enter() == OK
        assert fmu.step(0.0) == ERROR
        assert f"{function}: Illegal call sequence: the instance is in Initialization Mode" in fmu.last_message()
        assert fmu.enter() == ERROR  # twice
        assert f"fmi{version}EnterInitializationMode: Illegal call sequence" in fmu.last_message()
        assert fmu.exit() == OK
        assert fmu.exit() == ERROR  # twice
        if version == 3:  # no event mode, so never a legal call
            assert status_of(fmu.fmu.enterStepMode) == ERROR
            assert "fmi3EnterStepMode: Illegal call sequence" in fmu.last_message()
        before = fmu.get_real(BOGIE_OUTPUTS)
        assert fmu.step(0.0) == OK
        assert not np.array_equal(fmu.get_real(BOGIE_OUTPUTS), before)
        assert fmu.terminate() == OK
        after = fmu.get_real(BOGIE_OUTPUTS)  # reading after Terminate is legal
        assert fmu.step(H) == ERROR
        assert f"{function}: Illegal call sequence: the instance is in Terminated" in fmu.last_message()
        assert np.array_equal(fmu.get_real(BOGIE_OUTPUTS), after)
        assert fmu.terminate() == ERROR and fmu.set_real("em_force", 1.0) == ERROR
        assert all(status == ERROR for status, _, _ in fmu.messages)
    finally:
        fmu.free()


def test_setup_experiment_after_initialization_is_refused_and_keeps_the_time(native) -> None:
    """fmi2SetupExperiment is legal only in Instantiated: after initialisation it used to write its start
    time into the instance's time (a probe then stepped from 0.5 s). Now Error, and the time stays."""
    fmu = _bogie(native, 2, "setup")
    try:
        fmu.initialize()
        assert fmu.step(0.0) == OK
        assert fmu.setup(start=0.5) == ERROR
        assert "fmi2SetupExperiment: Illegal call sequence: the instance is in Step Mode" in fmu.last_message()
        assert fmu.fmu.getRealStatus(2) == H  # fmi2LastSuccessfulTime: still the end of the first step
        assert fmu.step(H) == OK and fmu.step(0.5) == ERROR
    finally:
        fmu.free()


@pytest.mark.parametrize("version", [2, 3])
def test_a_communication_point_that_is_not_the_fmus_time_is_refused(native, version: int) -> None:
    """A step from another time than the FMU's (the probe's 0.5 s after one step of 1 ms made the time jump
    to 0.501 s) is Error naming both times and changes nothing; round-off in the point is accepted, a
    thousandth of a step is not (the tolerance is a millionth of the step, core.c rc_time_tolerance)."""
    fmu = _bogie(native, version, "point")
    try:
        fmu.initialize()
        assert fmu.step(0.0) == OK
        before = fmu.get_real(BOGIE_OUTPUTS)
        for wrong in (0.5, 0.0, 2 * H, H + H / 1000, H - H / 1000, math.nan):
            assert fmu.step(wrong) == ERROR, wrong
            assert np.array_equal(fmu.get_real(BOGIE_OUTPUTS), before)
        assert f"fmi{version}DoStep: currentCommunicationPoint = 0.5 s is not the instance's time 0.001 s" \
               in fmu.messages[0][2]
        assert all(status == ERROR for status, _, _ in fmu.messages) and len(fmu.messages) == 6
        assert fmu.step(H + 3 * math.ulp(H)) == OK  # round-off in the master's t_k
        assert fmu.step(2 * H - 2 * math.ulp(2 * H)) == OK
    finally:
        fmu.free()


@pytest.mark.parametrize("version", [2, 3])
def test_legal_sequences_still_return_ok(native, version: int) -> None:
    """10,000 steps on our master's communication points (FixedStep: t_k = t_0 + k h, with a start and a
    step that are not binary fractions), a rollback by FMU state and one by serialized state that repeat
    steps bit for bit, input derivatives in every state that allows them, Reset and a second run of
    10,000 steps on the points of a host that passes a constant step."""
    fmu = _bogie(native, version, "legal")
    start, step, steps = 0.3, 1.1e-3, 10_000
    experiment = Experiment(start=start, stop=start + steps * step, step=step)
    controller = FixedStep()
    controller.start(SimpleNamespace(experiment=experiment))
    try:
        if version == 2:  # input derivatives: legal in Instantiated, Initialization Mode and Step Mode
            assert status_of(lambda: fmu.fmu.setRealInputDerivatives([fmu.refs["em_force"]], [1], [10.0])) == OK
            assert fmu.setup(start) == OK
            assert fmu.enter() == OK
            assert status_of(lambda: fmu.fmu.setRealInputDerivatives([fmu.refs["em_force"]], [2], [1.0])) == OK
        else:
            assert fmu.set_real("em_force_rate", 10.0) == OK
            assert fmu.enter(start) == OK
        assert fmu.exit() == OK
        t, k, rollbacks = start, 0, 0
        while (proposal := controller.propose(t)) is not None:
            h, t_end = proposal
            if k in (2_500, 7_500):  # roll back over three steps and take them again
                state = fmu.get_state()
                data = fmu.serialize(state) if k == 7_500 else None
                reference = []
                for j in range(3):
                    assert fmu.step(t + j * h, h) == OK
                    reference.append(fmu.get_real(BOGIE_OUTPUTS))
                restored = fmu.deserialize(data) if data is not None else state
                assert fmu.set_state(restored) == OK
                for j in range(3):
                    assert fmu.step(t + j * h, h) == OK
                    assert np.array_equal(fmu.get_real(BOGIE_OUTPUTS), reference[j])
                assert fmu.set_state(restored) == OK
                rollbacks += 1
            assert fmu.step(t, h) == OK, (k, t)
            if version == 2 and k == 5_000:
                assert status_of(lambda: fmu.fmu.setRealInputDerivatives([fmu.refs["em_force"]], [1], [0.0])) == OK
            controller.judge(t, h, 0.0)
            t, k = t_end, k + 1
        assert k == steps and rollbacks == 2 and not fmu.messages
        assert fmu.terminate() == OK
        assert status_of(fmu.fmu.reset) == OK  # back to Instantiated: a new run from its start
        assert fmu.step(0.0) == ERROR
        fmu.messages.clear()
        fmu.initialize()
        # a host that passes a constant step and the points k h (tests/data/c_host.c): the FMU's time
        # t_k + h is not t_{k+1} in the last bit in about 30 % of the steps; every one must be accepted
        assert sum((k * H + H) != (k + 1) * H for k in range(steps)) > steps // 5
        assert all(fmu.step(k * H, H) == OK for k in range(steps)) and not fmu.messages
    finally:
        fmu.free()


@pytest.mark.parametrize("version", [2, 3])
def test_log_categories_are_declared_and_honoured(native, version: int) -> None:
    """Every native model description declares the categories its messages carry (valid by fmpy's
    validation, which checks the FMI schema); an unknown category is refused; with logging off (at
    instantiation or by SetDebugLogging) nothing is sent, with only the error category on errors are."""
    for kind, path in native[version].items():
        assert validate_fmu(str(path)) == [], kind
        with zipfile.ZipFile(path) as archive:
            root = ElementTree.fromstring(archive.read("modelDescription.xml"))
        assert [c.get("name") for c in root.findall("LogCategories/Category")] == DECLARED, kind
    fmu = _bogie(native, version, "log")
    try:
        assert fmu.step(0.0) == ERROR  # logging on: the message carries a declared category
        assert [(s, c) for s, c, _ in fmu.messages] == [(ERROR, "logStatusError")]
        assert fmu.debug_logging(True, ["logEvents"]) == ERROR  # unknown here (the Reference FMUs' name)
        assert f'unknown log category "logEvents" (categories[0]); this FMU declares {", ".join(DECLARED)}' \
               in fmu.last_message()
        assert fmu.debug_logging(True, ["logStatusError", "logAll"]) == ERROR  # all or nothing
        assert fmu.debug_logging(True, ["logStatusWarning"]) == OK  # a category on leaves the others as they are
        fmu.messages.clear()
        assert fmu.debug_logging(False, ["logStatusError"]) == OK
        assert fmu.step(0.0) == ERROR and fmu.messages == []  # errors off: the status, no message
        assert fmu.debug_logging(True, ["logStatusError"]) == OK
        assert fmu.step(0.0) == ERROR and len(fmu.messages) == 1
        assert fmu.debug_logging(False, []) == OK  # every category off
        assert fmu.debug_logging(True, ["nonsense"]) == ERROR and fmu.step(0.0) == ERROR
        assert len(fmu.messages) == 1
        assert fmu.debug_logging(True, []) == OK and fmu.step(0.0) == ERROR and len(fmu.messages) == 2
    finally:
        fmu.free()
    quiet = _bogie(native, version, "quiet", logging_on=False)
    try:
        assert quiet.step(0.0) == ERROR and quiet.enter() == OK and quiet.exit() == OK
        assert quiet.set_real("bogie_mass", 1.0) == ERROR  # fixed after initialisation
        assert quiet.messages == []
    finally:
        quiet.free()


@pytest.mark.parametrize("version", [2, 3])
def test_a_corrupted_serialized_state_is_refused(native, version: int) -> None:
    """A serialized state is checked whole (format, size, checksum): one byte flipped anywhere in the body,
    a byte cut or added, is refused with Error and a message, and the instance keeps its own state; the
    intact bytes still restore it bit for bit."""
    fmu = _bogie(native, version, "bytes")
    try:
        fmu.initialize()
        assert fmu.step(0.0) == OK
        state = fmu.get_state()
        data = fmu.serialize(state)
        assert fmu.step(H) == OK
        expected = fmu.get_real(BOGIE_OUTPUTS)
        header = 24  # magic, format, GUID hash, size (4 bytes each), checksum (8): core.c RcHeader
        for position in (header, header + 8, len(data) // 2, len(data) - 1):
            corrupted = bytearray(data)
            corrupted[position] ^= 0x01
            with pytest.raises(FMICallException) as refused:
                fmu.deserialize(bytes(corrupted))
            assert refused.value.status == ERROR
            assert "cannot read the serialised FMU state: corrupted (checksum mismatch)" in fmu.last_message()
        for wrong, reason in ((data[:-1], f"{len(data) - 1} bytes given, the state has {len(data)}"),
                              (data + b"\0", f"{len(data) + 1} bytes given, the state has {len(data)}"),
                              (data[:10], "10 bytes are too few")):
            with pytest.raises(FMICallException):
                fmu.deserialize(wrong)
            assert reason in fmu.last_message()
        assert np.array_equal(fmu.get_real(BOGIE_OUTPUTS), expected)  # nothing was applied
        assert fmu.set_state(fmu.deserialize(data)) == OK
        assert fmu.step(H) == OK and np.array_equal(fmu.get_real(BOGIE_OUTPUTS), expected)
    finally:
        fmu.free()
