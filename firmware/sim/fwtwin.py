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
``EmulatedTwinRig`` work unchanged. Run as a script it is the firmware counterpart of
``ocm emulate --write-rig``: ``python firmware/sim/fwtwin.py --write-rig rig.toml``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import fwsim
import numpy as np

from ocm.hardware.devices import twin_device_model
from ocm.hardware.emulator import Emulator
from ocm.hardware.testrig import emulated_rig_config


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
        self._push_inputs()
        self._bridging = True
        self.sim.wait_boot()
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
