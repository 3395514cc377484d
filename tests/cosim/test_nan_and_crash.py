"""A non-finite output is blamed on the FMU instance that returned it; a crash inside an FMU names the call.

The FMU is a small foreign one in C (tests/data/railcosim_test_gain_fmu.c): y = gain * u(t + h) + offset
with the input interpolated over the step (canInterpolateInputs), so that under Gauss-Seidel a NaN
returned by one instance reaches the outputs of every instance stepped after it within the same step.
The truth is the instance made to return the NaN (mode 1), and the step at which it was told to.
"""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path

import pytest

from railcosim import cosim
from railcosim.cosim import compiled

from conftest import DATA

pytestmark = pytest.mark.skipif(compiled.find_compiler() is None, reason="no C compiler: the test FMU cannot be built")

IDENTIFIER = "railcosim_test_gain"
STEP = 1e-3
FAIL_TIME = 0.05  # s: the end of the 50th step

_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="TestGain" guid="{guid}" generationTool="railcosim tests"
                     variableNamingConvention="flat">
  <CoSimulation modelIdentifier="{identifier}" canHandleVariableCommunicationStepSize="true"
                canInterpolateInputs="true" maxOutputDerivativeOrder="0" canGetAndSetFMUstate="true"
                canSerializeFMUstate="true"/>
  <ModelVariables>
    <ScalarVariable name="gain" valueReference="0" causality="parameter" variability="tunable"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="offset" valueReference="1" causality="parameter" variability="tunable"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="2" causality="parameter" variability="tunable"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="fail_time" valueReference="3" causality="parameter" variability="tunable"><Real start="1e300"/></ScalarVariable>
    <ScalarVariable name="strict" valueReference="4" causality="parameter" variability="tunable"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="5" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="6" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="7" dependencies="6"/></Outputs>
    <InitialUnknowns><Unknown index="7" dependencies="6"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def build_gain_fmu(folder: Path) -> Path:
    """Compile tests/data/railcosim_test_gain_fmu.c against fmpy's FMI headers and zip it as an FMU."""
    import fmpy

    headers = Path(fmpy.__file__).resolve().parent / "c-code"
    staging = folder / "staging"
    binary = staging / "binaries" / "linux64" / f"{IDENTIFIER}.so"
    binary.parent.mkdir(parents=True)
    subprocess.run([compiled.find_compiler(), "-std=c99", "-O1", "-fPIC", "-shared", "-Wall", "-Werror",
                    f"-I{headers}", "-o", str(binary), str(DATA / "railcosim_test_gain_fmu.c"), "-lm"],
                   check=True, capture_output=True, text=True)
    (staging / "modelDescription.xml").write_text(_DESCRIPTION.format(guid=f"{{{uuid.uuid4()}}}",
                                                                      identifier=IDENTIFIER))
    fmu = folder / "TestGain.fmu"
    with zipfile.ZipFile(fmu, "w") as archive:
        for path in sorted(staging.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(staging).as_posix())
    return fmu


@pytest.fixture(scope="module")
def gain_fmu(tmp_path_factory) -> Path:
    return build_gain_fmu(tmp_path_factory.mktemp("gain"))


def ring(fmu: Path, declared: list[str], bad: str, *, strict: tuple[str, ...] = (), mode: float = 1.0,
         stop: float = 0.1) -> cosim.SystemDescription:
    """Instances ``a -> b -> c -> a`` (each y into the next one's u), declared in the order ``declared``;
    instance ``bad`` fails (``mode``) from :data:`FAIL_TIME`; ``strict`` ones refuse a non-finite input."""
    parameters = {"a": {"gain": 0.5, "offset": 1.0}, "b": {"gain": 0.8, "offset": 0.25},
                  "c": {"gain": -0.6, "offset": 0.5}}
    parameters[bad].update(mode=mode, fail_time=FAIL_TIME)
    for name in strict:
        parameters[name]["strict"] = 1.0
    components = tuple(cosim.Component(name, str(fmu), parameters[name]) for name in declared)
    connections = tuple(cosim.Connection(f"{source}.y", f"{target}.u")
                        for source, target in (("a", "b"), ("b", "c"), ("c", "a")))
    return cosim.SystemDescription(components, connections, cosim.Experiment(0.0, stop, STEP))


def _failure(system: cosim.SystemDescription, algorithm: str, **options) -> cosim.CosimError:
    with pytest.raises(cosim.CosimError) as raised:
        cosim.run(system, algorithm, **options)
    return raised.value


# (declared order, Gauss-Seidel order, the bad instance): the bad one stepped first, and second, with the
# instances stepped after it declared before it (so the first non-finite value in Y is not its own)
ORDERS = {"first": (["b", "c", "a"], ["a", "b", "c"], "a"),
          "second": (["c", "b", "a"], ["a", "b", "c"], "b")}


@pytest.mark.parametrize("loop", ["python", "compiled"])
@pytest.mark.parametrize("place", sorted(ORDERS))
def test_gauss_seidel_names_the_instance_that_returned_the_nan(gain_fmu, place, loop) -> None:
    declared, order, bad = ORDERS[place]
    error = _failure(ring(gain_fmu, declared, bad), "gauss-seidel", algorithm_options={"order": order},
                     extrapolation=2, loop=loop)
    assert error.instance == bad, str(error)
    assert str(error).startswith(f"FMU instance {bad!r} returned y = nan at t = {FAIL_TIME:.9g} s"), str(error)
    assert error.time == pytest.approx(FAIL_TIME, abs=1e-12)


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_jacobi_names_the_instance_that_returned_the_nan(gain_fmu, loop) -> None:
    error = _failure(ring(gain_fmu, ["c", "b", "a"], "b"), "jacobi", loop=loop)
    assert error.instance == "b" and str(error).startswith(f"FMU instance 'b' returned y = nan at t = "
                                                           f"{FAIL_TIME:.9g} s"), str(error)


