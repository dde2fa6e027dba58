"""Vacuum lifting test (paper Table 3: 10 N lifted at 40 kPa): the largest mass the hanging
manipulator lifts by contracting its columns under vacuum.

Model (docs/model.md section 13, "Vacuum lifting"): the robot hangs straight, every column of a
segment at one gauge pressure P <= 0, a mass m at the tool point. Straight and symmetric, every
floor j carries only an axial load ``F_z,j`` (statics.floor_loads, eq. 27: the weight of
everything below its base plate, tension negative) and its four OCMs (three columns and the
passive backbone, vented) share one length, so floor j's strain solves

    3 F_A(eps_j, P) + F_A(eps_j, 0) = F_z,j          (eq. 29 with M = 0)

by the per-layer model (:class:`ocm.actuator.Actuator`, which covers vacuum), with the design's
operating strain range [strain_min, strain_max] as hard stops (at the compression stop the
layers are near flat: the fold limit; the per-layer model has no fold stiffening, the full model
is evaluated there for comparison). The object rests on a support at the tool's height of the
unloaded, unpressurised robot; the lifted height at P is ``S(0, 0) - S(P, m)``, how far the tool
holds the mass above that pose (negative: the mass stays on its support). **Criterion**: the
largest mass lifted by at least ``stroke`` (default 10 mm) at the given vacuum. (The rise from
the unpressurised pose *with the mass hanging*, ``S(0, m) - S(P, m)``, hardly depends on m: an
OCM is a spring whose pressure force adds to the load, so it gives no load limit.)
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from ocm.actuator import Actuator
from ocm.errors import RangeError
from ocm.robot import statics as st
from ocm.robot.config import RobotConfig, load_robot

#: regulator minimum of the paper's vacuum test (Table 3: 40 kPa), gauge Pa
REGULATOR_MIN_PA = -40_000.0
TABLE3_PAYLOAD_N = 10.0
STROKE_M = 0.010
_EPS_NODES = 481  # strain nodes of the tabulated floor force per pressure


class VacuumLift:
    """Straight hanging statics of ``robot`` (one or more segments, all columns at one vacuum)."""

    def __init__(self, robot: RobotConfig | str = "paper_fit", regulator_min_Pa: float = REGULATOR_MIN_PA):
        self.robot = robot if isinstance(robot, RobotConfig) else load_robot(robot)
        if not (math.isfinite(regulator_min_Pa) and -101_325.0 <= regulator_min_Pa <= 0.0):
            raise RangeError(f"regulator minimum {regulator_min_Pa!r} Pa must be in [-101325, 0] Pa gauge")
        self.p_min = float(regulator_min_Pa)
        self.acts = [Actuator(d) for d in self.robot.designs]
        self.segments = [st.SegmentStatics(d=s.d_m, gamma1=s.gamma1_rad, floors=s.floors, l0=des.l0_m,
                                           spacer=s.spacer_m, ocm_mass=des.mass_kg, plate_mass=s.plate_mass_kg,
                                           backbone=s.backbone, strain_min=des.strain_min,
                                           strain_max=des.strain_max)
                         for s, des in zip(self.robot.segments, self.robot.designs)]
        self._tables: dict[float, list] = {}
        self._rest: float | None = None  # the unloaded, unpressurised length (m), once known

    def check_vacuum(self, P) -> float:
        P = float(P)
        if not (math.isfinite(P) and self.p_min <= P <= 0.0):
            raise RangeError(f"vacuum {-P / 1e3:g} kPa outside the regulator's 0 .. {-self.p_min / 1e3:g} kPa "
                             f"(gauge {self.p_min:g} .. 0 Pa)")
        return P

    def floor_loads(self, mass: float) -> list[np.ndarray]:
        """Axial load F_z (N, compression positive) of every floor, per segment, with ``mass`` (kg)
        and the tool at the tool point (statics.floor_loads at the straight rest configuration)."""
        r = self.robot
        su = [(s.floors * (s.l0 + s.spacer), 0.0, 0.0) for s in self.segments]
        loads = st.floor_loads(self.segments, su, r.base_transform, np.asarray(r.gravity_m_per_s2, float),
                               np.asarray(r.tool_offset_m, float), r.tool_mass_kg + mass)
        return [np.asarray(f, float) for f in loads.Fz]

    def _table(self, k: int, P: float):
        key = (k, P)
        if key not in self._tables:
            seg, act = self.segments[k], self.acts[k]
            eps = np.linspace(seg.strain_min, seg.strain_max, _EPS_NODES)
            f = 3.0 * act.force(eps, P) + (act.force(eps, 0.0) if seg.backbone else 0.0)
            if np.any(np.diff(f) >= 0):
                raise RangeError(f"floor force not decreasing in strain at {P:g} Pa: no unique equilibrium")
            self._tables[key] = (eps, f)
        return self._tables[key]

    def strains(self, P: float, mass: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per segment (floor strains, at-a-stop mask) at vacuum P (Pa) with ``mass`` (kg)."""
        P = self.check_vacuum(P)
        out = []
        for k, Fz in enumerate(self.floor_loads(mass)):
            seg, act = self.segments[k], self.acts[k]
            eps_t, f_t = self._table(k, P)
            lo, hi = Fz >= f_t[0], Fz <= f_t[-1]  # compression stop / extension stop
            e = np.interp(-Fz, -f_t, eps_t)
            for _ in range(3):  # Newton polish on the exact model: dF/deps = l0 dF/dl
                a, b = act.axial(e, P), act.axial(e, 0.0)
                g = 3 * a.force + (b.force if seg.backbone else 0.0) - Fz
                dg = seg.l0 * (3 * a.dforce_dl + (b.dforce_dl if seg.backbone else 0.0))
                e = np.clip(e - g / dg, seg.strain_min, seg.strain_max)
            e = np.where(lo, seg.strain_min, np.where(hi, seg.strain_max, e))
            out.append((e, lo | hi))
        return out

    def length(self, P: float, mass: float, strains=None) -> float:
        """Axis length of the hanging robot (m) from base plate to tip plate (``strains``: those of
        :meth:`strains` at P and ``mass`` if already known)."""
        strains = self.strains(P, mass) if strains is None else strains
        return float(sum(np.sum(seg.l0 * (1 + e) + seg.spacer) for seg, (e, _) in zip(self.segments, strains)))

    def lift(self, P: float, mass: float, strains=None) -> float:
        """Height (m) of the tool above its unloaded, unpressurised pose with ``mass`` hanging at P."""
        rest = self._rest
        if rest is None:
            rest = self._rest = self.length(0.0, 0.0)
        return rest - self.length(P, mass, strains)

    def max_mass(self, P: float, stroke: float = STROKE_M, m_hi: float = 50.0) -> float:
        """Largest mass (kg) lifted by at least ``stroke`` (m) at vacuum P (0 if none)."""
        P = self.check_vacuum(P)
        if not (math.isfinite(stroke) and stroke > 0):
            raise RangeError(f"stroke {stroke!r} m must be > 0")
        f = lambda m: self.lift(P, m) - stroke  # noqa: E731
        if f(0.0) < 0:
            return 0.0
        if f(m_hi) >= 0:
            raise RangeError(f"lift at {-P / 1e3:g} kPa exceeds {stroke * 1e3:g} mm even with {m_hi:g} kg")
        return float(brentq(f, 0.0, m_hi, xtol=1e-6))


