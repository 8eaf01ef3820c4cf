"""The service runtime: settings layering and validation, the bus's handling of bad samples, clocks."""

import threading
import time

import pytest

from schemas import UwbMeasurement
from schemas.codec import encode, encoding_for
from services.runtime import CommonSettings, SettingsError, SimClockFollower
from services.runtime.config import FieldValueError, field_error, resolve_settings
from services.runtime.logs import RateLimitedLog
from tests.conftest import wait_for


class S(CommonSettings, kw_only=True):
    rate_hz: float = 10.0
    port: str = "/dev/ttyACM0"
    enabled: bool = False


def _ns(**flags):
    import argparse

    return argparse.Namespace(**{"_s_" + k: v for k, v in flags.items()})


def test_settings_layers_defaults_toml_env_flags_in_that_order(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text('vehicle = "uav7"\nrate_hz = 5.0\n[svc]\nport = "/dev/ttyUSB1"\nrate_hz = 6.0\n')
    s = resolve_settings(S, "svc", _ns(settings=str(toml)), environ={})
    assert (s.vehicle, s.rate_hz, s.port) == ("uav7", 6.0, "/dev/ttyUSB1")  # the service's table wins
    s = resolve_settings(S, "svc", _ns(settings=str(toml)), environ={"UWBF_RATE_HZ": "7.5", "UWBF_ENABLED": "true"})
    assert (s.rate_hz, s.enabled) == (7.5, True)
    s = resolve_settings(S, "svc", _ns(settings=str(toml), rate_hz="8"), environ={"UWBF_RATE_HZ": "7.5"})
    assert s.rate_hz == 8.0
    s = resolve_settings(S, "svc", _ns(connect=["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]), environ={})
    assert s.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]
    assert resolve_settings(S, "svc", None, environ={}).rate_hz == 10.0


@pytest.mark.parametrize(
    "flags,env,needle",
    [
        ({"rate_hz": "fast"}, {}, "setting `rate_hz`"),
        ({}, {"UWBF_VEHICLE": "Bad Name"}, "setting `vehicle`"),
        ({"clock": "sundial"}, {}, "setting `clock`"),
        ({"settings": "/nonexistent.toml"}, {}, "setting `settings`"),
    ],
)
def test_bad_settings_are_errors_naming_the_setting(flags, env, needle):
    with pytest.raises(SettingsError, match=needle.replace("`", ".")):
        resolve_settings(S, "svc", _ns(**flags), environ=env)


def test_unknown_setting_in_the_service_table_is_an_error(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text("[svc]\nrate = 3\n")
    with pytest.raises(SettingsError, match="rate"):
        resolve_settings(S, "svc", _ns(settings=str(toml)), environ={})


def test_invalid_samples_are_dropped_counted_and_the_subscriber_keeps_working(zsession, bus):
    got = []
    bus.subscribe("uwb/measurement", lambda r: got.append(r.msg))
    key = bus.keys.uwb_measurement
    enc = encoding_for(UwbMeasurement)
    bad = [
        (b"\x00\x01garbage\xff", enc),
        (b'{"stamp": 1.0, "block": "x"}', enc),  # wrong type
        (b'{"stamp": 1.0}', enc),  # missing field
        (b'{"stamp": 1.0, "block": 1, "range_m": NaN}', enc),
        (b'{"stamp": 1.0, "mode": "idle"}', "application/json;uwbf.FollowerStatus/1"),  # wrong type on the key
    ]
    for payload, encoding in bad:
        zsession.put(key, payload, encoding=encoding)
    good = UwbMeasurement(stamp=2.0, block=5, range_m=1.5, aoa_rad=0.1)
    zsession.put(key, encode(good), encoding=enc)
    wait_for(lambda: got, what="the valid sample")
    assert got == [good]
    wait_for(lambda: bus.stats.invalid[key] == len(bad), what="all invalid samples counted")
    assert bus.stats.received[key] == 1
    # and it still works afterwards
    zsession.put(key, encode(UwbMeasurement(stamp=3.0, block=6)), encoding=enc)
    wait_for(lambda: len(got) == 2, what="a second valid sample")


def test_publisher_refuses_invalid_messages(bus):
    pub = bus.publisher("uwb/measurement")
    with pytest.raises(ValueError):
        pub.put(UwbMeasurement(stamp=1.0, block=1, range_m=float("nan")))
    assert bus.stats.published[pub.key] == 0


def test_sim_clock_follower_waits_for_simulated_time():
    clock = SimClockFollower()
    stop = threading.Event()
    assert not clock.ready()
    done = []
    t = threading.Thread(target=lambda: done.append(clock.wait_until(5.0, stop)))
    t.start()
    clock.update(1.0)
    time.sleep(0.05)
    assert not done
    clock.update(5.0)
    t.join(2)
    assert done == [True] and clock.now() == 5.0
    clock.update(4.0)  # time never runs backwards
    assert clock.now() == 5.0
    stop.set()
    assert clock.wait_until(99.0, stop) is False


def test_rate_limited_log_holds_back_and_counts():
    t = [0.0]
    messages = []

    class L:
        def warning(self, msg, *args):
            messages.append(msg % args)

    log = RateLimitedLog(L(), interval_s=5.0, monotonic=lambda: t[0])
    assert log.warn("k", "bad %d", 1)
    assert not log.warn("k", "bad %d", 2)
    assert not log.warn("k", "bad %d", 3)
    assert log.warn("other", "x")
    t[0] = 6.0
    assert log.warn("k", "bad %d", 4)
    assert messages == ["bad 1", "x", "bad 4 (+2 similar since last warning)"]


def test_string_literal_settings_are_not_parsed_as_numbers():
    from typing import Literal

    class F(CommonSettings, kw_only=True):
        firmware: Literal["1.0", "1.1"] = "1.0"

    assert resolve_settings(F, "svc", _ns(firmware="1.1"), environ={}).firmware == "1.1"
    assert resolve_settings(F, "svc", None, environ={"UWBF_FIRMWARE": "1.1"}).firmware == "1.1"
    with pytest.raises(SettingsError, match="firmware"):
        resolve_settings(F, "svc", _ns(firmware="2.0"), environ={})


def test_health_says_whether_the_service_has_a_clock(procs, router, zsession):
    """Every service's health carries `clock` and `clock_ready` (what `uwbf control` reads to say "no clock yet"):
    a --clock sim service before the first uwbf/@sim/clock sample has none; after it, it has."""
    import json
    import sys

    from schemas import SimClock
    from schemas.codec import encode as enc_msg
    from schemas.keys import SIM_CLOCK
    from schemas.keys import health_key

    procs.start([sys.executable, "-m", "tests.runtime.demo_service", "--connect", router, "--clock", "sim"])

    def health():
        for reply in zsession.get(health_key("uav1", "demo"), timeout=1.0):
            if getattr(reply, "ok", None) is not None:
                return json.loads(reply.ok.payload.to_bytes())
        return None

    report = wait_for(health, 30, what="the demo service's health")
    assert report["clock"] == "sim" and report["clock_ready"] is False
    clock = zsession.declare_publisher(SIM_CLOCK, encoding=encoding_for(SimClock))

    def ready():
        clock.put(enc_msg(SimClock(stamp=1.0, speed=1.0, running=True)))
        h = health()
        return h is not None and h["clock_ready"]

    wait_for(ready, 30, interval_s=0.1, what="clock_ready after a clock sample")


class Ranged(CommonSettings, kw_only=True):
    low_m: float = 1.0
    high_m: float = 2.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.high_m <= self.low_m:
            raise FieldValueError("high_m", "must be above low_m")


def test_a_field_error_of_a_settings_struct_names_its_setting_without_text_parsing():
    with pytest.raises(SettingsError) as err:
        resolve_settings(Ranged, "svc", _ns(high_m="0.5"), environ={})
    assert str(err.value) == "setting `high_m` (--high-m / UWBF_HIGH_M): must be above low_m"
    with pytest.raises(SettingsError, match=r"^setting `connect` \(--connect / UWBF_CONNECT\): 'nope' is not a Zenoh endpoint"):
        resolve_settings(Ranged, "svc", _ns(connect=["nope"]), environ={})
    assert field_error(ValueError("no field named")) == (None, "no field named")
