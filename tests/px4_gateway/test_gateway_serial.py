"""The gateway on a serial link (a real pty standing in for the flight controller's UART): unplugged, the
port is reopened; the link comes back on its own."""

from __future__ import annotations

import os
import pty
import select
import threading
import time
import tty

from tests.conftest import wait_for

os.environ.setdefault("MAVLINK20", "1")
ML = __import__("pymavlink.mavutil", fromlist=["mavlink"]).mavlink


class PtyPx4:
    """A pty whose master end speaks a little PX4 (HEARTBEAT, LOCAL_POSITION_NED); ``link`` points at the slave."""

    def __init__(self, link: str) -> None:
        self.link = link
        self.master, slave = pty.openpty()
        tty.setraw(slave)
        name = os.ttyname(slave)
        os.close(slave)
        tmp = link + ".new"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(name, tmp)
        os.replace(tmp, link)

        class _W:
            def write(_, buf):
                os.write(self.master, buf)

        self.mav = ML.MAVLink(_W(), srcSystem=1, srcComponent=1)
        self.received = bytearray()
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        n = 0
        while not self._stop.is_set():
            try:
                self.mav.heartbeat_send(2, 12, 0x1D, 0x03040000, 3)
                self.mav.local_position_ned_send(n * 10, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
                r, _, _ = select.select([self.master], [], [], 0.1)
                if r:
                    self.received += os.read(self.master, 4096)
            except OSError:
                pass
            n += 1

    def unplug(self) -> None:
        self._stop.set()
        self._t.join(1.0)
        os.close(self.master)


def test_serial_link_reopened_after_unplug(procs, router, bus, tmp_path):
    link = str(tmp_path / "fc-uart")
    dev = PtyPx4(link)
    events = bus.queue("vehicle/event")
    states = bus.queue("vehicle/state")
    log = tmp_path / "gw.log"
    procs.uwbf("px4-gateway", "--connect", router, "--mavlink", f"serial:{link}:921600", "--link-timeout-s", "1.0",
               "--reconnect-s", "0.2", "--no-check-params", stdout=open(os.devnull, "w"), stderr=open(log, "w"))
    seen: list = []

    def ev(pred):
        seen.extend(r.msg for r in events.drain())
        return next((e for e in seen if pred(e)), None)

    wait_for(lambda: ev(lambda e: e.kind == "link" and e.text == "connected"), 20, what="link connected over the pty")
    wait_for(lambda: any(r.msg.link_ok and r.msg.z_m == -1.0 for r in states.drain()), 5, what="state from the pty")
    # the gateway talks on the port too: its HEARTBEAT (GCS type) and the SET_MESSAGE_INTERVAL requests
    def parsed():
        return ML.MAVLink(None).parse_buffer(bytes(dev.received)) or []

    msgs = wait_for(lambda: (m := parsed()) and any(x.get_type() == "HEARTBEAT" for x in m) and m, 5, what="gateway HEARTBEAT on the port")
    hb = next(m for m in msgs if m.get_type() == "HEARTBEAT")
    assert (hb.type, hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()) == (6, 8, 245, 191)
    assert any(m.get_type() == "COMMAND_LONG" and m.command == 511 for m in msgs)
    dev.unplug()
    wait_for(lambda: ev(lambda e: e.kind == "link" and e.text.startswith("lost")), 5, what="link lost")
    time.sleep(0.5)  # the gateway retries opening a port that is gone
    dev2 = PtyPx4(link)  # plugged in again (a new pty behind the same path)
    try:
        wait_for(lambda: ev(lambda e: e.kind == "link" and e.text == "restored"), 10, what="link restored")
        wait_for(lambda: any(r.msg.link_ok for r in states.drain()), 5, what="fresh state")
    finally:
        dev2.unplug()
    text = log.read_text()
    assert "reopening" in text and "Traceback" not in text
