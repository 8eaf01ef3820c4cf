"""A Qorvo QM33120WDK1 initiator on a pseudo-terminal, speaking SDK 1.0 or SDK 1.1 (device-level twin).

``QorvoEmulator(link_path, generation)`` opens a pty and keeps ``link_path`` a symlink to its slave, so a
driver opens ``link_path`` like ``/dev/ttyACM0``. A reader thread answers the firmware's commands (STOP,
PAVRG -> ``JS000E{"AVERAGE":10}``, PDOAOFF -> ``JS0011{"PDOAOFF_deg":7}``, ANTENNA, SAVE, DIAG, INITF /
RESPF, CALKEY, LISTCAL, VERSION; ``ok`` / ``error``). Reports are printed only while the initiator runs
(after INITF): ``feed(m)`` writes the report the firmware would print for one UwbMeasurement (cm, degrees,
Status Err for a status other than ok, no angle fields when the AoA is None). ``unplug()`` closes the pty
and removes the link (the driver's reads fail, like a pulled USB cable); ``replug()`` opens a new pty,
re-points the link and boots the device idle. ``write_raw(b"...")`` injects arbitrary bytes for tests.

Test hooks: ``fail_commands`` (names answered ``error``), ``silent_commands`` (names never answered),
``commands`` (every command line received, in order).

Run alone (synthetic 10 Hz target): ``python -m sim.devices.qorvo --link /tmp/ttyUWB --generation 1.0``.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import select
import sys
import threading
import time
import tty
from typing import Iterable

from schemas.uwb import UwbMeasurement
from services.geometry import wrap_pi

ANTENNAS = {"NONE", "MAN5", "CPWING5", "CPWING9", "MONALISA5", "MONALISA9", "JOLIE5", "JOLIE9", "CUSTOM"}
SDK11_STATUSES = {
    "tx_failed",
    "rx_timeout",
    "rx_phy_dec_failed",
    "rx_phy_toa_failed",
    "rx_phy_sts_failed",
    "rx_mac_dec_failed",
    "rx_mac_ie_dec_failed",
    "rx_mac_ie_missing",
}
_CALKEY = re.compile(r"^ant_pair0\.ch(5|9)\.pdoa\.offset$")
_INITF11_OPT = re.compile(r"^-([A-Z_]+)(=(-?[0-9A-Fa-fx:,]+|\[[0-9,]+\]|[A-Z_]+))?$")


def _bounded_int(text: str, low: int, high: int, what: str) -> int:
    n = int(text)
    if not low <= n <= high:
        raise ValueError(f"{what} out of range")
    return n


def _antenna_name(text: str) -> str:
    name = text.upper()
    if name not in ANTENNAS:
        raise ValueError("unknown antenna")
    return name


def _diag_flag(text: str) -> int:
    if text not in ("0", "1"):
        raise ValueError("DIAG 0|1")
    return int(text)


def js(body: str) -> str:
    """``JS`` + 4 hex digits of the body's length + the JSON body."""
    return f"JS{len(body.encode()):04X}{body}"


def _fmt2(x: float) -> str:
    return f"{x:.2f}"


