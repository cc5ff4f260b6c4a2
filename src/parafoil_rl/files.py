"""Output files for the whole package: one atomic writer, one JSON encoder, one output-path check.

The base layer: it imports nothing from the package, and every layer above writes through it.

- `atomic_write(path, data)` and `atomic_output(path)`: a reader (or a kill) sees the old file or
  the new one, whole. The new content goes to a unique temporary file beside the target, is
  fsynced and renamed over it. A target that exists and is not a regular file (a device, a FIFO,
  a folder) is refused rather than replaced, and a symbolic link is written through (its target
  is replaced, the link stays).
- `to_json(obj)` / `json_clean(obj)`: numpy scalars and arrays become plain numbers and lists,
  and NaN or infinity becomes `null` (a mean landing error with no landing is "no value", and
  strict JSON has no NaN). Dict keys become strings.
- `check_output_file(path, flag)`: refuse a path that cannot be written, before any work is done.
- `open_text(path)`: read a text file, or its gzipped copy `path.gz` (the committed run logs).
"""

from __future__ import annotations

import contextlib
import errno
import glob
import gzip
import json
import math
import os
import re
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any


class OutputError(ValueError):
    """An output path that cannot (or must not) be written; the message names the path."""


def _target(path: str | Path) -> Path:
    """Where the bytes for `path` go: through a symbolic link to its target; refuse non-regular files."""
    path = Path(path)
    if path.is_symlink():
        path = Path(os.path.realpath(path))
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return path
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror})") from None
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
        raise OutputError(f"{path}: is {kind}; refusing to replace it with an output file")
    return path


def _fsync_dir(folder: Path) -> None:
    try:  # make the rename itself durable
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # pragma: no cover - directories cannot be fsynced on some filesystems
        pass


@contextlib.contextmanager
def atomic_output(path: str | Path, hook: Callable[[str], None] | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `path` to write; on success it is renamed over `path`.

    For writers that need a file name (matplotlib, onnx, animation writers). The temporary name
    keeps the target's suffix (writers choose the format from it) and is unique per call, so two
    processes writing one target never share a temporary file. `hook(point)` is called at
    `before-rename:NAME` and `after-rename:NAME` (the checkpoint crash tests inject faults there).
    """
    target = _target(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    _sweep(target.parent.glob(f".{glob.escape(target.stem)}.*.tmp{glob.escape(target.suffix)}"))  # a killed writer's
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{target.stem}.{os.getpid()}.", suffix=f".tmp{target.suffix}", dir=target.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        if hook:
            hook(f"before-rename:{target.name}")
        _target(target)  # still not a device or folder (it may have been replaced meanwhile)
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()
    if hook:
        hook(f"after-rename:{target.name}")
    _fsync_dir(target.parent)


def atomic_write(path: str | Path, data: bytes | str, hook: Callable[[str], None] | None = None) -> Path:
    """Write `data` to `path` atomically (see `atomic_output`); returns the path written."""
    if isinstance(data, str):
        data = data.encode()
    with atomic_output(path, hook) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def json_clean(obj: Any) -> Any:
    """`obj` with numpy values made plain and NaN / infinity made None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy scalar or array
        return json_clean(obj.tolist())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def to_json(obj: Any, indent: int | None = 2) -> str:
    """The package's JSON text of `obj` (after `json_clean`; never NaN or Infinity tokens)."""
    return json.dumps(json_clean(obj), indent=indent, allow_nan=False)


def write_json(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    """`to_json(obj)` written atomically to `path`."""
    return atomic_write(path, to_json(obj, indent) + "\n")


def check_output_file(path: str | Path, flag: str) -> Path:
    """Refuse an output file path that cannot be written, before any work is done."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{flag} {path}: is a folder; give a file name")
    try:
        _target(path)
    except OutputError as exc:
        raise OutputError(f"{flag} {exc}") from None
    parent = path.parent
    existing = next((p for p in (parent, *parent.parents) if p.exists()), Path("."))
    if not existing.is_dir():
        raise OutputError(f"{flag} {path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise OutputError(f"{flag} {path}: not writable")
    return path


def open_text(path: str | Path, newline: str | None = None) -> IO[str]:
    """Open the text file `path` for reading, or `path` + ".gz" (gzip, text mode) when only that exists.

    The committed copies of run logs are stored gzipped (`results/logs/.../episodes.csv.gz`) while
    a run folder's live log is plain: readers ask for `episodes.csv` and get whichever is there,
    the plain file first. A `path` that itself ends in .gz is read through gzip. Neither there:
    FileNotFoundError naming the path (and its .gz name).
    """
    path = Path(path)
    if path.exists():
        return gzip.open(path, "rt", newline=newline) if path.suffix == ".gz" else path.open(newline=newline)
    gz = path.with_name(path.name + ".gz")
    if gz.exists():
        return gzip.open(gz, "rt", newline=newline)
    raise FileNotFoundError(errno.ENOENT, f"no such file, nor its gzipped copy {gz.name}", str(path))


class InputError(ValueError):
    """An input file that cannot (or must not) be read; the message names the path."""


def read_limited(path: str | Path, limit: int, what: str = "file") -> bytes:
    """The bytes of the regular file `path`, refused in one line naming it when it is missing, not a
    regular file (a FIFO or a device would block or never end), or larger than `limit` bytes."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what}") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot be read ({getattr(exc, 'strerror', None) or exc})") from None
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
        raise InputError(f"{path}: is {kind}; a {what} must be a regular file")
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)  # never more than the limit, whatever the size on disk says
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(data) > limit:
        raise InputError(f"{path}: larger than {limit:,} bytes; a {what} may hold at most that")
    return data


