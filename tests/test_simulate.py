"""`ocm simulate`: the twin's truth under held pressures, written as trajectory.csv."""

import numpy as np
from click.testing import CliRunner

from ocm.cli import cli
from ocm.errors import DesignError
from ocm.twin.mismatch import MismatchParams
from ocm.twin.plant import DigitalTwin, TwinConfig
from ocm.twin.simulate import COLUMNS


def test_simulate_writes_the_trajectory_and_ends_at_the_static_pose_after_the_step(tmp_path):
    out = tmp_path / "sim"
    res = CliRunner().invoke(cli, ["simulate", "--plant", "dynamic", "--pressures", "0,0,0", "--step-at", "0.3",
                                    "--step-pressures", "12000,0,4000", "--duration", "2", "--out", str(out)])
    assert res.exit_code == 0, res.output
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0].split(",") == list(COLUMNS)
    rows = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert rows.shape == (201, len(COLUMNS)) and np.allclose(np.diff(rows[:, 0]), 0.01)
    assert (out / "trajectory.png").stat().st_size > 0
    twin = DigitalTwin("paper_fit", TwinConfig(plant="dynamic", mismatch=MismatchParams.none()), 0)
    p = np.array([12000.0, 0.0, 4000.0])
    _, pos = twin.dynamic_model.pose(twin.dynamic_model.static(p))
    assert np.abs(rows[-1, 1:4] - pos).max() < 1e-5
    assert np.abs(rows[-1, 11:14] - p).max() < 1.0  # chambers at the held pressures
    # before the step the robot hangs at rest; right after it the chambers trail the regulators
    k = int(np.searchsorted(rows[:, 0], 0.35))
    assert np.all(rows[k, 11:14] <= rows[k, 8:11] + 1e-6) and rows[k, 11] < rows[k, 8]


def test_simulate_refuses_bad_pressures_naming_the_flag(tmp_path):
    r = CliRunner().invoke(cli, ["simulate", "--pressures", "1000,2000", "--out", str(tmp_path)])
    assert r.exit_code != 0 and "--pressures" in r.output and "expected 3 comma-separated numbers" in r.output
    r = CliRunner().invoke(cli, ["simulate", "--pressures", "90000,0,0", "--duration", "0.1", "--out", str(tmp_path)])
    assert isinstance(r.exception, DesignError) and "twin's limits" in str(r.exception)
