"""EBIMU-9DOFV5 ASCII stream: orientation conventions, field order, bad lines, fuzzing."""

from __future__ import annotations

import math
import random
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocm.errors import DesignError, RangeError
from ocm.hardware.ebimu import (
    EBIMU_MAX_LINE_BYTES,
    EBIMU_REJECT_REASONS,
    EbimuParser,
    ImuSample,
    canonical_quat,
    ebimu_command,
    encode_ebimu_line,
    euler_zyx_to_quat,
    quat_to_euler_zyx,
)

C45 = math.cos(math.pi / 4)


def rotation_angle(q1, q2) -> float:
    """Angle in rad of the rotation taking q2 to q1 (sign of the quaternions ignored)."""
    dot = abs(sum(a * b for a, b in zip(q1, q2)))
    return 2 * math.acos(min(1.0, dot))


def quat_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def parse_one(line: bytes, **kwargs) -> ImuSample:
    """The single sample of one line (fails the test if the line is rejected)."""
    parser = EbimuParser(**kwargs)
    samples = parser.feed(line, host_time_s=0.0)
    assert len(samples) == 1, parser.stats
    return samples[0]


# --------------------------------------------------------------------------- conventions


@pytest.mark.parametrize(
    ("line", "quat"),
    [
        (b"*0.0000,0.0000,90.0000\r\n", (C45, 0.0, 0.0, C45)),
        (b"*90.0000,0.0000,0.0000\r\n", (C45, C45, 0.0, 0.0)),
        (b"*0.0000,90.0000,0.0000\r\n", (C45, 0.0, C45, 0.0)),
        (b"*0.0000,0.0000,-90.0000\r\n", (C45, 0.0, 0.0, -C45)),
        (b"*0.0000,0.0000,180.0000\r\n", (0.0, 0.0, 0.0, 1.0)),
        (b"*0.00,0.00,0.00\r\n", (1.0, 0.0, 0.0, 0.0)),
    ],
)
def test_euler_known_cases(line, quat):
    assert parse_one(line).quat_wxyz == pytest.approx(quat, abs=1e-12)


@given(
    roll=st.floats(-math.pi, math.pi),
    pitch=st.floats(-math.pi / 2, math.pi / 2),
    yaw=st.floats(-math.pi, math.pi),
)
def test_euler_is_aerospace_zyx(roll, pitch, yaw):
    q = euler_zyx_to_quat(roll, pitch, yaw)
    assert math.isclose(math.fsum(c * c for c in q), 1.0, abs_tol=1e-12) and q[0] >= 0
    assert np.allclose(quat_matrix(q), rz(yaw) @ ry(pitch) @ rx(roll), atol=1e-12)


unit_quats = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4)
    .filter(lambda q: sum(c * c for c in q) > 1e-2)
    .map(canonical_quat)
)


@given(unit_quats)
def test_quat_to_euler_inverts_euler_to_quat(q):
    assert rotation_angle(euler_zyx_to_quat(*quat_to_euler_zyx(q)), q) < 1e-5  # 2e-6 at gimbal lock


def test_convention_matches_robot_kinematics():
    """EBIMU quaternions mean what ocm.robot.kinematics means: q = qz(yaw) qy(pitch) qx(roll)."""
    from ocm.robot.kinematics import quaternion_multiply, quaternion_to_rotation

    roll, pitch, yaw = 0.3, -0.2, 1.1
    q = euler_zyx_to_quat(roll, pitch, yaw)
    assert np.allclose(quaternion_to_rotation(q), rz(yaw) @ ry(pitch) @ rx(roll), atol=1e-12)
    qx = (math.cos(roll / 2), math.sin(roll / 2), 0, 0)
    qy = (math.cos(pitch / 2), 0, math.sin(pitch / 2), 0)
    qz = (math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))
    product = quaternion_multiply(qz, quaternion_multiply(qy, qx))
    assert np.allclose(product, q, atol=1e-12)


def test_gimbal_lock_keeps_the_rotation():
    q = euler_zyx_to_quat(0.3, math.pi / 2, -0.4)  # only yaw - roll = -0.7 matters
    roll, pitch, yaw = quat_to_euler_zyx(q)
    assert (roll, pitch, yaw) == pytest.approx((0.0, math.pi / 2, -0.7), abs=1e-6)
    assert rotation_angle(euler_zyx_to_quat(roll, pitch, yaw), q) < 1e-6


