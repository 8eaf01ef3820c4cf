"""`uwbf echo KEYEXPR [--count N]`: one decoded sample per line, as JSON with its key."""

from __future__ import annotations

import json
import queue
import sys
from typing import Annotated

import msgspec
import zenoh

from schemas.codec import DecodeError, decode
from services.runtime.config import CommonSettings
from services.tools.common import keyexpr_tool_settings, tool_session, write_line


class EchoSettings(CommonSettings, kw_only=True):
    count: Annotated[int, msgspec.Meta(ge=0, description="stop after this many samples (0: never)")] = 0


def main(argv: list[str] | None = None) -> int:
    settings, keyexpr = keyexpr_tool_settings("echo", "print decoded samples, one JSON line each", EchoSettings, argv)
    samples: queue.Queue = queue.Queue(maxsize=10000)
    invalid = 0
    with tool_session(settings, "echo") as (session, stop):

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            try:
                samples.put_nowait(sample)
            except queue.Full:
                pass

        sub = session.declare_subscriber(keyexpr, on_sample)
        shown = 0
        while not stop.is_set() and (settings.count == 0 or shown < settings.count):
            try:
                sample = samples.get(timeout=0.1)
            except queue.Empty:
                continue
            key = str(sample.key_expr)
            encoding = str(sample.encoding)
            try:
                msg = decode(sample.payload.to_bytes(), encoding, key=key)
            except DecodeError as exc:
                invalid += 1
                print(f"uwbf echo: invalid sample on {key}: {exc}", file=sys.stderr)
                continue
            write_line(json.dumps({"key": key, "type": type(msg).TYPE_NAME, "sample": msgspec.to_builtins(msg)}))
            shown += 1
        sub.undeclare()
    return 0
