"""RobotModel.equilibrium: pressures beyond the robot's limits are clipped, flagged and warned."""

import warnings

import numpy as np
import pytest

from ocm.robot.segment import PressureClipWarning, RobotModel


@pytest.fixture(scope="module")
def model():
    return RobotModel("paper_fit")


def test_in_range_pressures_are_not_flagged(model):
    P = np.array([[0.0, 0.0, 0.0], [model.p_max, 2000.0, model.p_min]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning at all, the limits themselves included
        eq = model.equilibrium(P)
    assert eq.clipped.shape == (2,) and not eq.clipped.any()


def test_out_of_range_rows_are_flagged_warned_and_solved_at_the_limit(model):
    P = np.array([[model.p_max + 5000.0, 3000.0, 0.0], [1000.0, 2000.0, 3000.0], [-800.0, 0.0, 0.0]])
    with pytest.warns(PressureClipWarning) as rec:
        eq = model.equilibrium(P)
    assert eq.clipped.tolist() == [True, False, True]
    msg = str(rec[0].message)
    assert "2 of 3" in msg and f"{model.p_max + 5000.0:g} Pa" in msg and f"{model.p_max:g} Pa" in msg
    ref = model.equilibrium(np.clip(P, model.p_min, model.p_max))  # what a clipped row equals
    np.testing.assert_allclose(eq.position, ref.position, rtol=0, atol=1e-12)
    assert not ref.clipped.any()
