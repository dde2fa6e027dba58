"""Experiments on a serial rig: the :class:`~ocm.experiments.common.Setup` of a real (or
emulated) rig, and the control loop's safety limits on an emulated one.

This wiring of the hardware backend (:mod:`ocm.hardware.rig`) to the controllers and the
experiments lives here, above both, so that the hardware package uses no controller code.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from ocm.control.loop import SafetyParams
from ocm.errors import DesignError, SafetyError
from ocm.experiments.common import Setup
from ocm.hardware.rig import RigConfig, SerialRig
from ocm.hardware.testrig import EMULATED_PAUSE_S
from ocm.robot.segment import RobotModel

__all__ = ["rig_setup", "emulated_loop_safety"]


def rig_setup(
    config: RigConfig,
    robot="paper_fit",
    *,
    log_dir: str | Path | None = None,
    on_load: Callable[[object], None] | None = None,
    on_fault: Callable[[str], None] | None = None,
    **settings,
):
    """An experiment :class:`~ocm.experiments.common.Setup` on the rig ``config``.

    Every run gets a freshly opened :class:`SerialRig` (a new handshake), logging to
    ``log_dir/rig_log_<n>.csv``. The controller's model is ``robot``; the Hall
    calibrations are the rig config's ``[[hall]]`` tables (required). A rig cannot apply
    an experiment's tool load: ``on_load(load)`` is told each run's
    :class:`~ocm.twin.mechanics.LoadSchedule` (the operator applies it). Once a run ended
    in a fault, no further run is started: the next ``make_plant`` raises that fault.
    ``on_fault``: passed to every :class:`SerialRig`. ``settings``: further Setup fields
    (gains, lead_s, ...).
    """
    calibrations = config.hall_calibrations()
    if calibrations is None or len(calibrations) != 3 or config.n_channels != 3:
        raise DesignError(
            f"rig config {config.name!r}: the experiments need 3 pressure channels and one [[hall]] "
            f"calibration per column (ocm fit hall), got {config.n_channels} channels and "
            f"{0 if calibrations is None else len(calibrations)} calibrations"
        )
    folder = Path(log_dir) if log_dir is not None else None
    rigs: list[SerialRig] = []

    def make_plant(load):
        for previous in rigs:
            if previous.fault is not None:
                raise SafetyError(f"not starting another run: the previous one faulted ({previous.fault})")
        if on_load is not None:
            on_load(load)
        log = folder / f"rig_log_{len(rigs) + 1}.csv" if folder is not None else None
        rig = SerialRig(config, log=log, on_fault=on_fault)
        rigs.append(rig)
        return rig

    setup = Setup(
        model=RobotModel(robot),
        make_plant=make_plant,
        calibrations=list(calibrations),
        limits=config.pressure_limits(),
        source=f"rig {config.name}",
        **settings,
    )
    setup.rigs = rigs  # the runs' rigs, for their stats and faults
    return setup


def emulated_loop_safety(sample_rate_Hz: float, control_rate_Hz: float, **params):
    """:class:`ocm.control.loop.SafetyParams` of a control loop on an emulated rig.

    The stale limit is the rig's sensor timeout (:func:`ocm.hardware.testrig.emulated_safety`).
    After a pause of :data:`~ocm.hardware.testrig.EMULATED_PAUSE_S` the loop skips the ticks
    it owes, each counted as a deadline miss (:mod:`ocm.control.loop`, catch-up policy): the
    deadline allows that many consecutive misses (pause x control rate) plus two.
    ``params``: further SafetyParams fields.
    """
    return SafetyParams(stale_s=EMULATED_PAUSE_S + 2.0 / sample_rate_Hz,
                        max_deadline_misses=math.ceil(EMULATED_PAUSE_S * control_rate_Hz) + 2, **params)
