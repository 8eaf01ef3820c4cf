"""Shared fixtures: a real Zenoh router on a free loopback port per test, processes that are always reaped.

Nothing here mocks Zenoh: tests talk to real sessions over TCP on 127.0.0.1 (never the default 7447).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.runtime.ports import free_port
from services.runtime.ports import wait_port as _wait_port

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("UWBF_SHARED", REPO.parent / "shared"))
DATASETS = SHARED / "datasets"


def wait_port(port: int, timeout_s: float = 10.0) -> None:
    if not _wait_port(port, timeout_s):
        raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


def uwbf_cmd(*args: str) -> list[str]:
    """The argv that runs `uwbf ARGS` with this interpreter (no dependence on PATH)."""
    return [sys.executable, "-m", "services.cli", *args]


class Procs:
    """Started processes, each in its own process group; all are killed at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, argv: list[str], **kw) -> subprocess.Popen:
        kw.setdefault("stdout", subprocess.PIPE)
        kw.setdefault("stderr", subprocess.PIPE)
        kw.setdefault("text", True)
        env = dict(os.environ, **kw.pop("env", {}))
        env.setdefault("PYTHONUNBUFFERED", "1")
        p = subprocess.Popen(argv, cwd=kw.pop("cwd", REPO), env=env, start_new_session=True, **kw)
        self.procs.append(p)
        return p

    def uwbf(self, *args: str, **kw) -> subprocess.Popen:
        return self.start(uwbf_cmd(*args), **kw)

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 5
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(5)
        for p in self.procs:
            for stream in (p.stdout, p.stderr):
                if stream:
                    stream.close()


@pytest.fixture
def procs():
    group = Procs()
    yield group
    group.stop_all()


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def router(procs: Procs, endpoint: str) -> str:
    """A real `uwbf router` on a private port; yields its endpoint."""
    procs.uwbf("router", "--listen", endpoint)
    wait_port(int(endpoint.rsplit(":", 1)[1]))
    return endpoint


@pytest.fixture
def zsession(router: str):
    """A client session of the test itself, connected to the test's router."""
    from services.runtime.config import CommonSettings
    from services.runtime.session import open_session

    s = open_session(CommonSettings(connect=[router]))
    deadline = time.monotonic() + 5
    while not list(s.info.routers_zid()) and time.monotonic() < deadline:
        time.sleep(0.02)
    yield s
    s.close()


@pytest.fixture
def bus(zsession):
    """A Bus of vehicle uav1 on the test's session."""
    from services.runtime.bus import Bus

    b = Bus(zsession, "uav1")
    yield b
    b.close()


def wait_for(predicate, timeout_s: float = 10.0, interval_s: float = 0.02, what: str = "condition"):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def read_json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip().startswith("{")]
