"""Traced programs kept on disk, so that a command's second run skips tracing as well as compiling.

JAX's persistent compile cache (experiments/compile_cache.py) stores compiled executables, but a
new process still traces every jitted function before it can look one up: for a shielded rollout
that is seconds. `call(name, fn, args)` stores the traced program (`jax.export`, StableHLO) of
`fn(*args)` under a key of everything it depends on, and a later process deserializes it instead
of tracing; the compile that follows is then a hit in the persistent cache.

The key holds `name` (which must name the static arguments, e.g. the policy function and the
flight length), the shapes, dtypes and tree structure of `args`, the JAX version and a hash of the
package's own source, so an edited module never meets a stale program. The same program runs
either way: the numbers are those of `jax.jit(fn)(*args)`; `fn` must itself call a jitted function. Off unless `enable(folder)` was
called (the commands do; library calls trace as usual).
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path

import jax

_FOLDER: Path | None = None
_LOADED: dict[str, object] = {}


def enable(folder: str | Path | None) -> None:
    """Keep programs in `folder` (None: off)."""
    global _FOLDER
    _FOLDER = None if folder is None else Path(folder)


@lru_cache(maxsize=1)
def _source_hash() -> str:
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(jax.__version__.encode())
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def _key(name: str, leaves, treedef) -> str:
    shapes = ",".join(f"{jax.numpy.shape(x)}{jax.numpy.result_type(x)}" for x in leaves)
    return hashlib.sha256(f"{name}|{treedef}|{shapes}|{_source_hash()}".encode()).hexdigest()[:32]


def call(name: str, fn, args: tuple, out_tree):
    """`jax.jit(fn)(*args)`, with the traced program loaded from disk when it is there.

    `out_tree` is the tree structure of the result (the caller knows it without tracing); a
    traced program whose result has another structure is an error, never a silent mix-up."""
    return compiled(name, fn, args, out_tree)(*args)


def compiled(name: str, fn, args: tuple, out_tree):
    """A function of arguments shaped as `args` that computes `jax.jit(fn)`, its traced program
    loaded from disk when it is there (`call` without calling it: for a program called many
    times, as a timed decision). Off (no folder): `fn` itself."""
    if _FOLDER is None:  # `fn` dispatches to a jitted function: call it, whose compile is cached by its own
        return fn  # arguments (a fresh jax.jit(fn) here would trace and compile it again on every call)
    leaves, treedef = jax.tree_util.tree_flatten(args)
    key = _key(name, leaves, treedef)
    program = _LOADED.get(key)
    if program is None:

        def flat(*lv):  # pytrees of our NamedTuples do not serialize; their leaves do
            out, tree = jax.tree_util.tree_flatten(fn(*jax.tree_util.tree_unflatten(treedef, lv)))
            if tree != out_tree:
                raise TypeError(f"program {name}: its result is {tree}, not the declared {out_tree}")
            return out

        exported = _load(_FOLDER / f"{key}.stablehlo")
        if exported is None:
            exported = jax.export.export(jax.jit(flat))(*leaves)
            _save(_FOLDER / f"{key}.stablehlo", exported)

        # jitted once per process, over the pytrees themselves (flattened by jit's own fast path):
        # `exported.call` alone lowers and looks the executable up again on every call (0.7 s of a
        # warm `plan`'s two flights)
        def run(*a):
            return jax.tree_util.tree_unflatten(out_tree, exported.call(*jax.tree_util.tree_leaves(a)))

        program = _LOADED[key] = jax.jit(run)
    return program


def function_name(fn) -> str | None:
    """`module.qualname` of a module-level function, what a program's name may hold; None for a
    lambda or a closure, whose name does not say what it computes (trace those every time)."""
    qualname = getattr(fn, "__qualname__", "<unnamed>")
    return None if "<" in qualname else f"{fn.__module__}.{qualname}"


def _load(path: Path):
    try:
        return jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # missing, truncated or from another JAX: trace again (never fatal)
        return None


def _save(path: Path, exported) -> None:
    from parafoil_rl import files

    try:
        files.atomic_write(path, bytes(exported.serialize()))
    except (
        OSError,
        ValueError,
        ImportError,
    ):  # an unwritable cache (or no flatbuffers) only costs the next run a trace
        pass
    if len(os.listdir(path.parent)) > 200:  # keep the folder small: drop the oldest programs
        for old in sorted(path.parent.glob("*.stablehlo"), key=lambda p: p.stat().st_mtime)[:-100]:
            old.unlink(missing_ok=True)
