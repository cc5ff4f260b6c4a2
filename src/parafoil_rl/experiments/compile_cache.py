"""JAX's persistent compilation cache for the commands: a second run of a command loads its compiled
programs from disk instead of compiling them again."""

from __future__ import annotations

import os
from pathlib import Path

import jax

from parafoil_rl.evaluation import programs


def enable_compile_cache() -> str | None:
    """Keep JAX's compiled programs on disk (~/.cache/parafoil-rl/jax, or $XDG_CACHE_HOME), so a
    second `demo` skips most of the JIT compile, and the traced programs of the rollouts
    (evaluation/programs.py, off alone with PARAFOIL_NO_PROGRAM_CACHE=1), so it skips the trace
    too. Off with PARAFOIL_NO_JAX_CACHE=1; an explicit
    JAX_COMPILATION_CACHE_DIR wins. Returns the folder used, or None."""
    if os.environ.get("PARAFOIL_NO_JAX_CACHE") or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ.get("JAX_COMPILATION_CACHE_DIR")
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    folder = base / "parafoil-rl" / "jax"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", str(folder))
        if not os.environ.get("PARAFOIL_NO_PROGRAM_CACHE"):  # and the traced programs: no trace either
            programs.enable(folder.parent / "programs")
        # small programs too: a cache read is cheaper than their compile
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except Exception:  # an unwritable home or an old JAX: just compile every time
        return None
    return str(folder)
