"""Write the synthetic calibration examples src/ocm/data/{axial,bending}_example.csv.

They are made from the model with known coefficients (k_b = 1500 N/m, k_h = 0.13 N,
the paper design otherwise), 5 % hysteresis (a half-sine loop closing at the turning
points) and 2 % multiplicative Gaussian noise, seeded: `ocm fit axial` / `ocm fit
bending` started from the paper design (1300 N/m, 0.1 N) should recover them.

Run: .venv/bin/python examples/make_fit_examples.py
"""

from pathlib import Path

import numpy as np

from ocm.calibration.fit import synthetic_axial, synthetic_bending, write_csv
from ocm.design import PAPER

TRUE = {"k_b_N_per_m": 1500.0, "k_h_N": 0.13}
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


if __name__ == "__main__":
    main()
