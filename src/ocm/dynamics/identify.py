"""Identification of the dynamic model's damping and tube from a logged step response.

Log format (CSV, the header names the columns; ``ocm simulate`` writes it as ``trajectory.csv``,
docs/model.md section 11): ``t_s`` (uniform sample times, s), ``x_world_m, y_world_m, z_world_m``
(the tool point in the world), ``p1_regulator_Pa .. p3_regulator_Pa`` (the regulators' output
pressures, gauge: the input), optionally ``p1_chamber_Pa .. p3_chamber_Pa`` (measured chamber
pressures; empty cells or absent columns: not used) and ``tool_load_N`` (a load at the tool point
along gravity, N, e.g. a payload's weight: an input too; absent: none). Other columns are ignored.

The model (:class:`ocm.dynamics.DynamicModel` of the robot) is driven by the logged regulator
pressures (linear between samples) and tool load (each interval at its end value), from rest at
the static pose of the first sample's, and the column damping ``D`` and the tube's inner diameter
(its conductance, hence the chamber filling time constant) are fitted by least squares
(``scipy.optimize.least_squares`` on their logarithms) to the logged tool positions (residual scale
0.1 mm) and chamber pressures (100 Pa).
SI units.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ocm.dynamics.pneumatics import PneumaticParams
from ocm.errors import DataError

_POS = ("x_world_m", "y_world_m", "z_world_m")
_REG = ("p1_regulator_Pa", "p2_regulator_Pa", "p3_regulator_Pa")
_CH = ("p1_chamber_Pa", "p2_chamber_Pa", "p3_chamber_Pa")


@dataclass(frozen=True)
class StepLog:
    """A logged response: ``t`` (N,) s, ``position`` (N, 3) m world, ``regulator`` (N, 3) Pa,
    ``chamber`` (N, 3) Pa or None, ``tool_load`` (N,) N along gravity."""

    t: np.ndarray
    position: np.ndarray
    regulator: np.ndarray
    chamber: np.ndarray | None
    tool_load: np.ndarray


def read_log(path) -> StepLog:
    """Read a step-response CSV (module docstring); DataError naming the file, row or column."""
    path = Path(path)
    try:
        with path.open(encoding="ascii", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot be read as an ASCII CSV file ({exc})") from None
    if len(rows) < 3:
        raise DataError(f"{path}: needs a header and at least two rows")
    head = [h.strip() for h in rows[0]]
    missing = [c for c in ("t_s", *_POS, *_REG) if c not in head]
    if missing:
        raise DataError(f"{path}: missing column(s) {', '.join(missing)} (have {', '.join(head)})")

    def column(name, allow_empty=False):
        j = head.index(name)
        out = np.empty(len(rows) - 1)
        for i, r in enumerate(rows[1:], start=2):
            cell = r[j].strip() if j < len(r) else ""
            if cell == "" and allow_empty:
                out[i - 2] = np.nan
                continue
            try:
                out[i - 2] = float(cell)
            except ValueError:
                raise DataError(f"{path}: row {i}, column {name}: {cell!r} is not a number") from None
        return out

    t = column("t_s")
    dt = np.diff(t)
    if not (np.all(np.isfinite(t)) and dt.min() > 0 and np.ptp(dt) <= 1e-6 * dt.mean()):
        raise DataError(f"{path}: t_s must be finite, increasing and uniformly spaced")
    pos = np.stack([column(c) for c in _POS], 1)
    reg = np.stack([column(c) for c in _REG], 1)
    ch = None
    if all(c in head for c in _CH):
        ch = np.stack([column(c, allow_empty=True) for c in _CH], 1)
        if not np.isfinite(ch[1:]).all():
            ch = None
    load = column("tool_load_N") if "tool_load_N" in head else np.zeros(len(t))
    return StepLog(t=t, position=pos, regulator=reg, chamber=ch, tool_load=load)


def respond(model, log: StepLog, pneumatics: PneumaticParams):
    """(positions (N, 3), chamber pressures (N, 3)) of ``model`` driven by the log's regulators and
    tool load (each interval's load held at its end value, as the twin applies a schedule's)."""
    dt = model.params.dt_s
    p0 = log.regulator[0]
    down = model.tool_force(model.model.down)  # a unit load along gravity, base frame
    l, v = model.static(p0, f_base=down * log.tool_load[0]), np.zeros(3)
    c = model.content(l, p0)
    pos, ch = [model.pose(l)[1]], [p0.copy()]
    for k in range(len(log.t) - 1):
        n = max(1, int(round((log.t[k + 1] - log.t[k]) / dt)))
        ch.append(model.advance(l, v, c, log.regulator[k], log.regulator[k + 1], n,
                                f_base=down * log.tool_load[k + 1], pneumatics=pneumatics))
        pos.append(model.pose(l)[1])
    return np.array(pos), np.array(ch)


@dataclass(frozen=True)
class DynamicsFit:
    """Fitted ``column_damping_Ns_per_m`` and ``tube_inner_diameter_m``, the tube's time constant
    at rest (s), the residual RMS of positions (m) and chambers (Pa, NaN without chamber data)."""

    column_damping_Ns_per_m: float
    tube_inner_diameter_m: float
    tube_time_constant_s: float
    rmse_position_m: float
    rmse_chamber_Pa: float
    n_samples: int

    def to_toml(self) -> str:
        import tomli_w

        return tomli_w.dumps({"dynamics": {k: getattr(self, k) for k in self.__dataclass_fields__}})


def fit_dynamics(model, log: StepLog, pneumatics: PneumaticParams | None = None,
                 start=(3.0, 2.5e-3)) -> DynamicsFit:
    """Least-squares damping and tube diameter of ``model`` (a :class:`DynamicModel`, changed in
    place to the fit) for ``log``, from ``start`` = (N s/m, m)."""
    from scipy.optimize import least_squares

    base = pneumatics or PneumaticParams()

    def run(x):
        model.D = math.exp(x[0]) * np.eye(3)
        return respond(model, log, replace(base, tube_inner_diameter_m=math.exp(x[1])))

    def residual(x):
        pos, ch = run(x)
        r = [((pos - log.position) / 1e-4).ravel()]
        if log.chamber is not None:
            r.append(((ch - log.chamber) / 100.0)[1:].ravel())
        return np.concatenate(r)

    sol = least_squares(residual, np.log(np.asarray(start, dtype=float)), x_scale=1.0, diff_step=1e-4,
                        bounds=(np.log([1e-3, 1e-4]), np.log([1e3, 2e-2])))
    pos, ch = run(sol.x)
    pn = replace(base, tube_inner_diameter_m=float(math.exp(sol.x[1])))
    V = float(model.chamber_volume(model.rest_lengths)[0])
    tau = V / (pn.conductance * 101_325.0)
    rms_ch = float(np.sqrt(np.mean((ch - log.chamber)[1:] ** 2))) if log.chamber is not None else math.nan
    rms_pos = float(np.sqrt(np.mean((pos - log.position) ** 2)))
    return DynamicsFit(column_damping_Ns_per_m=float(math.exp(sol.x[0])),
                       tube_inner_diameter_m=pn.tube_inner_diameter_m, tube_time_constant_s=tau,
                       rmse_position_m=rms_pos, rmse_chamber_Pa=rms_ch, n_samples=len(log.t))
