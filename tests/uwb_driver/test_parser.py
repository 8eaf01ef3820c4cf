"""The pure parsers: framing, SDK 1.0 JSON lines, SDK 1.1 notifications, block tracking, bad input."""

from __future__ import annotations

import math

import pytest

from schemas.codec import decode, encode
from schemas.uwb import UwbMeasurement
from services.uwb_driver.framing import LineFramer
from services.uwb_driver.parser import ReportParser
from services.uwb_driver.reports import DeviceEvent, Reply

L10 = b'{"Block":1234, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":152,"LPDoA_deg":-12.40,"LAoA_deg":-6.95,"LFoM":100,"RAoA_deg":0.00,"CFO_100ppm":-381}]}\r\n'
NTF = (
    b"SESSION_INFO_NTF: {session_handle=1, sequence_number=39, block_index=39, n_measurements=1\r\n"
    b' [mac_address=0x0001, status="SUCCESS", distance[cm]=152, loc_az_pdoa=-12.40, loc_az=-6.95, RSSI[dBm]=-78.5]}\r\n'
)


def sdk10(block: int, body: str = '"Addr":"0x0001","Status":"Ok","D_cm":152,"LPDoA_deg":-12.40,"LAoA_deg":-6.95,"LFoM":100') -> bytes:
    return f'{{"Block":{block}, "results":[{{{body}}}]}}\r\n'.encode()


def only(items, kind=UwbMeasurement):
    return [i for i in items if isinstance(i, kind)]


# --- framing ----------------------------------------------------------------------------------------------
def test_framer_splits_crlf_across_chunks_and_keeps_partial_lines():
    f = LineFramer(64)
    assert f.feed(b"abc\r") == [b"abc"]
    assert f.feed(b"\ndef") == []  # the LF of the previous CR LF is not an empty line
    assert f.feed(b"gh\r\n\r\nij\n") == [b"defgh", b"ij"]


def test_framer_drops_overlong_lines_and_stays_bounded():
    f = LineFramer(32)
    assert f.feed(b"x" * 20) == []
    assert f.feed(b"y" * 20) == []  # now 40 > 32: dropped
    assert f.buffered == 0 and f.overlong == 1
    assert f.feed(b"zzz\r\nok\r\n") == [b"ok"]  # the rest of the long line is dropped too
    assert f.feed(b"w" * 100 + b"\r\nfine\r\n") == [b"fine"]
    assert f.overlong == 2
    for _ in range(100):
        f.feed(b"q" * 31)
        assert f.buffered <= 32


# --- SDK 1.0 ----------------------------------------------------------------------------------------------
def test_sdk10_report_in_si_units_with_stamp_and_fields():
    p = ReportParser()
    (m,) = p.feed(L10, 12.5)
    assert m.stamp == 12.5 and m.block == 1234 and m.tag == "0x0001" and m.status == "ok"
    assert m.range_m == pytest.approx(1.52)
    assert m.aoa_rad == pytest.approx(math.radians(-6.95))
    assert m.pdoa_rad == pytest.approx(math.radians(-12.40))
    assert m.fom == 100 and m.lost_blocks == 0
    assert p.stats.generation == "1.0"


def test_sdk10_stamp_is_when_the_line_ended_not_when_it_began():
    p = ReportParser()
    assert p.feed(L10[:40], 1.0) == []
    (m,) = p.feed(L10[40:], 2.0)
    assert m.stamp == 2.0


def test_zero_fom_or_missing_angle_is_no_angle_but_zero_degrees_is_a_value():
    p = ReportParser()
    (a,) = p.feed(sdk10(1, '"Addr":"0x0001","Status":"Ok","D_cm":100,"LAoA_deg":12.00,"LFoM":0'), 1.0)
    (b,) = p.feed(sdk10(2, '"Addr":"0x0001","Status":"Ok","D_cm":100'), 1.0)
    (c,) = p.feed(sdk10(3, '"Addr":"0x0001","Status":"Ok","D_cm":100,"LAoA_deg":0.00,"LFoM":100'), 1.0)
    assert a.aoa_rad is None and a.range_m == 1.0
    assert b.aoa_rad is None
    assert c.aoa_rad == 0.0  # a legitimate 0.00 (the paper's driver dropped it)


def test_status_err_gives_a_sample_without_range():
    p = ReportParser()
    (m,) = p.feed(b'{"Block":1235, "results":[{"Addr":"0x0001","Status":"Err"}]}\r\n', 3.0)
    assert m.status == "err" and m.range_m is None and m.aoa_rad is None


