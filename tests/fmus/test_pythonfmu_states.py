"""The pythonfmu FMUs keep FMI's state machine as far as pythonfmu 0.7 lets a slave answer
(railcosim.fmus.lifecycle, docs/fmus.md): a step outside Step Mode is refused with Discard and a
message, a fixed parameter after initialisation and any other call out of order with Fatal and a
message; what its C++ wrapper decides before the slave is called (the GUID, the log categories asked
for) is pinned here as it is, so that a pythonfmu that changes it shows up."""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
import zipfile

import numpy as np

from fmi_driver import DISCARD, FATAL, OK, Fmu, status_of

OUTPUTS = ["displacement", "velocity", "body_force"]
ILLEGAL = "fmi2DoStep: Illegal call sequence: the instance is in {}, the function is allowed in Step Mode"


def _bogie(fmus, name: str, logging_on: bool = True, guid: str | None = None) -> Fmu:
    fmu = Fmu(fmus["Bogie"], 2, name, logging_on, guid)
    if logging_on:  # pythonfmu forwards the slave's own messages once SetDebugLogging was called
        assert fmu.debug_logging(True, []) == OK
    assert fmu.set_real("track_velocity", 0.05) == OK
    return fmu


def test_steps_outside_step_mode_are_refused_with_discard(fmus) -> None:
    """Before EnterInitializationMode, in initialization mode and after Terminate a step is refused
    (Discard, the one refusal a slave's do_step has) with the native FMUs' message, and changes nothing."""
    fmu = _bogie(fmus, "py-order")
    try:
        assert fmu.step(0.0) == DISCARD
        assert fmu.last_message().endswith(ILLEGAL.format("Instantiated"))
        assert fmu.setup() == OK and fmu.enter() == OK
        assert fmu.step(0.0) == DISCARD
        assert fmu.last_message().endswith(ILLEGAL.format("Initialization Mode"))
        assert fmu.exit() == OK
        before = fmu.get_real(OUTPUTS)
        assert fmu.step(0.0) == OK
        after = fmu.get_real(OUTPUTS)
        assert not np.array_equal(after, before)
        assert fmu.terminate() == OK
        assert fmu.step(1e-3) == DISCARD
        assert fmu.last_message().endswith(ILLEGAL.format("Terminated"))
        assert np.array_equal(fmu.get_real(OUTPUTS), after)
        assert [(s, c) for s, c, _ in fmu.messages] == [(3, "logStatusError")] * 3  # a declared category
    finally:
        fmu.free()


def test_a_fixed_parameter_after_initialization_is_refused(fmus) -> None:
    """Setting bogie_mass after ExitInitializationMode used to return OK and change the steps after it (by
    82 % in issue 24's probe); now the value is refused with a message naming it. pythonfmu has no fmi2Error
    for a slave: the refusal is fmi2Fatal, and the instance is not used again (pythonfmu releases it; it is
    not freed)."""
    fmu = _bogie(fmus, "py-fixed")
    fmu.initialize()
    assert fmu.set_real("bogie_mass", 1000.0) == FATAL
    assert "parameter bogie_mass is fixed after initialisation" in fmu.last_message()
    before = _bogie(fmus, "py-before")  # in Instantiated and Initialization Mode a parameter may change
    try:
        assert before.set_real("bogie_mass", 1000.0) == OK and before.enter() == OK
        assert before.set_real("bogie_mass", 1200.0) == OK and before.exit() == OK
    finally:
        before.free()


def test_other_calls_out_of_order_are_fatal(fmus) -> None:
    """SetupExperiment after initialisation (which the native FMUs refuse with Error), EnterInitializationMode
    twice, ExitInitializationMode outside initialization mode: Fatal (pythonfmu's one refusal) and a message.
    Terminate is accepted in every state (lifecycle.FmiStates.terminate says why); a step after it is not."""
    early = _bogie(fmus, "py-terminate")
    try:
        assert early.terminate() == OK and early.step(0.0) == DISCARD
        assert early.last_message().endswith(ILLEGAL.format("Terminated"))
    finally:
        early.free()
    for name, calls, function in [
        ("py-setup", lambda f: (f.initialize(), f.setup(0.5))[1], "fmi2SetupExperiment"),
        ("py-enter", lambda f: (f.enter(), f.enter())[1], "fmi2EnterInitializationMode"),
        ("py-exit", lambda f: f.exit(), "fmi2ExitInitializationMode"),
    ]:
        fmu = _bogie(fmus, name)
        assert calls(fmu) == FATAL, name
        assert f"{function}: Illegal call sequence" in fmu.last_message(), (name, fmu.messages)


def test_what_pythonfmu_decides_before_the_slave(fmus) -> None:
    """pythonfmu 0.7's fmi2Instantiate never reads the GUID (our importer compares the model description's
    with the sources', cosim.fmi.FmuInstance), and its fmi2SetDebugLogging accepts any category without
    calling the slave. Its model description declares its categories; with logging off nothing is sent."""
    wrong = _bogie(fmus, "py-guid", guid="{00000000-0000-0000-0000-000000000000}")
    try:
        wrong.initialize()
        assert wrong.step(0.0) == OK  # instantiated and runs: the limitation, as it is
        assert wrong.debug_logging(True, ["noSuchCategory"]) == OK
    finally:
        wrong.free()
    with zipfile.ZipFile(fmus["Bogie"]) as archive:
        root = ElementTree.fromstring(archive.read("modelDescription.xml"))
    assert "logStatusError" in [c.get("name") for c in root.findall("LogCategories/Category")]
    quiet = _bogie(fmus, "py-quiet", logging_on=False)
    try:
        assert quiet.step(0.0) == DISCARD and quiet.messages == []
    finally:
        quiet.free()
