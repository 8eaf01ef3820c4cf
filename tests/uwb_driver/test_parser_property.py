"""Property: whatever bytes arrive, the parser never raises and every sample it outputs is valid on the wire."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from schemas.codec import decode, encode
from schemas.uwb import UwbMeasurement
from services.uwb_driver.parser import ReportParser

KEY = "uwbf/uav1/uwb/measurement"


def sdk10_line(block, tag, status, d_cm, aoa, fom, extra):
    body = f'"Addr":"0x{tag:04x}","Status":"{status}"'
    if d_cm is not None:
        body += f',"D_cm":{d_cm}'
    if aoa is not None:
        body += f',"LPDoA_deg":{aoa * 1.7:.2f},"LAoA_deg":{aoa:.2f}'
    if fom is not None:
        body += f',"LFoM":{fom}'
    return f'{{"Block":{block}, "results":[{{{body}{extra}}}]}}\r\n'.encode()


def sdk11_block(block, tag, d_cm, aoa):
    fields = f'mac_address=0x{tag:04x}, status="SUCCESS", distance[cm]={d_cm}'
    if aoa is not None:
        fields += f", loc_az_pdoa={aoa * 1.7:.2f}, loc_az={aoa:.2f}"
    return (f"SESSION_INFO_NTF: {{session_handle=1, sequence_number={block}, block_index={block}, n_measurements=1\r\n [{fields}]}}\r\n").encode()


numbers = st.one_of(
    st.integers(-(2**70), 2**70).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda x: repr(x)),
    st.sampled_from(["NaN", "Infinity", "-Infinity", "nan", "1e999", '"12"', "null", "true", "[]", "{}", "0x10", ""]),
)
valid_reports = st.builds(
    sdk10_line,
    st.integers(0, 2**33),
    st.integers(0, 0xFFFF),
    st.sampled_from(["Ok", "Err", "ok", "OK", "Bad"]),
    st.one_of(st.none(), st.integers(-10, 200_000), numbers),
    st.one_of(st.none(), st.floats(-120, 120, allow_nan=False)),
    st.one_of(st.none(), st.integers(-5, 300)),
    st.sampled_from(["", ',"RAoA_deg":0.00', ',"CFO_100ppm":-381', ',"Unknown":1', ',"RSSI_dBm":"-78.5"', ',"RSSI_dBm":"Invalid"', ',"RSSI_dBm":"x"', ',"NLOS_%":50']),
) | st.builds(sdk11_block, st.integers(0, 2**33), st.integers(0, 0xFFFF), st.integers(-10, 200_000), st.one_of(st.none(), st.floats(-120, 120, allow_nan=False)))


@st.composite
def mutated(draw):
    """A valid report with random corruptions: cut, byte flips, insertions, duplication."""
    data = bytearray(draw(valid_reports))
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["cut", "flip", "insert", "dup", "drop_end"]))
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        if op == "cut":
            del data[i:]
        elif op == "flip":
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(max_size=8))
        elif op == "dup":
            data = data + data
        elif op == "drop_end":
            data = data.replace(b"\r\n", b"", 1)
    return bytes(data)


chunks = st.lists(
    st.one_of(
        valid_reports,
        mutated(),
        st.binary(max_size=300),
        st.binary(min_size=1, max_size=10).map(lambda b: b * 700),  # huge lines
        st.sampled_from([b"ok\r\n", b"error\r\n", b'JS000E{"AVERAGE":10}\r\n', b'{"Session Stopped":"Unknown"}\r\n', b"}\r\n", b" [\r\n"]),
    ),
    max_size=25,
)


def check_outputs(items) -> int:
    n = 0
    for item in items:
        if isinstance(item, UwbMeasurement):
            n += 1
            assert decode(encode(item), key=KEY) == item  # valid on the wire, round trip exact
            if item.aoa_rad is not None:
                assert abs(item.aoa_rad) <= math.pi / 2 + 1e-9
            assert item.lost_blocks >= 0
    return n


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(chunks, st.integers(1, 64))
def test_parser_never_raises_and_never_outputs_an_invalid_sample(pieces, split):
    p = ReportParser(max_line_bytes=2048)
    stream = b"".join(pieces)
    t = 0.0
    for i in range(0, len(stream), split):
        t += 0.01
        check_outputs(p.feed(stream[i : i + split], t))
        assert p.framer.buffered <= 2048
    s = p.stats
    assert s.measurements >= 0 and s.bad_lines >= 0


@settings(max_examples=150, deadline=None)
@given(st.lists(valid_reports, min_size=1, max_size=10))
def test_valid_reports_survive_arbitrary_chunking(reports):
    """Splitting the same bytes differently never changes what comes out (apart from stamps)."""
    stream = b"".join(reports)
    whole = ReportParser()
    a = [(m.block, m.tag, m.range_m, m.aoa_rad) for m in whole.feed(stream, 1.0) if isinstance(m, UwbMeasurement)]
    bytewise = ReportParser()
    b = []
    for i in range(len(stream)):
        b += [(m.block, m.tag, m.range_m, m.aoa_rad) for m in bytewise.feed(stream[i : i + 1], 1.0) if isinstance(m, UwbMeasurement)]
    assert a == b
