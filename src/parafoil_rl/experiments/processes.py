"""Child processes that do not outlive their parent: `start_child` and `children_die_with_me`.

Training children run in their own process group (so that a signal to the group reaches the
child and whatever it started, and nothing else). While `children_die_with_me()` is active,
SIGTERM or SIGINT to this process terminates every child's group (SIGTERM, then SIGKILL after
a grace period) before this process exits with 128 + the signal number.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time

_children: list[subprocess.Popen] = []
_stopping = False  # set by the signal handler: no new child may start (queued jobs fail at once)


def start_child(cmd: list[str], **kwargs) -> subprocess.Popen:
    """`subprocess.Popen(cmd, **kwargs)` in a new process group, registered for `terminate_children`.

    Refused once a SIGTERM / SIGINT has stopped this process: a thread pool that is shutting down
    would otherwise start its queued jobs after the running ones were terminated."""
    if _stopping:
        raise RuntimeError("not starting a child: this process is stopping (SIGTERM or SIGINT)")
    proc = subprocess.Popen(cmd, start_new_session=True, **kwargs)
    _children.append(proc)
    return proc


def terminate_children(grace_s: float = 10.0) -> None:
    """SIGTERM to the group of every running child, then SIGKILL to those still alive after `grace_s`."""
    alive = [p for p in _children if p.poll() is None]
    for p in alive:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in alive:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=max(deadline - time.monotonic(), 0.0))
    for p in alive:
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    _children[:] = [p for p in _children if p.poll() is None]


@contextlib.contextmanager
def children_die_with_me():
    """On SIGTERM or SIGINT inside this block: terminate the children, then exit 128 + signum."""

    def handler(signum, frame):
        global _stopping
        _stopping = True
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        terminate_children()
        raise SystemExit(128 + signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
