"""Checkpoints that load without executing code: arrays in `.npz` (no pickle), metadata in JSON.

A checkpoint is a pair `NAME.npz` + `NAME.json`. The JSON manifest records what the arrays
are (kind, config, seed, package version, episode, ...) and the SHA-256 of the `.npz`, so a
truncated or altered file is caught before it is used.

Crash safety: each file is written to a temporary name, fsynced and renamed into place, and
the `.npz` also carries its own manifest (entry `__manifest__`, with a SHA-256 of the arrays),
so it is complete on its own. A kill between the two renames leaves a new `.npz` beside the
previous `.json`; the loader then finds the checksum mismatch, checks the `.npz` against its
embedded manifest and uses it. Either the previous checkpoint or the new one loads, never a
mixed pair. Anything else that does not check out is refused as corrupt.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import zipfile
from pathlib import Path
from typing import Any

import jax
import numpy as np

from parafoil_rl import files

EMBEDDED = "__manifest__"
FAULT_ENV = "PARAFOIL_FAULT_AT"  # test-only: SIGKILL this process at the named point (see _fault)


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or does not fit what it is loaded into."""


def _fault(point: str) -> None:
    """Fault injection for the crash tests: `PARAFOIL_FAULT_AT=point[@N]` kills the process with
    SIGKILL the N-th time (default 1st) it passes `point`, e.g. `after-rename:state.npz`."""
    wanted = os.environ.get(FAULT_ENV)
    if not wanted:
        return
    name, _, nth = wanted.partition("@")
    if name != point:
        return
    _FAULT_COUNTS[point] = _FAULT_COUNTS.get(point, 0) + 1
    if _FAULT_COUNTS[point] == int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


_FAULT_COUNTS: dict[str, int] = {}


def _keys(tree) -> tuple[list[str], list, Any]:
    leaves_with_path, treedef = jax.tree_util.tree_flatten_with_path(tree)
    keys = [jax.tree_util.keystr(path) for path, _ in leaves_with_path]
    return keys, [leaf for _, leaf in leaves_with_path], treedef


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """`files.atomic_write` with the crash tests' fault points (`_fault`, looked up at each call)."""
    files.atomic_write(path, data, hook=lambda point: _fault(point))


def arrays_digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of `arrays` (independent of zip layout)."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save(path_stem: str | Path, tree, manifest: dict[str, Any], compress: bool = False) -> Path:
    """Save the arrays of pytree `tree` and `manifest`; returns the manifest path."""
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    keys, leaves, _ = _keys(tree)
    arrays = {k: np.asarray(v) for k, v in zip(keys, leaves)}
    manifest = dict(manifest, arrays=keys, arrays_sha256=arrays_digest(arrays))
    embedded = np.frombuffer(json.dumps(manifest, default=_json_default).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buffer, **arrays, **{EMBEDDED: embedded})
    data = buffer.getvalue()
    manifest["sha256"] = hashlib.sha256(data).hexdigest()
    atomic_write(stem.with_suffix(".npz"), data)
    atomic_write(stem.with_suffix(".json"), json.dumps(manifest, indent=2, default=_json_default))
    return stem.with_suffix(".json")


def _json_default(obj):
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _read_json_manifest(stem: Path) -> tuple[dict | None, str | None]:
    """The `.json` manifest, or (None, why it cannot be used)."""
    mpath = stem.with_suffix(".json")
    if not mpath.is_file():
        return None, f"manifest {mpath} not found"
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        return None, f"manifest {mpath} is not valid JSON ({exc})"
    if not isinstance(manifest, dict) or not isinstance(manifest.get("sha256"), str):
        return None, f"manifest {mpath} lacks 'sha256'"
    if not isinstance(manifest.get("arrays"), list):
        return None, f"manifest {mpath} lacks 'arrays'"
    return manifest, None


def _open_npz(stem: Path, data: bytes) -> dict[str, np.ndarray]:
    try:
        arrays = np.load(io.BytesIO(data), allow_pickle=False)
        return {k: arrays[k] for k in arrays.files}
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise CheckpointError(f"checkpoint {stem}: {stem.name}.npz cannot be read ({exc})") from None


