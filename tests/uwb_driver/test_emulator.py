"""The Qorvo emulator on its own, through a real pyserial client on its pty link."""

from __future__ import annotations

import math
import os
import time

import pytest
import serial

from schemas.uwb import UwbMeasurement
from services.uwb_driver.parser import ReportParser
from sim.devices.qorvo import QorvoEmulator


def talk(ser: serial.Serial, command: str | None, wait_s: float = 0.3) -> list[str]:
    if command is not None:
        ser.write(command.encode() + b"\r\n")
    deadline = time.monotonic() + wait_s
    data = b""
    quiet_since = time.monotonic()
    while time.monotonic() < deadline:
        chunk = ser.read(ser.in_waiting or 1)
        if chunk:
            data += chunk
            quiet_since = time.monotonic()
        elif data.endswith(b"\r\n") and time.monotonic() - quiet_since > 0.06:
            break  # a complete answer and nothing more coming
    return [line for line in data.decode().split("\r\n") if line]


@pytest.fixture
def link(tmp_path):
    return str(tmp_path / "ttyUWB")


def test_sdk10_commands_and_replies(link):
    with QorvoEmulator(link, "1.0") as emu, serial.Serial(link, 115200, timeout=0.05) as ser:
        assert os.path.islink(link)
        assert talk(ser, "STOP") == ["ok"]
        assert talk(ser, "PAVRG") == ['JS000E{"AVERAGE":10}']
        assert talk(ser, "pavrg 1") == ['JS000D{"AVERAGE":1}']  # case-insensitive; PAVRG 1 allowed
        assert talk(ser, "PDOAOFF 7") == ['JS0011{"PDOAOFF_deg":7}']
        assert talk(ser, "ANTENNA JOLIE5") == ["ok"]
        assert talk(ser, "ANTENNA BANANA") == ["error"]
        assert talk(ser, "CALKEY ant_pair0.ch5.pdoa.offset 10") == ["error"]  # not on 1.0
        assert talk(ser, "FROB") == ["error"]
        # no reports before INITF
        assert emu.feed(UwbMeasurement(stamp=0, block=1, range_m=1.0)) is False
        assert talk(ser, None, 0.1) == []
        assert talk(ser, "INITF 4 2400 100") == ["ok"] and emu.running
        assert talk(ser, "PAVRG 5") == ["error"]  # idle-only commands refused while running
        assert emu.feed(UwbMeasurement(stamp=0, block=2, range_m=1.52, aoa_rad=math.radians(-6.95), fom=100))
        assert emu.feed(UwbMeasurement(stamp=0, block=3, range_m=1.5, aoa_rad=None))
        assert emu.feed(UwbMeasurement(stamp=0, block=4, status="err"))
        lines = talk(ser, None)
        assert lines[0].startswith('{"Block":2, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":152,')
        assert '"LAoA_deg":-6.95' in lines[0] and '"LFoM":100' in lines[0]
        assert "LAoA_deg" not in lines[1] and '"LFoM":0' in lines[1]  # no angle fields without an angle
        assert lines[2] == '{"Block":4, "results":[{"Addr":"0x0001","Status":"Err"}]}'
        assert talk(ser, "STOP") == ['{"Session Stopped":"Stop request"}', "ok"] and not emu.running
        assert talk(ser, "SAVE") == ["ok"] and emu.saved["pavrg"] == 1 and emu.saved["pdoaoff"] == 7
        emu.write_raw(b"\x00garbage")
        assert talk(ser, None, 0.1) == ["\x00garbage"]
        assert emu.commands[:3] == ["STOP", "PAVRG", "pavrg 1"]


def test_sdk11_commands_and_notifications_parse_back(link):
    with QorvoEmulator(link, "1.1") as emu, serial.Serial(link, 115200, timeout=0.05) as ser:
        assert talk(ser, "PAVRG 1") == ["error"]  # no PAVRG/PDOAOFF on 1.1
        assert talk(ser, "CALKEY ant_pair0.ch5.pdoa.offset 250") == ["ok"]
        assert talk(ser, "LISTCAL") == ["ant_pair0.ch5.pdoa.offset: 250", "ok"]
        assert talk(ser, "INITF -CHAN=5 -BLOCK=100") == ["ok"]
        sent = [
            UwbMeasurement(stamp=0, block=7, tag="0x0001", range_m=2.0, aoa_rad=0.25, rssi_dbm=-70.0),
            UwbMeasurement(stamp=0, block=7, tag="0x0002", status="rx_timeout"),
        ]
        assert emu.feed_block(7, sent)
        p = ReportParser()
        deadline = time.monotonic() + 2
        got = []
        while time.monotonic() < deadline and len(got) < 2:
            got += [i for i in p.feed(ser.read(ser.in_waiting or 1), 1.0) if isinstance(i, UwbMeasurement)]
        a, b = got
        assert a.tag == "0x0001" and a.range_m == 2.0 and a.aoa_rad == pytest.approx(0.25, abs=1e-4) and a.rssi_dbm == -70.0
        assert b.tag == "0x0002" and b.status == "rx_timeout"
        assert p.stats.generation == "1.1" and p.stats.bad_lines == 0


def test_unplug_fails_reads_and_replug_keeps_the_path(link):
    with QorvoEmulator(link, "1.0") as emu:
        ser = serial.Serial(link, 115200, timeout=0.05)
        first = os.readlink(link)
        assert talk(ser, "INITF") == ["ok"]
        emu.unplug()
        assert not os.path.exists(link)
        with pytest.raises((serial.SerialException, OSError)):
            for _ in range(20):
                ser.read(1)
                ser.write(b"STOP\r\n")
        ser.close()
        emu.replug()
        assert os.path.islink(link) and not emu.running  # boots idle
        with serial.Serial(link, 115200, timeout=0.05) as ser2:
            assert talk(ser2, "STOP") == ["ok"]
        assert os.readlink(link) != first or os.path.exists(os.readlink(link))
    assert not os.path.exists(link)  # close removes the link


def test_standalone_emulator_refuses_a_link_it_cannot_create(tmp_path, capsys):
    from sim.devices.qorvo import main

    assert main(["--link", str(tmp_path / "missing" / "ttyUWB")]) == 2
    assert "cannot create the link" in capsys.readouterr().err
