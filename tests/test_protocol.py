"""The wire protocol from Python: frames round-trip, the layout is the documented one (checked here
independently with struct and zlib), and every bad frame raises ProtocolError with the reason."""

import pathlib
import struct
import zlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

import vssea
from vssea import protocol as P


def test_command_layout_matches_the_documented_table():
    b = P.encode(P.CommandFrame(seq=7, currents=(0.5, -1.25), enable=True, timestamp_us=123456))
    assert len(b) == 32 == dict((n, ln) for n, _, ln in P.FRAME_TYPES)["command"]
    magic, version, kind, seq, ts, n = struct.unpack_from("<2sBBIQH", b, 0)
    assert (magic, version, kind, seq, ts, n) == (b"VS", 1, 2, 7, 123456, 10)
    assert struct.unpack_from("<ffH", b, 18) == (0.5, -1.25, 1)
    assert struct.unpack_from("<I", b, 28)[0] == zlib.crc32(b[:28])


def test_sensor_layout_matches_the_documented_table():
    f = P.SensorFrame(seq=2**32 - 1, counts=(-5, 2**40, 7), currents=(0.25, -3.0), command_seq=9, status=0b11)
    b = P.encode(f)
    assert len(b) == 60
    assert struct.unpack_from("<2sBBIQH", b, 0) == (b"VS", 1, 1, 2**32 - 1, 0, 38)
    assert struct.unpack_from("<qqqffIH", b, 18) == (-5, 2**40, 7, 0.25, -3.0, 9, 3)
    assert struct.unpack_from("<I", b, 56)[0] == zlib.crc32(b[:56])
    back = P.decode(b)
    assert back == f and back.status_names == ("enabled", "watchdog_tripped")


def test_watchdog_reset_is_an_empty_payload():
    b = P.encode(P.WatchdogReset(seq=3))
    assert len(b) == 22 and b[3] == 3 and struct.unpack_from("<H", b, 16)[0] == 0
    assert P.decode(b) == P.WatchdogReset(seq=3)


def test_dict_form_round_trips():
    d = {"type": "command", "seq": 1, "timestamp_us": 5, "currents": [1.0, 2.0], "flags": 1}
    assert P.decode_dict(P.encode(d)) == d


@given(
    seq=st.integers(0, 2**32 - 1),
    ts=st.integers(0, 2**64 - 1),
    counts=st.tuples(*[st.integers(-(2**63), 2**63 - 1)] * 3),
    i=st.tuples(*[st.floats(-100, 100, width=32)] * 2),
    cseq=st.integers(0, 2**32 - 1),
    status=st.integers(0, 127),
)
def test_sensor_round_trip(seq, ts, counts, i, cseq, status):
    f = P.SensorFrame(seq=seq, timestamp_us=ts, counts=counts, currents=i, command_seq=cseq, status=status)
    assert P.decode(P.encode(f)) == f


@given(data=st.binary(max_size=80))
def test_arbitrary_bytes_never_crash(data):
    try:
        P.decode(data)
    except P.ProtocolError as e:
        assert str(e)


def _frame():
    return bytearray(P.encode(P.CommandFrame(seq=1, currents=(0.5, 0.0), enable=True)))


def _recrc(b: bytearray) -> bytes:
    b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))
    return bytes(b)


@pytest.mark.parametrize(
    "damage, reason",
    [
        (lambda b: bytes(b[:-1]), "truncated frame: got 31 bytes, needed 32"),
        (lambda b: bytes(b) + b"\0", "trailing bytes"),
        (lambda b: bytes(b[:-1]) + bytes([b[-1] ^ 1]), "bad CRC"),
        (lambda b: b"XS" + bytes(b[2:]), "not a vssea frame"),
        (lambda b: bytes(b[:2]) + b"\x02" + bytes(b[3:]), "unsupported protocol version 2"),
        (lambda b: _recrc(bytearray(b[:3]) + b"\x09" + b[4:]), "unknown message type 9"),
        (lambda b: _recrc(b[:18] + bytearray(struct.pack("<f", float("nan"))) + b[22:]), "command.current_m1 = NaN"),
        (lambda b: _recrc(b[:22] + bytearray(struct.pack("<f", 150.0)) + b[26:]), "command.current_m2 = 150"),
        (lambda b: _recrc(b[:26] + bytearray(struct.pack("<H", 0x8001)) + b[28:]), "command.flags has reserved bits"),
    ],
)
def test_bad_frames_name_the_reason(damage, reason):
    with pytest.raises(P.ProtocolError, match=reason.replace("(", r"\(")):
        P.decode(damage(_frame()))


def test_encode_refuses_bad_values_by_name():
    assert issubclass(P.ProtocolError, vssea.VsseaError)
    with pytest.raises(P.ProtocolError, match="command.current_m1 = inf"):
        P.encode(P.CommandFrame(seq=1, currents=(float("inf"), 0.0)))
    with pytest.raises(P.ProtocolError, match=r"command.current_m2 = 1e300 is outside"):
        P.encode(P.CommandFrame(seq=1, currents=(0.0, 1e300)))
    with pytest.raises(P.ProtocolError, match="seq"):
        P.encode(P.CommandFrame(seq=2**32, currents=(0.0, 0.0)))
    with pytest.raises(P.ProtocolError, match='"type" = "nope"'):
        P.encode({"type": "nope", "seq": 1})
    with pytest.raises(P.ProtocolError, match='"counts" is missing'):
        P.encode({"type": "sensors", "seq": 1, "currents": [0, 0]})
    with pytest.raises(TypeError):
        P.encode(42)


# The frames of docs/protocol.md's "Example frames", regenerated with `python tests/test_protocol.py`.
DOC_FRAMES = [
    P.SensorFrame(
        seq=1000, timestamp_us=1_000_250, counts=(15708, 2500, -40000), currents=(0.75, -0.125), command_seq=999, status=1
    ),
    P.CommandFrame(seq=1000, timestamp_us=1_000_410, currents=(0.75, -0.125), enable=True),
    P.WatchdogReset(seq=1001, timestamp_us=1_000_900),
    P.Step(seq=5, period=3),
    P.Release(seq=1002, timestamp_us=1_001_000),
    P.Config(seq=1, watchdog_timeout_us=50_000),
]
#: The command above, authenticated with this key (the last dump).
DOC_KEY = "5a" * 32
DOCS = pathlib.Path(__file__).resolve().parent.parent / "docs" / "protocol.md"


def _doc_dumps() -> str:
    parts = []
    for f in DOC_FRAMES:
        parts.append(f"`{f!r}`:\n\n```text\n{P.hexdump(P.encode(f))}\n```\n")
    f = DOC_FRAMES[1]
    parts.append(f"`{f!r}` with the key `{DOC_KEY[:8]}...`:\n\n```text\n{P.hexdump(P.encode(f, DOC_KEY))}\n```\n")
    return "\n".join(parts)


def test_docs_dump_is_what_the_code_sends():
    text = DOCS.read_text()
    inner = text.split("<!-- dumps: begin -->\n", 1)[1].split("<!-- dumps: end -->", 1)[0]
    assert inner == _doc_dumps(), "docs/protocol.md dumps are stale: run python tests/test_protocol.py"


if __name__ == "__main__":
    text = DOCS.read_text()
    head, rest = text.split("<!-- dumps: begin -->\n", 1)
    tail = rest.split("<!-- dumps: end -->", 1)[1]
    DOCS.write_text(head + "<!-- dumps: begin -->\n" + _doc_dumps() + "<!-- dumps: end -->" + tail)
