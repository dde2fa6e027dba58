"""E2BOX EBIMU-9DOFV5 ASCII output: stream parser, orientation conversion, emulator encoder.

The IMU prints one line per sample, ``*f1,f2,...\\r\\n`` (115200 baud by default), with
no checksum. The orientation comes first:

* Euler output (``<sof1>``): roll, pitch, yaw in degrees. We read them as the aerospace
  Z-Y-X sequence, sensor -> world rotation ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
* Quaternion output (``<sof2>``): the components in the order z, y, x, w.

Further fields (gyro, accel, mag, temperature, battery, timestamp, as enabled on the
IMU) may follow; the parser checks they are numbers and drops them. Orientation
leaves as a unit quaternion, scalar first, with w >= 0. Only ASCII output
(``<soc1>``) is supported. Spec: docs/protocol.md, "EBIMU stream".
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from ocm.errors import DesignError, RangeError
from ocm.hardware.protocol import LineParser, LineRejected

EBIMU_BAUD = 115200
EBIMU_MAX_LINE_BYTES = 256
#: orientation fields per output mode
MODE_FIELDS = {"euler": 3, "quaternion": 4}
#: configuration commands (sent as-is, the IMU answers ``<ok>``)
_COMMANDS = {"euler": b"<sof1>", "quaternion": b"<sof2>", "ascii": b"<soc1>"}
#: accepted Euler ranges, degrees: roll, pitch, yaw
EULER_LIMITS_DEG = (180.0, 90.0, 180.0)
DECIMALS = 4
#: |sin(pitch)| above 1 - this counts as gimbal lock (orientation error <= 2e-6 rad)
_GIMBAL_LOCK_EPS = 1e-12

EBIMU_REJECT_REASONS = (
    "empty",
    "overlong",
    "non_ascii",
    "reply",
    "framing",
    "field_count",
    "non_numeric",
    "not_finite",
    "range",
    "norm",
)

Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class ImuSample:
    """Orientation as a unit quaternion (w, x, y, z), w >= 0, and the host receive time in s."""

    quat_wxyz: Quat
    host_time_s: float


# --------------------------------------------------------------------------- rotations


def canonical_quat(quat_wxyz: Sequence[float]) -> Quat:
    """The unit quaternion (w, x, y, z) with w >= 0 for the same rotation; RangeError if ~0."""
    norm = math.sqrt(sum(c * c for c in quat_wxyz))
    if not (math.isfinite(norm) and norm > 1e-9):
        raise RangeError(f"quaternion {tuple(quat_wxyz)!r} has no direction (norm {norm:g})")
    sign = -1.0 if quat_wxyz[0] < 0 else 1.0
    w, x, y, z = (sign * c / norm for c in quat_wxyz)
    return (w, x, y, z)


def euler_zyx_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """Unit quaternion (w, x, y, z), w >= 0, of R = Rz(yaw) Ry(pitch) Rx(roll); angles in rad."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return canonical_quat(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
    )