def test_quaternion_fields_are_z_y_x_w():
    # (w, x, y, z) = (4, 1, 2, 3) / sqrt(30), printed by the IMU as z, y, x, w
    n = math.sqrt(30)
    line = b"*%.4f,%.4f,%.4f,%.4f\r\n" % (3 / n, 2 / n, 1 / n, 4 / n)
    sample = parse_one(line, mode="quaternion")
    assert sample.quat_wxyz == pytest.approx((4 / n, 1 / n, 2 / n, 3 / n), abs=1e-4)


def test_quaternion_is_normalised_and_made_scalar_positive():
    long_w = parse_one(b"*0.0000,0.0000,0.0000,1.0050\r\n", mode="quaternion")
    assert long_w.quat_wxyz == (1, 0, 0, 0)
    flipped = parse_one(b"*-0.5477,-0.3651,-0.1826,-0.7303\r\n", mode="quaternion").quat_wxyz
    assert flipped[0] > 0 and flipped[3] == pytest.approx(0.5477, abs=1e-4)


def test_encode_ebimu_line_exact_output():
    yaw90 = (C45, 0.0, 0.0, C45)
    assert encode_ebimu_line(yaw90) == b"*0.0000,0.0000,90.0000\r\n"
    assert encode_ebimu_line(yaw90, mode="quaternion") == b"*0.7071,0.0000,0.0000,0.7071\r\n"
    roll90 = (C45, C45, 0.0, 0.0)
    assert encode_ebimu_line(roll90, "quaternion", extra=[1.5, -2]) == (
        b"*0.0000,0.0000,0.7071,0.7071,1.5000,-2.0000\r\n"
    )


