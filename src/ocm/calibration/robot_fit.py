"""Calibrating the OCM constants of a robot to system-level targets (paper Fig. 7A, Tables 2-3).

Targets (a ``[targets]`` TOML table, SI keys, or the built-in set ``paper``): the extents
``dx, dy, dz`` of the tool-point cloud of the pressure sweep (``levels`` per column over
``pressure_min_Pa .. pressure_max_Pa``), the largest tip tilt ``theta_max``, an upper bound on the
fraction of sweep points with an OCM at a strain limit, and optionally measured tool positions
per pressure triple (a CSV with the columns of ``workspace.csv``: ``p1_Pa, p2_Pa, p3_Pa, x_m,
y_m, z_m``). Each target has a standard uncertainty (``*_sigma``); the residuals are in units of
it.

Free parameters (any subset of :data:`PARAMETERS`), relative to the start robot's design:
``stiffness_scale`` ``s`` multiplies both k_b and k_h, ``area_scale`` ``a`` multiplies the
pressure work ``P (V - V0)`` of eq. 3 (``Design.pressure_area_scale``), ``spacer_m`` is the rigid
length of caps and plate per floor (every segment).

**No LUT is rebuilt during the fit.** The energy of the scaled design is
``s U(x) - a P dV(x) = s [U(x) - (a P / s) dV(x)]``, so the inner nodes sit where they sit for the
start design at the pressure ``a P / s`` and every elastic force and moment is ``s`` times the start
design's there (exact, for the relaxed and prescribed inner nodes alike):
``F_A(eps, P; s, a) = s F_A(eps, a P / s)``, ``F_B(phi, l, P; s, a) = s F_B(phi, l, a P / s)``.
The statics (eqs. 27-35) are linear in every force, so the robot with the scaled design under
gravity ``g`` at pressures ``P`` is in exactly the equilibrium of the start robot under gravity
``g / s`` at pressures ``(a / s) P``: same lengths, configuration and saturation, forces divided by
``s``. Each evaluation is one compiled workspace sweep on the start design's cached LUT.

Saturation enters through a smooth margin: per sweep point the least, over its OCMs, of the
force margin to the strain stops (``F - F_A(eps_max, P)`` and ``F_A(eps_min, P) - F``, N, negative
= held by a stop); ``saturated_fraction <= f`` holds when the ``f``-quantile of that margin is
>= 0, and the residual is ``max(0, -quantile) / saturation_sigma_N`` (zero when satisfied).

Fit: ``scipy.optimize.least_squares`` (trust region, bounds) in log space for the scales.
95 % intervals: ``1.96 sqrt(diag((J^T J)^-1) max(1, chi^2 / dof))`` from the forward-difference
Jacobian of the normalised residuals at the optimum; the report lists correlations above 0.9
and the singular values of ``J`` (a near-zero one: a combination the targets do not determine).
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pydantic

from ocm.config import Frozen, build, builtin_or_path, read_toml
from ocm.design import design_to_toml
from ocm.errors import DataError, DesignError
from ocm.robot import kinematics as kin
from ocm.robot.config import RobotConfig, load_robot, make_robot
from ocm.robot.workspace import Workspace, pressure_grid

__all__ = ["PARAMETERS", "RobotTargets", "RobotFit", "ScaledRobot", "load_targets", "fit_robot", "BUILTIN_TARGETS"]

#: name -> (unit, lower bound, upper bound, log-parametrised)
PARAMETERS = {
    "stiffness_scale": ("", 0.05, 500.0, True),
    "area_scale": ("", 0.01, 50.0, True),
    "spacer_m": ("m", 0.0, 0.2, False),
}
_SPACER_STEP = 0.01  # m: the spacer's unit in the optimiser's coordinates


class RobotTargets(Frozen):
    """System-level targets of a robot calibration (SI keys; ``None`` leaves a target out)."""

    name: str = "custom"
    robot: str = pydantic.Field(default="paper", description="start robot: built-in name or robot TOML")
    payload_kg: float = pydantic.Field(default=0.0, ge=0, le=100.0, description="payload during the sweep (kg)")
    levels: int = pydantic.Field(default=16, ge=2, le=64, description="pressure levels per column")
    pressure_min_Pa: float = pydantic.Field(default=0.0, ge=0.0)
    pressure_max_Pa: float = pydantic.Field(default=30e3, gt=0.0, le=1e6)
    extent_m: tuple[float, float, float] | None = pydantic.Field(default=None, description="dx, dy, dz (m)")
    extent_rel_sigma: float = pydantic.Field(default=0.10, gt=0, description="uncertainty of each extent, relative")
    theta_max_rad: float | None = pydantic.Field(default=None, gt=0, description="largest tip tilt (rad)")
    theta_rel_sigma: float = pydantic.Field(default=0.05, gt=0, description="uncertainty of theta_max, relative")
    saturated_fraction_max: float | None = pydantic.Field(default=0.05, ge=0, lt=1)
    saturation_sigma_N: float = pydantic.Field(default=0.01, gt=0, description="scale of the stop-force margin (N)")
    positions_csv: str | None = pydantic.Field(default=None, description="measured tool positions per pressure triple")
    position_sigma_m: float = pydantic.Field(default=0.002, gt=0, description="uncertainty of a measured position (m)")
    free: tuple[str, ...] = pydantic.Field(default=("stiffness_scale", "area_scale", "spacer_m"), min_length=1)
    start: dict[str, float] = pydantic.Field(default_factory=dict, description="initial values of free parameters")
    fitted_name: str = pydantic.Field(default="fitted", description="name of the fitted design and robot")

    @pydantic.model_validator(mode="after")
    def _check(self) -> "RobotTargets":
        bad = [p for p in self.free if p not in PARAMETERS]
        if bad:
            raise ValueError(f"free = {bad}: allowed parameters are {', '.join(PARAMETERS)}")
        bad = [p for p in self.start if p not in PARAMETERS]
        if bad:
            raise ValueError(f"start keys {bad}: allowed parameters are {', '.join(PARAMETERS)}")
        if self.pressure_max_Pa <= self.pressure_min_Pa:
            raise ValueError("pressure_max_Pa must exceed pressure_min_Pa")
        if self.extent_m is None and self.theta_max_rad is None and self.positions_csv is None:
            raise ValueError("no target: give extent_m, theta_max_rad or positions_csv")
        return self


#: The paper's prototype: Table 3's 160 x 160 x 80 mm workspace, Table 2's theta_max, the 238 g
#: robot hanging, 16 levels 0-30 kPa (Fig. 7A), at most 5 % of the sweep at a strain stop.
BUILTIN_TARGETS = {
    # The area scale stays 1: with it free, only area_scale / stiffness_scale is determined (docs/model.md
    # section 7, "Calibrated design").
    "paper": RobotTargets(name="paper", robot="paper", extent_m=(0.160, 0.160, 0.080), theta_max_rad=0.788,
                          free=("stiffness_scale", "spacer_m"), start={"stiffness_scale": 6.0, "spacer_m": 0.025},
                          fitted_name="paper_fit"),
}


def load_targets(source: str | Path) -> RobotTargets:
    """A built-in target set by name or a TOML file with a ``[targets]`` table (a relative
    ``positions_csv`` or ``robot`` path is relative to the file)."""
    path = builtin_or_path(source, BUILTIN_TARGETS, "targets")
    if isinstance(path, RobotTargets):
        return path
    data = read_toml(path, "targets")
    for key in ("positions_csv", "robot"):
        v = data.get(key)
        if isinstance(v, str) and (key == "positions_csv" or v.endswith(".toml")) and not Path(v).is_absolute():
            data[key] = str(path.parent / v)
    return build(RobotTargets, data, "targets")


def _read_positions(path) -> tuple[np.ndarray, np.ndarray]:
    """Pressures (M, 3) Pa and tool positions (M, 3) m from a CSV with p1_Pa..p3_Pa, x/y/z columns."""
    try:
        with open(path, newline="") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    except OSError as exc:
        raise DataError(f"positions_csv {path}: {exc}") from None
    if len(rows) < 2:
        raise DataError(f"positions_csv {path}: needs a header and at least one row")
    head = [h.strip() for h in rows[0]]

    def col(prefix, suffix):
        for i, h in enumerate(head):
            if h == f"{prefix}{suffix}" or (h.startswith(f"{prefix}_") and h.endswith(suffix)):
                return i
        raise DataError(f"positions_csv {path}: no column {prefix}{suffix} (header: {', '.join(head)})")

    idx = [col(p, "_Pa") for p in ("p1", "p2", "p3")] + [col(a, "_m") for a in ("x", "y", "z")]
    try:
        data = np.array([[float(r[i]) for i in idx] for r in rows[1:]])
    except (ValueError, IndexError) as exc:
        raise DataError(f"positions_csv {path}: unreadable row ({exc})") from None
    if not np.all(np.isfinite(data)):
        raise DataError(f"positions_csv {path}: NaN or inf values")
    return data[:, :3], data[:, 3:]


class ScaledRobot:
    """The start robot with its design scaled by ``s`` (stiffness) and ``a`` (pressure area) and a
    new spacer, evaluated exactly on the start design's LUT (module doc: gravity ``g/s``,
    pressures ``(a/s) P``)."""

    def __init__(self, start: RobotConfig, lut, s: float, a: float, spacer_m: float):
        from ocm.robot.model import Robot

        self.s, self.a, self.c = float(s), float(a), float(a) / float(s)
        segs = [dict(seg.model_dump(), spacer_m=float(spacer_m)) for seg in start.segments]
        g = tuple(v / self.s for v in start.gravity_m_per_s2)
        cfg = start.model_dump()
        cfg.update(segments=segs, gravity_m_per_s2=g, pressure_min_Pa=start.pressure_min_Pa * self.c,
                   pressure_max_Pa=start.pressure_max_Pa * self.c)
        self.robot = Robot(make_robot(cfg), lut=lut)
        self.lut = lut

    def sweep(self, pressures, payload_kg):
        """Workspace of the scaled robot at ``pressures`` (Pa), and the stop-force margin (N) per point."""
        robot = self.robot
        Pe = np.asarray(pressures, float) * self.c
        p_hi = self.lut.pressure_range[1]
        if Pe.max() > p_hi:
            raise DesignError(f"area_scale / stiffness_scale = {self.c:.4g}: the highest pressure maps to "
                              f"{Pe.max():.6g} Pa of the start design, beyond its LUT ({p_hi:.6g} Pa); "
                              f"start from a stiffer design or lower the area scale")
        fk = robot.fk(Pe, payload_kg=payload_kg, saturate=True)
        tilt = kin.quaternion_angle_error(fk.quaternion, kin.rotation_to_quaternion(robot.base[:3, :3]))
        margin = np.full(len(Pe), np.inf)
        for k, (F, des) in enumerate(zip(fk.forces, robot.config.designs)):
            for i in range(3):
                p = Pe[:, 3 * k + i]
                f_hi = np.asarray(self.lut.force(np.full_like(p, des.strain_max), p, clamp=True).value)
                f_lo = np.asarray(self.lut.force(np.full_like(p, des.strain_min), p, clamp=True).value)
                Fi = F[:, :, i]
                m = np.minimum(Fi - f_hi[:, None], f_lo[:, None] - Fi).min(axis=1)
                margin = np.minimum(margin, m)
        ws = Workspace(np.asarray(pressures, float), fk.position, fk.quaternion, tilt, fk.saturated,
                       float(payload_kg), fk.iterations)
        return ws, margin * self.s


@dataclass
class RobotFit:
    """Result of :func:`fit_robot` (SI). ``targets``: one row per target with its value, the
    model's, the residual (model - target) and the normalised residual."""

    targets_name: str
    parameters: dict[str, float]
    interval95: dict[str, tuple[float, float]]
    start: dict[str, float]
    rows: list[dict]
    rom: dict
    correlations: dict[str, float]
    singular_values: list[float]
    not_identified: list[str]
    design: object
    robot: RobotConfig
    nfev: int
    seconds: float
    cost: float

    def summary(self) -> str:
        lines = [f"robot fit to targets {self.targets_name!r}: {self.nfev} workspace sweeps, {self.seconds:.1f} s"]
        for k, v in self.parameters.items():
            lo, hi = self.interval95[k]
            unit = PARAMETERS[k][0]
            lines.append(f"  {k} = {v:.6g} {unit} (95 %: {lo:.4g} .. {hi:.4g}; start {self.start[k]:.4g})")
        d = self.design
        lines.append(f"  -> k_b = {d.k_b_N_per_m:.6g} N/m, k_h = {d.k_h_N:.6g} N, pressure_area_scale = "
                     f"{d.pressure_area_scale:.6g}, spacer = {self.robot.segments[0].spacer_m * 1e3:.3f} mm")
        lines.append("  target                 wanted       model        residual   /sigma")
        for r in self.rows:
            lines.append(f"  {r['name']:<22} {r['target']:<12.6g} {r['model']:<12.6g} {r['residual']:<+10.4g} "
                         f"{r['normalised']:+.3f}")
        lines.append(f"  sweep: l_max = {self.rom['l_max_m'] * 1e3:.2f} mm, saturated fraction "
                     f"{self.rom['saturated_fraction']:.4f}")
        values = ", ".join(f"{v:.3g}" for v in self.singular_values)
        lines.append(f"  singular values of the normalised Jacobian: {values}")
        for k, v in self.correlations.items():
            lines.append(f"  correlation {k}: {v:+.3f}")
        for note in self.not_identified:
            lines.append(f"  not identified: {note}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "targets": self.targets_name,
            "parameters": dict(self.parameters),
            "interval95_low": {k: v[0] for k, v in self.interval95.items()},
            "interval95_high": {k: v[1] for k, v in self.interval95.items()},
            "start": dict(self.start),
            "residuals": [dict(r) for r in self.rows],
            "rom": {k: v for k, v in self.rom.items()},
            "correlations": dict(self.correlations),
            "singular_values": list(self.singular_values),
            "not_identified": list(self.not_identified),
            "workspace_sweeps": self.nfev,
            "seconds": round(self.seconds, 3),
            "identity": "s U - a P dV = s (U - (a/s) P dV): scaled robot = start robot under g/s at (a/s) P",
        }

    def to_toml(self, design_ref: str) -> str:
        """``[design]``, ``[robot]`` (its segments' design = ``design_ref``) and ``[fit]`` tables."""
        import tomli_w

        robot = self.robot.model_dump()
        for seg in robot["segments"]:
            seg["design"] = design_ref
        return (design_to_toml(self.design) + "\n" + tomli_w.dumps({"robot": robot}) + "\n"
                + tomli_w.dumps({"fit": self.to_dict()}))