class QorvoEmulator:
    """A pty that behaves like the kit's initiator for one firmware generation ("1.0" or "1.1")."""

    def __init__(self, link_path: str, generation: str = "1.0") -> None:
        if generation not in ("1.0", "1.1"):
            raise ValueError(f"generation must be '1.0' or '1.1', got {generation!r}")
        self.link_path = str(link_path)
        self.generation = generation
        self.fail_commands: set[str] = set()
        self.silent_commands: set[str] = set()
        self.commands: list[str] = []
        self.dropped_writes = 0  # bytes that could not be written (nobody reading, buffer full)
        # the board's own PDoA offset, deg (None: print the fed PDoA as is). When set, the printed PDoA is
        # the fed one + this - the configured offset (PDOAOFF on 1.0, the CALKEY on 1.1), like the firmware.
        self.pdoa_hw_offset_deg: float | None = None
        self.plugged = False
        self._lock = threading.RLock()
        self._master: int | None = None
        self._slave: int | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._boot()

    # --- device state -----------------------------------------------------------------------------------
    def _boot(self) -> None:
        """Power-on state: idle; the stored configuration survives (SAVE)."""
        saved = getattr(self, "saved", None)
        cfg = saved or {"pavrg": 10, "pdoaoff": 0, "antenna": "JOLIE9", "diag": 0, "calkeys": {}}
        self.pavrg: int = cfg["pavrg"]
        self.pdoaoff: int = cfg["pdoaoff"]
        self.antenna: str = cfg["antenna"]
        self.diag: int = cfg["diag"]
        self.calkeys: dict[str, int] = dict(cfg["calkeys"])
        self.saved: dict | None = saved
        self.running = False  # initiator started (INITF)
        self.role: str | None = None
        self.initf_args: list[str] = []
        self._rx = bytearray()

    # --- life cycle -------------------------------------------------------------------------------------
    def start(self) -> "QorvoEmulator":
        """Opens the pty, points the link at it and starts the reader thread."""
        self._open_pty()
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name="qorvo-emulator", daemon=True)
        self._thread.start()
        return self

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        name = os.ttyname(slave)
        tmp = f"{self.link_path}.tmp{os.getpid()}"
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        try:
            os.symlink(name, tmp)
            os.replace(tmp, self.link_path)
        except OSError:
            os.close(master)
            os.close(slave)
            raise
        with self._lock:
            self._master, self._slave = master, slave
            self.plugged = True

    def _close_pty(self) -> None:
        with self._lock:
            fds = [fd for fd in (self._master, self._slave) if fd is not None]
            self._master = self._slave = None
            self.plugged = False
        for fd in fds:
            try:
                os.close(fd)
            except OSError:
                pass

    def unplug(self) -> None:
        """Like pulling the USB cable: the pty goes away (reads fail) and so does the link."""
        self._close_pty()
        try:
            os.unlink(self.link_path)
        except FileNotFoundError:
            pass

    def replug(self) -> None:
        """A new pty behind the same link; the device boots idle (stored configuration kept)."""
        with self._lock:
            if self.plugged:
                self._close_pty()
            self._boot()
            self._open_pty()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        self.unplug()

    def __enter__(self) -> "QorvoEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- output -----------------------------------------------------------------------------------------
    def write_raw(self, data: bytes) -> int:
        """Writes bytes as they are (garbage, partial lines ...); returns how many were written."""
        with self._lock:
            if self._master is None:
                self.dropped_writes += len(data)
                return 0
            written = 0
            deadline = time.monotonic() + 0.5
            view = memoryview(bytes(data))
            while written < len(view):
                try:
                    written += os.write(self._master, view[written:])
                except BlockingIOError:
                    if time.monotonic() > deadline:
                        break
                    time.sleep(0.002)
                except OSError:
                    break
            self.dropped_writes += len(view) - written
            return written

    def _print(self, line: str) -> None:
        self.write_raw(line.encode() + b"\r\n")

    def feed(self, m: UwbMeasurement) -> bool:
        """Prints the report of one sample (one tag); False if the initiator is not running."""
        return self.feed_block(m.block, [m])

    def feed_block(self, block: int, results: Iterable[UwbMeasurement]) -> bool:
        """Prints one block's report for several tags; False if the initiator is not running."""
        results = list(results)
        if not self.running or not self.plugged:
            return False
        text = self.format_sdk10(block, results) if self.generation == "1.0" else self.format_sdk11(block, results)
        self.write_raw(text.encode())
        return True

    def configured_offset_deg(self) -> float:
        """The PDoA offset the device subtracts now, deg."""
        if self.generation == "1.0":
            return float(self.pdoaoff)
        return math.degrees(next(iter(self.calkeys.values()), 0) / 2048.0)

    def _pdoa_deg(self, m: UwbMeasurement) -> float:
        pdoa = m.pdoa_rad if m.pdoa_rad is not None else _ideal_pdoa_rad(m.aoa_rad or 0.0)
        deg = math.degrees(pdoa)
        if self.pdoa_hw_offset_deg is not None:
            deg += self.pdoa_hw_offset_deg - self.configured_offset_deg()
        return max(-180.0, min(180.0, deg))

    def format_sdk10(self, block: int, results: list[UwbMeasurement]) -> str:
        """One SDK 1.0 JSON line (with its CR LF)."""
        parts = []
        for m in results:
            if m.status != "ok" or m.range_m is None:
                parts.append(f'{{"Addr":"{m.tag}","Status":"Err"}}')
                continue
            fields = [f'"Addr":"{m.tag}"', '"Status":"Ok"', f'"D_cm":{int(round(m.range_m * 100.0))}']
            if m.aoa_rad is not None:
                fields.append(f'"LPDoA_deg":{_fmt2(self._pdoa_deg(m))}')
                fields.append(f'"LAoA_deg":{_fmt2(max(-90.0, min(90.0, math.degrees(m.aoa_rad))))}')
                fields.append(f'"LFoM":{m.fom if m.fom else 100}')
            else:
                fields.append('"LFoM":0')
            fields.append('"RAoA_deg":0.00')
            fields.append('"CFO_100ppm":-381')
            parts.append("{" + ",".join(fields) + "}")
        line = f'{{"Block":{block}, "results":[{",".join(parts)}]'
        if self.diag:
            rssi = next((m.rssi_dbm for m in results if m.rssi_dbm is not None), None)
            line += f', "RSSI_dBm":"{rssi:.1f}"' if rssi is not None else ', "RSSI_dBm":"Invalid"'
        return line + "}\r\n"

    def format_sdk11(self, block: int, results: list[UwbMeasurement]) -> str:
        """One SDK 1.1 SESSION_INFO_NTF (header line, one line per measurement)."""
        head = f"SESSION_INFO_NTF: {{session_handle=1, sequence_number={block}, block_index={block}, n_measurements={len(results)}"
        lines = [head]
        for i, m in enumerate(results):
            if m.status == "ok" and m.range_m is not None:
                fields = [f"mac_address={m.tag}", 'status="SUCCESS"', f"distance[cm]={int(round(m.range_m * 100.0))}"]
                if m.aoa_rad is not None:
                    fields.append(f"loc_az_pdoa={_fmt2(self._pdoa_deg(m))}")
                    fields.append(f"loc_az={_fmt2(max(-90.0, min(90.0, math.degrees(m.aoa_rad))))}")
                if m.elevation_rad is not None:
                    fields.append(f"loc_el={_fmt2(math.degrees(m.elevation_rad))}")
            else:
                st = m.status.lower() if m.status.lower() in SDK11_STATUSES else "rx_timeout"
                fields = [f"mac_address={m.tag}", f'status="{st.upper()}"']
            if m.rssi_dbm is not None:
                fields.append(f"RSSI[dBm]={m.rssi_dbm:.1f}")
            sep = "]}" if i == len(results) - 1 else "];"
            lines.append(" [" + ", ".join(fields) + sep)
        if not results:
            lines[0] += "}"
        return "\r\n".join(lines) + "\r\n"

    def stop_session(self, reason: str = "Max attempts") -> None:
        """The firmware ending its session by itself (e.g. too many failed attempts): a notice, then idle."""
        if not self.running:
            return
        self.running = False
        self.role = None
        if self.generation == "1.0":
            self._print(f'{{"Session Stopped":"{reason}"}}')
        else:
            self._print(f'SESSION_STATUS_NTF: {{state="DEINIT", reason="{reason}"}}')

    # --- input: commands --------------------------------------------------------------------------------
    def _reader(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                master = self._master
            if master is None:
                self._stop.wait(0.02)
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.05)
            except (OSError, ValueError):
                self._stop.wait(0.02)
                continue
            if not ready:
                continue
            try:
                data = os.read(master, 4096)
            except BlockingIOError:
                continue
            except OSError:
                self._stop.wait(0.02)  # closed under us (unplug) or no slave: try again later
                continue
            if not data:
                continue
            with self._lock:
                if master != self._master:
                    continue
                self._rx += data
                while True:
                    m = re.search(rb"\r\n|\r|\n", self._rx)
                    if not m:
                        if len(self._rx) > 1024:
                            self._rx.clear()
                        break
                    line = bytes(self._rx[: m.start()])
                    del self._rx[: m.end()]
                    if line.strip():
                        self._command(line.decode("ascii", "replace").strip())

    def _command(self, line: str) -> None:
        self.commands.append(line)
        words = line.split()
        name = words[0].upper()
        args = words[1:]
        if name in self.silent_commands:
            return
        if name in self.fail_commands:
            self._print("error")
            return
        handler = getattr(self, f"_cmd_{name.lower()}", None)
        if handler is None or (self.generation == "1.1" and name in ("PAVRG", "PDOAOFF", "ANTENNA")) or (self.generation == "1.0" and name in ("CALKEY", "LISTCAL")):
            self._print("error")
            return
        try:
            handler(args)
        except (ValueError, IndexError):
            self._print("error")

    def _idle_only(self) -> bool:
        if self.running:
            self._print("error")
            return False
        return True

    def _cmd_stop(self, args: list[str]) -> None:
        if self.running:
            if self.generation == "1.0":
                self._print('{"Session Stopped":"Stop request"}')
            else:
                self._print('SESSION_STATUS_NTF: {state="DEINIT", reason="Stop request"}')
        self.running = False
        self.role = None
        self._print("ok")

    def _set_while_idle(self, args: list[str], attr: str, parse) -> bool:
        """A setting the device takes only while idle: ``parse(args[0])`` (ValueError when bad) becomes ``attr``;
        no argument leaves it. False (and "error" printed) while running."""
        if not self._idle_only():
            return False
        if args:
            setattr(self, attr, parse(args[0]))
        return True

    def _cmd_pavrg(self, args: list[str]) -> None:
        if self._set_while_idle(args, "pavrg", lambda a: _bounded_int(a, 1, 255, "PAVRG")):
            self._print(js(f'{{"AVERAGE":{self.pavrg}}}'))

    def _cmd_pdoaoff(self, args: list[str]) -> None:
        if self._set_while_idle(args, "pdoaoff", lambda a: _bounded_int(a, -180, 180, "PDOAOFF")):
            self._print(js(f'{{"PDOAOFF_deg":{self.pdoaoff}}}'))

    def _cmd_antenna(self, args: list[str]) -> None:
        if self._set_while_idle(args, "antenna", _antenna_name):
            self._print("ok")

    def _cmd_diag(self, args: list[str]) -> None:
        if self._set_while_idle(args, "diag", _diag_flag):
            self._print("ok")

    def _cmd_save(self, args: list[str]) -> None:
        self.saved = {"pavrg": self.pavrg, "pdoaoff": self.pdoaoff, "antenna": self.antenna, "diag": self.diag, "calkeys": dict(self.calkeys)}
        self._print("ok")

    def _cmd_version(self, args: list[str]) -> None:
        ver = "1.0.2" if self.generation == "1.0" else "1.1.0"
        self._print(js(f'{{"Version":"{ver}"}}'))

    def _cmd_stat(self, args: list[str]) -> None:
        self._print(js(f'{{"Running":{1 if self.running else 0}}}'))

    def _cmd_initf(self, args: list[str]) -> None:
        if not self._idle_only():
            return
        if self.generation == "1.0":
            for a in args:
                int(a)  # positional numbers only
        else:
            for a in args:
                if not _INITF11_OPT.match(a.upper()):
                    raise ValueError(f"bad INITF option {a}")
        self.initf_args = list(args)
        self.running = True
        self.role = "initiator"
        self._print("ok")

    def _cmd_respf(self, args: list[str]) -> None:
        if not self._idle_only():
            return
        self.role = "responder"
        self._print("ok")

    def _cmd_calkey(self, args: list[str]) -> None:
        if not self._idle_only():
            return
        if len(args) != 2 or not _CALKEY.match(args[0]):
            raise ValueError("CALKEY key value")
        self.calkeys[args[0]] = int(args[1])
        self._print("ok")

    def _cmd_listcal(self, args: list[str]) -> None:
        for k, v in sorted(self.calkeys.items()):
            self._print(f"{k}: {v}")
        self._print("ok")


