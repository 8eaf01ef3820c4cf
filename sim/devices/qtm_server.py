"""A fake Qualisys QTM RT server (protocol 1.x, little-endian TCP) for tests and `uwbf sim --devices`.

Speaks what the qtm-rt client uses: the greeting "QTM RT Interface connected", ``version``,
``qtmversion``, ``byteorder``, ``getparameters 6d`` (XML with the body names), ``getcurrentframe 6d``, ``streamframes
allframes|frequency:N 6d`` (data packets with a 6D component: per body position in mm and the rotation
matrix as 9 float32 in COLUMN-major order, as real QTM sends it; NaN for an untracked body),
``streamframes stop`` and disconnect. Runs an asyncio loop in a background thread.

``update(body, position_ned_m, q_frd_ned)`` takes the world's truth (NED, FRD -> NED quaternion w, x, y, z)
and converts it into the lab frame: "zup" (x east, y north, z up; body FLU, the usual Qualisys set-up) or
"zdown" (already NED / FRD). ``origin_lab_m`` is where the world origin sits in the lab (lab frame, m), so
that a bridge has something to re-originate. ``position_ned_m=None`` (or ``untrack``) makes the body
untracked (NaN) until the next update.
"""

from __future__ import annotations

import asyncio
import math
import struct
import threading
import time
from typing import Iterable, Sequence

# packet types of the QTM RT protocol
ERROR, COMMAND, XML, DATA, NO_MORE_DATA, EVENT = 0, 1, 2, 3, 4, 6
COMPONENT_6D = 5
HEADER = struct.Struct("<II")  # size (incl. this header), type
DATA_HEADER = struct.Struct("<qII")  # timestamp us, frame number, component count
COMPONENT_HEADER = struct.Struct("<II")  # size (incl. this header), type
SIXD_HEADER = struct.Struct("<Ihh")  # body count, 2D drop rate, 2D out-of-sync rate
BODY = struct.Struct("<12f")  # x y z (mm), rotation 9 floats column-major
NAN = float("nan")
GREETING = "QTM RT Interface connected"


