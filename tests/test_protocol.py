"""OCM/1 line protocol: checksum, encoders, both stream parsers, regulator scaling, fuzzing."""

from __future__ import annotations

import math
import random
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocm.errors import DesignError, RangeError
from ocm.hardware.protocol import (
    BOARD_STATES,
    MAX_CHANNELS,
    MAX_LINE_BYTES,
    REJECT_ERROR_CODE,
    REJECT_REASONS,
    Ack,
    BoardLineParser,
    ErrorCode,
    ErrorReport,
    Heartbeat,
    Hello,
    HelloRequest,
    HostLineParser,
    Ping,
    SensorSample,
    SetPressures,
    Vent,
    checksum,
    encode_ack,
    encode_error,
    encode_heartbeat,
    encode_hello,
    encode_hello_request,
    encode_ping,
    encode_sensor_sample,
    encode_set_pressures,
    encode_vent,
)

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"


def framed(body: str) -> bytes:
    """A correctly checksummed line around an arbitrary body (for bad-content lines)."""
    return b"$%s*%02X\n" % (body.encode("ascii"), checksum(body))


def wrong_checksum(body: str) -> bytes:
    """The line of ``body`` with its checksum's lowest bit flipped."""
    return b"$%s*%02X\n" % (body.encode("ascii"), checksum(body) ^ 0x01)


def only_rejection(parser, reason: str) -> None:
    """Exactly one line was rejected, for ``reason``."""
    assert parser.stats[reason] == 1, parser.stats
    assert sum(parser.stats.values()) == 1, parser.stats


# --------------------------------------------------------------------------- checksum


