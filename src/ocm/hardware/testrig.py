"""Timing limits of an emulated (test) rig, derived in one place from its stream rates.

An emulated rig (:mod:`ocm.hardware.emulator`) is a test rig: host and emulator share a
loaded machine -- CI runs on two shared cores beside other processes -- where any thread
can be paused (scheduler, interpreter lock) for far longer than real hardware ever waits.
Its silence, stale and deadline limits therefore allow for a pause of
:data:`EMULATED_PAUSE_S` on top of the sample periods. Real rigs keep the limits of their
configuration (``examples/rig.toml``: 0.25 s silence, the control loop's 0.1 s stale limit);
docs/hardware.md, "Test rigs and real rigs", says which is which.
"""

from __future__ import annotations

from ocm.hardware.protocol import WATCHDOG_S

__all__ = ["EMULATED_PAUSE_S", "EMULATED_WATCHDOG_S", "emulated_safety"]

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