def stack_check(lift: VacuumLift, P: float, strains=(-0.3, -0.45, -0.6)) -> list[dict]:
    """F_A (N) of the per-layer and the full N-layer model (``ocm.stack``, fold stiffening on) at
    vacuum P (Pa) on the base segment's design, at ``strains``."""
    from ocm.stack import stack_axial_force

    act = lift.acts[0]
    eps = np.asarray(strains, float)
    full = stack_axial_force(act.design, eps, [P])[0]
    layer = act.force(eps, P)
    return [{"strain": float(e), "per_layer_N": float(a), "full_model_N": float(b)}
            for e, a, b in zip(eps, layer, full)]


def run_max_load(robot="paper_fit", out_dir=None, vacuums_Pa=None, masses_kg=None, stroke_m=STROKE_M,
                 regulator_min_Pa=REGULATOR_MIN_PA, plot=True, check=True) -> dict:
    """The vacuum lifting test: lifted height over a (vacuum, mass) grid, the largest mass lifted by
    ``stroke_m`` at each vacuum, Table 3's 10 N beside it. Writes max_load.csv / .json / .png to
    ``out_dir`` if given. Vacuum levels are gauge pressures <= 0 (Pa)."""
    import json
    from pathlib import Path

    lift = VacuumLift(robot, regulator_min_Pa)
    V = np.linspace(regulator_min_Pa, 0.0, 5)[::-1][1:] if vacuums_Pa is None else np.asarray(vacuums_Pa, float)
    V = np.array([lift.check_vacuum(p) for p in V])
    m_max = np.array([lift.max_mass(p, stroke_m) for p in V])
    M = np.linspace(0.0, 1.25 * m_max.max(), 11) if masses_kg is None else np.asarray(masses_kg, float)
    if np.any(~np.isfinite(M) | (M < 0)):
        raise RangeError("masses must be finite and >= 0 kg")
    states = [[lift.strains(p, m) for m in M] for p in V]  # one statics solve per grid point
    H = np.array([[lift.lift(p, m, s) for m, s in zip(M, row)] for p, row in zip(V, states)])
    at_stop = np.array([[any(stop.any() for _, stop in s) for s in row] for row in states])
    deepest = int(np.argmin(V))
    metrics = {
        "robot": lift.robot.name,
        "criterion": f"largest mass held at least {stroke_m * 1e3:g} mm above the unloaded, unpressurised tool pose",
        "stroke_m": stroke_m,
        "regulator_min_Pa": regulator_min_Pa,
        "vacuum_Pa": V.tolist(),
        "max_mass_kg": m_max.tolist(),
        "max_payload_N": (m_max * 9.81).tolist(),
        "max_payload_at_deepest_N": float(m_max[deepest] * 9.81),
        "paper_table3_payload_N": TABLE3_PAYLOAD_N,
        "paper_table3_vacuum_Pa": -40_000.0,
        # beside Table 3 only at its vacuum
        "ratio_to_paper": (float(m_max[deepest] * 9.81 / TABLE3_PAYLOAD_N) if V[deepest] == -40_000.0 else None),
        "monotone_in_vacuum": bool(np.all(np.diff(m_max[np.argsort(-V)]) > 0)),
        "truth": "per-layer model (ocm.actuator), straight hanging statics; no twin",
    }
    if check:
        metrics["stack_check"] = stack_check(lift, float(V[deepest]))
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        rows = ["vacuum_Pa,mass_kg,lift_m,at_stop"] + [f"{V[i]:.6g},{M[j]:.6g},{H[i, j]:.9g},{int(at_stop[i, j])}"
                                                       for i in range(len(V)) for j in range(len(M))]
        (out / "max_load.csv").write_text("\n".join(rows) + "\n")
        (out / "max_load.json").write_text(json.dumps(metrics, indent=2) + "\n")
        if plot:
            plot_max_load(V, M, H, at_stop, m_max, stroke_m, out / "max_load.png", lift.robot.name)
    return metrics