def test_encode_ebimu_line_refuses_bad_input():
    with pytest.raises(RangeError):
        encode_ebimu_line((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(RangeError):
        encode_ebimu_line((1.0, 0.0, 0.0, 0.0), extra=[math.nan])
    with pytest.raises(RangeError):
        encode_ebimu_line((1.0, 0.0, 0.0, 0.0), extra=[123456.0] * 30)
    with pytest.raises(DesignError):
        encode_ebimu_line((1.0, 0.0, 0.0, 0.0), mode="matrix")


@given(quat=unit_quats, mode=st.sampled_from(["euler", "quaternion"]))
def test_encode_parse_round_trip(quat, mode):
    sample = parse_one(encode_ebimu_line(quat, mode), mode=mode)
    assert rotation_angle(sample.quat_wxyz, quat) < 1e-3  # 4 printed decimals
    assert sample.quat_wxyz[0] >= 0


def test_ebimu_commands():
    assert ebimu_command("euler") == b"<sof1>"
    assert ebimu_command("quaternion") == b"<sof2>"
    assert ebimu_command("ascii") == b"<soc1>"
    with pytest.raises(DesignError, match="binary"):
        ebimu_command("binary")


@pytest.mark.parametrize(
    "kwargs",
    [{"mode": "hex"}, {"n_fields": 2}, {"mode": "quaternion", "n_fields": 3}, {"norm_tol": 0.0}],
)
def test_parser_configuration_is_checked(kwargs):
    with pytest.raises(DesignError):
        EbimuParser(**kwargs)


# --------------------------------------------------------------------------- stream handling


def test_extra_fields_are_checked_and_dropped():
    line = b"*10.0000,-5.0000,45.0000,0.1,0.2,0.3,-0.01,0.02,0.98\r\n"
    sample = parse_one(line, n_fields=9)
    expected = euler_zyx_to_quat(*np.radians([10, -5, 45]))
    assert sample.quat_wxyz == pytest.approx(expected, abs=1e-12)
    parser = EbimuParser(n_fields=9)
    assert parser.feed(line.replace(b"0.98", b"nan"), 0.0) == []
    assert parser.stats["not_finite"] == 1


def test_host_time_stamp():
    line = encode_ebimu_line((1.0, 0.0, 0.0, 0.0))
    assert EbimuParser().feed(line, host_time_s=12.5)[0].host_time_s == 12.5
    before = time.monotonic()
    stamp = EbimuParser().feed(line)[0].host_time_s
    assert before <= stamp <= time.monotonic()


GOOD = b"*1.0000,2.0000,3.0000\r\n"

BAD_EULER_LINES = [
    (b"\r\n", "empty"),
    (b"*" + b"1" * (EBIMU_MAX_LINE_BYTES + 5) + b"\r\n", "overlong"),
    (b"*1.0,2.0,3.0\xb0\r\n", "non_ascii"),
    (b"*1.0,2.0,\x003.0\r\n", "non_ascii"),
    (b"<ok>\r\n", "reply"),
    (b"1.0,2.0,3.0\r\n", "framing"),
    (b"$1.0,2.0,3.0\r\n", "framing"),
    (b" *1.0,2.0,3.0\r\n", "framing"),
    (b"*1.0,2.0\r\n", "field_count"),
    (b"*1.0,2.0,3.0,4.0\r\n", "field_count"),
    (b"*1.0,,2.0,3.0\r\n", "field_count"),
    (b"*1.0,2.0,3.0*1.0,2.0,3.0\r\n", "field_count"),
    (b"*1.0,2.0,\r\n", "non_numeric"),
    (b"*1e1,2.0,3.0\r\n", "non_numeric"),
    (b"*1.0,2.,3.0\r\n", "non_numeric"),
    (b"*1.0,2.0, 3.0\r\n", "non_numeric"),
    (b"*1.0,abc,3.0\r\n", "non_numeric"),
    (b"*nan,2.0,3.0\r\n", "not_finite"),
    (b"*1.0,-inf,3.0\r\n", "not_finite"),
    (b"*1.0,2.0,Infinity\r\n", "not_finite"),
    (b"*180.0001,0.0,0.0\r\n", "range"),
    (b"*0.0,90.01,0.0\r\n", "range"),
    (b"*0.0,0.0,-181.0\r\n", "range"),
    (b"*" + b"9" * 200 + b",0.0,0.0\r\n", "range"),
]


@pytest.mark.parametrize(("line", "reason"), BAD_EULER_LINES)
def test_bad_euler_line_is_counted_under_its_reason(line, reason):
    seen = []
    parser = EbimuParser(on_reject=seen.append)
    samples = parser.feed(line + GOOD, host_time_s=1.0)
    assert [s.quat_wxyz for s in samples] == [euler_zyx_to_quat(*np.radians([1.0, 2.0, 3.0]))]
    assert parser.stats[reason] == 1 and sum(parser.stats.values()) == 1, parser.stats
    assert parser.n_ok == 1 and seen == [reason]


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"*0.5000,0.5000,0.5000,0.9000\r\n", "norm"),
        (b"*0.0000,0.0000,0.0000,0.0000\r\n", "norm"),
        (b"*0.0000,0.0000,0.0000,0.9800\r\n", "norm"),
        (b"*0.0000,0.0000,0.0000,1.0000,0.5\r\n", "field_count"),
        (b"*0.0000,0.0000,nan,1.0000\r\n", "not_finite"),
    ],
)
def test_bad_quaternion_line_is_counted_under_its_reason(line, reason):
    parser = EbimuParser(mode="quaternion")
    samples = parser.feed(line + b"*0.0000,0.0000,0.0000,0.9950\r\n", host_time_s=0.0)
    assert [s.quat_wxyz for s in samples] == [(1.0, 0.0, 0.0, 0.0)]
    assert parser.stats[reason] == 1 and sum(parser.stats.values()) == 1, parser.stats


STREAM = GOOD + b"<ok>\r\n" + GOOD.replace(b"3.0000", b"-3.5") + b"junk\xff\r\n" + GOOD


@given(st.lists(st.integers(0, len(STREAM)), max_size=20))
def test_chunk_boundaries_do_not_matter(cuts):
    expected = EbimuParser().feed(STREAM, host_time_s=0.0)
    assert len(expected) == 3
    parser = EbimuParser()
    bounds = [0, *sorted(cuts), len(STREAM)]
    got = [s for a, b in zip(bounds, bounds[1:]) for s in parser.feed(STREAM[a:b], host_time_s=0.0)]
    assert got == expected
    assert parser.stats["reply"] == parser.stats["non_ascii"] == 1


def test_buffer_stays_bounded_under_a_megabyte_without_newline():
    parser = EbimuParser()
    garbage = np.random.default_rng(2).integers(0, 256, 2**20, dtype=np.uint8).tobytes()
    garbage = garbage.replace(b"\n", b"")
    for start in range(0, len(garbage), 4096):
        assert parser.feed(garbage[start : start + 4096], 0.0) == []
        assert parser.pending_bytes <= EBIMU_MAX_LINE_BYTES + 1
    assert len(parser.feed(b"\r\n" + GOOD, 0.0)) == 1
    assert parser.stats["overlong"] == 1 and sum(parser.stats.values()) == 1


