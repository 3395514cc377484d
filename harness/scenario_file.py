"""Reading a scenario file and checking its values, with messages that name the key and the value.

The checks every part of a scenario uses (a type, one of some choices, a finite positive number,
a label for a name, no unknown key), the shipped scenarios by name, and a misspelt name or key
answered with the closest ones ("did you mean").
"""

from __future__ import annotations

import difflib
import math
import re
import stat
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from railcosim.physics import ParameterError
from railcosim.physics.errors import reject_unknown_keys

__all__ = ["ScenarioError", "SCENARIO_DIR", "shipped_scenarios", "scenario_source", "read_scenario_file",
           "did_you_mean", "known_keys", "one_of", "expect", "shown", "check_integers", "positive", "check_name",
           "tables"]

#: Folder of the scenarios shipped with railcosim.
SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
#: A scenario name becomes a folder under the results folder: a label, never a path.
_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")
_NAME_LENGTH = 128
#: TOML integers are 64-bit; tomllib reads any size, and a larger one cannot become a float.
_INT_RANGE = (-2**63, 2**63 - 1)


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the key and the value."""


def did_you_mean(word: str, choices: Iterable[str], quote: bool = False, prefix: str = "") -> str:
    """``" (did you mean X?)"`` with the closest of ``choices`` to ``word``, or ``""`` if none is close.

    Parameters
    ----------
    word : str
        What the user wrote.
    choices : iterable of str
        What would have been understood.
    quote : bool
        Show the suggestion as ``repr`` (keys), else as written (names, commands).
    prefix : str
        Put before the suggestion (the table of a key: ``"master."``).
    """
    close = difflib.get_close_matches(word, sorted(choices), n=1)
    if not close:
        return ""
    suggestion = prefix + close[0]
    return f" (did you mean {suggestion!r}?)" if quote else f" (did you mean {suggestion}?)"


def known_keys(where: str, data: dict[str, Any], allowed: set[str]) -> None:
    """Raise :class:`ScenarioError` naming the first key of ``data`` outside ``allowed``, and the allowed ones."""
    try:
        reject_unknown_keys(where, data, allowed)
    except ParameterError as error:
        # A ScenarioError, not the physics' error: the key is one of the file's, not a model parameter.
        prefix = f"{where}." if where else ""
        hint = did_you_mean(str(error.field).rpartition(".")[2], allowed, quote=True, prefix=prefix)
        raise ScenarioError(f"unknown key {error.field!r}{hint}; allowed {where + ' ' if where else 'top-level '}"
                            f"keys: {', '.join(sorted(allowed))}") from None


def one_of(key: str, value: Any, choices: Iterable[Any]) -> Any:
    """``value`` if it is one of ``choices``; else :class:`ScenarioError` naming the key and the choices."""
    choices = list(choices)  # a list: an unhashable value (a table, an array) is simply not found
    if value not in choices:
        names = [repr(choice) for choice in choices]
        listed = names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"
        raise ScenarioError(f"{key} = {value!r}: must be {listed}")
    return value


#: How a type is named in a message (TOML's words: a table, a list).
_TYPE_NAMES = {dict: "a table", list: "a list", str: "a string", int: "an integer", float: "a number",
               (int, float): "a number"}


def expect(kind: type | tuple, key: str, value: Any) -> Any:
    """``value`` if it is a ``kind``; else :class:`ScenarioError` naming the key, the value and the type wanted."""
    if not isinstance(value, kind) or (isinstance(value, bool) and kind in (int, float, (int, float))):
        names = _TYPE_NAMES.get(kind) or (kind.__name__ if isinstance(kind, type) else
                                          " or ".join(k.__name__ for k in kind))
        raise ScenarioError(f"{key} = {shown(value)}: must be {names}")
    return value


def shown(value: Any) -> str:
    """``repr(value)``, shortened for a one-line message (a 400-digit integer, a long list)."""
    text = repr(value)
    if len(text) <= 60:
        return text
    if isinstance(value, int):
        return f"{text[:6]}...{text[-3:]} ({len(text.lstrip('-'))} digits)"
    return f"{text[:50]}... ({len(text)} characters)"


def check_integers(data: Any, key: str = "") -> None:
    """Refuse an integer beyond 64 bits anywhere in ``data``, naming its dotted key.

    TOML integers are 64-bit, but ``tomllib`` reads any size; a larger one would end in an
    ``OverflowError`` wherever it becomes a float (``master.step = 1`` and 400 zeros).
    """
    if isinstance(data, Mapping):
        for part, value in data.items():
            check_integers(value, f"{key}.{part}" if key else str(part))
    elif isinstance(data, list):
        for index, value in enumerate(data):
            check_integers(value, f"{key}[{index}]")
    elif isinstance(data, int) and not isinstance(data, bool) and not _INT_RANGE[0] <= data <= _INT_RANGE[1]:
        raise ScenarioError(f"{key} = {shown(data)}: too large (integers have at most 64 bits; write a float "
                            "such as 1e400 if you mean it)")


def positive(key: str, value: Any) -> float:
    """``value`` as a float if it is a finite number > 0; else :class:`ScenarioError` naming the key."""
    number = float(expect((int, float), key, value))
    if not (math.isfinite(number) and number > 0):
        raise ScenarioError(f"{key} = {value!r}: must be a finite number > 0")
    return number


def check_name(name: Any, key: str = "name") -> str:
    """A scenario name: a label that becomes one folder under the results folder, never a path.

    Parameters
    ----------
    name : object
        The value given for ``key``.
    key : str
        What the user wrote (``name``), for the message.

    Returns
    -------
    str
        ``name``, if it is letters, digits, ``_``, ``-`` and ``.``, not starting with ``.``
        and at most 128 characters.

    Raises
    ------
    ScenarioError
        Otherwise (``../../somewhere``, ``/tmp/x``, ``""``), naming the key and the value.
    """
    if not isinstance(name, str) or len(name) > _NAME_LENGTH or not _NAME.fullmatch(name):
        raise ScenarioError(f"{key} = {shown(name)}: must be a label of letters, digits, '_', '-' and '.' that "
                            f"does not start with '.' (at most {_NAME_LENGTH} characters); it names the results "
                            "folder")
    return name


def tables(where: str, data: Mapping[str, Any], keys: Iterable[str]) -> None:
    """Refuse a non-table value of ``keys`` in ``data`` before the physics tries ``dict()`` on it."""
    for key in keys:
        if key in data:
            expect(dict, f"{where}.{key}", data[key])


def read_scenario_file(path: Path) -> dict[str, Any]:
    """The TOML data of a scenario file; :class:`ScenarioError` saying what the path is if it is not one."""
    try:
        mode = path.stat().st_mode
    except (FileNotFoundError, NotADirectoryError):
        hint = did_you_mean(str(path), shipped_scenarios()) if path.suffix == "" and len(path.parts) == 1 else ""
        raise ScenarioError(f"scenario file {str(path)!r} not found{hint}") from None
    except OSError as error:
        raise ScenarioError(f"scenario file {str(path)!r} cannot be read: {error.strerror}") from None
    if not stat.S_ISREG(mode):
        kinds = ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                 (stat.S_ISFIFO, "a named pipe"), (stat.S_ISSOCK, "a socket"))
        kind = next((name for test, name in kinds if test(mode)), "not a regular file")
        raise ScenarioError(f"scenario {str(path)!r} is {kind}, not a scenario file (give a .toml file or the name "
                            f"of a shipped scenario: {', '.join(shipped_scenarios())})")
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ScenarioError(f"scenario file {str(path)!r} cannot be read: {error.strerror}") from None
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ScenarioError(f"{path}: UTF-16 text; TOML files are UTF-8 (save it as UTF-8)")
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark is harmless (editors on Windows write one)
    except UnicodeDecodeError as error:
        line = raw[:error.start].count(b"\n") + 1
        raise ScenarioError(f"{path}: not UTF-8 text (line {line}: byte 0x{raw[error.start]:02x}); TOML files are "
                            "UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{path}: not valid TOML: {error}") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise ScenarioError(f"{path}: not a scenario: its arrays or tables are nested too deeply to read") from None


def shipped_scenarios() -> dict[str, Path]:
    """The scenarios shipped with railcosim, by name."""
    return {path.stem: path for path in sorted(SCENARIO_DIR.glob("*.toml"))}


def scenario_source(source: str) -> str | Path:
    """A scenario file, or the file of the shipped scenario of that name (a file of that name wins).

    Anything else is returned as given: :func:`read_scenario_file` says what it is (missing, with
    the closest shipped names; a folder; a device).
    """
    shipped = shipped_scenarios()
    try:
        is_file = Path(source).is_file()
    except OSError:  # a name too long for the file system: read_scenario_file says it cannot be read (exit 2)
        is_file = False
    if not is_file and source in shipped:
        return shipped[source]
    return source
