"""The digital twin behind the real firmware: an :class:`ocm.hardware.emulator.Emulator`
whose board is the firmware binary in simavr (:class:`fwsim.FirmwareSim`), by default
the Mega build (14-bit command outputs; the Uno's 8-bit PWM steps are 2 kPa, a fifth
of the twin's 10 kPa working range).

The emulator still advances the device model (``TwinDeviceModel``) in wall-clock time and
serves the IMU terminals; its own Python board stays silent and unused. The harness's
event thread bridges the two:

* every PWM output change of the firmware (``OUT``, mV at the regulator input) becomes
  the twin's command voltages, the twin advanced to that moment first;
* every ``input_period_s`` of AVR time (the harness's ``T`` events) the twin's Hall and
  monitor voltages are written to the AVR's ADC pins (the firmware samples them at its
  own 100 Hz, on the AVR clock).

``paths()["board"]`` is the firmware's pseudo-terminal, so ``emulated_rig_config`` and
``EmulatedTwinRig`` work unchanged.

Lockstep (:class:`LockstepFirmwareEmulator`, :class:`LockstepTwinRig`): the twin, the AVR
and the host all run on the AVR's clock. The AVR only runs when the host's control loop
waits (``wait_until``), in steps of ``input_period_s`` at whose ends the twin is advanced,
the ADC pins set and the IMU lines written, and the host is handed a tick only after it
has taken in every line the board and the IMU sent before it. A slow simulator or a
loaded machine then slows the whole experiment down instead of ageing its samples: what
the controller sees, and when its commands reach the AVR, no longer depends on the
real-time factor (docs/hardware.md section 11). Run as a script it is the firmware counterpart of
``ocm emulate --write-rig``: ``python firmware/sim/fwtwin.py --write-rig rig.toml``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import fwsim
import numpy as np

from ocm.hardware.devices import twin_device_model
from ocm.hardware.emulator import Emulator
from ocm.hardware.testrig import EmulatedTwinRig, emulated_rig_config


class FirmwareEmulator(Emulator):
    """``Emulator(model)`` with the firmware ``elf`` as its board (see the module doc)."""

    def __init__(self, model, board: str = "mega", *, input_period_s: float = 0.002, **kwargs) -> None:
        super().__init__(model, **kwargs)
        self.elf, self.mcu = fwsim.BOARDS[board]
        self.input_period_s = input_period_s
        self.sim: fwsim.FirmwareSim | None = None
        self._bridging = False
        self.outputs_applied = 0
        #: the (Hall, monitor) voltages last written to the ADC pins, V
        self.inputs_V: tuple[np.ndarray, np.ndarray] | None = None

    def start(self) -> FirmwareEmulator:
        self.sim = fwsim.FirmwareSim(self.elf, mcu=self.mcu, tick_us=1e6 * self.input_period_s,
                                     on_event=self._on_event)
        super().start()
        self.set_silent("board")  # the Python board is not the board here
        mark = self.sim.mark()
        self._push_inputs()
        self._bridging = True
        self.sim.wait_boot()
        # Until the harness has read the first inputs the ADC pins sit at 0 V: a host that
        # saw such a SENS would stop for a broken monitor wire. A T event after the push
        # means the harness has read it; the second SENS after that was converted later.
        t = self.sim.wait_for(lambda e: e.kind == "T", after=mark, what="the first inputs read")
        sens = self.sim.wait_for(lambda e: e.kind == "TX" and e.text.startswith("$SENS,") and e.cycle > t.cycle,
                                 after=mark, what="a SENS after the first inputs")
        self.sim.wait_for(lambda e: e.kind == "TX" and e.text.startswith("$SENS,") and e.cycle > sens.cycle,
                          after=mark, what="the second SENS after the first inputs")
        return self

    def paths(self) -> dict[str, str]:
        out = super().paths()
        out["board"] = self.sim.path
        return out

    @property
    def board_path(self) -> str:
        return self.sim.path

    def stop(self) -> None:
        self._bridging = False
        try:
            super().stop()
        finally:
            if self.sim is not None:
                self.sim.close()

    def _push_inputs(self) -> None:
        with self.lock:
            self.advance_to(self.clock())
            hall, monitor = self.model.hall_V(), self.model.monitor_V()
        self.sim.set_inputs_V(hall, monitor)
        self.inputs_V = (np.array(hall, float), np.array(monitor, float))

    def _on_event(self, ev: fwsim.Event) -> None:
        """The harness's event thread: OUT -> twin commands, T -> ADC inputs."""
        if not self._bridging or self.error is not None:
            return
        try:
            if ev.kind == "OUT":
                if min(ev.values) < 0:
                    self.error = f"firmware output in a timer mode the harness does not model: {ev.text}"
                    return
                with self.lock:
                    self.advance_to(self.clock())  # the new command acts from now on
                    self.model.apply_command_V(np.asarray(ev.values, float) / 1e3)
                self.outputs_applied += 1
            elif ev.kind == "T":
                self._push_inputs()
        except Exception as exc:  # the model failed: stop bridging, say why
            self.error = f"{type(exc).__name__}: {exc}"