def test_block_index_stale_repeat_and_lost_blocks_per_tag():
    p = ReportParser()
    assert len(p.feed(sdk10(10), 1.0)) == 1
    assert p.feed(sdk10(10), 1.1) == []  # stale repeat: not output
    (m,) = p.feed(sdk10(14), 1.2)
    assert m.lost_blocks == 3
    assert p.stats.stale == 1 and p.stats.lost_blocks == 3
    # another tag has its own history
    (o,) = p.feed(sdk10(14, '"Addr":"0x0002","Status":"Ok","D_cm":50'), 1.3)
    assert o.tag == "0x0002" and o.lost_blocks == 0
    # a step back is a session restart, not lost data
    (r,) = p.feed(sdk10(2), 1.4)
    assert r.lost_blocks == 0 and p.stats.block_resets == 1


def test_several_tags_in_one_block_give_one_sample_each():
    p = ReportParser()
    line = b'{"Block":7, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":100,"LAoA_deg":5.0,"LFoM":90},{"Addr":"0x00AB","Status":"Err"}], "RSSI_dBm":"-80.5"}\r\n'
    a, b = p.feed(line, 1.0)
    assert (a.tag, b.tag) == ("0x0001", "0x00ab")
    assert a.rssi_dbm == -80.5 and b.status == "err"


def test_replies_and_session_events_are_recognised():
    p = ReportParser()
    items = p.feed(b'ok\r\nerror\r\nJS000E{"AVERAGE":10}\r\nJS0011{"PDOAOFF_deg":7}\r\n{"Session Stopped":"Max attempts"}\r\n', 1.0)
    assert [type(i) for i in items] == [Reply, Reply, Reply, Reply, DeviceEvent]
    assert items[2].data == {"AVERAGE": 10} and items[3].data == {"PDOAOFF_deg": 7}
    assert items[4].text == "Max attempts"
    assert p.stats.bad_lines == 0


@pytest.mark.parametrize(
    "line,reason",
    [
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":NaN}]}', "bad_json"),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":152', "bad_json"),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":-5}]}', "out_of_range"),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":100,"LAoA_deg":123.0}]}', "out_of_range"),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":1e999}]}', None),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":"152"}]}', "bad_value"),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":152,"Bogus":1}]}', "unknown_key"),
        (b'{"Block":1, "Extra":2, "results":[]}', "unknown_key"),
        (b'{"Block":-1, "results":[]}', "out_of_range"),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Ok!"}]}', "bad_status"),
        (b'{"Block":1, "results":[{"Addr":"0x0001","Status":7}]}', "bad_status"),
        (b'{"Block":1, "results":[{"Addr":"tag1","Status":"Ok","D_cm":5}]}', "bad_addr"),
        (b"\xff\xfe\x00garbage", "garbage"),
        (b"hello there", "unrecognised"),
        (b"JS0005{}", "bad_reply"),
    ],
)
def test_bad_lines_are_rejected_and_counted_never_raised(line, reason):
    p = ReportParser()
    assert p.feed(line + b"\r\n", 1.0) == []
    assert p.stats.bad_lines == 1
    if reason:
        assert p.stats.bad_reasons[reason] == 1, p.stats.bad_reasons
    # and the parser carries on
    assert len(p.feed(L10, 2.0)) == 1


def test_bad_stamp_is_refused():
    p = ReportParser()
    assert p.feed(L10, float("nan")) == []
    assert p.stats.bad_reasons["bad_stamp"] == 1


# --- SDK 1.1 ----------------------------------------------------------------------------------------------
def test_sdk11_notification_spanning_lines():
    p = ReportParser()
    assert p.feed(NTF[:70], 1.0) == []
    (m,) = p.feed(NTF[70:], 1.5)
    assert m.stamp == 1.5 and m.block == 39 and m.tag == "0x0001"
    assert m.range_m == pytest.approx(1.52) and m.aoa_rad == pytest.approx(math.radians(-6.95))
    assert m.rssi_dbm == -78.5 and m.fom is None
    assert p.stats.generation == "1.1"


def test_sdk11_several_measurements_statuses_and_no_angle():
    p = ReportParser()
    text = (
        b"SESSION_INFO_NTF: {session_handle=1, sequence_number=5, block_index=5, n_measurements=3\r\n"
        b' [mac_address=0x0001, status="SUCCESS", distance[cm]=200];\r\n'
        b' [mac_address=0x0002, status="RX_TIMEOUT"];\r\n'
        b' [mac_address=0x0003, status="SUCCESS", distance[cm]=80, loc_az_pdoa=0.00, loc_az=0.00, loc_el=3.50]}\r\n'
    )
    a, b, c = p.feed(text, 2.0)
    assert a.aoa_rad is None and a.range_m == 2.0
    assert b.status == "rx_timeout" and b.range_m is None
    assert c.aoa_rad == 0.0 and c.elevation_rad == pytest.approx(math.radians(3.5))


