"""Child processes of benchmarks and launchers: each in its own process group, stopped SIGTERM-then-SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
from typing import Iterable


def stop_process_groups(procs: Iterable[subprocess.Popen], timeout_s: float = 5.0) -> None:
    """SIGTERM to every still-running process group (started with start_new_session=True), wait, then SIGKILL."""
    procs = list(procs)
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout_s)
