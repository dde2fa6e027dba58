"""The vacuum lifting test (Table 3): straight hanging statics under vacuum, the load criterion."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from ocm.errors import RangeError
from ocm.experiments.max_load import VacuumLift, run_max_load


@pytest.fixture(scope="module")
def lift():
    return VacuumLift("paper_fit")


def test_floor_equilibrium_closes_on_the_actuator_model(lift):
    """3 F_A(eps, P) + F_A(eps, 0) equals every floor's axial load (floors not at a stop)."""
    for P, m in ((-20e3, 2.0), (-30e3, 0.5), (0.0, 1.0)):
        (eps, stop), = lift.strains(P, m)
        Fz = lift.floor_loads(m)[0]
        act = lift.acts[0]
        assert not stop.any()
        np.testing.assert_allclose(3 * act.force(eps, P) + act.force(eps, 0.0), Fz, atol=1e-9)
        # the lower floors carry less of the hanging weight: they stretch less
        assert np.all(np.diff(eps) <= 0)


def test_lift_criterion_and_monotone_in_vacuum(lift):
    assert lift.lift(0.0, 0.0) == 0.0
    m = [lift.max_mass(P, 0.01) for P in (-10e3, -25e3, -40e3)]
    assert m[0] > 0 and np.all(np.diff(m) > 0)
    for P, mm in zip((-10e3, -25e3, -40e3), m):
        assert lift.lift(P, mm) == pytest.approx(0.01, abs=1e-6)
        assert lift.lift(P, mm * 1.01) < 0.01 < lift.lift(P, mm * 0.99)


def test_more_vacuum_than_the_regulator_gives_is_refused(lift, tmp_path):
    with pytest.raises(RangeError, match="regulator"):
        lift.lift(-45e3, 0.1)
    from ocm.cli.experiment import command

    res = CliRunner().invoke(command, ["max-load", "--vacuum", "50000", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--regulator-min" in res.output and "--vacuum" in res.output


def test_run_writes_metrics_beside_table3(tmp_path):
    m = run_max_load("paper_fit", tmp_path, [-20e3, -40e3], masses_kg=[0.0, 2.0, 4.0], check=False)
    assert m["monotone_in_vacuum"] and m["paper_table3_payload_N"] == 10.0
    assert m["ratio_to_paper"] == pytest.approx(m["max_payload_at_deepest_N"] / 10.0)
    assert json.loads((tmp_path / "max_load.json").read_text()) == m
    rows = (tmp_path / "max_load.csv").read_text().splitlines()
    assert rows[0] == "vacuum_Pa,mass_kg,lift_m,at_stop" and len(rows) == 1 + 2 * 3
    assert (tmp_path / "max_load.png").stat().st_size > 10_000