TEMPORARY_PATTERNS = (".*.tmp*", "*.tmp[0-9]*")  # atomic_output's names, and the package's older ones


def _writer_pid(path: Path) -> int | None:
    """The PID in a temporary's name (`.STEM.PID.XXXXXXXX.tmpSUFFIX`, or the older `NAME.tmpPID`)."""
    m = re.search(r"\.(\d+)\.[A-Za-z0-9_]{8}\.tmp", path.name) or re.search(r"\.(?:tmp|old-)(\d+)$", path.name)
    return int(m.group(1)) if m else None


def _alive(pid: int | None) -> bool:
    if pid is None or pid == os.getpid():
        return pid is not None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def _sweep(paths) -> list[Path]:
    removed = []
    for p in paths:
        if p.is_file() and not p.is_symlink() and not _alive(_writer_pid(p)):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def sweep_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporary files that killed writers left in `folder` (not its subfolders): those
    whose writer (the PID in the name) is no longer running, or that carry no PID; the names
    removed. A live writer's temporary stays."""
    folder = Path(folder)
    return [p for pattern in TEMPORARY_PATTERNS for p in _sweep(folder.glob(pattern))]


def temporary_folder(parent: str | Path, name: str) -> Path:
    """A new folder `.NAME.PID.XXXXXXXX.tmpdir` in `parent` for output that is renamed into place
    once whole; what killed writers left for NAME (such folders, and `.NAME.old-PID` ones moved
    aside during a replace) is removed first."""
    import shutil

    parent = Path(parent)
    parent.mkdir(parents=True, exist_ok=True)
    stale = [*parent.glob(f".{glob.escape(name)}.*.tmpdir"), *parent.glob(f".{glob.escape(name)}.old-*")]
    for old in stale:  # a killed writer's half-written folder, or the previous output it was replacing
        if old.is_dir() and not old.is_symlink() and not _alive(_writer_pid(old)):
            shutil.rmtree(old, ignore_errors=True)
    return Path(tempfile.mkdtemp(prefix=f".{name}.{os.getpid()}.", suffix=".tmpdir", dir=parent))
