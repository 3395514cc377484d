"""The compiled loop's cache (railcosim.cosim.compiled.build): a damaged library is found and rebuilt.

A truncated library used to end every later run with SIGBUS and no message, and a valid library
without the loop's functions with an ``AttributeError`` traceback. The truths: the run after the
damage gives the same results file, byte for byte, as the run before it (the compiled loop is
deterministic), the cached file is whole again (its size and SHA-256 are the record's), and
where the rebuild fails too the run takes the Python loop and says why, as without a compiler.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from railcosim import cosim, physics
from railcosim.cosim import compiled
from railcosim.cosim.compiled import build  # noqa: F401  (the module the tests patch)
from railcosim.fmus import vehicle_system

pytestmark = pytest.mark.skipif(compiled.find_compiler() is None, reason="no C compiler: nothing is cached")

STEP = 1e-3


def _system(fmus_dir, stop=0.3):
    return vehicle_system(physics.paper_example(), physics.Excitation.case_track(wavelength=25.0), "full",
                          experiment=cosim.Experiment(0.0, stop, STEP), fmu_dir=fmus_dir)


def _cached(cache: Path) -> Path:
    (library,) = cache.glob("loop-*.so")
    return library


def _whole(library: Path) -> bool:
    """Whether the cached library is the one its record describes."""
    record = json.loads(library.with_suffix(".json").read_text())
    data = library.read_bytes()
    return record == {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _foreign_library(path: Path) -> None:
    """A valid shared library at ``path`` that has none of the loop's functions."""
    source = path.with_name("foreign.c")
    source.write_text("int railcosim_something_else(void) { return 1; }\n")
    subprocess.run([compiled.find_compiler(), "-shared", "-fPIC", "-o", str(path), str(source)], check=True)
    source.unlink()


def _run_cli(fmus_dir: Path, out: Path, cache: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "railcosim", "run", "case1_track", "--slaves", "inprocess",
                           "--stop", "0.3", "--step", str(STEP), "--quiet", "--fmu-dir", str(fmus_dir),
                           "--out", str(out)], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "RAILCOSIM_CACHE": str(cache)})


