"""Write the synthetic calibration examples src/ocm/data/{axial,bending,step}_example.csv.

The OCM ones are made from the model with known coefficients (k_b = 1500 N/m, k_h = 0.13 N,
the paper design otherwise), 5 % hysteresis (a half-sine loop closing at the turning
points) and 2 % multiplicative Gaussian noise, seeded: `ocm fit axial` / `ocm fit
bending` started from the paper design (1300 N/m, 0.1 N) should recover them.

The step response is the dynamic truth of `paper_fit` (no mismatch) with a known column damping
(6 N s/m) and tube (1.8 mm inner diameter, 1 m), the regulators stepped from vented to 12/0/4 kPa at
0.1 s, logged at 100 Hz for 1.2 s, with Gaussian noise on the tool position (0.05 mm, a motion
capture's) and the chamber pressures (50 Pa), seeded: `ocm fit dynamics` should recover both.

Run: .venv/bin/python examples/make_fit_examples.py
"""

from pathlib import Path

import numpy as np

from ocm.calibration.fit import synthetic_axial, synthetic_bending, write_csv
from ocm.design import PAPER

TRUE = {"k_b_N_per_m": 1500.0, "k_h_N": 0.13}
STEP_TRUE = {"column_damping_Ns_per_m": 6.0, "tube_inner_diameter_m": 1.8e-3}
STEP_NOISE = {"position_m": 5e-5, "chamber_Pa": 50.0}
DATA = Path(__file__).resolve().parents[1] / "src" / "ocm" / "data"


def main() -> None:
    true = PAPER.replace(**TRUE)
    note = (f"synthetic: ocm model of the paper design with k_b = {TRUE['k_b_N_per_m']} N/m, k_h = {TRUE['k_h_N']} N,\n"
            "5 % hysteresis, 2 % noise (seeded); made by examples/make_fit_examples.py")
    ax = synthetic_axial(true, strains=np.linspace(-0.6, 1.5, 22), pressures=(0.0, 10e3, 20e3, 30e3), seed=1)
    write_csv(DATA / "axial_example.csv", ax, ["strain", "pressure_Pa", "force_N"], note)
    be = synthetic_bending(true, strains0=(-0.3, 0.0, 0.3), fractions=np.linspace(0.0, 0.8, 17),
                           pressures=(0.0, 20e3), seed=2)
    write_csv(DATA / "bending_example.csv", be, ["strain0", "pressure_Pa", "phi_rad", "moment_Nm"], note)
    print(f"wrote {DATA / 'axial_example.csv'} ({ax['strain'].size} rows) and "
          f"{DATA / 'bending_example.csv'} ({be['phi_rad'].size} rows)")
    rows = step_example()
    print(f"wrote {DATA / 'step_example.csv'} ({len(rows)} rows)")


def step_example() -> np.ndarray:
    """The step response of the module docstring, written to src/ocm/data/step_example.csv."""
    from ocm.dynamics import DynamicsParams
    from ocm.dynamics.pneumatics import PneumaticParams
    from ocm.twin.simulate import Simulation, simulate, write_csv

    sim = simulate("paper_fit", (0.0, 0.0, 0.0), 1.2, "dynamic", step_at_s=0.1, step_pressures=(12e3, 0.0, 4e3),
                   dynamics=DynamicsParams(column_damping_Ns_per_m=STEP_TRUE["column_damping_Ns_per_m"]),
                   pneumatics=PneumaticParams(tube_inner_diameter_m=STEP_TRUE["tube_inner_diameter_m"]))
    rng = np.random.default_rng(3)
    rows = sim.rows.copy()
    rows[:, 1:4] += rng.normal(0.0, STEP_NOISE["position_m"], (len(rows), 3))
    rows[:, 11:14] += rng.normal(0.0, STEP_NOISE["chamber_Pa"], (len(rows), 3))
    write_csv(Simulation(rows=rows, plant=sim.plant, robot=sim.robot), DATA / "step_example.csv")
    return rows


if __name__ == "__main__":
    main()
