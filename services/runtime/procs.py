"""Child processes of benchmarks and launchers: each in its own process group, stopped SIGTERM-then-SIGKILL;
their CPU and memory read from /proc; a benchmark's run with SIGTERM, a temporary folder and a busy core."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Iterable


def uwbf_argv(*args: str) -> list[str]:
    """The command line of ``uwbf <args>`` with this interpreter (no installed entry point needed)."""
    return [sys.executable, "-m", "services.cli", *args]


def start_child(argv: list[str], log_path: Path) -> subprocess.Popen:
    """A child in its own process group, stdout and stderr into ``log_path``, no stdin, unbuffered output."""
    with open(log_path, "w") as log:
        return subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))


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


_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_PAGE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


def proc_cpu_s(pid: int) -> float | None:
    """User + system CPU time of a process (all its threads), s; None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) ": state is fields[0]
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


def proc_rss_mb(pid: int) -> float | None:
    """Resident set size, MB (10^6 bytes); None when the process is gone."""
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * _PAGE / 1e6
    except (OSError, IndexError, ValueError):
        return None


def proc_pss_mb(pid: int) -> float | None:
    """Proportional set size (shared pages split among their users), MB; None when unknown. Summing PSS over
    processes does not count the shared libraries (Python, zenoh, numpy) once per process as summing RSS does."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024 / 1e6
    except (OSError, IndexError, ValueError):
        return None
    return None


class ProcMeter:
    """CPU % of one core and RSS of named processes between ``start()`` and ``stop()``, sampled from /proc."""

    def __init__(self, pids: dict[str, int], period_s: float = 0.5) -> None:
        self.pids = dict(pids)
        self.period_s = period_s
        self._cpu0: dict[str, float | None] = {}
        self._t0 = 0.0
        self.rss_max: dict[str, float] = {}
        self.rss_last: dict[str, float] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _sample_rss(self) -> None:
        for name, pid in self.pids.items():
            r = proc_rss_mb(pid)
            if r is not None:
                self.rss_last[name] = r
                self.rss_max[name] = max(r, self.rss_max.get(name, 0.0))

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self._sample_rss()

    def start(self) -> "ProcMeter":
        self._t0 = time.monotonic()
        self._cpu0 = {n: proc_cpu_s(p) for n, p in self.pids.items()}
        self._sample_rss()
        self._thread = threading.Thread(target=self._loop, name="proc-meter", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> dict[str, dict]:
        """{name: {cpu_pct, rss_mb (last), rss_max_mb, alive}} over the measured interval."""
        cpu1 = {n: proc_cpu_s(p) for n, p in self.pids.items()}
        wall = max(time.monotonic() - self._t0, 1e-9)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sample_rss()
        pss = {n: proc_pss_mb(p) for n, p in self.pids.items()}
        out = {}
        for n in self.pids:
            c0, c1 = self._cpu0.get(n), cpu1.get(n)
            out[n] = {
                "cpu_pct": None if c0 is None or c1 is None else round(100.0 * (c1 - c0) / wall, 2),
                "rss_mb": None if n not in self.rss_last else round(self.rss_last[n], 1),
                "rss_max_mb": None if n not in self.rss_max else round(self.rss_max[n], 1),
                "pss_mb": None if pss[n] is None else round(pss[n], 1),
                "alive": c1 is not None,
            }
        out["_wall_s"] = round(wall, 2)  # type: ignore[assignment]
        return out


@contextlib.contextmanager
def busy_core(enabled: bool = True):
    """One core held busy by a spinning Python process for the duration of the block (killed after)."""
    if not enabled:
        yield None
        return
    p = subprocess.Popen([sys.executable, "-c", "while 1: pass"], start_new_session=True)
    try:
        yield p
    finally:
        stop_process_groups([p], timeout_s=2.0)


def host_load() -> str:
    """The 1-minute load average and core count, for the report (the host is shared)."""
    try:
        la = os.getloadavg()[0]
    except OSError:
        return f"{os.cpu_count()} cores"
    return f"load average {la:.2f} on {os.cpu_count()} cores"


def run_measured(prog: str, measure: Callable[[Path], dict], report: Callable[[dict], None], *,
                 busy: bool = False, as_json: bool = False) -> int:
    """A benchmark's run: ``measure(tmp_dir)`` in a temporary folder, with one core held busy if ``busy``,
    SIGTERM turned into KeyboardInterrupt (so every finally block stops the processes it started); then
    the result (with ``busy_core``) as one JSON line or through ``report``. Exit status 0; 1 when ``measure``
    raised RuntimeError (its message printed); 130 when interrupted."""
    def on_term(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        with tempfile.TemporaryDirectory(prefix=prog.replace(" ", "-") + "-") as tmp, busy_core(busy):
            try:
                r = measure(Path(tmp))
            except RuntimeError as exc:
                print(f"{prog}: {exc}", file=sys.stderr)
                return 1
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; every process it started is stopped", file=sys.stderr)
        return 130
    r["busy_core"] = bool(busy)
    if as_json:
        print(json.dumps(r))
    else:
        report(r)
    return 0
