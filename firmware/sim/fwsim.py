"""Python side of the simavr harness ``ocm_sim`` (firmware/sim/ocm_sim.c).

:class:`FirmwareSim` starts the harness on a firmware ``.elf``, reads its event stream
(``READY``, ``RX``, ``TX``, ``OUT``, ``T``, ``DROP``, ``AT``, ``END``; times in AVR cycles)
in a thread, sets the AVR's ADC inputs and, in lockstep (:meth:`FirmwareSim.run_to`), tells
the AVR how far it may run. The board's UART is the pseudo-terminal
:attr:`FirmwareSim.path`, which a host opens like a serial port.

Every time this module reports is the simulated AVR's (cycles / F_CPU, seconds); wall
time only bounds how long a wait may take before it is called a failure.
"""

from __future__ import annotations

import subprocess
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

FIRMWARE_DIR = Path(__file__).resolve().parents[1]
BUILD_DIR = FIRMWARE_DIR / "build"
HARNESS = BUILD_DIR / "ocm_sim"
#: board -> (firmware, simavr MCU name)
BOARDS = {"uno": (BUILD_DIR / "uno" / "ocm_board.elf", "atmega328p"),
          "mega": (BUILD_DIR / "mega" / "ocm_board.elf", "atmega2560")}
ELF = BOARDS["uno"][0]
ELF_OCM2 = BUILD_DIR / "uno" / "ocm_board_ocm2.elf"

#: ADC channels of the reference sketch on the Uno: monitors on A0..A2, Halls on A3..A5.
MONITOR_ADC = (0, 1, 2)
HALL_ADC = (3, 4, 5)