def crc8_bitwise(data: bytes) -> int:
    """Independent reference: polynomial division by x^8+x^2+x+1, one bit at a time."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def test_checksum_known_values():
    # CRC-8/SMBUS catalogue check value
    assert checksum(b"123456789") == 0xF4
    # by hand: 0x01 shifts up 7 times to 0x80, the 8th shift drops x^8 -> 0x07
    assert checksum(b"\x01") == 0x07
    # by hand: 0x80 -> 0x07 -> 0x0E 0x1C 0x38 0x70 0xE0 -> (0xC0^0x07)=0xC7 -> (0x8E^0x07)=0x89
    assert checksum(b"\x80") == 0x89
    assert checksum("PING") == checksum(b"PING") == crc8_bitwise(b"PING") == 0x1F
    assert encode_ping() == b"$PING*1F\n"


@given(st.binary(max_size=64))
def test_checksum_matches_bitwise_reference(data):
    assert checksum(data) == crc8_bitwise(data)


def test_checksum_catches_digit_transposition_that_xor_misses():
    a, b = b"SET,1,1200,0,0", b"SET,1,2100,0,0"
    xor = lambda data: np.bitwise_xor.reduce(np.frombuffer(data, np.uint8))  # noqa: E731
    assert xor(a) == xor(b)
    assert checksum(a) != checksum(b)


@given(st.data())
def test_single_byte_substitution_is_always_rejected(data):
    """CRC-8 detects every error burst of <= 8 bits, so any one changed byte is caught."""
    line = encode_sensor_sample(1.5, 7, [1.0, 2.0, 3.0], [1.0, 1.5, 4.999]).rstrip(b"\n")
    i = data.draw(st.integers(0, len(line) - 1))
    new = data.draw(st.integers(0, 255).filter(lambda b: b != line[i]))
    parser = BoardLineParser()
    assert parser.feed(line[:i] + bytes([new]) + line[i + 1 :] + b"\n") == []
    assert parser.n_ok == 0


# --------------------------------------------------------------------------- wire format


def test_encoders_produce_the_documented_lines():
    assert encode_hello_request() == b"$HELLO*35\n"
    assert encode_set_pressures(17, [5.0, 2.5, 0.0]) == b"$SET,17,5000,2500,0*34\n"
    assert encode_vent() == b"$VENT*E8\n"
    assert encode_hello(3, 3) == b"$HELLO,OCM/1,3,3*C2\n"
    assert (
        encode_sensor_sample(12.345678, 42, [1.234, 2.5, 0.0], [1.0, 3.0, 5.0])
        == b"$SENS,12345678,42,1234,2500,0,1000,3000,5000*5E\n"
    )
    assert encode_ack(17) == b"$ACK,17*F0\n"
    assert encode_error(ErrorCode.WATCHDOG, "watchdog") == b"$ERR,6,watchdog*D9\n"
    assert encode_heartbeat(12.5, "ARMED") == b"$HB,12500000,ARMED*17\n"


def doc_examples(prefix: str) -> list[bytes]:
    """Example lines written as ``<prefix>> $...`` in docs/protocol.md."""
    pattern = re.compile(rf"^\s*{prefix}> (\S+)\s*$", re.MULTILINE)
    return [m.encode("ascii") + b"\n" for m in pattern.findall(DOC.read_text())]


def test_every_example_line_in_the_spec_is_right():
    host, board, bad = doc_examples("H"), doc_examples("B"), doc_examples("X")
    assert len(host) >= 4 and len(board) >= 5 and len(bad) >= 3
    host_parser, board_parser = HostLineParser(), BoardLineParser()
    assert len(host_parser.feed(b"".join(host))) == len(host)
    assert len(board_parser.feed(b"".join(board))) == len(board)
    assert sum(host_parser.stats.values()) == sum(board_parser.stats.values()) == 0
    assert BoardLineParser().feed(b"".join(bad)) == []


def test_longest_possible_line_fits_the_limit():
    n = MAX_CHANNELS
    line = encode_sensor_sample(999_999_999.999999, 65535, [4.444] * n, [4.444] * n)
    assert len(line.rstrip(b"\n")) == 120 <= MAX_LINE_BYTES  # as docs/protocol.md section 2 says
    assert BoardLineParser(n_pressure=n, n_hall=n).feed(line)[0].seq == 65535


# --------------------------------------------------------------------------- round trips

volts_5 = st.integers(0, 5000).map(lambda mv: mv / 1000)


@given(
    t_us=st.integers(0, 10**15 - 1),
    seq=st.integers(0, 0xFFFF),
    n_hall=st.integers(1, MAX_CHANNELS),
    n_pressure=st.integers(1, MAX_CHANNELS),
    data=st.data(),
)
def test_sensor_sample_round_trip(t_us, seq, n_hall, n_pressure, data):
    hall = data.draw(st.lists(volts_5, min_size=n_hall, max_size=n_hall))
    monitor = data.draw(st.lists(volts_5, min_size=n_pressure, max_size=n_pressure))
    line = encode_sensor_sample(t_us / 1e6, seq, hall, monitor)
    parser = BoardLineParser(n_pressure=n_pressure, n_hall=n_hall)
    assert parser.feed(line) == [SensorSample(t_us / 1e6, seq, tuple(hall), tuple(monitor))]


@given(
    t_s=st.floats(0, 1e6),
    hall=st.lists(st.floats(0, 5.0), min_size=3, max_size=3),
    monitor=st.lists(st.floats(0, 5.0), min_size=3, max_size=3),
)
def test_sensor_sample_keeps_values_to_wire_resolution(t_s, hall, monitor):
    [sample] = BoardLineParser().feed(encode_sensor_sample(t_s, 0, hall, monitor))
    assert abs(sample.board_time_s - t_s) <= 0.5e-6 + 1e-9
    assert np.allclose(sample.hall_V, hall, rtol=0, atol=0.5e-3 + 1e-12)
    assert np.allclose(sample.monitor_V, monitor, rtol=0, atol=0.5e-3 + 1e-12)


@given(
    seq=st.integers(0, 0xFFFF),
    command=st.lists(st.floats(0, 10.0), min_size=1, max_size=MAX_CHANNELS),
)
def test_set_pressures_round_trip(seq, command):
    [message] = HostLineParser(n_pressure=len(command)).feed(encode_set_pressures(seq, command))
    assert message.seq == seq
    assert np.allclose(message.values, command, rtol=0, atol=0.5e-3 + 1e-12)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (encode_hello(2, 9, "OCM/12"), Hello("OCM/12", 2, 9)),
        (encode_ack(65535), Ack(65535)),
        (encode_ack(0), Ack(0)),
        (encode_error(ErrorCode.RANGE, "range"), ErrorReport(5, "range")),
        (encode_error(99, "adc fault: ch 2"), ErrorReport(99, "adc fault: ch 2")),
        (encode_heartbeat(0.000001, "TRIPPED"), Heartbeat(0.000001, "TRIPPED")),
    ],
)
def test_board_message_round_trip(line, message):
    assert BoardLineParser().feed(line) == [message]


@pytest.mark.parametrize("state", BOARD_STATES)
def test_heartbeat_round_trip_every_state(state):
    assert BoardLineParser().feed(encode_heartbeat(3.25, state)) == [Heartbeat(3.25, state)]


def test_host_message_round_trip():
    stream = encode_hello_request() + encode_vent() + encode_ping()
    assert HostLineParser().feed(stream + encode_set_pressures(9, [1, 2, 3])) == [
        HelloRequest(),
        Vent(),
        Ping(),
        SetPressures(9, (1.0, 2.0, 3.0)),
    ]


@pytest.mark.parametrize(
    "encode",
    [
        lambda: encode_set_pressures(0, [10.001, 0, 0]),
        lambda: encode_set_pressures(0, [-0.001, 0, 0]),
        lambda: encode_set_pressures(0, [math.nan, 0, 0]),
        lambda: encode_set_pressures(65536, [0, 0, 0]),
        lambda: encode_set_pressures(-1, [0, 0, 0]),
        lambda: encode_set_pressures(0, [0] * (MAX_CHANNELS + 1)),
        lambda: encode_set_pressures(0, []),
        lambda: encode_sensor_sample(-1e-3, 0, [0], [0]),
        lambda: encode_sensor_sample(math.inf, 0, [0], [0]),
        lambda: encode_sensor_sample(0, 0, [5.001], [0]),
        lambda: encode_hello(0, 3),
        lambda: encode_hello(3, 3, "ocm-1"),
        lambda: encode_error(0, "x"),
        lambda: encode_error(1, "has,comma"),
        lambda: encode_error(1, "x" * 33),
        lambda: encode_heartbeat(0, "ON"),
    ],
)
def test_encoders_refuse_values_the_wire_cannot_carry(encode):
    with pytest.raises(RangeError):
        encode()


@pytest.mark.parametrize("kwargs", [{"n_pressure": 0}, {"n_hall": 10}, {"n_pressure": 2.0}])
def test_parser_channel_counts_are_checked(kwargs):
    with pytest.raises(DesignError):
        BoardLineParser(**kwargs)


# --------------------------------------------------------------------------- stream handling

STREAM = (
    encode_hello(3, 3)
    + encode_sensor_sample(1.0, 1, [1, 2, 3], [1.5, 2.5, 3.5])
    + b"\r\n"
    + b"garbage \xff\x00 here\n"
    + encode_ack(5).replace(b"\n", b"\r\n")
    + encode_error(2, "syntax")
    + encode_heartbeat(1.01, "VENTED")
)


@given(st.lists(st.integers(0, len(STREAM)), max_size=20))
def test_chunk_boundaries_do_not_matter(cuts):
    whole = BoardLineParser()
    expected = whole.feed(STREAM)
    assert len(expected) == 5 and whole.stats["empty"] == whole.stats["non_ascii"] == 1
    chunked = BoardLineParser()
    bounds = [0, *sorted(cuts), len(STREAM)]
    got = [m for a, b in zip(bounds, bounds[1:]) for m in chunked.feed(STREAM[a:b])]
    assert got == expected
    assert chunked.stats == whole.stats and chunked.n_ok == whole.n_ok == 5


def test_byte_at_a_time():
    parser = BoardLineParser()
    got = [m for i in range(len(STREAM)) for m in parser.feed(STREAM[i : i + 1])]
    assert got == BoardLineParser().feed(STREAM)


GOOD_SENS = "SENS,1000,3,100,200,300,1000,2000,3000"


def sens_with(i: int, token: str) -> bytes:
    """GOOD_SENS with field ``i`` (0 = type) replaced, correctly checksummed."""
    fields = GOOD_SENS.split(",")
    fields[i] = token
    return framed(",".join(fields))


BAD_BOARD_LINES = [
    (b"\n", "empty"),
    (b"\r\n", "empty"),
    (b"$" + b"7" * 200 + b"*00\n", "overlong"),
    (b"x" * (MAX_LINE_BYTES + 1) + b"\r\n", "overlong"),
    (b"$SENS,1\xb5s*00\n", "non_ascii"),
    (b"$PING\x00*1F\n", "non_ascii"),
    (b"\t" + encode_ack(1), "non_ascii"),
    (b"x" * MAX_LINE_BYTES + b"\r\n", "framing"),
    (b"hello world\n", "framing"),
    (b"ACK,1*01\n", "framing"),
    (b"$ACK,1\n", "framing"),
    (b"$ACK,1*1\n", "framing"),
    (encode_ping().lower(), "framing"),
    (encode_ack(1).rstrip(b"\n") + b" \n", "framing"),
    (encode_ack(1).rstrip(b"\n") + encode_ack(2), "framing"),
    (encode_ack(1).replace(b"ACK,1", b"ACK,2"), "checksum"),
    (encode_ack(1).replace(b"*", b"0*", 1), "checksum"),
    (wrong_checksum(GOOD_SENS), "checksum"),
    (framed("SENSE,1,2"), "unknown_type"),
    (framed("PING"), "unknown_type"),
    (framed(""), "unknown_type"),
    (sens_with(0, "sens"), "unknown_type"),
    (framed(GOOD_SENS + ",4000"), "field_count"),
    (framed(GOOD_SENS.rsplit(",", 1)[0]), "field_count"),
    (framed(GOOD_SENS.replace(",", ",,", 1)), "field_count"),
    (framed("ACK"), "field_count"),
    (framed("HB,1,ARMED,x"), "field_count"),
    (framed("ERR,1,a,b"), "field_count"),
    (sens_with(3, "nan"), "non_numeric"),
    (sens_with(3, "inf"), "non_numeric"),
    (sens_with(3, "1.5"), "non_numeric"),
    (sens_with(3, "+100"), "non_numeric"),
    (sens_with(3, "0x10"), "non_numeric"),
    (sens_with(3, ""), "non_numeric"),
    (sens_with(1, "1e3"), "non_numeric"),
    (framed("ACK, 1"), "non_numeric"),
    (sens_with(3, "-100"), "range"),
    (sens_with(3, "-0"), "range"),
    (sens_with(8, "5001"), "range"),
    (sens_with(1, "9" * 40), "range"),
    (sens_with(1, "-1"), "range"),
    (sens_with(2, "65536"), "range"),
    (framed("ACK,65536"), "range"),
    (framed("HB,5,ON"), "range"),
    (framed("HB,-5,ARMED"), "range"),
    (framed("ERR,0,zero"), "range"),
    (framed("ERR,100,big"), "range"),
    (framed("ERR,1,"), "range"),
    (framed("ERR,1," + "x" * 33), "range"),
    (framed("HELLO,XYZ/1,3,3"), "range"),
    (framed("HELLO,OCM/1,0,3"), "range"),
    (framed("HELLO,OCM/1,3,10"), "range"),
]


@pytest.mark.parametrize(("line", "reason"), BAD_BOARD_LINES)
def test_bad_board_line_is_counted_under_its_reason(line, reason):
    assert reason in REJECT_REASONS
    seen = []
    parser = BoardLineParser(on_reject=seen.append)
    assert parser.feed(line + framed(GOOD_SENS)) == [
        SensorSample(0.001, 3, (0.1, 0.2, 0.3), (1.0, 2.0, 3.0))
    ]
    only_rejection(parser, reason)
    assert parser.n_ok == 1 and seen == [reason]


BAD_HOST_LINES = [
    (framed("SET,1,100,200"), "field_count"),
    (framed("SET,1,100,200,300,400"), "field_count"),
    (framed("VENT,1"), "field_count"),
    (framed("SET,1,100,200,10001"), "range"),
    (framed("SET,1,100,-200,300"), "range"),
    (framed("SET,70000,100,200,300"), "range"),
    (framed("SET,1,100,NaN,300"), "non_numeric"),
    (framed("SET,1,100,2e3,300"), "non_numeric"),
    (framed("SENS,1,2,3,4,5,6,7,8"), "unknown_type"),
    (encode_set_pressures(1, [1, 2, 3]).replace(b"1,", b"2,", 1), "checksum"),
    (b"$SET,1,1,1,1*\n", "framing"),
    (b"\xc3\xa9\n", "non_ascii"),
]


@pytest.mark.parametrize(("line", "reason"), BAD_HOST_LINES)
def test_bad_host_line_is_counted_and_mapped_to_an_error_code(line, reason):
    seen = []
    parser = HostLineParser(on_reject=seen.append)
    assert parser.feed(line + encode_ping()) == [Ping()]
    only_rejection(parser, reason)
    assert [REJECT_ERROR_CODE[r] for r in seen] == [REJECT_ERROR_CODE[reason]]


def test_error_code_of_each_reason():
    assert REJECT_ERROR_CODE["checksum"] == ErrorCode.CHECKSUM == 1
    assert REJECT_ERROR_CODE["range"] == ErrorCode.RANGE == 5
    assert "empty" not in REJECT_ERROR_CODE  # empty lines are ignored without reply
    assert set(REJECT_ERROR_CODE) == set(REJECT_REASONS) - {"empty"}


def test_buffer_stays_bounded_under_a_megabyte_without_newline():
    parser = BoardLineParser()
    rng = np.random.default_rng(1)
    garbage = rng.integers(0, 256, 2**20, dtype=np.uint8).tobytes().replace(b"\n", b"")
    worst = 0
    for start in range(0, len(garbage), 4096):
        assert parser.feed(garbage[start : start + 4096]) == []
        worst = max(worst, parser.pending_bytes)
    assert worst <= MAX_LINE_BYTES + 1
    assert parser.feed(b"\n" + encode_ack(7)) == [Ack(7)]
    only_rejection(parser, "overlong")


def test_partial_line_is_held_until_its_newline():
    parser = BoardLineParser()
    line = encode_ack(12)
    assert parser.feed(line[:-1]) == []
    assert parser.pending_bytes == len(line) - 1
    assert parser.feed(b"\n") == [Ack(12)]
    assert parser.pending_bytes == 0


# --------------------------------------------------------------------------- fuzzing
#
# Each generated line comes from one hypothesis-drawn seed: drawing every field through
# hypothesis costs ~0.6 ms a line, too slow for 10^4 lines per parser; hypothesis still
# chooses, replays and shrinks the list of seeds.

#: numbers a corrupted or buggy sender might put in a field
NASTY_NUMBERS = ["nan", "NaN", "inf", "-inf", "1e999", "9" * 40, "-1", "1.5", "", " 1", "0x1F"]
MUTATIONS = ["flip", "truncate", "dup_sep", "number", "overlong", "random"]
TEXT_CHARS = "abcxyz_ -.:0123456789"


def board_line(rng: random.Random, n_pressure: int = 3, n_hall: int = 3):
    """A valid board line and its message, values on the wire grid."""
    t_s = rng.randrange(10**15) / 1e6
    seq = rng.randrange(0x10000)
    kind = rng.choice(["SENS", "SENS", "HELLO", "ACK", "ERR", "HB"])
    if kind == "SENS":
        hall = tuple(rng.randrange(5001) / 1000 for _ in range(n_hall))
        monitor = tuple(rng.randrange(5001) / 1000 for _ in range(n_pressure))
        return encode_sensor_sample(t_s, seq, hall, monitor), SensorSample(t_s, seq, hall, monitor)
    if kind == "HELLO":
        return encode_hello(n_pressure, n_hall), Hello("OCM/1", n_pressure, n_hall)
    if kind == "ACK":
        return encode_ack(seq), Ack(seq)
    if kind == "ERR":
        code, text = rng.randint(1, 99), "".join(rng.choices(TEXT_CHARS, k=rng.randint(1, 32)))
        return encode_error(code, text), ErrorReport(code, text)
    state = rng.choice(BOARD_STATES)
    return encode_heartbeat(t_s, state), Heartbeat(t_s, state)


def host_line(rng: random.Random, n_pressure: int = 3):
    """A valid host line and its message."""
    kind = rng.choice(["SET", "SET", "HELLO", "VENT", "PING"])
    if kind == "SET":
        seq = rng.randrange(0x10000)
        volts = tuple(rng.randrange(10_001) / 1000 for _ in range(n_pressure))
        return encode_set_pressures(seq, volts), SetPressures(seq, volts)
    return {
        "HELLO": (encode_hello_request(), HelloRequest()),
        "VENT": (encode_vent(), Vent()),
        "PING": (encode_ping(), Ping()),
    }[kind]


def reframe(content: bytes) -> bytes:
    """Give mutated content a correct checksum again if it still looks like ``$body*hh``."""
    if content.startswith(b"$") and b"*" in content:
        body = content[1:].rsplit(b"*", 1)[0]
        return b"$%s*%02X" % (body, checksum(body))
    return content


def mutate(rng: random.Random, content: bytes) -> bytes:
    """A corrupted version of a line ``$body*hh`` (terminator excluded); half re-checksummed."""
    kind = rng.choice(MUTATIONS)
    if kind == "flip":
        i = rng.randrange(len(content))
        content = content[:i] + bytes([rng.randrange(256)]) + content[i + 1 :]
    elif kind == "truncate":
        content = content[: rng.randrange(len(content))]
    elif kind == "dup_sep":
        i = content.find(b",")
        content = content[:i] + b"," + content[i:] if i >= 0 else content + b","
    elif kind == "number":
        fields = content[1:-3].split(b",")
        fields[rng.randrange(len(fields))] = rng.choice(NASTY_NUMBERS).encode()
        content = b"$" + b",".join(fields) + content[-3:]
    elif kind == "overlong":
        padding = b"0" * rng.randint(MAX_LINE_BYTES - 10, 3 * MAX_LINE_BYTES)
        content = content[:-3] + padding + content[-3:]
    else:
        content = rng.randbytes(rng.randrange(120))
    return reframe(content) if rng.random() < 0.5 else content


def fuzz_item(seed: int, valid_line) -> tuple[bytes, object]:
    """A terminated line from ``seed``: valid (with its expected message) or mutated (None)."""
    rng = random.Random(seed)
    line, message = valid_line(rng)
    content, terminator = line.rstrip(b"\n"), rng.choice([b"\n", b"\r\n"])
    if rng.random() < 0.4:
        return content + terminator, message
    return mutate(rng, content) + terminator, None


def check_fuzz(parser, chunked_parser, items, cuts) -> None:
    """Item by item: valid lines give their message, every line is counted; chunking is moot."""
    messages = []
    for line, expected in items:
        got = parser.feed(line)
        if expected is not None:
            assert got == [expected], line
        messages += got
    stream = b"".join(line for line, _ in items)
    assert parser.n_ok + sum(parser.stats.values()) == stream.count(b"\n")
    assert parser.pending_bytes == 0
    bounds = [0, *sorted(c % (len(stream) + 1) for c in cuts), len(stream)]
    chunks = [stream[a:b] for a, b in zip(bounds, bounds[1:])]
    assert [m for chunk in chunks for m in chunked_parser.feed(chunk)] == messages
    assert chunked_parser.stats == parser.stats


#: 250 examples x >= 40 lines >= 10^4 lines per parser
FUZZ = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
seeds = st.lists(st.integers(0, 2**32 - 1), min_size=40, max_size=50)
cut_points = st.lists(st.integers(0, 10**6), max_size=30)


@FUZZ
@given(seeds=seeds, cuts=cut_points)
def test_fuzz_board_parser(seeds, cuts):
    items = [fuzz_item(s, board_line) for s in seeds]
    check_fuzz(BoardLineParser(), BoardLineParser(), items, cuts)


@FUZZ
@given(seeds=seeds, cuts=cut_points)
def test_fuzz_host_parser(seeds, cuts):
    items = [fuzz_item(s, host_line) for s in seeds]
    check_fuzz(HostLineParser(), HostLineParser(), items, cuts)


def test_fuzz_mutations_reach_every_rejection_reason():
    """The generator is not toothless: 2000 mutated lines hit every rejection reason."""
    parser = BoardLineParser()
    for seed in range(2000):
        rng = random.Random(seed)
        parser.feed(mutate(rng, board_line(rng)[0].rstrip(b"\n")) + b"\n")
    assert all(parser.stats[r] > 0 for r in REJECT_REASONS), parser.stats

