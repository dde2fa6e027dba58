"""`ocm emulate` and `ocm run`: an emulated rig behind pseudo-terminals, and any
experiment on a rig described by a rig config file (docs/hardware.md)."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
from pathlib import Path

import click
import numpy as np

from ocm.cli.experiment import PLANT
from ocm.cli.out import out_dir
from ocm.cli.values import SEED
from ocm.errors import DesignError, SafetyError, retold

#: Hardware bring-up experiments built into `ocm run` (open loop, pressure only).
BUILTIN_EXPERIMENTS = ("hold", "sine")
#: After a fault `ocm run --on-fault exit` vents, writes the fault to the log, prints the
#: message and leaves with ``os._exit(2)`` from the thread that found the fault: the
#: interpreter's normal teardown with numpy/scipy/matplotlib loaded takes ~0.2 s, too long
#: for a host that must be out within 200 ms of a fault. In-process callers (tests) set
#: this to False and get a SafetyError instead.
FAST_EXIT_ON_FAULT = True


# --------------------------------------------------------------------------- ocm emulate


def _make_model(kind: str, seed: int, n: int, robot: str, plant: str = "quasi-static"):
    """(device model, hall calibration dicts or []) for `ocm emulate --model`, the twin's truth `--plant`."""
    from ocm.hardware import devices
    from ocm.twin.plant import TwinConfig

    if kind == "first-order" and plant != "quasi-static":
        raise DesignError(f"--plant {plant}: a truth model of the twin; --model first-order has none "
                          "(use --model twin)")
    if kind in ("twin", "auto"):
        try:
            twin_model = devices.twin_device_model(seed=seed, robot=robot, config=TwinConfig(plant=plant))
        except ImportError as exc:
            if kind == "twin":
                raise DesignError(f"--model twin: the digital twin is not available ({exc})") from None
        else:
            return twin_model
    return devices.FirstOrderModel(n, seed=seed), []


@click.command("emulate")
@click.option("--model", "kind", type=click.Choice(["auto", "twin", "first-order"]), default="auto",
              show_default=True, help="Device model behind the terminals (auto: the twin if available).")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of the model (twin: mismatch and noise).")
@click.option("--robot", default="paper_fit", show_default=True, metavar="NAME|FILE", help="Robot of the twin.")
@click.option("--channels", "n", type=click.IntRange(1, 9), default=3, show_default=True,
              help="Channels of the first-order model.")
@click.option("--rate-hz", "rate", type=float, default=100.0, show_default=True, help="Board SENS rate (Hz).")
@click.option("--imu-rate-hz", "imu_rate", type=float, default=100.0, show_default=True, help="IMU line rate (Hz).")
@click.option("--baud", type=int, default=115200, show_default=True,
              help="Board baud rate (a host at another rate reads garbage).")
@click.option("--imu-baud", type=int, default=115200, show_default=True, help="IMU baud rate.")
@click.option("--imu-mode", type=click.Choice(["quaternion", "euler"]), default="quaternion", show_default=True)
@click.option("--firmware-version", "version", default="OCM/1", show_default=True,
              help="Protocol version the board reports in HELLO (to test a mismatch).")
