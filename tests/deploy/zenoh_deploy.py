"""Helpers: run deploy/zenoh's router configs on private loopback ports with the example dictionaries."""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path

import zenoh

from tests.conftest import REPO, free_port, uwbf_cmd, wait_port

ZDIR = REPO / "deploy" / "zenoh"
DRONE_ADDR = "tcp/192.168.10.2:7447"


def password_of(user: str, dictionary: str = "drone-users.example.txt") -> str:
    for line in (ZDIR / dictionary).read_text().splitlines():
        u, _, p = line.partition(":")
        if u == user:
            return p
    raise KeyError(user)


def router_config_copy(name: str, tmp: Path, listen: str, connect: str | None = None) -> Path:
    """A copy of deploy/zenoh/<name>.json5 with the same rules: own listen endpoint, the example dictionary."""
    tmp.mkdir(parents=True, exist_ok=True)
    for d in ("drone-users", "ground-users"):
        shutil.copy(ZDIR / f"{d}.example.txt", tmp / f"{d}.txt")
    text = (ZDIR / f"{name}.json5").read_text()
    text = text.replace("/etc/uwbf/zenoh/", f"{tmp}/")
    text = text.replace('"tcp/0.0.0.0:7447"', json.dumps(listen))
    if connect is not None:
        text = text.replace(json.dumps(DRONE_ADDR), json.dumps(connect))
    assert f"{tmp}/" in text and json.dumps(listen) in text
    out = tmp / f"{name}.json5"
    out.write_text(text)
    return out


def start_router(procs, name: str, tmp: Path, connect: str | None = None, port: int | None = None) -> str:
    port = port or free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg = router_config_copy(name, tmp / name, endpoint, connect)
    procs.start(uwbf_cmd("router", "--zenoh-config", str(cfg)))
    wait_port(port)
    return endpoint


def client_config(role: str, endpoint: str, password: str | None = None, user: str | None = None, timeout_ms: int = 5000) -> zenoh.Config:
    """deploy/zenoh/clients/<role>.json5 pointed at ``endpoint``; ``password``/``user`` override its credentials."""
    cfg = zenoh.Config.from_file(str(ZDIR / "clients" / f"{role}.json5"))
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("connect/timeout_ms", str(timeout_ms))  # the deploy files wait forever; a refused test client must fail
    if password is not None or user is not None:
        cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user or role, "password": password or ""}))
    return cfg


def open_client(role: str, endpoint: str, **kw) -> zenoh.Session:
    s = zenoh.open(client_config(role, endpoint, **kw))
    deadline = time.monotonic() + 5
    while not list(s.info.routers_zid()) and time.monotonic() < deadline:
        time.sleep(0.02)
    return s


def anonymous_config(endpoint: str) -> zenoh.Config:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return cfg


def example_passwords_are_placeholders() -> bool:
    return all(re.fullmatch(r"[a-z0-9-]+:CHANGE-ME-[a-z0-9-]+", line) for f in ("drone-users.example.txt", "ground-users.example.txt")
               for line in (ZDIR / f).read_text().splitlines() if line.strip())
