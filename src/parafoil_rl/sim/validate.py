"""Validation shared by every data file the package reads (scenarios, disturbances, ranges,
demonstrations) and by every command's seed: one rule each, one message style.

Every failure is one line that names the file (or flag), the field and the problem.
"""

from __future__ import annotations

import math
import os
import tomllib
import warnings
from pathlib import Path
from typing import Any, NoReturn

from parafoil_rl.files import InputError, read_limited

MAX_FILE_BYTES = 1_000_000  # a data file larger than this is refused before parsing
SEED_MAX = 2**32 - 1  # what a JAX PRNG key holds


class ScenarioError(ValueError):
    """A scenario file is missing, malformed, or describes an impossible problem."""


def is_regular_file(path: Path) -> bool:
    """`path.is_file()`, false for a name the OS refuses (too long, invalid) instead of raising."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def read_toml(path: Path, kind: str, error: type[ScenarioError] = ScenarioError, hint: str = "") -> dict:
    """A TOML file of at most MAX_FILE_BYTES, parsed; every failure is one `error` line naming the
    file (scenario, disturbance and ranges files share this)."""
    try:
        data = read_limited(path, MAX_FILE_BYTES, f"{kind} file")
    except InputError as exc:
        if "larger than" in str(exc):
            raise error(f"{path}: a {kind} file may hold at most {MAX_FILE_BYTES // 1000} kB{hint}") from None
        raise error(str(exc)) from None
    try:
        return tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise error(f"{path}: nested too deeply to be a {kind} file") from None


def fail(source: str, field_name: str, problem: str) -> NoReturn:
    """Raise the one-line error that names the file, the field and the problem. A field name
    from the file itself (an unknown key) may hold a newline or another control character: it is
    shown escaped, so the message stays one line."""
    shown = field_name if field_name.isprintable() else field_name.encode("unicode_escape").decode("ascii")
    raise ScenarioError(f"{source}: field '{shown}': {problem}")


def check_keys(source: str, where: str, table: Any, allowed: set[str], required: set[str]) -> dict:
    """`table` itself, once it is a table with only `allowed` keys and every `required` one."""
    if not isinstance(table, dict):
        fail(source, where, f"must be a table, got {type(table).__name__}")
    for key in table:
        if key not in allowed:
            fail(source, f"{where}.{key}" if where else key, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    for key in required:
        if key not in table:
            fail(source, f"{where}.{key}" if where else key, "missing")
    return table


def number(source: str, name: str, value: Any) -> float:
    """`value` as a finite float; a bool, a string or a non-finite value is refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        fail(source, name, f"must be a number, got {type(value).__name__} {shown}")
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        fail(source, name, f"must be finite, got {'a number beyond 1e308' if isinstance(value, int) else value}")
    return number


def within(source: str, name: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    """Refuse `value` outside [lo, hi]."""
    if not lo <= value <= hi:
        fail(source, name, f"must lie in [{lo:g}, {hi:g}]{unit}, got {value:g}")


MAX_NAME_CHARS = 100  # a name goes into file names (figures, run folders): one path component


def file_name(source: str, field_name: str, value: Any) -> str:
    """`value` as a name that is safe inside a file name: one non-empty path component, with no
    separator, no `..` and no control character (a name like "../x" would write outside --out)."""
    if not isinstance(value, str) or not value.strip():
        fail(source, field_name, "must be a non-empty string")
    if len(value) > MAX_NAME_CHARS:
        fail(source, field_name, f"at most {MAX_NAME_CHARS} characters, got {len(value)}")
    bad = sorted({c for c in value if c in "/\\:" or ord(c) < 32 or ord(c) == 127})
    if bad or value in (".", "..") or value.startswith("."):
        shown = ", ".join(repr(c) for c in bad) or "a leading '.'"
        fail(source, field_name, f"{value!r} cannot be part of a file name ({shown}); use letters, digits, - and _")
    return value


def shadowed_warning(name: str, kind: str) -> None:
    """Warn when the shipped `name` is used although a file or folder of that name exists here: a
    shipped name wins over a relative path; `./NAME` picks the local one."""
    if os.path.lexists(name):
        warnings.warn(
            f"{kind} '{name}': the shipped {kind} of that name is used, not ./{name} (give ./{name} to use it)",
            stacklevel=3,
        )


def data_file(text: str, kind: str, error: type[ValueError], shipped_hint: str = "") -> Path:
    """The regular file `text` names, or one `error` line saying why not (missing, a folder, a FIFO
    or a device: "no such file" only when there is none)."""
    path = Path(text)
    if is_regular_file(path):
        return path
    try:
        present = os.path.lexists(path)
    except (OSError, ValueError):
        present = False
    hint = f" ({shipped_hint})" if shipped_hint else ""
    if not present:
        raise error(f"{kind} '{text}': no such file{hint}")
    what = "a folder" if path.is_dir() else "not a regular file"
    raise error(f"{kind} '{text}': is {what}; give a TOML file{hint}")


def check_seed(seed: int, flag: str = "--seed") -> int:
    """`seed` itself, once it lies in 0..SEED_MAX; otherwise a ValueError naming `flag`."""
    if not 0 <= seed <= SEED_MAX:
        raise ValueError(f"{flag} must lie in 0..{SEED_MAX}, got {seed}")
    return seed