# --------------------------------------------------------------------------- fuzzing
#
# As in test_protocol.py: one hypothesis-drawn seed per line keeps 10^4 lines fast.

NASTY_NUMBERS = ["nan", "-inf", "Infinity", "1e5", "9" * 60, "-999.9", "", "1.", ".5", "0x1", "1,5"]
MUTATIONS = ["flip", "truncate", "dup_sep", "number", "overlong", "reply", "random"]


def imu_line(rng: random.Random, mode: str, n_extra: int):
    """A valid IMU line and the quaternion it encodes."""
    quat = canonical_quat([rng.gauss(0, 1) for _ in range(4)])
    extra = [rng.uniform(-2000, 2000) for _ in range(n_extra)]
    return encode_ebimu_line(quat, mode, extra), quat


def mutate(rng: random.Random, content: bytes) -> bytes:
    """A corrupted version of ``*f1,f2,...`` (terminator excluded)."""
    kind = rng.choice(MUTATIONS)
    if kind == "flip":
        i = rng.randrange(len(content))
        return content[:i] + bytes([rng.randrange(256)]) + content[i + 1 :]
    if kind == "truncate":
        return content[: rng.randrange(len(content))]
    if kind == "dup_sep":
        i = content.find(b",")
        return content[:i] + b"," + content[i:]
    if kind == "number":
        fields = content[1:].split(b",")
        fields[rng.randrange(len(fields))] = rng.choice(NASTY_NUMBERS).encode()
        return b"*" + b",".join(fields)
    if kind == "overlong":
        return content + b"0" * rng.randint(EBIMU_MAX_LINE_BYTES - 20, 3 * EBIMU_MAX_LINE_BYTES)
    if kind == "reply":
        return b"<ok>"
    return rng.randbytes(rng.randrange(120))


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    mode=st.sampled_from(["euler", "quaternion"]),
    n_extra=st.integers(0, 10),
    seeds=st.lists(st.integers(0, 2**32 - 1), min_size=40, max_size=50),
    cuts=st.lists(st.integers(0, 10**6), max_size=30),
)
def test_fuzz_ebimu_parser(mode, n_extra, seeds, cuts):
    n_fields = (3 if mode == "euler" else 4) + n_extra
    parser = EbimuParser(mode, n_fields)
    samples, stream = [], b""
    for seed in seeds:
        rng = random.Random(seed)
        line, quat = imu_line(rng, mode, n_extra)
        if rng.random() > 0.4:
            line = mutate(rng, line.rstrip(b"\r\n")) + rng.choice([b"\n", b"\r\n"])
            quat = None
        got = parser.feed(line, host_time_s=0.0)
        if quat is not None:  # every unmutated line is accepted with its orientation
            assert len(got) == 1 and rotation_angle(got[0].quat_wxyz, quat) < 1e-3, line
        samples += got
        stream += line
    assert parser.n_ok + sum(parser.stats.values()) == stream.count(b"\n")
    assert set(parser.stats) == set(EBIMU_REJECT_REASONS)
    chunked = EbimuParser(mode, n_fields)
    bounds = [0, *sorted(c % (len(stream) + 1) for c in cuts), len(stream)]
    chunks = [stream[a:b] for a, b in zip(bounds, bounds[1:])]
    assert [s for chunk in chunks for s in chunked.feed(chunk, host_time_s=0.0)] == samples
    assert chunked.stats == parser.stats


@pytest.mark.parametrize("mode", ["euler", "quaternion"])
def test_fuzz_mutations_reach_every_rejection_reason(mode):
    """The generator is not toothless: 2000 mutated lines hit every reason of the mode."""
    parser = EbimuParser(mode, (3 if mode == "euler" else 4) + 2)
    for seed in range(2000):
        rng = random.Random(seed)
        line, _ = imu_line(rng, mode, 2)
        parser.feed(mutate(rng, line.rstrip(b"\r\n")) + b"\n", host_time_s=0.0)
    unreachable = {"euler": "norm", "quaternion": "range"}[mode]
    assert all(parser.stats[r] > 0 for r in EBIMU_REJECT_REASONS if r != unreachable), parser.stats