@click.option("--link-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also create stable symlinks DIR/board, DIR/imu1, ...")
@click.option("--write-rig", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write a rig config TOML for the emulated devices to this file.")
@click.option("--duration", type=float, default=None, help="Stop after this many seconds (default: until Ctrl-C).")
@PLANT
def emulate(kind, seed, robot, n, rate, imu_rate, baud, imu_baud, imu_mode, version, link_dir, write_rig, duration,
            plant):
    """Emulate a rig (OCM/1 board + EBIMU IMUs) on pseudo-terminals and print their paths.

    Example: ocm emulate --plant dynamic --write-rig /tmp/rig.toml   then, elsewhere:
    ocm run --rig /tmp/rig.toml circle --quick   (the rig's name, in every report, names the truth)
    """
    from ocm.hardware.emulator import Emulator
    from ocm.hardware.testrig import emulated_rig_config

    if duration is not None and not 0 < duration < math.inf:
        raise DesignError(f"--duration {duration:g}: must be a finite number of seconds > 0 "
                          "(or left out: until Ctrl-C)")
    model, hall = _make_model(kind, seed, n, robot, plant)
    flags = {"sample_rate_Hz": "--rate-hz", "imu_rate_Hz": "--imu-rate-hz", "board_baud": "--baud",
             "imu_baud": "--imu-baud"}
    with retold(flags, DesignError):  # the emulator's argument names, told as the flags
        em = Emulator(model, sample_rate_Hz=rate, imu_rate_Hz=imu_rate, board_baud=baud, imu_baud=imu_baud,
                      imu_mode=imu_mode, version=version, link_dir=link_dir, seed=seed)
    stop = threading.Event()

    def on_signal(signum, frame):  # noqa: ARG001
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    em.start()
    try:
        paths = em.paths()
        click.echo(f"board: {paths['board']} ({version}, {model.n_pressure} pressure + {model.n_hall} Hall, "
                   f"{rate:g} Hz, {baud} baud, model {type(model).__name__})")
        for k in range(model.n_imu):
            click.echo(f"imu{k + 1}: {paths[f'imu{k + 1}']} (EBIMU {imu_mode}, {imu_rate:g} Hz, {imu_baud} baud)")
        if write_rig is not None:
            import tomli_w

            cfg = emulated_rig_config(em, hall_calibrations=hall,
                                      **({"name": f"emulated rig ({plant} truth)"} if hasattr(model, "twin") else {}))
            write_rig.parent.mkdir(parents=True, exist_ok=True)
            write_rig.write_text(tomli_w.dumps(cfg))
            click.echo(f"rig config: {write_rig}")
        click.echo("ready (Ctrl-C to stop)")
        sys.stdout.flush()
        stop.wait(duration)
    finally:
        em.stop()
    b = em.board
    click.echo(f"stopped: board {b.state}, outputs {', '.join(f'{v:.3f}' for v in b.command_V)} V; received "
               f"{b.counts['HELLO']} HELLO, {b.counts['SET']} SET, {b.counts['VENT']} VENT, {b.counts['PING']} PING; "
               f"sent {em.samples_sent} samples, {b.counts['ERR']} ERR, {b.counts['watchdog']} watchdog trips")
    if em.error:
        raise SafetyError(f"emulator stopped: {em.error}")


# --------------------------------------------------------------------------- ocm run


def _builtin(name: str, rig, duration: float, pressure: float, rate: float):
    from ocm.hardware.rig import run_pressure_profile

    n = rig.n_channels
    if name == "hold":
        target = np.full(n, pressure)
        return run_pressure_profile(rig, lambda t: target, duration, rate)
    phases = 2 * np.pi * np.arange(n) / n
    return run_pressure_profile(
        rig, lambda t: pressure * (0.5 + 0.5 * np.sin(2 * np.pi * t / 2.0 + phases)), duration, rate
    )


@click.command("run")
@click.option("--rig", "rig_path", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Rig config TOML (see examples/rig.toml).")
@click.argument("experiment")
@out_dir("logs, metrics, plots", default=Path("out/rig"), show_default=True,
         help="Folder for the logs, metrics and plots.")
@click.option("--log", "log_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Sample log CSV of a built-in check (default OUT/rig_log.csv); experiments write "
                   "OUT/rig_log_<run>.csv. Flushed every sample.")
@click.option("--on-fault", type=click.Choice(["exit", "finish"]), default="exit", show_default=True,
              help="exit: vent and leave at once (exit code 2); finish: vent, let the experiment "
                   "write its partial results, then exit 2.")
@click.option("--duration", type=float, default=5.0, show_default=True, help="Duration of a built-in check (s).")
@click.option("--pressure", type=float, default=20e3, show_default=True, help="Pressure of hold / peak of sine (Pa).")
@click.option("--rate-hz", "rate", type=float, default=100.0, show_default=True,
              help="Control rate of a built-in check.")
@click.option("--robot", default="paper_fit", show_default=True, metavar="NAME|FILE",
              help="Robot model of the controllers.")
@click.option("--quick", is_flag=True, help="Shorter experiments (as `ocm experiment --quick`).")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of an experiment's random targets.")
@click.option("--view", is_flag=True, help="Stream an experiment's loop to a 3-D viewer on 127.0.0.1:8765.")
def run(rig_path, experiment, out, log_path, on_fault, duration, pressure, rate, robot, quick, seed, view):
    """Run EXPERIMENT on the rig RIG: a built-in bring-up check (hold, sine: open-loop
    pressures) or one of the experiments of `ocm experiment` (rom, triangle, circle,
    points, load-ramp). Vents on every exit; a fault exits with code 2.

    Example: ocm run --rig examples/rig.toml sine --duration 10
    """
    from ocm.experiments.rig import rig_setup
    from ocm.hardware.rig import SerialRig, load_rig
    from ocm.hardware.safety import sigterm_raises, vent_on_exit

    config = load_rig(rig_path)
    name = experiment.replace("-", "_")
    if name not in BUILTIN_EXPERIMENTS:
        _check_experiment(name, experiment)
    else:
        _check_builtin(config, rig_path, duration, pressure, rate)
    out.mkdir(parents=True, exist_ok=True)
    exit_now = _fast_exit if on_fault == "exit" and FAST_EXIT_ON_FAULT else None
    with sigterm_raises():
        if name in BUILTIN_EXPERIMENTS:
            log_path = log_path or out / "rig_log.csv"
            hook = (lambda message: exit_now(f"{message} [log {log_path}: {rig.board.n_samples} samples]")) \
                if exit_now else None
            rig = SerialRig(config, log=log_path, on_fault=hook)
            rigs = [rig]
            click.echo(f"rig {config.name}: board {config.board.port}, {len(config.imu)} IMU(s), "
                       f"limits {config.limits.min_Pa:g}..{config.limits.max_Pa:g} Pa; log {log_path}")
            try:
                with vent_on_exit(rig):
                    result = _builtin(name, rig, duration, pressure, rate)
            except SafetyError as exc:
                raise SafetyError(f"{exc} [log {log_path}: {rig.board.n_samples} samples]") from None
        else:
            from ocm.experiments import run_experiment

            holder: list = []
            hook = (lambda message: exit_now(f"{message} [logs in {out}: {_samples(holder)} samples]")) \
                if exit_now else None
            setup = rig_setup(config, robot, log_dir=out, on_load=_tell_load, on_fault=hook)
            holder.append(setup)
            rigs = setup.rigs
            click.echo(f"rig {config.name}: {name} on {config.board.port}; outputs in {out}")
            if view:  # the viewer runs in its own process; the loop only stores each tick for it
                from ocm.viewer import live

                viewer = live.start_viewer(robot)
                click.echo(f"live view: {viewer[2]}")
                setup.make_plant = live.viewed(setup.make_plant, viewer[1])
            try:
                result = run_experiment(name, setup, out, seed=seed, quick=quick)
            finally:
                for r in rigs:
                    r.close()
                if view:
                    live.stop_viewer(*viewer[:2])
            faults = [r.fault for r in rigs if r.fault]
            if faults:
                raise SafetyError(f"{faults[0]} [partial results in {out}]")
    summary = _json_ready({"experiment": name, "result": result, "stats": [r.stats() for r in rigs]})
    (out / "run_summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    click.echo(f"done: {json.dumps(summary['result'], allow_nan=False)}; vented; outputs in {out}")
    for r in rigs:
        clamped = r.clamped_note()
        if clamped:
            click.echo(f"note: {clamped}", err=True)


def _check_builtin(config, rig_path, duration: float, pressure: float, rate: float) -> None:
    """DesignError unless the built-in check's values fit the rig: finite, pressure within
    the rig limits, rate within what the serial link carries (checked before anything runs)."""
    from ocm.hardware.rig_config import LINK_BUDGET, command_rate_limit_Hz

    lim, board = config.limits, config.board
    if not 0 < duration < math.inf:
        raise DesignError(f"--duration {duration:g}: must be a finite number of seconds > 0")
    if not lim.min_Pa <= pressure <= lim.max_Pa:
        raise DesignError(
            f"--pressure {pressure:g}: outside the rig limits {lim.min_Pa:g}..{lim.max_Pa:g} Pa "
            f"([limits] min_Pa, max_Pa in {rig_path})"
        )
    top = command_rate_limit_Hz(board)
    if not 0 < rate <= top:
        raise DesignError(
            f"--rate-hz {rate:g}: must be > 0 and at most {math.floor(top)} Hz, the SET rate the link carries "
            f"at board.baud = {board.baud} with {board.n_pressure} + {board.n_hall} channels at "
            f"board.sample_rate_Hz = {board.sample_rate_Hz:g} (one SET and its ACK per tick, within "
            f"{LINK_BUDGET:.0%} of the link)"
        )


def _json_ready(x):
    """Results and stats as plain JSON values: numpy scalars and arrays as numbers and lists,
    NaN and infinities as null (JSON has no NaN; ``allow_nan=False`` then guards it)."""
    if isinstance(x, dict):
        return {str(k): _json_ready(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_ready(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json_ready(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return str(x)


def _samples(holder: list) -> int:
    return sum(r.board.n_samples for r in holder[0].rigs) if holder else 0


def _fast_exit(message: str) -> None:
    """Called in the thread that found the fault, after VENT and the log's fault line."""
    click.echo(f"error: {message}", err=True)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(2)  # the plant is vented and every sample is in the log: nothing to tear down


def _tell_load(load) -> None:
    """A rig cannot put loads on the tool: tell the operator what the run expects."""
    t, mass, force = load.arrays
    if np.any(mass) or np.any(force):
        click.echo(f"  this run expects a tool payload of {mass.max():.3g} kg and vertical force up to "
                   f"{np.abs(force).max():.3g} N (t = {t[0]:g}..{t[-1]:g} s): apply it on the rig", err=True)


def _check_experiment(name: str, given: str) -> None:
    """DesignError unless ``name`` is an experiment of ocm.experiments."""
    from ocm.experiments import EXPERIMENTS

    if name not in EXPERIMENTS:
        known = ", ".join([*BUILTIN_EXPERIMENTS, *(e.replace("_", "-") for e in EXPERIMENTS)])
        raise DesignError(f"experiment {given!r}: unknown; choose one of {known}")