@pytest.mark.parametrize(
    "text,reason",
    [
        # cut off by a new header: the first is truncated, the second still parses
        (NTF.split(b"\r\n")[0] + b"\r\n" + NTF, "truncated"),
        (NTF.replace(b"n_measurements=1", b"n_measurements=2"), "count_mismatch"),
        (NTF.replace(b"distance[cm]=152", b"distance[cm]=nan"), "bad_value"),
        (NTF.replace(b"distance[cm]=152", b"distance[cm]=152, colour=7"), "unknown_key"),
        (NTF.replace(b'"SUCCESS"', b'"FINE"'), "bad_status"),
        (NTF.replace(b"loc_az=-6.95", b"loc_az=-96.95"), "out_of_range"),
    ],
)
def test_sdk11_bad_notifications(text, reason):
    p = ReportParser()
    out = only(p.feed(text, 1.0))
    assert p.stats.bad_reasons[reason] == 1, p.stats.bad_reasons
    assert len(out) == (1 if reason == "truncated" else 0)


def test_sdk11_notification_cut_by_a_foreign_line():
    p = ReportParser()
    head = NTF.split(b"\r\n")[0] + b"\r\n"
    items = p.feed(head + L10, 1.0)
    assert p.stats.bad_reasons["truncated"] == 1
    assert len(only(items)) == 1  # the JSON line itself is fine


def test_both_generations_mixed_in_one_stream():
    p = ReportParser()
    out = only(p.feed(L10 + NTF.replace(b"0x0001", b"0x0002"), 1.0))
    assert [m.tag for m in out] == ["0x0001", "0x0002"]


def test_every_output_survives_the_wire():
    p = ReportParser()
    for m in only(p.feed(L10 + NTF + sdk10(2000, '"Addr":"0x0001","Status":"Err"'), 1.0)):
        assert decode(encode(m), key="uwbf/uav1/uwb/measurement") == m


def test_real_world_1_1_quirks_prompt_echo_and_stray_cr():
    """As captured from real SDK 1.1 boards: a stray CR before the measurement line, echoed commands,
    the prompt, 'error unknown command', and a sequence_number that differs from block_index."""
    p = ReportParser()
    text = (
        b"> STOP\r\n\r\nok\r\nreps\r\nerror unknown command\r\n"
        b"SESSION_INFO_NTF: {session_handle=1, sequence_number=0, block_index=386, n_measurements=1\n"
        b'\r [mac_address=0x0001, status="SUCCESS", distance[cm]=210, RSSI[dBm]=-78.0]}\r\n'
        b"SESSION_STATUS_NTF: {state=\"ACTIVE\", reason=\"State change with session management commands\"}\r\n"
    )
    items = p.feed(text, 1.0)
    (m,) = only(items)
    assert m.block == 386 and m.range_m == 2.1 and m.rssi_dbm == -78.0
    replies = only(items, Reply)
    assert [r.kind for r in replies] == ["ok", "error"]
    assert p.stats.bad_reasons == {"unrecognised": 1}  # only the typo "reps" is unknown


def test_sdk11_whole_notification_on_one_line_and_empty_notification():
    p = ReportParser()
    one = b'SESSION_INFO_NTF: {session_handle=1, sequence_number=39, block_index=39, n_measurements=1 [mac_address=0x0001, status="SUCCESS", distance[cm]=71]}\r\n'
    empty = b"SESSION_INFO_NTF: {session_handle=1, sequence_number=40, block_index=40, n_measurements=0}\r\n"
    nxt = one.replace(b"block_index=39", b"block_index=41")
    out = only(p.feed(one + empty + nxt, 1.0))
    assert [m.block for m in out] == [39, 41] and out[0].range_m == 0.71
    assert out[1].lost_blocks == 1  # block 40 carried no measurement of this tag
    assert p.stats.bad_lines == 0


def test_sdk10_build_variants_cfo_ppm_and_other_error_statuses():
    p = ReportParser()
    a, b = only(
        p.feed(
            b'{"Block":0, "results":[{"Addr":"0x0001","Status":"Ok","D_cm":9,"LPDoA_deg":113.38,"LAoA_deg":46.35,"LFoM":0,"RAoA_deg":-59.33,"CFO_ppm":-0.58}]}\r\n'
            b'{"Block":1, "results":[{"Addr":"0x0001","Status":"Rx timeout"}]}\r\n',
            1.0,
        )
    )
    assert a.range_m == 0.09 and a.aoa_rad is None  # LFoM 0: a single-antenna board's angle is not valid
    assert b.status == "rx_timeout" and b.range_m is None
