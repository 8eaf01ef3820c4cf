"""The real driver as a process on a real pty against the emulator, publishing on a real Zenoh router."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time

import pytest

from conftest import uwbf_cmd, wait_for
from schemas.uwb import UwbMeasurement
from sim.devices.qorvo import QorvoEmulator


@pytest.fixture
def link(tmp_path):
    return str(tmp_path / "ttyUWB")


def start_driver(procs, router, link, *extra):
    # a generous reply timeout: two cores are shared by many test runs
    return procs.uwbf("uwb-driver", "--port", link, "--connect", router, "--reconnect-min-s", "0.1", "--reconnect-max-s", "0.4", "--reply-timeout-s", "3", *extra)


def health(zsession) -> dict:
    for reply in zsession.get("uwbf/uav1/health/uwb-driver", timeout=2.0):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())
    return {}


def stop(proc, timeout_s=2.0) -> tuple[int, str]:
    """SIGTERM; returns (exit status, stderr). Fails if the process needs longer than timeout_s."""
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGTERM)
    rc = proc.wait(timeout_s + 3)
    assert time.monotonic() - t0 < timeout_s, "driver took too long to stop"
    return rc, proc.stderr.read()


def feed_until(emu, q, make, n_min=1, timeout_s=8.0):
    """Feeds samples (make(i)) at 20 Hz until at least n_min arrived; returns the received messages."""
    got = []
    i = 0
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and len(got) < n_min:
        emu.feed(make(i))
        i += 1
        time.sleep(0.05)
        got += [r.msg for r in q.drain()]
    return got


@pytest.mark.parametrize("generation", ["1.0", "1.1"])
def test_driver_sets_up_device_and_publishes_si_samples(generation, procs, router, bus, link):
    q = bus.queue("uwb/measurement")
    with QorvoEmulator(link, generation) as emu:
        drv = start_driver(procs, router, link, "--firmware", generation, "--pdoaoff-deg", "7", "--pavrg", "1", "--save")
        wait_for(lambda: emu.running, 15, what="INITF")
        if generation == "1.0":
            assert emu.commands[-6:] == ["STOP", "PAVRG 1", "PDOAOFF 7", "ANTENNA JOLIE5", "SAVE", "INITF 4 2400 100"]
            assert emu.pavrg == 1 and emu.pdoaoff == 7  # PAVRG 1: raw angles for a downstream filter
        else:
            assert emu.commands[-4:] == ["STOP", "CALKEY ant_pair0.ch5.pdoa.offset 250", "SAVE", "INITF -CHAN=5 -BLOCK=100"]
        assert emu.saved is not None
        wait_for(lambda: bus.session.info.routers_zid(), 5)
        # the subscriber may need a moment: feed until the stream flows, then check a known sequence
        feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=i, range_m=2.0, aoa_rad=0.1, fom=100), 1)
        t0 = time.time()
        base = 1000
        samples = [
            UwbMeasurement(stamp=0, block=base, range_m=1.52, aoa_rad=math.radians(-6.95), fom=100),
            UwbMeasurement(stamp=0, block=base + 1, range_m=1.50, aoa_rad=0.0, fom=100),  # a real 0 deg
            UwbMeasurement(stamp=0, block=base + 2, range_m=1.48, aoa_rad=None, fom=0),  # no angle
            UwbMeasurement(stamp=0, block=base + 2, range_m=1.48, aoa_rad=None),  # stale repeat
            UwbMeasurement(stamp=0, block=base + 5, status="err"),  # two blocks lost, error status
        ]
        for m in samples:
            emu.feed(m)
            time.sleep(0.02)
        got = wait_for(lambda: [r.msg for r in q.drain() if r.msg.block >= base] or None, 5, what="samples")
        got += [r.msg for r in q.drain()]
        time.sleep(0.3)
        got += [r.msg for r in q.drain()]
        assert [m.block for m in got] == [base, base + 1, base + 2, base + 5]
        a, b, c, d = got
        assert a.range_m == pytest.approx(1.52) and a.aoa_rad == pytest.approx(math.radians(-6.95), abs=1e-4)
        assert b.aoa_rad == 0.0
        assert c.aoa_rad is None and c.range_m == pytest.approx(1.48)
        assert d.status != "ok" and d.range_m is None and d.lost_blocks == 2
        assert all(abs(m.stamp - t0) < 5 for m in got)  # wall-clock stamps
        h = wait_for(lambda: (lambda h: h if h.get("lost_blocks", 0) >= 2 else None)(health(bus.session)), 5, what="health counters")
        assert h["connected"] is True and h["stale_blocks"] >= 1
        assert h["generation_seen"] == generation
        rc, _ = stop(drv)
        assert rc == 0


def test_bad_input_is_counted_and_never_published(procs, router, bus, link):
    q = bus.queue("uwb/measurement")
    with QorvoEmulator(link, "1.0") as emu:
        drv = start_driver(procs, router, link, "--max-line-bytes", "512")
        wait_for(lambda: emu.running, 15, what="INITF")
        feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=i, range_m=2.0, aoa_rad=0.1, fom=100), 1)
        bad = [
            b"\x00\xff\xfe garbage \x1b[2J\r\n",  # random bytes
            b'{"Block":500, "results":[{"Addr":"0x0001","Status":"Ok","D_c',  # a partial line ...
            b"\r\n",  # ... ended early: truncated JSON
            b'{"Block":501, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":NaN}]}\r\n',
            b'{"Block":502, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":-40}]}\r\n',
            b'{"Block":503, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":100,"LAoA_deg":400.0,"LFoM":100}]}\r\n',
            b'{"Block":504, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":100,"Secret":1}]}\r\n',
            b"X" * 5000 + b"\r\n",  # overlong
            b"SESSION_INFO_NTF: {session_handle=1, sequence_number=505, block_index=505, n_measurements=1\r\n",
            b'{"Block":506, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":123,"LAoA_deg":1.00,"LFoM":100}]}\r\n',  # good
        ]
        for chunk in bad:
            emu.write_raw(chunk)
            time.sleep(0.01)
        got = wait_for(lambda: [r.msg for r in q.drain() if r.msg.block >= 500] or None, 5, what="the good line")
        time.sleep(0.3)
        got += [r.msg for r in q.drain() if r.msg.block >= 500]
        assert [m.block for m in got] == [506]
        assert got[0].range_m == pytest.approx(1.23)
        h = wait_for(lambda: (lambda h: h if h.get("bad_lines", 0) >= 8 else None)(health(bus.session)), 5, what="health counters")
        reasons = h["bad_reasons"]
        for r in ("garbage", "bad_json", "out_of_range", "unknown_key", "overlong", "truncated"):
            assert reasons.get(r, 0) >= 1, reasons
        # still alive and publishing
        assert feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=600 + i, range_m=1.0), 1)
        assert drv.poll() is None
        rc, err = stop(drv)
        assert rc == 0
        assert "bad input" in err  # warned about (rate-limited)
        assert err.count("bad input") < 10


def test_unplug_and_replug_reconnects_sets_up_again_and_resumes(procs, router, bus, link):
    q = bus.queue("uwb/measurement")
    with QorvoEmulator(link, "1.0") as emu:
        drv = start_driver(procs, router, link)
        wait_for(lambda: emu.running, 15, what="INITF")
        assert feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=i, range_m=1.0), 3)
        emu.unplug()
        wait_for(lambda: health(bus.session).get("connected") is False, 5, what="disconnected")
        time.sleep(0.5)  # a few failed reconnect attempts while the link is missing
        emu.replug()
        assert not emu.running
        wait_for(lambda: emu.running, 10, what="set-up after replug")
        assert emu.commands.count("STOP") >= 2 and emu.commands.count("INITF 4 2400 100") >= 2
        got = feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=5000 + i, range_m=3.0), 3)
        assert all(m.range_m == 3.0 for m in got if m.block >= 5000) and len(got) >= 3
        h = health(bus.session)
        assert h["connected"] is True and h["reconnects"] >= 1 and h["setups"] >= 2
        assert h["lost_blocks"] == 0  # a new session after the replug is not lost data
        rc, _ = stop(drv)
        assert rc == 0


def test_failing_setup_command_is_named_and_retried(procs, router, bus, link):
    with QorvoEmulator(link, "1.0") as emu:
        emu.fail_commands = {"ANTENNA"}
        drv = start_driver(procs, router, link, "--antenna", "jolie9")
        h = wait_for(lambda: (lambda h: h if "ANTENNA" in h.get("last_error", "") else None)(health(bus.session)), 10, what="set-up error")
        assert "ANTENNA JOLIE9" in h["last_error"] and "error" in h["last_error"]
        assert not emu.running and "INITF 4 2400 100" not in emu.commands
        # a command that is never answered: a timeout naming it
        emu.fail_commands = set()
        emu.silent_commands = {"PAVRG"}
        wait_for(lambda: "PAVRG 10: no reply" in health(bus.session).get("last_error", ""), 10, what="timeout error")
        # the device recovers: the driver sets it up on its next attempt
        emu.silent_commands = set()
        wait_for(lambda: emu.running, 10, what="INITF after recovery")
        assert emu.antenna == "JOLIE9"
        rc, err = stop(drv)
        assert rc == 0
        assert "ANTENNA JOLIE9: the device answered 'error'" in err


def test_followed_tag_only_unless_all(procs, router, bus, link):
    q = bus.queue("uwb/measurement")
    with QorvoEmulator(link, "1.1") as emu:
        drv = start_driver(procs, router, link, "--firmware", "1.1", "--tag", "0x0002")
        wait_for(lambda: emu.running, 15, what="INITF")

        def both(i):
            return [UwbMeasurement(stamp=0, block=i, tag="0x0001", range_m=1.0), UwbMeasurement(stamp=0, block=i, tag="0x0002", range_m=2.0)]

        deadline = time.monotonic() + 8
        got = []
        i = 0
        while time.monotonic() < deadline and len(got) < 3:
            emu.feed_block(i, both(i))
            i += 1
            time.sleep(0.05)
            got += [r.msg for r in q.drain()]
        assert len(got) >= 3 and {m.tag for m in got} == {"0x0002"}
        stop(drv)
    with QorvoEmulator(link, "1.1") as emu:
        drv = start_driver(procs, router, link, "--firmware", "1.1", "--tag", "all", "--initf=-MULTI -ADDR=3 -PADDR=[1,2] -CHAN=5")
        wait_for(lambda: emu.running, 15, what="INITF")
        assert emu.initf_args == ["-MULTI", "-ADDR=3", "-PADDR=[1,2]", "-CHAN=5"]
        deadline = time.monotonic() + 8
        got = []
        while time.monotonic() < deadline and len({m.tag for m in got}) < 2:
            emu.feed_block(i, both(i))
            i += 1
            time.sleep(0.05)
            got += [r.msg for r in q.drain()]
        assert {m.tag for m in got} == {"0x0001", "0x0002"}
        stop(drv)


def test_sigterm_stops_quickly_even_without_a_device(procs, router, link):
    drv = start_driver(procs, router, link)  # no emulator: the port does not exist, the driver backs off
    time.sleep(1.5)
    assert drv.poll() is None
    rc, err = stop(drv, 2.0)
    assert rc == 0
    assert "cannot open" in err


def test_bad_setting_exits_2_naming_it(link):
    p = subprocess.run(uwbf_cmd("uwb-driver", "--port", link, "--tag", "tag-one"), capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "tag" in p.stderr
    p = subprocess.run(uwbf_cmd("uwb-driver", "--port", link, "--firmware", "2.0"), capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "firmware" in p.stderr
    p = subprocess.run(uwbf_cmd("uwb-driver", "--port", link, "--pavrg", "0"), capture_output=True, text=True, timeout=30)
    assert p.returncode == 2 and "pavrg" in p.stderr


@pytest.mark.parametrize("generation", ["1.0", "1.1"])
def test_device_ending_its_session_is_set_up_again(generation, procs, router, bus, link):
    q = bus.queue("uwb/measurement")
    with QorvoEmulator(link, generation) as emu:
        drv = start_driver(procs, router, link, "--firmware", generation)
        wait_for(lambda: emu.running, 15, what="INITF")
        assert feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=i, range_m=1.0), 1)
        emu.stop_session("Max attempts")
        wait_for(lambda: emu.running and emu.commands.count("STOP") >= 2, 10, what="set-up after the session ended")
        assert feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=100 + i, range_m=1.0), 1)
        assert "Max attempts" in health(bus.session)["last_event"]
        stop(drv)


def test_silent_device_is_set_up_again(procs, router, bus, link):
    with QorvoEmulator(link, "1.0") as emu:
        drv = start_driver(procs, router, link, "--silence-s", "0.5")
        wait_for(lambda: emu.running, 15, what="INITF")
        # nothing is fed: after 0.5 s without a report the driver sets the device up again
        wait_for(lambda: emu.commands.count("INITF 4 2400 100") >= 2, 10, what="second INITF")
        h = health(bus.session)
        assert h["setups"] >= 2 and h["connected"] is True
        stop(drv)


def test_uwbf_status_shows_the_driver_health(procs, router, bus, link):
    q = bus.queue("uwb/measurement")
    with QorvoEmulator(link, "1.0") as emu:
        drv = start_driver(procs, router, link)
        wait_for(lambda: emu.running, 15, what="INITF")
        feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=i, range_m=1.0), 2)
        emu.write_raw(b"garbage\r\n")
        time.sleep(0.3)
        p = subprocess.run(uwbf_cmd("status", "--connect", router, "--json", "--window", "0.5"), capture_output=True, text=True, timeout=30)
        assert p.returncode == 0, p.stderr
        report = json.loads(p.stdout.strip().splitlines()[-1])
        assert "uwb-driver" in report["vehicles"]["uav1"]["services"]
        h = report["health"]["uwbf/uav1/health/uwb-driver"]
        assert h["connected"] is True and h["state"] == "running" and h["lines"] >= 2 and h["bad_lines"] >= 1
        assert h["port"] == link
        stop(drv)


def test_driver_survives_random_and_mutated_input_and_publishes_only_valid_samples(procs, router, bus, zsession, link):
    """Seeded random input through the real pty: the driver stays up, every published sample is valid."""
    import numpy as np

    from schemas.codec import DecodeError, decode

    raw, invalid = [], []

    def on_raw(sample):
        try:
            raw.append(decode(sample.payload.to_bytes(), str(sample.encoding), key=str(sample.key_expr)))
        except DecodeError as exc:  # pragma: no cover - this is what the test must never see
            invalid.append(str(exc))

    sub = zsession.declare_subscriber("uwbf/uav1/uwb/measurement", on_raw)
    rng = np.random.default_rng(5)
    with QorvoEmulator(link, "1.0") as emu:
        drv = start_driver(procs, router, link, "--diag", "true")
        wait_for(lambda: emu.running, 15, what="INITF")
        assert emu.diag == 1 and "DIAG 1" in emu.commands
        q = bus.queue("uwb/measurement")
        feed_until(emu, q, lambda i: UwbMeasurement(stamp=0, block=i, range_m=1.0, rssi_dbm=-80.0), 1)
        for i in range(300):
            good = emu.format_sdk10(1000 + i, [UwbMeasurement(stamp=0, block=1000 + i, range_m=float(rng.uniform(0.1, 9)), aoa_rad=float(rng.uniform(-1.5, 1.5)), fom=100)]).encode()
            kind = rng.integers(0, 5)
            if kind == 0:
                chunk = rng.bytes(int(rng.integers(1, 200)))
            elif kind == 1:  # byte flips
                b = bytearray(good)
                for _ in range(int(rng.integers(1, 5))):
                    b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
                chunk = bytes(b)
            elif kind == 2:  # cut short
                chunk = good[: int(rng.integers(1, len(good)))]
            elif kind == 3:  # numbers replaced
                chunk = good.replace(b'"D_cm":', b'"D_cm":' + rng.choice([b"NaN", b"-", b"1e999", b'"x"', b"99999999"]), 1)
            else:
                chunk = good
            emu.write_raw(chunk)
            if i % 20 == 0:
                time.sleep(0.01)
        emu.write_raw(b"\r\n")
        final = UwbMeasurement(stamp=0, block=9000, range_m=2.5, aoa_rad=0.2, fom=100, rssi_dbm=-77.5)
        emu.feed(final)
        wait_for(lambda: any(m.block == 9000 for m in raw), 10, what="the final good sample")
        assert drv.poll() is None
        assert invalid == []
        assert sum(bus.stats.invalid.values()) == 0
        (last,) = [m for m in raw if m.block == 9000]
        assert last.range_m == 2.5 and last.rssi_dbm == -77.5
        h = health(bus.session)
        assert h["bad_lines"] > 30 and h["published_measurements"] >= 2
        rc, _ = stop(drv)
        assert rc == 0
    sub.undeclare()
