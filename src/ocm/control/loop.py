"""The fixed-rate control loop on any :class:`ocm.plant.Plant`, with its safe-state logic.

Each tick ``k`` of the reference (period ``ref.dt``): wait for plant time ``t0 + t_k``, read
the measurement, run the controller, send the pressures, log. Whatever goes wrong ends in a
safe state with a message, never in an exception:

* NaN / non-finite measurement, a measurement stamped after the plant's present, or a
  sensor reading the estimator rejects (out of its calibrated range) -> sensor fault;
* stale sensor: no new ``seq`` (or a measurement older than ``stale_s``) for ``stale_s``;
* instability: the configuration error beyond ``error_bound`` for longer than
  ``bound_grace_s``; the error's RMS growing by ``growth_factor`` in each of three
  consecutive windows; or the pressure commands oscillating (``oscillation_reversals``
  reversals of at least ``oscillation_swing`` of the pressure range within a window);
* deadline: ``max_deadline_misses`` consecutive ticks whose computation overran the period,
  that started more than a period late, or that were skipped (below);
* any error raised by the plant or the controller.

Catch-up policy: a tick whose successor is already due when it starts (the loop, or the
plant's reads, paused for more than a period) is skipped -- no read, no controller step,
no command: the plant keeps the last command -- and counted as a deadline miss; the loop
resumes at the latest due tick on a fresh reading. Running owed ticks back to back would act
several times on one delayed sample (a derivative of zero, an integral wound up by the
ticks' count instead of the time) and on a real rig made the closed loop oscillate after a
pause. A skipped tick still has its log row (``skipped`` = 1: the last command, measurement
and estimate held, ``compute_s`` 0), so the log stays one row per reference tick.

The safe state is latched: the loop vents the plant (or, for sensor faults with
``sensor_fault_action="hold"``, holds the last good command), stops and returns a
:class:`RunResult` with ``status = "tripped"`` and the reason.
"""

from __future__ import annotations

import gc
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ocm.errors import DataError, DesignError
from ocm.records import Records

#: Log columns and their widths (0: one value per tick).
LOG_FIELDS = {"t": 0, "seq": 0, "p_cmd": 3, "p_applied": 3, "p_meas": 3, "lengths_est": 3, "su_est": 3,
              "position_est": 3, "quat_est": 4, "saturated": 0, "compute_s": 0, "skipped": 0}
_NAN3, _NAN13 = (math.nan,) * 3, (math.nan,) * 13  # p_meas; lengths, su, position, quat estimates