def _ideal_pdoa_rad(aoa_rad: float, channel: int = 5) -> float:
    """PDoA = 2 pi d sin(AoA) / lambda for the Jolie board (d = 17.88 mm), wrapped into (-pi, pi]."""
    lam = 299_792_458.0 / (499.2e6 * (13 if channel == 5 else 16))
    return wrap_pi(2.0 * math.pi * 0.01788 * math.sin(aoa_rad) / lam)


def main(argv: list[str] | None = None) -> int:
    """Runs the emulator alone with a synthetic tag circling slowly at 1.5 m (for manual tests)."""
    ap = argparse.ArgumentParser(prog="python -m sim.devices.qorvo")
    ap.add_argument("--link", required=True, help="symlink path to create (e.g. /tmp/ttyUWB)")
    ap.add_argument("--generation", choices=["1.0", "1.1"], default="1.0")
    ap.add_argument("--rate", type=float, default=10.0, help="blocks per second")
    args = ap.parse_args(argv)
    if not args.rate > 0:
        ap.error("--rate must be positive")
    try:
        emu = QorvoEmulator(args.link, args.generation).start()
    except OSError as exc:
        print(f"python -m sim.devices.qorvo: cannot create the link {args.link}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(f"Qorvo {args.generation} emulator on {args.link}", flush=True)
    block = 0
    try:
        while True:
            t = block / args.rate
            aoa = math.radians(30.0 * math.sin(0.2 * t))
            emu.feed(UwbMeasurement(stamp=time.time(), block=block, range_m=1.5 + 0.3 * math.sin(0.1 * t), aoa_rad=aoa, fom=100))
            block += 1
            time.sleep(1.0 / args.rate)
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
