"""An emulated (test) rig: its timing limits, its rig config, and an in-process twin rig.

:func:`emulated_rig_config` writes the rig config of an
:class:`~ocm.hardware.emulator.Emulator`'s devices; :class:`EmulatedTwinRig` is a SerialRig
to an in-process emulated twin together with that twin's ground truth
(:class:`TruthOnRigClock`), for evaluating the serial path.

An emulated rig is a test rig: host and emulator share a loaded machine -- CI runs on two
shared cores beside other processes -- where any thread can be paused (scheduler,
interpreter lock) for far longer than real hardware ever waits. Its silence, stale and
deadline limits therefore allow for a pause of :data:`EMULATED_PAUSE_S` on top of the
sample periods. Real rigs keep the limits of their
configuration (``examples/rig.toml``: 0.25 s silence, the control loop's 0.1 s stale limit);
docs/hardware.md, "Test rigs and real rigs", says which is which.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ocm.hardware.protocol import WATCHDOG_S
from ocm.plant import Measurement, PressureLimits

if TYPE_CHECKING:
    from ocm.hardware.emulator import Emulator

__all__ = [
    "EMULATED_PAUSE_S",
    "EMULATED_WATCHDOG_S",
    "emulated_safety",
    "emulated_rig_config",
    "TruthOnRigClock",
    "EmulatedTwinRig",
]

#: The longest pause (s) of a thread that the limits of an emulated rig allow for.
#: benchmarks/reaction.py measured pauses of up to ~35 ms under two CPU-bound processes;
#: a 0.1 s pause once tripped the loop's 0.1 s stale limit in a test. 1 s is ten times that.
EMULATED_PAUSE_S = 1.0

#: The emulated board's watchdog (s) in tests that are not about it: the firmware's 250 ms
#: plus the pause allowance (the watchdog test itself runs the firmware's value).
EMULATED_WATCHDOG_S = WATCHDOG_S + EMULATED_PAUSE_S


def emulated_safety(sample_rate_Hz: float, imu_rate_Hz: float) -> dict:
    """The ``[safety]`` table of an emulated rig: each silence limit (s) is
    :data:`EMULATED_PAUSE_S` plus two periods of its stream (the sample that was due and the
    phase of the next), the write timeout the pause plus a real rig's 0.1 s, the ACK
    deadline the pause (the most ``[safety] ack_timeout_s`` allows); every other key keeps
    the default of a real rig."""
    return {"sensor_timeout_s": EMULATED_PAUSE_S + 2.0 / sample_rate_Hz,
            "imu_timeout_s": EMULATED_PAUSE_S + 2.0 / imu_rate_Hz,
            # pyserial reports a write as timed out if its thread waited that long for the
            # interpreter lock after the bytes went out: a pause is no lost board here
            "write_timeout_s": EMULATED_PAUSE_S + 0.1,
            # a host paused between stamping a SET and writing it lets the board send
            # samples "after the deadline"; the config allows at most 1 s (= the pause)
            "ack_timeout_s": min(EMULATED_PAUSE_S, 1.0)}


class TruthOnRigClock:
    """The ground truth of the twin behind an in-process :class:`~ocm.hardware.emulator.Emulator`,
    on the clock of a plant that talks to it (a :class:`~ocm.hardware.rig.SerialRig`):
    ``at(t)`` takes times relative to the plant's first ``time()`` call, like a fresh
    twin's truth (the two clocks' zeros are the public ``t0`` of each). For evaluating the
    serial path against ground truth; a real rig has no such channel."""

    def __init__(self, em: Emulator, rig) -> None:
        self.em, self.rig = em, rig
        self.t_first: float | None = None

    def at(self, t) -> dict:
        twin = self.em.model.twin
        # twin time = monotonic - emulator start; rig time = monotonic - rig start
        origin = (self.t_first or 0.0) + self.rig.t0 - self.em.t0
        with self.em.lock:  # the emulator thread appends to the truth log while it steps
            return twin.truth.at(np.asarray(t, float) + origin)


class EmulatedTwinRig:
    """A SerialRig to an in-process emulated twin, with that twin's ``truth`` (see
    :class:`TruthOnRigClock`). ``close`` closes the rig and stops the emulator.

    Records the timing the controller saw: ``sample_age_s`` (rig time at each ``read``
    minus the sample's receive time) and ``lateness_s`` (how late each ``wait_until``
    returned); with the twin's own sample age at each board sample
    (``TwinDeviceModel.sample_age_s``) that is the sensor delay of the serial path,
    which :meth:`mean_delay_s` sums up for the comparison with the direct twin.
    """

    def __init__(self, em: Emulator, rig) -> None:
        self.em, self.rig = em, rig
        self.n_channels, self.limits = rig.n_channels, rig.limits
        self.truth = TruthOnRigClock(em, rig)
        self.sample_age_s: deque[float] = deque(maxlen=100_000)
        self.lateness_s: deque[float] = deque(maxlen=100_000)

    def mean_delay_s(self) -> float:
        """Mean age of the twin state the controller acted on: the twin sample's age when
        the board sampled it + the board sample's age at ``read`` + the tick's lateness."""
        twin_age = self.em.model.sample_age_s
        parts = [twin_age, self.sample_age_s, self.lateness_s]
        return float(sum(np.mean(p) for p in parts if len(p)))

    def time(self) -> float:
        t = self.rig.time()
        if self.truth.t_first is None:
            self.truth.t_first = t
        return t

    def send_pressures(self, p_Pa) -> np.ndarray:
        return self.rig.send_pressures(p_Pa)

    def read(self) -> Measurement:
        m = self.rig.read()
        self.sample_age_s.append(self.rig.time() - m.t)
        return m

    def wait_until(self, t: float) -> None:
        self.rig.wait_until(t)
        self.lateness_s.append(max(0.0, self.rig.time() - t))

    def vent(self) -> None:
        self.rig.vent()

    def close(self) -> None:
        try:
            self.rig.close()
        finally:
            self.em.stop()


def emulated_rig_config(
    em: Emulator,
    *,
    hall_calibrations: Sequence[dict] = (),
    limits: PressureLimits | None = None,
    name: str = "emulated rig",
) -> dict:
    """A rig config (dict, the TOML layout of examples/rig.toml) for an emulator's devices.

    The ``[regulator]`` table is the device model's ``regulator``, every key written, so
    the rig scales volts <-> Pa exactly as the emulated regulators do. ``limits`` default
    to the model's ``limits`` attribute if it has one (the twin's configured safety
    limits), else 0..40 kPa at 200 kPa/s; ``max_Pa`` is capped at the regulator's range.
    The silence limits are a test rig's (:func:`emulated_safety`), not a real rig's."""
    regulator = em.model.regulator
    p_max_Pa = regulator.p_max_Pa
    limits = limits or getattr(em.model, "limits", None) or PressureLimits(0.0, 40e3, 200e3, p_max_Pa)
    paths = em.paths()
    cfg: dict = {
        "name": name,
        "board": {
            "port": paths["board"],
            "baud": em.board_baud,
            "n_pressure": em.model.n_pressure,
            "n_hall": em.model.n_hall,
            "sample_rate_Hz": em.sample_rate_Hz,
        },
        "imu": [
            {"port": paths[f"imu{k + 1}"], "baud": em.imu_baud, "mode": em.imu_mode,
             "n_fields": {"quaternion": 4, "euler": 3}[em.imu_mode] + em.imu_extra_fields}
            for k in range(len(em.imus))
        ],
        "regulator": regulator.model_dump(),
        "limits": {"min_Pa": float(limits.min_Pa), "max_Pa": float(min(limits.max_Pa, p_max_Pa)),
                   "rate_Pa_per_s": float(limits.rate_Pa_per_s)},
        "safety": emulated_safety(em.sample_rate_Hz, em.imu_rate_Hz),
    }
    if hall_calibrations:
        cfg["hall"] = [dict(c) for c in hall_calibrations]
    return cfg
