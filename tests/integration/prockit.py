"""Stopping the processes a test started: all at once, so that their shutdowns overlap."""

from __future__ import annotations

import subprocess
import time


def stop_all(procs: list[subprocess.Popen], timeout: float = 5.0) -> None:
    """SIGTERM every process still running at once, then wait for them together (one shared deadline), and
    SIGKILL whatever is left: the processes shut down in parallel, not one after the other."""
    alive = [p for p in reversed(procs) if p.poll() is None]
    for p in alive:
        p.terminate()
    deadline = time.monotonic() + timeout
    for p in alive:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout)