class LockstepFirmwareEmulator(FirmwareEmulator):
    """:class:`FirmwareEmulator` on the AVR's clock: ``clock()`` is the simulated time (s,
    zero at the AVR's reset) and the twin's time is the same; the Python emulator's own
    real-time thread does not run. Until :meth:`attach` the AVR runs free (paced at real
    time by the harness), the harness's ``T`` events setting the ADC pins and writing the
    IMU lines, so that a host can open the ports and handshake; from :meth:`attach` on it
    runs only in :meth:`run_until`."""

    def __init__(self, model, board: str = "mega", *, input_period_s: float = 0.002, **kwargs) -> None:
        super().__init__(model, board, input_period_s=input_period_s, **kwargs)
        self.clock = self.avr_time
        self.t0 = self._t_model = 0.0
        self._rig = None
        self._held = 0  # the cycle the AVR holds at (lockstep)
        self._next_imu = 0.0
        self._imu_offset = 0  # IMU bytes written that the host never got (before it opened)
        self.last_sens_seq: int | None = None
        self.steps = 0  # lockstep steps run

    def avr_time(self) -> float:
        """The simulated time (s): the latest event's cycle."""
        return 0.0 if self.sim is None else self.sim.seconds(self.sim.cycle)

    def _run(self) -> None:  # the twin is stepped on the AVR's events, not in real time
        self._stop.wait()

    def _on_event(self, ev: fwsim.Event) -> None:
        if ev.kind == "TX" and ev.text.startswith("$SENS,"):
            self.last_sens_seq = int(ev.text.split(",")[2])
        if ev.kind == "T" and self._rig is not None:
            return  # in lockstep the inputs are set at the steps' ends
        super()._on_event(ev)
        if ev.kind == "T" and self._bridging:
            self._serve_imus(self.clock())

    def _imu_ports(self):
        return [self._ports[f"imu{k + 1}"] for k in range(len(self.imus))]

    def _serve_imus(self, now: float) -> None:
        """Answer the host's IMU commands; write each IMU's line if one is due at ``now``."""
        ports = self._imu_ports()
        with self.lock:
            for port, logic in zip(ports, self.imus):
                if port.open:
                    data = port.read()
                    if data:
                        port.write(logic.feed(data))
            if ports and now >= self._next_imu:
                self.advance_to(now)
                for port, logic, q in zip(ports, self.imus, self.model.imu_quat()):
                    if port.open and not port.silent:
                        port.write(logic.line(q))
                        self.imu_lines_sent += 1
                period = 1.0 / self.imu_rate_Hz
                self._next_imu += period
                if self._next_imu < now:
                    self._next_imu = now + period

    def attach(self, rig, settle_s: float = 0.05, timeout_s: float = 30.0) -> None:
        """Start lockstep with ``rig`` (a SerialRig on this emulator's ``clock``, handshake
        done): once the host has seen a SENS the AVR holds; waits until the host's IMU input
        is quiet for ``settle_s`` (wall) to count what it never received."""
        deadline = time.monotonic() + timeout_s
        while rig.board.seq_seen is None and time.monotonic() < deadline:
            time.sleep(0.001)  # a SENS after the host opened its port (those before were flushed)
        self._held = self.sim.run_to(0, rig.board.bytes_tx)
        self._rig = rig
        seen = -1
        while seen != self._imu_bytes_rx() and time.monotonic() < deadline:
            seen = self._imu_bytes_rx()
            time.sleep(settle_s)
        self._imu_offset = sum(p.bytes_tx for p in self._imu_ports()) - seen
        self._sync(timeout_s)

    def _imu_bytes_rx(self) -> int:
        return sum(imu.bytes_rx for imu in self._rig.imus)

    def run_until(self, t_s: float, timeout_s: float = 60.0) -> None:
        """Run the AVR (and with it the twin) to simulated time ``t_s`` in steps of
        ``input_period_s`` on the AVR's cycle grid, then wait for the host to take in what
        was sent (:meth:`_sync`). ``timeout_s`` (wall) bounds each wait."""
        f = self.sim.f_cpu
        target = math.ceil(t_s * f - 1e-6)
        step = max(1, round(self.input_period_s * f))
        while self._held < target:
            self._push_inputs()
            self._serve_imus(self.clock())
            nxt = min(target, (self._held // step + 1) * step)
            self._held = self.sim.run_to(nxt, self._rig.board.bytes_tx, timeout_s)
            self.steps += 1
        self._sync(timeout_s)

    def _sync(self, timeout_s: float) -> None:
        """Wait (wall, at most ``timeout_s``) until the host's reader threads have taken the
        latest SENS the AVR wrote and every IMU byte written; AssertionError if not."""
        rig, deadline = self._rig, time.monotonic() + timeout_s
        imu_tx = sum(p.bytes_tx for p in self._imu_ports()) - self._imu_offset
        while True:
            last = rig.board.seq_seen  # the sample may have been dropped (before lockstep: a late clock)
            board_ok = self.last_sens_seq is None or last == self.last_sens_seq
            if board_ok and self._imu_bytes_rx() >= imu_tx:
                return
            if rig.fault is not None:
                return  # the host tripped: its loop finds out on its next call
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"lockstep: the host did not take in the board's SENS {self.last_sens_seq} (it has "
                    f"{last}) or the IMU bytes ({self._imu_bytes_rx()} of "
                    f"{imu_tx}) within {timeout_s:g} s of wall time")
            time.sleep(0.0002)


class LockstepTwinRig(EmulatedTwinRig):
    """:class:`EmulatedTwinRig` whose ``wait_until`` runs the lockstep
    (:meth:`LockstepFirmwareEmulator.run_until`); ``rig`` must run on ``em.clock``."""

    def __init__(self, em: LockstepFirmwareEmulator, rig) -> None:
        super().__init__(em, rig)
        em.attach(rig)

    def wait_until(self, t: float) -> None:
        """Run the lockstep to rig time ``t``; SafetyError if the rig tripped or closed. (The
        rig's own ``wait_until`` would wait for a clock that only moves here.)"""
        self.em.run_until(self.rig.t0 + t)
        self.rig.wait_until(min(t, self.rig.time()))  # the rig's fault and closed checks
        self.lateness_s.append(max(0.0, self.rig.time() - t))


def main() -> None:
    ap = argparse.ArgumentParser(description="The digital twin behind the real firmware in simavr (cf. ocm emulate).")
    ap.add_argument("--seed", type=int, default=0, help="seed of the twin (default 0)")
    ap.add_argument("--board", choices=sorted(fwsim.BOARDS), default="mega",
                    help="firmware build (default mega: 14-bit outputs; uno: 8-bit, 2 kPa steps)")
    ap.add_argument("--write-rig", type=Path, default=None, help="write a rig config TOML for these devices")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: Ctrl-C)")
    args = ap.parse_args()
    import tomli_w

    model, calibrations = twin_device_model(args.seed)
    em = FirmwareEmulator(model, args.board, seed=args.seed).start()
    try:
        print(f"board: {em.board_path} (firmware {em.elf}, simavr {em.mcu})")
        for name, path in em.paths().items():
            if name != "board":
                print(f"{name}: {path}")
        if args.write_rig is not None:
            cfg = emulated_rig_config(em, hall_calibrations=calibrations, name="firmware twin")
            args.write_rig.write_text(tomli_w.dumps(cfg))
            print(f"rig config: {args.write_rig}")
        print("ready (Ctrl-C to stop)", flush=True)
        try:
            time.sleep(args.duration if args.duration is not None else 1e9)
        except KeyboardInterrupt:
            pass
    finally:
        em.stop()
    print(f"stopped: {em.outputs_applied} output changes applied; error: {em.error}")


if __name__ == "__main__":
    main()
