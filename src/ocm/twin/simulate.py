"""Open-loop simulation of the twin's truth under held pressures (``ocm simulate``).

The twin (:class:`ocm.twin.plant.DigitalTwin`, a chosen truth model, no model mismatch unless
asked) is commanded constant pressures, optionally stepped to other pressures at a time, with an
optional payload at the tool point that may drop at a time. The result is the truth at every
sensor instant (100 Hz): time, the tool position in the world, the tip orientation in the
segment base frame, the regulator pressures, on the dynamic truth the chamber pressures, and the
tool load along gravity (the payload's weight, N) (:func:`write_csv`, :func:`plot`). SI units; kPa
and mm only in the plot.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocm.errors import DesignError
from ocm.twin.mechanics import LoadSchedule
from ocm.twin.mismatch import MismatchParams

#: CSV columns of :func:`write_csv` (frames in the names: world position, base-frame quaternion)
COLUMNS = ("t_s", "x_world_m", "y_world_m", "z_world_m", "qw_base", "qx_base", "qy_base", "qz_base",
           "p1_regulator_Pa", "p2_regulator_Pa", "p3_regulator_Pa", "p1_chamber_Pa", "p2_chamber_Pa", "p3_chamber_Pa",
           "tool_load_N")


@dataclass(frozen=True)
class Simulation:
    """Rows (N, len(COLUMNS)) of :data:`COLUMNS` and what produced them."""

    rows: np.ndarray
    plant: str
    robot: str


def simulate(robot: str = "paper_fit", pressures=(0.0, 0.0, 0.0), duration_s: float = 2.0, plant: str = "dynamic",
             payload_kg: float = 0.0, step_at_s: float | None = None, step_pressures=None,
             drop_at_s: float | None = None, mismatch: MismatchParams | None = None, seed: int = 0,
             **config) -> Simulation:
    """Hold ``pressures`` (3,) Pa (then ``step_pressures`` from ``step_at_s``) for ``duration_s`` s on the
    twin's ``plant`` truth, ``payload_kg`` at the tool point (dropped at ``drop_at_s``). Without
    ``mismatch`` the twin is the model itself (``MismatchParams.none()``); ``config``: other
    :class:`TwinConfig` fields (``dynamics``, ``pneumatics``, ...)."""
    from ocm.twin.plant import DigitalTwin, TwinConfig

    if not (np.isfinite(duration_s) and 0 < duration_s <= 3600):
        raise DesignError(f"simulate: duration {duration_s!r} s must be in (0, 3600]")
    p = np.asarray(pressures, dtype=float).reshape(-1)
    p2 = p if step_pressures is None else np.asarray(step_pressures, dtype=float).reshape(-1)
    if step_pressures is not None and step_at_s is None:
        raise DesignError("simulate: step pressures need a step time")
    if drop_at_s is not None and payload_kg <= 0:
        raise DesignError("simulate: a payload drop needs a payload > 0 kg")
    for name, t in (("step time", step_at_s), ("drop time", drop_at_s)):
        if t is not None and not (np.isfinite(t) and 0 <= t < duration_s):
            raise DesignError(f"simulate: {name} {t!r} s must be in [0, {duration_s:g}) s, inside the duration")
    cfg = TwinConfig(plant=plant, mismatch=mismatch or MismatchParams.none(), **config)
    for name, q in (("pressures", p), ("step pressures", p2)):
        if q.size != 3 or not np.all(np.isfinite(q)) or q.min() < cfg.limits.min_Pa or q.max() > cfg.limits.max_Pa:
            raise DesignError(f"simulate: {name} {q.tolist()} must be 3 values in "
                              f"[{cfg.limits.min_Pa:g}, {cfg.limits.max_Pa:g}] Pa (the twin's limits)")
    if drop_at_s is None:
        load = LoadSchedule.constant(payload_kg)
    else:
        load = LoadSchedule((drop_at_s, drop_at_s + 1e-3), (payload_kg, 0.0), ((0.0, 0.0, 0.0),) * 2)
    twin = DigitalTwin(robot, cfg, seed, load)
    period = twin.period
    n = int(round(duration_s / period))
    chamber = []
    for k in range(1, n + 1):
        t = k * period
        twin.send_pressures(p2 if step_at_s is not None and t > step_at_s else p)
        twin.wait_until(t)
        chamber.append(twin.chamber if twin.dynamic_model is not None else np.full(3, np.nan))
    tr = twin.truth
    chamber = np.vstack([np.full(3, np.nan) if twin.dynamic_model is None else np.zeros(3), *chamber])
    rows = np.column_stack([tr.t, tr.position, tr.quat_base, tr.pressure, chamber[: len(tr.t)], tr.tool_load_N])
    return Simulation(rows=rows, plant=plant, robot=str(robot))


def write_csv(sim: Simulation, path: Path) -> None:
    """``trajectory.csv``: a header of :data:`COLUMNS`, one row per sensor instant (chamber
    pressures empty on the quasi-static truth, which has none)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", encoding="ascii", newline="\n") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        for row in sim.rows:
            fh.write(",".join("" if not np.isfinite(v) else repr(float(v)) for v in row) + "\n")


def plot(sim: Simulation, path: Path) -> None:
    """Tool position (mm) and pressures (kPa) against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = sim.rows
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8.5, 5.5), sharex=True)
    for j, name in enumerate("xyz"):
        start_mm = round(r[0, 1 + j] * 1e3, 1) + 0.0  # + 0.0: no "-0.0"
        ax1.plot(r[:, 0], (r[:, 1 + j] - r[0, 1 + j]) * 1e3, label=f"{name} (from {start_mm:.1f} mm)")
    ax1.set_ylabel("tool point moved, world (mm)")
    # beside the panels: inside, they covered curves
    outside = dict(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax1.legend(**outside)
    ax1.set_title(f"{sim.robot}, {sim.plant} truth: open-loop response")
    for j in range(3):
        line, = ax2.plot(r[:, 0], r[:, 8 + j] * 1e-3, lw=1, label=f"P{j + 1} regulator")
        if np.isfinite(r[1:, 11 + j]).any():
            ax2.plot(r[:, 0], r[:, 11 + j] * 1e-3, "--", color=line.get_color(), lw=1, label=f"P{j + 1} chamber")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("pressure (kPa)")
    ax2.legend(**outside)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
