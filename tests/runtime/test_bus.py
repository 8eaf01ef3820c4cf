"""The Bus: types per key on wildcard subscriptions, congestion control of publishers."""

import zenoh

from schemas import FollowerStatus, UwbMeasurement
from schemas.codec import encode, encoding_for
from schemas.keys import SIM_CLOCK, vehicle_key
from services.runtime.bus import blocks_by_default
from tests.conftest import wait_for


def test_a_wildcard_subscription_types_each_key_and_drops_a_wrong_type(zsession, bus):
    got = []
    bus.subscribe("uwbf/*/uwb/measurement", lambda r: got.append((r.key, r.msg)))
    k1, k2, k3 = (vehicle_key(v, "uwb/measurement") for v in ("uav1", "uav2", "uav3"))
    m = UwbMeasurement(stamp=1.0, block=1, range_m=1.5)
    zsession.put(k2, encode(FollowerStatus(stamp=1.0, mode="idle")), encoding=encoding_for(FollowerStatus))  # wrong type on k2
    zsession.put(k1, encode(m), encoding=encoding_for(UwbMeasurement))
    zsession.put(k2, encode(m), encoding=encoding_for(UwbMeasurement))
    zsession.put(k3, encode(m), encoding="application/json")  # no schema in the encoding: the type comes from the key
    zsession.put(k3, encode(m), encoding="application/msgpack;uwbf.UwbMeasurement/1")  # JSON bytes named msgpack
    wait_for(lambda: len(got) == 3, what="three valid samples")
    assert sorted(k for k, _ in got) == [k1, k2, k3] and all(msg == m for _, msg in got)
    wait_for(lambda: bus.stats.invalid[k2] == 1 and bus.stats.invalid[k3] == 1, what="the two invalid samples counted")
    assert dict(bus.stats.received) == {k1: 1, k2: 1, k3: 1}


def test_publishers_block_where_the_key_says_or_where_asked(bus):
    assert blocks_by_default("uwbf/uav1/vehicle/command") and not blocks_by_default("uwbf/uav1/uwb/measurement")
    def congestion(pub):
        return pub._pub.congestion_control  # what Zenoh was given

    assert congestion(bus.publisher("vehicle/command")) == zenoh.CongestionControl.BLOCK
    assert congestion(bus.publisher("uwb/measurement")) == zenoh.CongestionControl.DROP
    world = bus.publisher("uwb/measurement", block=True)
    assert world.block is True and world.msg_type is UwbMeasurement and congestion(world) == zenoh.CongestionControl.BLOCK
    clock = bus.publisher(SIM_CLOCK, block=True)
    assert clock.msg_type.TYPE_NAME == "SimClock" and clock.key == SIM_CLOCK
    assert congestion(bus.publisher("vehicle/command", block=False)) == zenoh.CongestionControl.DROP
    assert {p.key for p in bus._pubs} >= {"uwbf/uav1/vehicle/command", SIM_CLOCK}  # closed with the bus



def test_a_delete_is_neither_a_sample_nor_invalid_and_an_empty_put_is_invalid(zsession, bus):
    got = []
    bus.subscribe("uwb/measurement", lambda r: got.append(r.msg))
    key = bus.keys.uwb_measurement
    zsession.delete(key)
    zsession.put(key, b"", encoding=encoding_for(UwbMeasurement))
    zsession.put(key, encode(UwbMeasurement(stamp=1.0, block=1)), encoding=encoding_for(UwbMeasurement))
    wait_for(lambda: got and bus.stats.invalid[key] == 1, what="the valid sample and the empty one counted")
    assert len(got) == 1 and bus.stats.received[key] == 1 and bus.stats.invalid[key] == 1
