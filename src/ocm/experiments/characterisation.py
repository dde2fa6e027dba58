"""OCM characterisation (paper Fig. 3, Table 2's first rows): hysteresis (eq. 37), mean curves
(eq. 38) and the model's force / moment error (eq. 39) after fitting k_b, k_h to loading and
unloading curves (:mod:`ocm.calibration.fit`, `ocm fit axial|bending`).

Run on the example data shipped with ocm (``src/ocm/data/axial_example.csv``,
``bending_example.csv``): **synthetic** curves of the model with known constants, 5 %
hysteresis and 2 % noise, so the figures show what the pipeline recovers, not a prototype.
"""

from __future__ import annotations

from pathlib import Path

from ocm.experiments import common

DATA = Path(__file__).resolve().parents[1] / "data"
FILES = {"axial": DATA / "axial_example.csv", "bending": DATA / "bending_example.csv"}
PAPER = {"force_error_pct": 7.4, "force_error_N": 0.77, "hysteresis_pct": 4.7, "moment_error_pct": 18.0,
         "moment_error_Nm": 0.014}


def run_characterisation(out_dir, design=None, axial_csv=None, bending_csv=None) -> dict:
    """Fit k_b, k_h to the axial and the bending curves from ``design`` (default: the paper's
    Table 1); writes ``ocm_metrics.json`` into ``out_dir``."""
    from ocm.calibration.fit import fit_axial_file, fit_bending_file
    from ocm.design import PAPER as TABLE1

    des = design or TABLE1
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    a_csv, b_csv = Path(axial_csv or FILES["axial"]), Path(bending_csv or FILES["bending"])
    ax = fit_axial_file(a_csv, des)
    be = fit_bending_file(b_csv, des)
    label = "synthetic example data" if a_csv == FILES["axial"] and b_csv == FILES["bending"] else "measured data"
    metrics = {
        "experiment": "ocm", "source": label, "data": [a_csv.name, b_csv.name], "design": des.name,
        "paper": PAPER,
        "axial": ax.to_dict(), "bending": be.to_dict(),
        "hysteresis_axial_pct": ax.hysteresis.mean_percent if ax.hysteresis else float("nan"),
        "hysteresis_bending_pct": be.hysteresis.mean_percent if be.hysteresis else float("nan"),
        "force_error_pct": ax.error_after.mean_percent, "force_error_N": ax.error_after.mean_abs,
        "moment_error_pct": be.error_after.mean_percent, "moment_error_Nm": be.error_after.mean_abs,
    }
    common.write_metrics(out / "ocm_metrics.json", metrics)
    return metrics