def quat_to_euler_zyx(quat_wxyz: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad with R = Rz(yaw) Ry(pitch) Rx(roll); pitch in [-pi/2, pi/2].

    At gimbal lock (pitch = +-90 deg) only yaw -+ roll is defined; roll is then set to 0.
    """
    w, x, y, z = canonical_quat(quat_wxyz)
    sin_pitch = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(sin_pitch)
    if abs(sin_pitch) > 1 - _GIMBAL_LOCK_EPS:
        return 0.0, pitch, math.atan2(-2 * (x * y - w * z), 1 - 2 * (x * x + z * z))
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


# --------------------------------------------------------------------------- encoders


def _check_mode(mode: str) -> int:
    """Orientation field count of an output mode, DesignError for an unknown mode."""
    if mode not in MODE_FIELDS:
        raise DesignError(f"EBIMU mode = {mode!r}: must be one of {sorted(MODE_FIELDS)}")
    return MODE_FIELDS[mode]


def ebimu_command(fmt: str) -> bytes:
    """The configuration command for an output format, sent verbatim without terminator.

    'euler' -> ``<sof1>``, 'quaternion' -> ``<sof2>``, 'ascii' -> ``<soc1>``; the binary
    output (``<soc2>``) is not supported and raises DesignError.
    """
    if fmt not in _COMMANDS:
        raise DesignError(
            f"EBIMU output {fmt!r}: must be one of {sorted(_COMMANDS)} (binary is unsupported)"
        )
    return _COMMANDS[fmt]


def encode_ebimu_line(
    quat_wxyz: Sequence[float], mode: str = "euler", extra: Sequence[float] = ()
) -> bytes:
    """One IMU output line ``*...\\r\\n`` with 4 decimals, as the EBIMU prints it.

    ``mode='euler'``: roll, pitch, yaw in degrees; ``mode='quaternion'``: z, y, x, w.
    ``extra`` values (e.g. gyro in deg/s) follow the orientation.
    """
    _check_mode(mode)
    quat = canonical_quat(quat_wxyz)
    if mode == "euler":
        orientation = [math.degrees(a) for a in quat_to_euler_zyx(quat)]
    else:
        w, x, y, z = quat
        orientation = [z, y, x, w]
    if not all(math.isfinite(v) for v in extra):
        raise RangeError(f"extra EBIMU fields {tuple(extra)!r} must be finite")
    line = "*" + ",".join(f"{v:.{DECIMALS}f}" for v in [*orientation, *extra]) + "\r\n"
    if len(line) - 2 > EBIMU_MAX_LINE_BYTES:
        raise RangeError(f"EBIMU line of {len(line) - 2} bytes exceeds {EBIMU_MAX_LINE_BYTES}")
    return line.encode("ascii")


# --------------------------------------------------------------------------- parser

_REPLY = re.compile(rb"<[^<>]*>")
_DECIMAL = re.compile(r"[+-]?[0-9]+(?:\.[0-9]+)?")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)


def _float_field(token: str) -> float:
    """A plain decimal number (no exponent, no spaces), else LineRejected."""
    if _NON_FINITE.fullmatch(token):
        raise LineRejected("not_finite")
    if not _DECIMAL.fullmatch(token):
        raise LineRejected("non_numeric")
    return float(token)


class EbimuParser(LineParser):
    """Stream parser of EBIMU ASCII lines -> :class:`ImuSample`; never raises on input.

    ``n_fields`` is the total field count per line (orientation plus enabled extras);
    it defaults to the orientation alone (3 for Euler, 4 for quaternion). Quaternions
    whose norm differs from 1 by more than ``norm_tol`` are rejected ('norm'), accepted
    ones are normalised. ``<...>`` command replies are counted as 'reply'.
    """

    reasons = EBIMU_REJECT_REASONS

    def __init__(
        self,
        mode: str = "euler",
        n_fields: int | None = None,
        norm_tol: float = 0.01,
        max_line_bytes: int = EBIMU_MAX_LINE_BYTES,
        on_reject: Callable[[str], None] | None = None,
    ) -> None:
        n_orientation = _check_mode(mode)
        n_fields = n_orientation if n_fields is None else n_fields
        if isinstance(n_fields, bool) or not isinstance(n_fields, int) or n_fields < n_orientation:
            raise DesignError(f"n_fields = {n_fields!r}: must be an integer >= {n_orientation}")
        if not (math.isfinite(norm_tol) and 0 < norm_tol < 1):
            raise DesignError(f"norm_tol = {norm_tol!r}: must be in (0, 1)")
        super().__init__(max_line_bytes, on_reject)
        self.mode = mode
        self.n_fields = n_fields
        self.norm_tol = norm_tol

    def feed(self, data: bytes, host_time_s: float | None = None) -> list[ImuSample]:
        """Samples of the complete valid lines in ``data``, stamped with ``host_time_s``.

        ``host_time_s`` is the receive time of ``data`` in s (default: ``time.monotonic()``).
        """
        stamp = time.monotonic() if host_time_s is None else host_time_s
        return self._parse_stream(data, lambda line: self._parse_line(line, stamp))

    def _parse_line(self, line: bytes, host_time_s: float) -> ImuSample:
        if _REPLY.fullmatch(line):
            raise LineRejected("reply")
        if not line.startswith(b"*"):
            raise LineRejected("framing")
        tokens = line[1:].decode("ascii").split(",")
        if len(tokens) != self.n_fields:
            raise LineRejected("field_count")
        values = [_float_field(t) for t in tokens]
        if self.mode == "euler":
            quat = _euler_deg_to_quat(values[:3])
        else:
            quat = self._zyxw_to_quat(values[:4])
        return ImuSample(quat, host_time_s)

    def _zyxw_to_quat(self, zyxw: list[float]) -> Quat:
        """EBIMU quaternion fields (z, y, x, w) -> canonical (w, x, y, z), or 'norm' rejection."""
        z, y, x, w = zyxw
        if abs(math.sqrt(w * w + x * x + y * y + z * z) - 1.0) > self.norm_tol:
            raise LineRejected("norm")
        return canonical_quat((w, x, y, z))


def _euler_deg_to_quat(rpy_deg: list[float]) -> Quat:
    """EBIMU roll, pitch, yaw (deg) -> quaternion, or 'range' rejection outside the limits."""
    if any(abs(a) > limit for a, limit in zip(rpy_deg, EULER_LIMITS_DEG)):
        raise LineRejected("range")
    roll, pitch, yaw = (math.radians(a) for a in rpy_deg)
    return euler_zyx_to_quat(roll, pitch, yaw)