def _quat_to_rows(q: Sequence[float]) -> list[list[float]]:
    """Rows of the rotation matrix of unit quaternion (w, x, y, z) (body -> world)."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


def ned_pose_to_lab(position_ned_m: Sequence[float], q_frd_ned: Sequence[float], lab_frame: str,
                    origin_lab_m: Sequence[float] = (0.0, 0.0, 0.0)) -> tuple[tuple[float, float, float], list[list[float]]]:
    """(position in the lab, mm; rotation rows body -> lab) of a NED/FRD pose, for the given lab frame."""
    n, e, d = (float(v) for v in position_ned_m)
    r = _quat_to_rows(q_frd_ned)  # FRD -> NED
    if lab_frame == "zdown":
        p = (n, e, d)
        rot = r
    elif lab_frame == "zup":
        p = (e, n, -d)
        # lab (ENU) <- NED swaps x/y and flips z; body FLU -> FRD flips y and z (columns 1 and 2)
        enu = [r[1], r[0], [-v for v in r[2]]]
        rot = [[row[0], -row[1], -row[2]] for row in enu]
    else:
        raise ValueError(f"lab_frame must be 'zup' or 'zdown', not {lab_frame!r}")
    p_mm = tuple(1000.0 * (p[i] + float(origin_lab_m[i])) for i in range(3))
    return p_mm, rot  # type: ignore[return-value]


def column_major(rows: list[list[float]]) -> list[float]:
    """The 9 floats as QTM sends them: column by column (r11, r21, r31, r12 ...)."""
    return [rows[i][j] for j in range(3) for i in range(3)]


def _packet(kind: int, body: bytes) -> bytes:
    return HEADER.pack(HEADER.size + len(body), kind) + body


def _text(kind: int, text: str) -> bytes:
    return _packet(kind, text.encode() + b"\0")


class FakeQtmServer:
    """A QTM RT server on ``host``:``port`` (0: a free port, read ``.port`` after ``start``)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, bodies: Iterable[str] = ("drone", "target"),
                 lab_frame: str = "zup", rate_hz: float = 100.0, origin_lab_m: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        if lab_frame not in ("zup", "zdown"):
            raise ValueError(f"lab_frame must be 'zup' or 'zdown', not {lab_frame!r}")
        self.host = host
        self.port = int(port)
        self.bodies = list(bodies)
        self.lab_frame = lab_frame
        self.rate_hz = float(rate_hz)
        self.origin_lab_m = tuple(float(v) for v in origin_lab_m)
        self._lock = threading.Lock()
        # body -> (x, y, z mm, 9 rotation floats) in the lab; None: untracked
        self._state: dict[str, tuple[float, ...] | None] = {b: None for b in self.bodies}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: asyncio.base_events.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._t0 = time.monotonic()
        self.frame = 0
        self.connections = 0  # accepted so far
        self.commands: list[str] = []  # every command received, in order

    # --- the world's side ------------------------------------------------------------------------------
    def update(self, body: str, position_ned_m: Sequence[float] | None, q_frd_ned: Sequence[float] | None = (1.0, 0.0, 0.0, 0.0)) -> None:
        """Sets a body's pose from world NED / FRD (None position: untracked)."""
        if body not in self._state:
            raise KeyError(f"unknown body {body!r} (bodies: {', '.join(self.bodies)})")
        if position_ned_m is None or q_frd_ned is None or not all(math.isfinite(float(v)) for v in (*position_ned_m, *q_frd_ned)):
            value = None
        else:
            p_mm, rows = ned_pose_to_lab(position_ned_m, q_frd_ned, self.lab_frame, self.origin_lab_m)
            value = (*p_mm, *column_major(rows))
        with self._lock:
            self._state[body] = value

    def untrack(self, body: str) -> None:
        self.update(body, None, None)

    def set_raw(self, body: str, position_lab_mm: Sequence[float], rotation9_column_major: Sequence[float]) -> None:
        """Sets a body exactly as QTM would send it (lab frame, mm, 9 floats column-major): for tests."""
        with self._lock:
            self._state[body] = (*map(float, position_lab_mm), *map(float, rotation9_column_major))

    # --- life ------------------------------------------------------------------------------------------
    def start(self) -> "FakeQtmServer":
        self._ready.clear()
        self._thread = threading.Thread(target=self._run, name="fake-qtm", daemon=True)
        self._thread.start()
        if not self._ready.wait(5.0):
            raise TimeoutError("fake QTM server did not start")
        if self._error is not None:
            raise self._error
        return self

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
            loop.run_forever()
        finally:
            try:
                loop.run_until_complete(loop.shutdown_asyncgens())
            except Exception:
                pass
            loop.close()

    async def _serve(self) -> None:
        try:
            self._server = await asyncio.start_server(self._client, self.host, self.port, reuse_address=True)
            self.port = self._server.sockets[0].getsockname()[1]
        except BaseException as exc:  # e.g. the port is taken
            self._error = exc
            self._ready.set()
            asyncio.get_running_loop().stop()
            return
        self._ready.set()

    def drop_clients(self) -> None:
        """Closes every client connection (as QTM does when it shuts down), keeps listening."""
        if self._loop is None:
            return
        fut = asyncio.run_coroutine_threadsafe(self._drop(), self._loop)
        fut.result(5.0)

    async def _drop(self) -> None:
        for w in list(self._writers):
            w.close()
        self._writers.clear()

    def close(self) -> None:
        """Stops listening, closes every client and the loop's thread."""
        loop = self._loop
        if loop is None or not loop.is_running():
            return

        async def shutdown() -> None:
            if self._server is not None:
                self._server.close()
            await self._drop()
            if self._server is not None:
                try:
                    await asyncio.wait_for(self._server.wait_closed(), 2.0)
                except Exception:
                    pass
            for task in [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]:
                task.cancel()

        try:
            asyncio.run_coroutine_threadsafe(shutdown(), loop).result(5.0)
        except Exception:
            pass
        loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(5.0)
        self._loop = None

    def __enter__(self) -> "FakeQtmServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- protocol --------------------------------------------------------------------------------------
    def parameters_xml(self) -> str:
        bodies = "".join(
            f"<Body><Name>{name}</Name><Enabled>true</Enabled><Color R=\"255\" G=\"0\" B=\"0\"/>"
            f"<MaximumResidual>10</MaximumResidual><MinimumMarkersInBody>3</MinimumMarkersInBody></Body>"
            for name in self.bodies
        )
        return f"<QTM_Parameters_Ver_1.25><The_6D><Bodies>{len(self.bodies)}</Bodies>{bodies}</The_6D></QTM_Parameters_Ver_1.25>"

    def data_packet(self) -> bytes:
        """One frame: the 6D component with every body (NaN where untracked)."""
        with self._lock:
            rows = [self._state[b] for b in self.bodies]
            self.frame += 1
            frame = self.frame
        bodies = b"".join(BODY.pack(*(r if r is not None else (NAN,) * 12)) for r in rows)
        comp_body = SIXD_HEADER.pack(len(rows), 0, 0) + bodies
        comp = COMPONENT_HEADER.pack(COMPONENT_HEADER.size + len(comp_body), COMPONENT_6D) + comp_body
        stamp_us = int((time.monotonic() - self._t0) * 1e6)
        return _packet(DATA, DATA_HEADER.pack(stamp_us, frame, 1) + comp)

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.add(writer)
        self.connections += 1
        stream: asyncio.Task | None = None
        try:
            writer.write(_text(COMMAND, GREETING))
            await writer.drain()
            while True:
                head = await reader.readexactly(HEADER.size)
                size, kind = HEADER.unpack(head)
                if size < HEADER.size or size > 1 << 20:
                    break
                body = await reader.readexactly(size - HEADER.size)
                if kind != COMMAND:
                    writer.write(_text(ERROR, "Command expected"))
                    continue
                cmd = body.rstrip(b"\0").decode(errors="replace").strip()
                self.commands.append(cmd)
                words = cmd.lower().split()
                if not words:
                    writer.write(_text(ERROR, "Parse error"))
                elif words[0] == "version":
                    writer.write(_text(COMMAND, f"Version set to {words[1] if len(words) > 1 else '1.25'}"))
                elif words[0] == "qtmversion":
                    writer.write(_text(COMMAND, "QTM Version is 2024.1 (fake, uwb-follow)"))
                elif words[0] == "byteorder":
                    writer.write(_text(COMMAND, "Byte order is little endian"))
                elif words[0] == "getparameters":
                    if len(words) > 1 and all(w in ("6d", "all") for w in words[1:]):
                        writer.write(_text(XML, self.parameters_xml()))
                    else:
                        writer.write(_text(ERROR, "Parse error: only 6d parameters in this fake"))
                elif words[0] == "getcurrentframe":
                    if "6d" in words[1:]:
                        writer.write(self.data_packet())
                    else:
                        writer.write(_text(ERROR, "Parse error: only the 6d component in this fake"))
                elif words[0] == "streamframes":
                    if stream is not None:
                        stream.cancel()
                        stream = None
                    if len(words) > 1 and words[1] == "stop":
                        continue
                    rate = self.rate_hz
                    if len(words) > 1 and words[1].startswith("frequency:"):
                        try:
                            rate = min(self.rate_hz, float(words[1].split(":", 1)[1]))
                        except ValueError:
                            writer.write(_text(ERROR, "Parse error"))
                            continue
                    elif len(words) < 2 or words[1] != "allframes":
                        writer.write(_text(ERROR, "Parse error"))
                        continue
                    if "6d" not in words[2:]:
                        writer.write(_text(ERROR, "Parse error: only the 6d component in this fake"))
                        continue
                    stream = asyncio.ensure_future(self._stream(writer, rate))
                else:
                    writer.write(_text(ERROR, "Parse error"))
                await writer.drain()
        except (asyncio.IncompleteReadError, ConnectionError, asyncio.CancelledError):
            pass
        finally:
            if stream is not None:
                stream.cancel()
            self._writers.discard(writer)
            try:
                writer.close()
            except Exception:
                pass

    async def _stream(self, writer: asyncio.StreamWriter, rate_hz: float) -> None:
        period = 1.0 / rate_hz
        nxt = time.monotonic()
        try:
            while not writer.is_closing():
                writer.write(self.data_packet())
                await writer.drain()
                nxt += period
                delay = nxt - time.monotonic()
                if delay < -period:
                    nxt = time.monotonic()
                    delay = 0.0
                await asyncio.sleep(max(0.0, delay))
        except (ConnectionError, asyncio.CancelledError):
            pass