def plot_max_load(V, M, H, at_stop, m_max, stroke, path, name) -> None:
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for i, p in enumerate(V):
        c = cmap(i / max(1, len(V) - 1))
        ax0.plot(M * 9.81, H[i] * 1e3, "-", color=c, label=f"{-p / 1e3:g} kPa vacuum")
        stop = at_stop[i]
        if stop.any():
            ax0.plot(M[stop] * 9.81, H[i, stop] * 1e3, "x", color=c, ms=5)
    ax0.axhline(stroke * 1e3, color="0.4", ls=":", lw=1, label=f"criterion: {stroke * 1e3:g} mm lift")
    ax0.plot([], [], "kx", ms=5, label="a floor at the strain stop")
    ax0.set_xlabel("hanging load (N)")
    ax0.set_ylabel("tool above the unloaded rest pose (mm)")
    ax0.set_title(f"lifted height against load ({name})")
    ax0.legend(fontsize=7, loc="upper right")
    order = np.argsort(-V)
    ax1.plot(-V[order] / 1e3, m_max[order] * 9.81, "o-", label="model (per-layer OCM)")
    ax1.plot([40.0], [TABLE3_PAYLOAD_N], "r*", ms=12, label="paper, Table 3")
    ax1.set_xlabel("vacuum (kPa below atmosphere)")
    ax1.set_ylabel("largest load lifted (N)")
    ax1.set_title("maximum load against vacuum")
    ax1.set_ylim(0.0, None)
    ax1.legend(fontsize=8, loc="upper left")
    fig.savefig(path, dpi=120)
    plt.close(fig)
