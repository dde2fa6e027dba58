"""The circle experiment (one 10 s lap) with the twin behind the real firmware (simavr),
against the direct twin: `python firmware/sim/circle.py [--board mega|uno] [--real-time]`.

The comparison of docs/hardware.md section 7 (:func:`ocm.experiments.serial_compare.circle_comparison`,
the rule `benchmarks/serial.py --circle` applies to the Python emulator) with the firmware
binary as the board. By default in lockstep (:class:`fwtwin.LockstepTwinRig`): the host's
rig clock, its control loop, the twin and the AVR all run on the AVR's simulated clock, so
the figures do not depend on how fast the simulator runs on this machine. ``--real-time``:
the host and the twin on the wall clock, the AVR paced at most at real time (it falls
behind on a loaded machine, and then the samples age). Prints each metric, the band of the
direct twin at the measured sensor delay, the simulated AVR's speed (simulated s per wall
s), and ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import fwsim  # noqa: E402
import fwtwin  # noqa: E402

from ocm.experiments import serial_compare  # noqa: E402
from ocm.hardware.devices import twin_device_model  # noqa: E402
from ocm.hardware.rig import SerialRig, load_rig  # noqa: E402
from ocm.hardware.testrig import EmulatedTwinRig, emulated_rig_config  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--board", choices=sorted(fwsim.BOARDS), default="mega")
    ap.add_argument("--real-time", action="store_true", help="host and twin on the wall clock (no lockstep)")
    ap.add_argument("--seed", type=int, default=0, help="twin seed (default 0)")
    args = ap.parse_args()
    fwsim.build()
    runs = []

    def firmware(robot, seed, load):
        model, cals = twin_device_model(seed, robot, load=load)
        if args.real_time:
            em = fwtwin.FirmwareEmulator(model, args.board).start()
            rig = SerialRig(load_rig(emulated_rig_config(em, hall_calibrations=cals)))
            plant = EmulatedTwinRig(em, rig)
        else:
            em = fwtwin.LockstepFirmwareEmulator(model, args.board).start()
            rig = SerialRig(load_rig(emulated_rig_config(em, hall_calibrations=cals)), clock=em.clock)
            plant = fwtwin.LockstepTwinRig(em, rig)
        r = {"em": em, "rig": rig, "wall0": time.monotonic(), "avr0": em.sim.seconds(em.sim.cycle)}
        close = plant.close

        def timed_close():
            r["wall_s"], r["avr_s"] = time.monotonic() - r["wall0"], em.sim.seconds(em.sim.cycle) - r["avr0"]
            close()

        plant.close = timed_close
        runs.append(r)
        return plant

    mode = "real time" if args.real_time else "lockstep"
    result = serial_compare.circle_comparison(firmware, seed=args.seed)
    print(f"circle experiment, one 10 s lap, twin seed {args.seed}, firmware ({args.board}) in simavr, {mode}, "
          f"vs the direct twin")
    print("\n".join(serial_compare.describe(result, "firmware")))
    out = {"board": args.board, "mode": mode, **serial_compare.figures(result)}
    for name, r in zip(serial_compare.KEYS, runs):  # run order: open, closed loop
        rig, speed = r["rig"], r["avr_s"] / r["wall_s"]
        stats = rig.stats()["board"]
        print(f"  {name}: AVR {r['avr_s']:.2f} s simulated in {r['wall_s']:.1f} s wall ({speed:.2f}x real "
              f"time); {stats['samples']} board samples, {stats['lost_samples']} lost, {stats['acks']} ACKs, "
              f"{stats['acks_missed']} missed; fault: {rig.fault}")
        out[name].update({"avr_simulated_s": round(r["avr_s"], 3), "wall_s": round(r["wall_s"], 2),
                          "avr_speed": round(speed, 3), "fault": rig.fault, "lost_samples": stats["lost_samples"]})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