def build() -> Path:
    """Build firmware/build (``make -C firmware``); RuntimeError with the output if it fails
    (the AVR toolchain missing: ``make firmware`` installs it)."""
    r = subprocess.run(["make", "-C", str(FIRMWARE_DIR), "--no-print-directory"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"firmware build failed (`make firmware` installs the AVR toolchain):\n"
                           f"{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return BUILD_DIR


@dataclass(frozen=True)
class Event:
    kind: str  # RX, TX, OUT, T, DROP, END
    cycle: int
    text: str  # the line for RX/TX, the values for OUT/DROP, the reason for END

    @property
    def values(self) -> tuple[float, ...]:
        """OUT: the regulator commands in mV (1 uV resolution)."""
        return tuple(float(v) for v in self.text.split())


class FirmwareSim:
    """One simulated board: ``with FirmwareSim(elf) as sim: open(sim.path) ...``.

    ``mcu``: simavr's name (``atmega328p``: Uno, ``atmega2560``: Mega; the harness then
    watches the sketch's command pins of that board). ``speed``: simulated seconds per
    wall second at most (1: never ahead of a real board; 0: free-running). ``tick_us``:
    period of the ``T`` events (simulated time). ``on_event(event)``: called in the
    reader thread for every event after ``READY``, in order (it must not block).
    """

    def __init__(self, elf: Path | str = ELF, *, mcu: str = "atmega328p", speed: float = 1.0,
                 tick_us: float = 10_000, on_event=None) -> None:
        for f, what in ((HARNESS, "the harness"), (Path(elf), "the firmware")):
            if not f.exists():
                raise FileNotFoundError(f"{what} {f} is missing: run `make firmware` first")
        self.elf = Path(elf)
        self.on_event = on_event
        self._stderr = tempfile.TemporaryFile("w+")  # simavr's own messages, for errors
        self._proc = subprocess.Popen(
            [str(HARNESS), "--mcu", mcu, "--speed", str(speed), "--tick-us", str(tick_us), str(self.elf)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, text=True, bufsize=1,
        )
        self._cond = threading.Condition()
        self.events: list[Event] = []
        self.cycle = 0  # latest simulated cycle seen
        head = self._proc.stdout.readline().split()
        while head and head[0] == "OUT":  # the reset state before READY
            self._add(Event("OUT", int(head[1]), " ".join(head[2:])))
            head = self._proc.stdout.readline().split()
        if len(head) != 3 or head[0] != "READY":
            self.close()
            self._stderr.seek(0)
            err = self._stderr.read()[-2000:]
            raise RuntimeError(f"ocm_sim did not start: {head!r} {err}")
        self.path, self.f_cpu = head[1], int(head[2])
        self._reader = threading.Thread(target=self._read, name="ocm-sim-events", daemon=True)
        self._reader.start()

    # ------------------------------------------------------------------ events

    def _add(self, ev: Event) -> None:
        with self._cond:
            self.events.append(ev)
            self.cycle = max(self.cycle, ev.cycle)
            self._cond.notify_all()

    def _read(self) -> None:
        for line in self._proc.stdout:
            kind, _, rest = line.rstrip("\n").partition(" ")
            cycle, _, text = rest.partition(" ")
            try:
                ev = Event(kind, int(cycle), text)
            except ValueError:
                continue
            self._add(ev)
            if self.on_event is not None:
                self.on_event(ev)
        with self._cond:
            self.events.append(Event("END", self.cycle, "harness exited"))
            self._cond.notify_all()

    def seconds(self, cycles: int) -> float:
        """Simulated seconds of a cycle count."""
        return cycles / self.f_cpu

    def wait_for(self, match, *, after: int = 0, timeout_s: float = 30.0, what: str = "an event") -> Event:
        """The first event with index >= ``after`` for which ``match(event)`` is true.

        ``timeout_s`` is wall time and only bounds a hang (the harness may run slower
        than real time on a loaded machine): a miss raises AssertionError naming
        ``what`` and the last events seen.
        """
        with self._cond:
            i = after
            ok = self._cond.wait_for(lambda: any(match(e) for e in self.events[i:]) or self._ended(), timeout_s)
            for e in self.events[i:]:
                if match(e):
                    return e
            tail = "\n  ".join(f"{e.kind} {e.cycle} {e.text}" for e in self.events[-8:])
            why = "the harness ended" if ok else f"not within {timeout_s:g} s of wall time"
            raise AssertionError(f"no {what}: {why}; last events:\n  {tail}")

    def _ended(self) -> bool:
        return bool(self.events) and self.events[-1].kind == "END"

    def wait_cycles(self, cycles: int, timeout_s: float = 60.0) -> None:
        """Wait until the simulated clock has advanced ``cycles`` past its latest event."""
        target = self.cycle + cycles
        self.wait_for(lambda e: e.cycle >= target, after=len(self.events), timeout_s=timeout_s,
                      what=f"simulated time {self.seconds(target):.3f} s")

    def wait_boot(self, timeout_s: float = 30.0) -> Event:
        """The board's first line: from here on its UART receives (bytes written to the
        terminal before the firmware enabled the receiver are lost, as on hardware)."""
        return self.wait_for(lambda e: e.kind == "TX", timeout_s=timeout_s, what="first line of the board")

    def mark(self) -> int:
        """Index of the next event (for ``wait_for(after=...)``)."""
        with self._cond:
            return len(self.events)

    def since(self, index: int, kind: str | None = None) -> list[Event]:
        with self._cond:
            return [e for e in self.events[index:] if kind is None or e.kind == kind]

    def outputs_mV(self) -> tuple[float, ...]:
        """The latest regulator commands (mV)."""
        with self._cond:
            return next(e.values for e in reversed(self.events) if e.kind == "OUT")

    # ------------------------------------------------------------------ inputs

    def set_input_mV(self, channel: int, mV: float) -> None:
        """The voltage at ADC channel ``channel`` (0..7) from now on (mV at the pin)."""
        self._proc.stdin.write(f"IN {channel} {mV:.3f}\n")
        self._proc.stdin.flush()

    def set_inputs_V(self, hall_V, monitor_V) -> None:
        """Hall and monitor voltages (V) on the sketch's ADC pins."""
        lines = [f"IN {ch} {1e3 * v:.3f}\n" for ch, v in zip(HALL_ADC, hall_V)]
        lines += [f"IN {ch} {1e3 * v:.3f}\n" for ch, v in zip(MONITOR_ADC, monitor_V)]
        self._proc.stdin.write("".join(lines))
        self._proc.stdin.flush()

    # ------------------------------------------------------------------ lockstep

    def run_to(self, cycle: int, host_bytes: int, timeout_s: float = 60.0) -> int:
        """Let the AVR run to ``cycle`` once the harness has read ``host_bytes`` bytes from the
        terminal in all (so every byte the host wrote before this call enters the AVR's
        UART from the cycle it holds at), and wait until it holds there; returns the cycle
        it holds at (>= ``cycle``: an instruction or a sleep may end past it). The first
        call ends the harness's free run: from then on the AVR only runs when told.
        ``timeout_s`` (wall) bounds a hang."""
        at = self.mark()
        self._proc.stdin.write(f"RUN {int(cycle)} {int(host_bytes)}\n")
        self._proc.stdin.flush()
        return self.wait_for(lambda e: e.kind == "AT" and e.cycle >= cycle, after=at, timeout_s=timeout_s,
                             what=f"the AVR holding at cycle {cycle}").cycle

    # ------------------------------------------------------------------ life cycle

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self._proc.stdin.write("QUIT\n")
                self._proc.stdin.flush()
                self._proc.wait(5)
            except (OSError, subprocess.TimeoutExpired, ValueError):
                self._proc.kill()
                self._proc.wait()
        for f in (self._proc.stdin, self._proc.stdout, self._stderr):
            try:
                f.close()
            except (OSError, ValueError):
                pass

    def __enter__(self) -> FirmwareSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