@pytest.mark.slow
def test_a_truncated_cached_library_is_rebuilt_and_the_run_writes_the_same_file(fmus_dir, tmp_path) -> None:
    """Real processes: the first builds the library, the second finds it truncated (as a full disk or a
    killed copy leaves it), says so on stderr, rebuilds it and writes the same signals.csv."""
    cache = tmp_path / "cache"
    clean = _run_cli(fmus_dir, tmp_path / "clean", cache)
    assert clean.returncode == 0, clean.stderr[-2000:]
    library = _cached(cache)
    assert _whole(library)
    whole_size = library.stat().st_size
    with open(library, "r+b") as handle:  # half of it, as an interrupted write leaves it
        handle.truncate(whole_size // 2)
    damaged = _run_cli(fmus_dir, tmp_path / "damaged", cache)
    assert damaged.returncode == 0, damaged.stderr[-2000:]  # (was: -7, SIGBUS, and nothing on stderr)
    assert (f"could not be verified ({library} is {whole_size // 2} bytes, {whole_size} as built (truncated or "
            "replaced)); rebuilt it") in " ".join(damaged.stderr.split()), damaged.stderr
    assert _whole(library) and library.stat().st_size == whole_size
    assert not list(cache.glob(".loop-*"))  # no temporary file left
    (first,), (second,) = ((tmp_path / name).glob("case1_track/*/signals.csv") for name in ("clean", "damaged"))
    meta = json.loads((second.parent / "metadata.json").read_text())
    assert meta["loop"]["used"] == "compiled" and meta["status"] == "completed"
    assert first.read_bytes() == second.read_bytes()


@pytest.mark.parametrize("recorded", [False, True], ids=["unrecorded", "recorded"])
def test_a_cached_library_without_the_loops_functions_is_rebuilt(fmus_dir, tmp_path, monkeypatch,
                                                                 recorded) -> None:
    """A valid ELF in the library's place: found by its hash, or (its record made for it) by the functions
    the loop needs; rebuilt either way, and the run's results are the clean run's to the last bit."""
    monkeypatch.setenv("RAILCOSIM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(compiled.build, "_LIBRARY", None)
    clean = cosim.run(_system(fmus_dir), slaves="inprocess")
    assert clean.metadata["loop"]["used"] == "compiled"
    library = _cached(tmp_path / "cache")
    _foreign_library(library)
    if recorded:
        data = library.read_bytes()
        library.with_suffix(".json").write_text(json.dumps({"size": len(data),
                                                            "sha256": hashlib.sha256(data).hexdigest()}))
    monkeypatch.setattr(compiled.build, "_LIBRARY", None)  # as a new process finds the cache
    why = "lacks the compiled loop's functions" if recorded else "SHA-256 differs|bytes, .* as built"
    with pytest.warns(RuntimeWarning, match=f"could not be verified .*({why}).*; rebuilt it"):
        again = cosim.run(_system(fmus_dir), slaves="inprocess")
    assert again.metadata["loop"]["used"] == "compiled" and _whole(library)
    assert again.signals.keys() == clean.signals.keys()
    for name in clean.signals:
        assert again[name].tobytes() == clean[name].tobytes(), name


def test_when_the_rebuild_fails_too_the_run_takes_the_python_loop_and_says_why(fmus_dir, tmp_path,
                                                                               monkeypatch) -> None:
    """As without a compiler: ``loop = "auto"`` takes the Python loop with the reason in the metadata,
    ``loop = "compiled"`` is refused with it."""
    compiler = tmp_path / "cc"  # the system's compiler until the file ``broken`` exists
    compiler.write_text(f"#!/bin/sh\n[ -e {tmp_path}/broken ] && {{ echo 'cc: out of order' >&2; exit 1; }}\n"
                        f"exec {compiled.find_compiler()} \"$@\"\n")
    compiler.chmod(0o755)
    monkeypatch.setenv("CC", str(compiler))
    monkeypatch.setenv("RAILCOSIM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))  # the fallback folder, this test's own
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(compiled.build, "_LIBRARY", None)
    assert not isinstance(compiled.compiled_library(), str)
    library = _cached(tmp_path / "cache")
    library.write_bytes(library.read_bytes()[:1000])
    (tmp_path / "broken").touch()
    monkeypatch.setattr(compiled.build, "_LIBRARY", None)
    result = cosim.run(_system(fmus_dir, stop=0.01), slaves="inprocess")
    loop = result.metadata["loop"]
    assert loop["used"] == "python", loop
    assert (f"the cached compiled loop could not be verified ({library} is 1000 bytes" in loop["reason"]
            and "and rebuilding it in" in loop["reason"] and "cc: out of order" in loop["reason"]), loop
    with pytest.raises(cosim.CosimError, match="could not be verified"):
        cosim.run(_system(fmus_dir, stop=0.01), slaves="inprocess", loop="compiled")
    assert library.stat().st_size == 1000 and not list((tmp_path / "cache").glob(".loop-*"))


_LOAD = """
import sys
from railcosim.cosim import compiled
library = compiled.compiled_library()
print("LOADED" if not isinstance(library, str) else library)
"""


def test_two_processes_building_the_library_at_once_both_load_a_whole_one(tmp_path) -> None:
    """Sweep workers starting together on an empty cache: each compiles under its own temporary name,
    loads that file and renames it; both load, and the cache holds one whole library and no temporary file."""
    env = {**os.environ, "RAILCOSIM_CACHE": str(tmp_path / "cache")}
    processes = [subprocess.Popen([sys.executable, "-c", _LOAD], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True, env=env) for _ in range(2)]
    outputs = [process.communicate(timeout=300) for process in processes]
    assert [out.strip() for out, _ in outputs] == ["LOADED", "LOADED"], outputs
    library = _cached(tmp_path / "cache")
    assert _whole(library) and not list((tmp_path / "cache").glob(".loop-*"))