@pytest.mark.parametrize("algorithm", ["iterative", "newton"])
def test_the_iterations_name_the_instance_that_returned_the_nan(gain_fmu, algorithm) -> None:
    """Was: 'did not converge ... (normalised residual nan)' after every iteration, naming no instance."""
    error = _failure(ring(gain_fmu, ["c", "b", "a"], "b"), algorithm)
    assert error.instance == "b" and str(error).startswith(f"FMU instance 'b' returned y = nan at t = "
                                                           f"{FAIL_TIME:.9g} s"), str(error)


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_an_fmu_that_refuses_the_nan_it_was_given_blames_the_instance_that_returned_it(gain_fmu, loop) -> None:
    """Instance c checks its inputs (as railcosim's FMUs do) and refuses the step with b's NaN: the error
    names b, which returned it, and keeps c's refusal."""
    error = _failure(ring(gain_fmu, ["c", "b", "a"], "b", strict=("c",)), "gauss-seidel",
                     algorithm_options={"order": ["a", "b", "c"]}, loop=loop)
    text = str(error)
    assert error.instance == "b", text
    assert text.startswith(f"FMU instance 'b' returned y = nan at t = {FAIL_TIME:.9g} s"), text
    assert "FMU instance 'c': fmi2DoStep" in text and "input u is not finite; step refused" in text, text



@pytest.mark.slow  # a real process each (about 2 s of CPU)
@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_a_segfault_inside_fmi2DoStep_names_the_instance_and_the_call_on_stderr(gain_fmu, tmp_path, loop) -> None:
    """``railcosim run`` in a real process on a system whose instance b dereferences a null pointer in
    fmi2DoStep: it dies of SIGSEGV, and stderr names the instance and the FMI function (in the compiled
    loop from the loop's own record), followed by faulthandler's Python traceback."""
    from railcosim.cosim.ssp import write_ssp

    ssp = write_ssp(tmp_path / "ring.ssp", ring(gain_fmu, ["c", "b", "a"], "b", mode=2.0))
    done = subprocess.run([sys.executable, "-m", "railcosim", "run", str(ssp), "--quiet", "--stop", "0.1",
                           "--out", str(tmp_path / "out"), "--loop", loop], capture_output=True, text=True, timeout=120,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONFAULTHANDLER"})
    assert done.returncode == -11, (done.returncode, done.stderr[-3000:])  # SIGSEGV, as the crash itself
    where = " (in the compiled loop)" if loop == "compiled" else ""
    assert "railcosim: fatal signal SIGSEGV\n" in done.stderr, done.stderr[-3000:]
    assert f"railcosim: the process crashed inside an FMU call: instance 'b', fmi2DoStep{where}\n" in done.stderr
    assert done.stderr.count("crashed inside an FMU call") == 1, done.stderr  # only the call that was running
    assert "Fatal Python error: Segmentation fault" in done.stderr  # faulthandler's traceback follows
    assert ("in run_block" if loop == "compiled" else "in do_step") in done.stderr, done.stderr[-3000:]


_CRASH_AFTER_A_RUN = """
import ctypes, sys
from pathlib import Path
sys.path[:0] = sys.argv[2:]
from railcosim import cosim
from railcosim.cosim.compiled.crash import enable_crash_reports
from test_nan_and_crash import ring
assert enable_crash_reports() is None
system = ring(Path(sys.argv[1]), ["c", "b", "a"], "b", mode=0.0, stop=0.5)
simulation = cosim.CoSimulation(system, "gauss-seidel")
simulation.run()
assert simulation.loop_info["used"] == "compiled"
cosim.run(system, "jacobi", extrapolation=0, loop="python")
ctypes.string_at(0)  # a crash in no FMU call, after both loops made thousands of them
"""


@pytest.mark.slow  # a real process each (about 2 s of CPU)
def test_a_crash_outside_the_fmus_says_no_fmu_call_was_running(gain_fmu) -> None:
    """The record is cleared after every call, in both loops: a crash after them blames no FMU."""
    done = subprocess.run([sys.executable, "-c", _CRASH_AFTER_A_RUN, str(gain_fmu), str(Path(__file__).parent),
                           str(DATA.parent)], capture_output=True, text=True, timeout=120)
    assert done.returncode == -11, (done.returncode, done.stderr[-3000:])
    assert "railcosim: no FMU call was running (the crash is not inside an FMU)\n" in done.stderr, done.stderr[-3000:]
    assert "crashed inside an FMU call" not in done.stderr


_CRASHING_WORKER = """
import ctypes
from railcosim.harness.workers import map_in_workers
try:
    map_in_workers(ctypes.string_at, [0, 0], workers=2)  # string_at(0): a null pointer read in each worker
except RuntimeError as error:
    print("PARENT:", error)
"""


@pytest.mark.slow  # a real process each (about 2 s of CPU)
def test_a_sweep_worker_that_crashes_prints_the_report() -> None:
    """Sweep workers enable the report as the command line does: a worker's crash is reported on the
    stderr they share with their parent, which goes on to its own message."""
    done = subprocess.run([sys.executable, "-c", _CRASHING_WORKER], capture_output=True, text=True, timeout=120)
    assert "PARENT: a worker process ended unexpectedly" in done.stdout, (done.stdout, done.stderr[-3000:])
    assert "railcosim: fatal signal SIGSEGV\nrailcosim: no FMU call was running" in done.stderr, done.stderr[-3000:]
    assert "Fatal Python error: Segmentation fault" in done.stderr
