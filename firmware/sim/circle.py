"""The circle experiment (3 s lap) with the twin behind the real firmware (simavr), the
Python emulator and the direct twin: `python firmware/sim/circle.py [--board mega|uno]`.

The comparison of tests/test_emulator_twin.py (docs/hardware.md sections 7 and 11) with
the firmware as the board. It depends on the simulation keeping up with real time (the
host and the twin run on the wall clock, the AVR on its own), so it is a measurement, not
a test: it prints each metric, the band of the direct twin at the measured sensor delay,
the simulated AVR's speed (simulated s per wall s), and ends with one JSON line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import fwsim  # noqa: E402
import fwtwin  # noqa: E402

from ocm.control.loop import SafetyParams  # noqa: E402
from ocm.experiments import common  # noqa: E402
from ocm.hardware.devices import twin_device_model  # noqa: E402
from ocm.hardware.protocol import BOARD_SILENCE_S  # noqa: E402
from ocm.hardware.rig import SerialRig, load_rig  # noqa: E402
from ocm.hardware.testrig import EmulatedTwinRig, emulated_rig_config  # noqa: E402
from ocm.twin.mechanics import LoadSchedule  # noqa: E402
from test_emulator_twin import SEED, Circle  # noqa: E402


class FirmwareCircle(Circle):
    """The circle with the loop's staleness limit at the protocol's board silence (0.25 s)
    for every path: the simulated AVR is one more process on a shared machine."""

    def __init__(self, board: str):
        super().__init__()
        self.board = board
        self.setup = dataclasses.replace(self.setup, safety=SafetyParams(stale_s=BOARD_SILENCE_S))

    def firmware(self, load):
        model, calibrations = twin_device_model(SEED, load=load)
        em = fwtwin.FirmwareEmulator(model, self.board).start()
        cfg = emulated_rig_config(em, hall_calibrations=calibrations)
        cfg["safety"] = {"sensor_timeout_s": 1.0, "imu_timeout_s": 1.0}
        self.last_rig = EmulatedTwinRig(em, SerialRig(load_rig(cfg)))
        self.t_start, self.c_start = time.monotonic(), em.sim.cycle
        return self.last_rig

    def run(self, make_plant, which):
        setup = common.Setup(**{**self.setup.__dict__, "make_plant": make_plant})
        (run,) = common.run_controllers(setup, self.ref, LoadSchedule.constant(), which=(which,),
                                        table=self.table).values()
        rmse = common.position_rmse(run, self.ref, self.start) if run.result.completed else None
        return rmse, run.result.message


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--board", choices=sorted(fwsim.BOARDS), default="mega")
    args = ap.parse_args()
    fwsim.build()
    c = FirmwareCircle(args.board)
    out = {"board": args.board}
    for which in ("closed_loop", "open_loop"):
        emu, _ = c.run(c.emulated, which)  # first: it also warms up the compiled kernels
        emu_delay = c.serial_delay()
        fw, msg = c.run(c.firmware, which)
        em = c.last_rig.em
        speed = em.sim.seconds(em.sim.cycle - c.c_start) / (time.monotonic() - c.t_start)
        fw_delay = c.serial_delay()
        lo, hi, info = c.direct_band(which, fw_delay if fw is not None else emu_delay)

        def mm(v):
            return None if v is None else round(1e3 * v, 3)

        print(f"{which}: firmware {mm(fw)} mm ({msg}; sensor delay {1e3 * fw_delay:.1f} ms, AVR at "
              f"{speed:.2f}x real time), Python emulator {mm(emu)} mm (delay {1e3 * emu_delay:.1f} ms), "
              f"direct twin {[mm(v) for v in info['by_delay']]} mm at {info['delays']} s, band "
              f"{mm(lo)}..{mm(hi)} mm")
        out[which] = {"firmware_mm": mm(fw), "firmware_status": msg, "firmware_delay_ms": round(1e3 * fw_delay, 1),
                      "avr_speed": round(speed, 2), "emulator_mm": mm(emu),
                      "emulator_delay_ms": round(1e3 * emu_delay, 1),
                      "band_mm": [mm(lo), mm(hi)],
                      "firmware_in_band": fw is not None and lo <= fw <= hi}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
