"""What every benchmark reports about the machine it ran on (one definition for all of them)."""

from __future__ import annotations

import os
import platform
import re
import subprocess


def cpu_name() -> str:
    """The CPU model (lscpu's 'Model name', else platform.processor())."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        m = re.search(r"Model name:\s*(.+)", out)
        if m:
            return m.group(1).strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown"


def machine() -> tuple[str, int, int]:
    """(CPU model, cores visible, cores this process may run on)."""
    cores = os.cpu_count() or 1
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = cores
    return cpu_name(), cores, affinity


def machine_line() -> str:
    """One line: CPU, cores, OS and the JAX backend."""
    import jax

    model, cores, _ = machine()
    return f"{model}, {cores} cores visible, {platform.system()} {platform.release()}, jax {jax.__version__} on {jax.default_backend()}"
