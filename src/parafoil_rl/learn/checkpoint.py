"""Checkpoints that load without executing code: arrays in `.npz` (no pickle), metadata in JSON.

A checkpoint is a pair `NAME.npz` + `NAME.json`. The JSON manifest records what the arrays
are (kind, config, seed, package version, episode, ...) and the SHA-256 of the `.npz`, so a
truncated or altered file is caught before it is used. Both files are written to a temporary
name and renamed into place, so an interrupted save never leaves a half-written checkpoint.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from pathlib import Path
from typing import Any

import jax
import numpy as np


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or does not fit what it is loaded into."""


def _keys(tree) -> tuple[list[str], list, Any]:
    leaves_with_path, treedef = jax.tree_util.tree_flatten_with_path(tree)
    keys = [jax.tree_util.keystr(path) for path, _ in leaves_with_path]
    return keys, [leaf for _, leaf in leaves_with_path], treedef


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save(path_stem: str | Path, tree, manifest: dict[str, Any]) -> Path:
    """Save the arrays of pytree `tree` and `manifest`; returns the manifest path."""
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    keys, leaves, _ = _keys(tree)
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.asarray(v) for k, v in zip(keys, leaves)})
    data = buffer.getvalue()
    manifest = dict(manifest, arrays=keys, sha256=hashlib.sha256(data).hexdigest())
    _atomic_write(stem.with_suffix(".npz"), data)
    _atomic_write(stem.with_suffix(".json"), json.dumps(manifest, indent=2, default=_json_default).encode())
    return stem.with_suffix(".json")


def _json_default(obj):
    if isinstance(obj, (np.generic,)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def read_manifest(path_stem: str | Path) -> dict[str, Any]:
    stem = Path(path_stem)
    mpath = stem.with_suffix(".json")
    if not mpath.is_file():
        raise CheckpointError(f"checkpoint {stem}: manifest {mpath} not found")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"checkpoint {stem}: manifest {mpath} is not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or "sha256" not in manifest or "arrays" not in manifest:
        raise CheckpointError(f"checkpoint {stem}: manifest {mpath} lacks 'sha256'/'arrays'")
    return manifest


def load(path_stem: str | Path, template) -> tuple[Any, dict[str, Any]]:
    """Load arrays into the structure of `template` (a pytree of the expected shapes/dtypes)."""
    stem = Path(path_stem)
    manifest = read_manifest(stem)
    npz_path = stem.with_suffix(".npz")
    try:
        data = npz_path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"checkpoint {stem}: cannot read {npz_path} ({exc.strerror})") from None
    if hashlib.sha256(data).hexdigest() != manifest["sha256"]:
        raise CheckpointError(f"checkpoint {stem}: {npz_path.name} is corrupt (checksum does not match its manifest)")
    try:
        arrays = np.load(io.BytesIO(data), allow_pickle=False)
        stored = {k: arrays[k] for k in arrays.files}
    except (ValueError, OSError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"checkpoint {stem}: {npz_path.name} cannot be read ({exc})") from None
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
        if stored[k].shape != ref.shape:
            raise CheckpointError(f"checkpoint {stem}: array {k} has shape {stored[k].shape}, expected {ref.shape}")
        out.append(stored[k].astype(ref.dtype))
    return jax.tree_util.tree_unflatten(treedef, out), manifest