def _resolve(stem: Path) -> tuple[dict[str, Any], dict[str, np.ndarray] | None, bytes | None]:
    """(manifest, arrays or None, npz bytes or None) of a checkpoint whose files agree.

    The `.json` is used when the `.npz` matches its checksum; otherwise the manifest embedded
    in the `.npz` is used if the `.npz` is whole by its own check (a save was cut between renames).
    """
    manifest, why = _read_json_manifest(stem)
    npz_path = stem.with_suffix(".npz")
    if not npz_path.is_file():
        if manifest is None:
            raise CheckpointError(f"checkpoint {stem}: {why}")
        raise CheckpointError(f"checkpoint {stem}: {npz_path} not found")
    try:
        data = npz_path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"checkpoint {stem}: cannot read {npz_path} ({exc.strerror})") from None
    if manifest is not None and hashlib.sha256(data).hexdigest() == manifest["sha256"]:
        return manifest, None, data
    # The json is stale, torn or missing: the npz must stand on its own.
    corrupt = f"checkpoint {stem}: {npz_path.name} is corrupt (checksum does not match its manifest)"
    if manifest is None and why and "not found" not in why:
        corrupt = f"checkpoint {stem}: {why}, and {npz_path.name} cannot stand in for it"
    try:
        arrays = _open_npz(stem, data)
        embedded = json.loads(arrays.pop(EMBEDDED).tobytes().decode())
    except (CheckpointError, KeyError, UnicodeDecodeError, json.JSONDecodeError, ValueError, RecursionError):
        if manifest is None and why and "not found" in why:
            raise CheckpointError(f"checkpoint {stem}: {why}") from None
        raise CheckpointError(corrupt) from None
    if not isinstance(embedded, dict) or embedded.get("arrays_sha256") != arrays_digest(arrays):
        raise CheckpointError(corrupt)
    embedded["sha256"] = hashlib.sha256(data).hexdigest()
    return embedded, arrays, data


def read_manifest(path_stem: str | Path) -> dict[str, Any]:
    """The manifest of a checkpoint whose files check out (see the module docstring)."""
    manifest, _, _ = _resolve(Path(path_stem))
    return manifest


def load(path_stem: str | Path, template, pad: tuple[str, ...] = ()) -> tuple[Any, dict[str, Any]]:
    """Load arrays into the structure of `template` (a pytree of the expected shapes/dtypes).

    Arrays whose key contains one of `pad` may be stored shorter along axis 0 (a replay buffer
    saved up to its fill level); they are padded with zeros to the template's shape.
    """
    stem = Path(path_stem)
    manifest, stored, data = _resolve(stem)
    if stored is None:
        stored = _open_npz(stem, data)
        stored.pop(EMBEDDED, None)
    keys, leaves, treedef = _keys(template)
    missing = [k for k in keys if k not in stored]
    extra = [k for k in stored if k not in keys]
    if missing or extra:
        raise CheckpointError(
            f"checkpoint {stem}: arrays do not match the expected structure "
            f"(missing {missing[:3]}, unexpected {extra[:3]})"
        )
    out = []
    for k, ref in zip(keys, leaves):
        ref = np.asarray(ref)
        a = stored[k]
        if a.shape != ref.shape and any(p in k for p in pad) and a.ndim == ref.ndim and a.ndim >= 1:
            if a.shape[1:] == ref.shape[1:] and a.shape[0] <= ref.shape[0]:
                full = np.zeros(ref.shape, a.dtype)
                full[: a.shape[0]] = a
                a = full
        if a.shape != ref.shape:
            raise CheckpointError(f"checkpoint {stem}: array {k} has shape {a.shape}, expected {ref.shape}")
        if a.dtype.kind != ref.dtype.kind:  # complex, text or object arrays never cast silently
            raise CheckpointError(f"checkpoint {stem}: array {k} has dtype {a.dtype}, expected {ref.dtype}")
        out.append(a.astype(ref.dtype))
    return jax.tree_util.tree_unflatten(treedef, out), manifest