@dataclass(frozen=True)
class SafetyParams:
    """Thresholds of the safe-state logic (SI; error bounds per axis S m, ux rad, uy rad)."""

    stale_s: float = 0.1
    error_bound: tuple = (0.05, 0.8, 0.8)
    bound_grace_s: float = 2.0
    growth_window_s: float = 1.0
    growth_factor: float = 2.0
    growth_floor: float = 0.2
    oscillation_window_s: float = 1.0
    oscillation_reversals: int = 6
    oscillation_swing: float = 0.1
    max_deadline_misses: int = 20
    sensor_fault_action: str = "vent"

    def __post_init__(self):
        if self.sensor_fault_action not in ("vent", "hold"):
            raise DesignError(f"safety: sensor_fault_action = {self.sensor_fault_action!r} must be 'vent' or 'hold'")
        if len(self.error_bound) != 3 or not all(b > 0 for b in self.error_bound):
            raise DesignError(f"safety: error_bound = {self.error_bound!r} needs 3 positive values")
        for name in ("stale_s", "bound_grace_s", "growth_window_s", "growth_factor", "oscillation_window_s",
                     "oscillation_swing"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise DesignError(f"safety: {name} = {getattr(self, name)!r} must be a finite number > 0")


@dataclass
class RunResult:
    """Outcome of :func:`run`: ``status`` "completed" or "tripped", the safe-state ``kind``
    ("sensor", "stale", "instability", "deadline", "error") and ``message``, the trip time, the
    log (arrays over the ticks run, SI; with ``log_window`` only the latest that many), the
    count of deadline misses, the ticks run, and the longest controller step (s)."""

    controller: str
    status: str
    message: str
    kind: str | None
    t_trip: float | None
    log: dict = field(repr=False)
    deadline_misses: int = 0
    ticks: int = 0
    compute_max_s: float = 0.0

    @property
    def completed(self) -> bool:
        return self.status == "completed"


class _Oscillation:
    """Counts reversals of one command channel with swings of at least ``swing`` (Pa)."""

    def __init__(self, swing: float, window: float):
        self.swing, self.window = swing, window
        self.extreme, self.direction = None, 0
        self.times: deque = deque()

    def update(self, t: float, p: float) -> int:
        if self.extreme is None:
            self.extreme = p
            return 0
        d = p - self.extreme
        if self.direction >= 0 and d > 0 or self.direction <= 0 and d < 0:
            if self.direction == 0 and abs(d) >= self.swing:
                self.direction = 1 if d > 0 else -1
            if self.direction != 0:
                self.extreme = p
        elif abs(d) >= self.swing:  # moved back by a full swing: a reversal
            self.times.append(t)
            self.direction, self.extreme = -self.direction, p
        while self.times and self.times[0] < t - self.window:
            self.times.popleft()
        return len(self.times)


class _Watch:
    """Instability monitors over the normalised configuration error and the commands."""

    def __init__(self, safety: SafetyParams, limits, dt: float):
        self.s, self.dt = safety, dt
        swing = safety.oscillation_swing * (limits.max_Pa - limits.min_Pa)
        self.osc = [_Oscillation(swing, safety.oscillation_window_s) for _ in range(3)]
        self.outside_since = None
        self.n_window = max(1, int(round(safety.growth_window_s / dt)))
        self.acc, self.count, self.rms = 0.0, 0, deque(maxlen=4)

    def check(self, t: float, err, p) -> str | None:
        s = self.s
        e = max(abs(x) / b for x, b in zip(err, s.error_bound))
        if e > 1.0:
            self.outside_since = t if self.outside_since is None else self.outside_since
            if t - self.outside_since > s.bound_grace_s:
                return (f"configuration error beyond its bound for {t - self.outside_since:.2f} s "
                        f"(error {[round(x, 4) for x in err]} vs bound {list(s.error_bound)} in m, rad, rad)")
        else:
            self.outside_since = None
        self.acc += e * e
        self.count += 1
        if self.count == self.n_window:
            self.rms.append(math.sqrt(self.acc / self.count))
            self.acc, self.count = 0.0, 0
            r = list(self.rms)
            if len(r) == 4 and r[-1] > s.growth_floor and all(b > s.growth_factor * a for a, b in zip(r, r[1:])):
                return (f"configuration error growing: window RMS {[round(x, 3) for x in r]} (fraction of the "
                        f"bound) rose by more than {s.growth_factor}x in each of three windows")
        for i, (o, x) in enumerate(zip(self.osc, p)):
            n = o.update(t, x)
            if n >= s.oscillation_reversals:
                return (f"pressure command {i + 1} oscillating: {n} reversals of at least {o.swing:.0f} Pa "
                        f"within {s.oscillation_window_s:g} s")
        return None


def log_row(t: float, m, cmd, applied, compute_s: float) -> list:
    """The log row (:data:`LOG_FIELDS`) of a tick at ``t`` s since the start: measurement ``m``, the
    controller's command ``cmd``, the pressures the plant applied (Pa) and the step's compute time (s);
    not skipped (a skipped tick repeats the last row with ``t`` and the last two fields changed)."""
    pm = _NAN3 if m.pressure_Pa is None else m.pressure_Pa
    est = cmd.estimate
    return [t, m.seq, *cmd.pressures, *applied, *pm,
            *(_NAN13 if est is None else (*est.lengths, *est.su, *est.position, *est.quat_base)),
            cmd.saturated, compute_s, 0.0]


def _finite(a) -> bool:
    return a is None or bool(np.all(np.isfinite(np.asarray(a, dtype=float))))


def run(plant, controller, ref, safety: SafetyParams | None = None, *, clock=time.perf_counter,
        log_window: int | None = None, log_path=None) -> RunResult:
    """Run ``controller`` along reference ``ref`` on ``plant`` at the reference's rate.

    Ticks at plant time ``t0 + ref.t[k]`` with ``t0`` the plant time at the call. Returns a
    :class:`RunResult`; on a trip the plant has been vented (or holds, see SafetyParams).
    ``clock`` (s) times each controller step for the deadline check (tests inject one).
    ``log_window``: keep only the latest that many ticks in memory (None: all; a run of any
    length then needs fixed memory); ``log_path``: also stream every tick's log row to this
    CSV file, in batches of at most 0.1 s, with a ``# fault: ...`` line written at once on a
    trip (:class:`ocm.records.Records`).

    The objects that exist when the loop starts are frozen out of the cyclic garbage
    collector for the loop's duration (``gc.freeze``, undone at the end): a full collection
    then walks only what the loop itself created, so its pause does not grow with the
    models, tables and modules loaded before (docs/hardware.md section 8, "Long runs").
    """
    records = Records(LOG_FIELDS, log_window, log_path)
    gc.freeze()
    try:
        return _loop(plant, controller, ref, safety or SafetyParams(), clock, records)
    finally:
        gc.unfreeze()
        records.close()


def _loop(plant, controller, ref, s: SafetyParams, clock, records: Records) -> RunResult:
    dt = ref.dt
    watch = _Watch(s, plant.limits, dt)
    compute_max = 0.0
    t0 = plant.time()
    last_seq, last_new_t, last_good = None, t0, None
    misses, total_misses = 0, 0
    controller.reset()

    def trip(kind: str, message: str, t: float) -> RunResult:
        hold = kind in ("sensor", "stale") and s.sensor_fault_action == "hold" and last_good is not None
        action = "holding the last good command" if hold else "vented"
        try:
            plant.send_pressures(np.asarray(last_good)) if hold else plant.vent()
        except Exception as exc:  # the plant is gone too: nothing more we can do here
            action = f"venting failed too ({type(exc).__name__}: {exc})"
        text = f"safe state ({action}) at t = {t - t0:.3f} s: {message}"
        records.comment(f"fault: {text}")
        return RunResult(controller.name, "tripped", text, kind, t - t0, records.arrays(), total_misses,
                         records.total, compute_max)

    n, last_row = len(ref), None
    for k in range(n):
        t_tick = t0 + float(ref.t[k] - ref.t[0])
        try:
            plant.wait_until(t_tick)
            if k + 1 < n and last_row is not None and plant.time() >= t0 + float(ref.t[k + 1] - ref.t[0]):
                misses, total_misses = misses + 1, total_misses + 1  # behind: skip (module doc)
                last_row[0], last_row[-2], last_row[-1] = t_tick - t0, 0.0, 1.0
                records.append(last_row)
                if misses >= s.max_deadline_misses:
                    return trip("deadline", f"{misses} consecutive ticks missed the {dt * 1e3:.1f} ms deadline "
                                            f"(last: skipped, {(plant.time() - t_tick) * 1e3:.2f} ms behind)", t_tick)
                continue
            m = plant.read()
        except Exception as exc:
            return trip("error", f"plant failed: {type(exc).__name__}: {exc}", t_tick)
        if not (_finite(m.hall_V) and _finite(m.quat_wxyz) and _finite(m.pressure_Pa) and math.isfinite(m.t)):
            return trip("sensor", f"non-finite measurement (seq {m.seq}): hall_V = {m.hall_V}, "
                                  f"quat_wxyz = {m.quat_wxyz}", t_tick)
        now = plant.time()
        if m.t > now + 1e-9:
            return trip("sensor", f"measurement stamped in the future (seq {m.seq}: t = {m.t - t0:.6f} s, "
                                  f"plant time {now - t0:.6f} s)", t_tick)
        if m.seq != last_seq:
            last_seq, last_new_t = m.seq, t_tick
        age = max(t_tick - last_new_t, t_tick - m.t)
        if age > s.stale_s + 1e-9:  # 1 ns absorbs the rounding of tick times (sums of float periods)
            return trip("stale", f"sensor stale: no new sample for {age:.3f} s (seq stuck at {m.seq}, "
                                 f"limit {s.stale_s:g} s)", t_tick)
        w0 = clock()
        try:
            cmd = controller.step(k, m, ref)
        except Exception as exc:
            kind = "sensor" if isinstance(exc, DataError) else "error"
            return trip(kind, f"controller {controller.name}: {type(exc).__name__}: {exc}", t_tick)
        compute = clock() - w0
        compute_max = max(compute_max, compute)
        late = plant.time() - t_tick
        if compute > dt or late > dt:
            misses, total_misses = misses + 1, total_misses + 1
            if misses >= s.max_deadline_misses:
                return trip("deadline", f"{misses} consecutive ticks missed the {dt * 1e3:.1f} ms deadline "
                                        f"(last: compute {compute * 1e3:.2f} ms, late {late * 1e3:.2f} ms)", t_tick)
        else:
            misses = 0
        est = cmd.estimate
        if est is not None and controller.closed_loop:
            reason = watch.check(t_tick - t0, [a - b for a, b in zip(ref.rows["su"][k], est.su)], cmd.pressures)
            if reason is not None:
                return trip("instability", reason, t_tick)
        try:
            applied = plant.send_pressures(np.asarray(cmd.pressures))
        except Exception as exc:
            return trip("error", f"plant rejected the command: {type(exc).__name__}: {exc}", t_tick)
        last_good = cmd.pressures
        last_row = log_row(t_tick - t0, m, cmd, applied, compute)
        records.append(last_row)
    return RunResult(controller.name, "completed", "completed", None, None, records.arrays(), total_misses,
                     records.total, compute_max)