def _encode(name, value):
    return math.log(value) if PARAMETERS[name][3] else value / _SPACER_STEP


def _decode(name, x):
    return math.exp(x) if PARAMETERS[name][3] else x * _SPACER_STEP


def fit_robot(targets: RobotTargets | str | Path, max_nfev: int = 60) -> RobotFit:
    """Fit the free parameters of ``targets`` (module doc); the fitted design and robot carry
    ``targets.fitted_name``."""
    from scipy.optimize import least_squares

    from ocm.lut import default_lut

    t0 = time.perf_counter()
    tg = targets if isinstance(targets, RobotTargets) else load_targets(targets)
    start = load_robot(tg.robot)
    designs = {d.digest: d for d in start.designs}
    if len(designs) != 1:
        raise DesignError(f"fit robot: robot {start.name!r} uses {len(designs)} designs; the fit scales one design")
    base = next(iter(designs.values()))
    lut = default_lut(base, progress=False)
    values0 = {"stiffness_scale": 1.0, "area_scale": 1.0, "spacer_m": start.segments[0].spacer_m}
    values0.update({k: float(v) for k, v in tg.start.items()})
    for k in tg.free:
        lo, hi = PARAMETERS[k][1:3]
        if not lo <= values0[k] <= hi:
            raise DesignError(f"targets: start {k} = {values0[k]} outside [{lo}, {hi}]")
    levels = np.linspace(tg.pressure_min_Pa, tg.pressure_max_Pa, tg.levels)
    step = levels[1] - levels[0]
    grid = pressure_grid(start.n_segments, tg.pressure_min_Pa, tg.pressure_max_Pa, step)
    measured = _read_positions(tg.positions_csv) if tg.positions_csv else None
    if measured is not None and start.n_segments * 3 != 3:
        raise DesignError("targets: positions_csv needs a one-segment robot (three pressures per row)")
    nfev = [0]

    def values(x):
        v = dict(values0)
        v.update({k: _decode(k, xi) for k, xi in zip(tg.free, x)})
        return v

    def evaluate(x):
        v = values(x)
        sr = ScaledRobot(start, lut, v["stiffness_scale"], v["area_scale"], v["spacer_m"])
        ws, margin = sr.sweep(grid, tg.payload_kg)
        nfev[0] += 1
        rom = ws.rom()
        rows = []
        if tg.extent_m is not None:
            for axis, want, got in zip("xyz", tg.extent_m, rom["extent_m"]):
                rows.append(dict(name=f"extent d{axis} (m)", target=want, model=got, sigma=tg.extent_rel_sigma * want))
        if tg.theta_max_rad is not None:
            rows.append(dict(name="theta_max (rad)", target=tg.theta_max_rad, model=rom["theta_max_rad"],
                             sigma=tg.theta_rel_sigma * tg.theta_max_rad))
        if tg.saturated_fraction_max is not None:
            q = float(np.quantile(margin, tg.saturated_fraction_max))
            rows.append(dict(name=f"stop margin q{tg.saturated_fraction_max:g} (N)", target=0.0, model=q,
                             sigma=tg.saturation_sigma_N, bound=True))
        if measured is not None:
            P, X = measured
            wp, _ = sr.sweep(P, tg.payload_kg)
            for j in range(len(P)):
                for a in range(3):
                    rows.append(dict(name=f"row {j + 1} {'xyz'[a]} (m)", target=float(X[j, a]),
                                     model=float(wp.position[j, a]), sigma=tg.position_sigma_m))
        for r in rows:  # a bound (margin >= 0) counts only when violated
            r["residual"] = min(r["model"], 0.0) if r.pop("bound", False) else r["model"] - r["target"]
            r["normalised"] = r["residual"] / r["sigma"]
        return rows, rom, sr

    def fun(x):
        return np.array([r["normalised"] for r in evaluate(x)[0]])

    x0 = np.array([_encode(k, values0[k]) for k in tg.free])
    lo = np.array([_encode(k, PARAMETERS[k][1]) for k in tg.free])
    hi = np.array([_encode(k, PARAMETERS[k][2]) for k in tg.free])
    res = least_squares(fun, x0, bounds=(lo, hi), method="trf", diff_step=1e-4, x_scale=1.0,
                        max_nfev=max_nfev, xtol=1e-10, ftol=1e-10)
    x = res.x
    rows, rom, sr = evaluate(x)
    J = res.jac
    r = np.array([row["normalised"] for row in rows])
    dof = max(r.size - x.size, 1)
    chi2 = max(1.0, float(r @ r) / dof)
    sv = np.linalg.svd(J, compute_uv=False) if J.size else np.zeros(0)
    notes = []
    try:
        cov = np.linalg.pinv(J.T @ J) * chi2
        se = np.sqrt(np.maximum(np.diag(cov), 0.0))
        dd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
        corr = cov / np.outer(dd, dd)
    except np.linalg.LinAlgError:
        se, corr = np.full(x.size, np.inf), np.full((x.size, x.size), np.nan)
    vals = values(x)
    interval = {}
    for i, k in enumerate(tg.free):
        lo_x, hi_x = x[i] - 1.96 * se[i], x[i] + 1.96 * se[i]
        interval[k] = (_decode(k, lo_x), _decode(k, hi_x))
        if not np.isfinite(se[i]) or (PARAMETERS[k][3] and se[i] * 1.96 > math.log(2)) or \
                (not PARAMETERS[k][3] and 1.96 * se[i] * _SPACER_STEP > max(0.5 * vals[k], 0.005)):
            notes.append(f"{k}: 95 % interval {interval[k][0]:.4g} .. {interval[k][1]:.4g} (the targets hardly "
                         f"constrain it)")
    correlations = {}
    for i in range(x.size):
        for j in range(i + 1, x.size):
            if abs(corr[i, j]) > 0.9:
                correlations[f"{tg.free[i]} / {tg.free[j]}"] = float(corr[i, j])
                notes.append(f"{tg.free[i]} and {tg.free[j]} are correlated ({corr[i, j]:+.3f}): the targets fix a "
                             "combination of them better than each")
    notes.append("k_b and k_h separately: only their common scale (stiffness_scale) is fitted; their ratio shapes "
                 "the force-strain curve, which the workspace extents do not resolve")
    new_design = base.replace(name=tg.fitted_name, k_b_N_per_m=base.k_b_N_per_m * vals["stiffness_scale"],
                              k_h_N=base.k_h_N * vals["stiffness_scale"],
                              pressure_area_scale=base.pressure_area_scale * vals["area_scale"])
    robot_data = start.model_dump()
    robot_data["name"] = tg.fitted_name
    for seg in robot_data["segments"]:
        seg["spacer_m"] = vals["spacer_m"]
    fitted_robot = make_robot(robot_data)
    for row in rows:
        row.pop("sigma", None)
    return RobotFit(targets_name=tg.name, parameters={k: vals[k] for k in tg.free}, interval95=interval,
                    start={k: values0[k] for k in tg.free}, rows=rows, rom=rom, correlations=correlations,
                    singular_values=[float(v) for v in sv], not_identified=notes, design=new_design,
                    robot=fitted_robot, nfev=nfev[0], seconds=time.perf_counter() - t0, cost=float(res.cost))
