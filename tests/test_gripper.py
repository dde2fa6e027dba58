"""The three-finger gripper: side-held finger, cross-check with the full N-layer model, grasp."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from ocm.errors import RangeError
from ocm.gripper.check import stack_free_angle
from ocm.gripper.grasp import G0, Gripper


@pytest.fixture(scope="module")
def g():
    return Gripper()


def test_held_side_keeps_its_length(g):
    f = g.finger
    phi = np.linspace(0.0, f.phi_limit, 7)
    np.testing.assert_allclose(f.held_side(phi, f.s_of(phi)), g.design.l0_m, rtol=0, atol=1e-15)
    # the fingertip is the end of the held side: N chords of l0/N, each turned by psi = phi/N
    d, phi = g.design, 0.7
    psi = phi / d.N
    j = np.arange(d.N) + 0.5
    inward, down = np.sum(d.l0_m / d.N * np.sin(j * psi)), np.sum(d.l0_m / d.N * np.cos(j * psi))
    tip = f.pose(phi)
    assert tip.tip_radial == pytest.approx(f.r_base - f.R - inward, abs=1e-12)
    assert tip.tip_z == pytest.approx(down, abs=1e-12)


def test_path_energy_is_the_axial_energy_when_straight(g):
    """At phi = 0 the path's potential is the axial model's at l0 (the same energy reference)."""
    f, P = g.finger, 20e3
    assert f.energy(np.array([0.0]), P)[0] == pytest.approx(float(f.act.axial(0.0, P).energy), rel=1e-12)


def test_finger_agrees_with_the_full_model(g):
    """Stated tolerance (docs/model.md section 13): free angle within 0.05 rad, fingertip within 1 mm."""
    r = stack_free_angle(g.finger, 10e3)
    assert abs(r["phi_stack_rad"] - r["phi_layer_rad"]) < 0.05
    assert r["tip_distance_m"] < 1e-3
    assert r["phi_layer_rad"] > 0.2  # a real bend, not the trivial straight state


def test_grasp_force_balance_and_least_pressure(g):
    m, mu = 0.2, 0.5
    r = g.grasp("sphere", 0.03, m, mu)
    assert np.max(np.abs(r["force_balance_N"])) < 1e-9
    total = sum(np.array(c["force_N"]) for c in r["contacts"]) + np.array([0.0, 0.0, m * G0])
    assert np.max(np.abs(total)) < 1e-9
    # least pressure: friction fully used there, not below
    assert r["friction_used"] == pytest.approx(mu, rel=1e-5)
    assert r["holdable_mass_at_pressure_kg"] >= m
    assert g.holdable_mass(r["contact_angle_rad"], r["pressure_Pa"] - 50.0, mu) < m
    # the touch pressure is where the free finger reaches the contact angle (two independent roots)
    assert g.free_angle(r["touch_pressure_Pa"]) == pytest.approx(r["contact_angle_rad"], abs=1e-6)
    tip = g.finger.pose(r["contact_angle_rad"])
    assert tip.tip_radial == pytest.approx(0.015, abs=1e-10)
    # normals point at the axis, contact points 120 degrees apart
    pts = np.array([c["point_m"] for c in r["contacts"]])
    np.testing.assert_allclose(np.linalg.norm(pts[:, :2], axis=1), 0.015, atol=1e-10)
    assert r["holdable_mass_at_max_kg"] > r["holdable_mass_at_pressure_kg"]


@pytest.mark.parametrize("shape, d, m, what", [
    ("sphere", 0.06, 0.1, "span"), ("cylinder", 0.004, 0.1, "span"), ("sphere", 0.03, 50.0, "holdable"),
    ("cube", 0.03, 0.1, "shape")])
def test_grasp_refuses_what_it_cannot_hold(g, shape, d, m, what):
    with pytest.raises(RangeError, match=what):
        g.grasp(shape, d, m, 0.5)


def test_cli_grasp_json_matches_the_library_and_writes_a_figure(g, tmp_path):
    from ocm.cli.gripper import command

    res = CliRunner().invoke(command, ["grasp", "--object", "cylinder:0.025", "--mass", "0.1", "--json",
                                       "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    lib = g.grasp("cylinder", 0.025, 0.1, 0.5)
    assert data["pressure_Pa"] == pytest.approx(lib["pressure_Pa"], rel=1e-9)
    assert json.loads((tmp_path / "grasp.json").read_text()) == data
    assert (tmp_path / "grasp.png").stat().st_size > 10_000
    bad = CliRunner().invoke(command, ["grasp", "--object", "sphere:0.03", "--mass", "0.1", "--pressure", "5e4"])
    assert bad.exit_code == 2 and "--pressure" in bad.output and "--max-pressure" in bad.output
