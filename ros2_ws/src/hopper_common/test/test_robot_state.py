import numpy as np
import pytest

from hopper_common.robot import REAL, SIM, robot_parameters
from hopper_common.state import (
    STATE_DIM,
    STATE_FIELDS,
    X0_1,
    X0_2,
    foot_height,
    initial_state,
    knee_height,
    state_violations,
)


def test_parameter_sets_are_the_papers_table():
    assert (SIM.hip_mass, SIM.thigh_mass, SIM.shank_mass, SIM.max_torque) == (0.15, 0.1, 0.01, 1.3)
    assert (REAL.hip_mass, REAL.thigh_mass, REAL.shank_mass, REAL.max_torque) == (0.265, 0.145, 0.025, 0.675)
    assert SIM.leg_length == pytest.approx(0.2) and REAL.leg_length == pytest.approx(0.2)
    assert SIM.nominal_torque_limit == pytest.approx(0.9 * 1.3)
    assert robot_parameters("real") is REAL


def test_unknown_parameter_set_and_override_are_named():
    with pytest.raises(ValueError, match="'moon'.*real.*sim"):
        robot_parameters("moon")
    with pytest.raises(ValueError, match="hip_mas"):
        SIM.with_overrides({"hip_mas": 1.0})
    assert SIM.with_overrides({"max_torque": 0.5}).max_torque == 0.5


def test_state_layout_and_initial_states():
    assert STATE_FIELDS == ("h", "h_dot", "phi_h", "phi_h_dot", "phi_k", "phi_k_dot", "contact")
    assert STATE_DIM == 7
    np.testing.assert_array_equal(initial_state(1), [0.2, 0.0, 1.3, 0.0, 2.3, 0.0, 0.0])
    np.testing.assert_array_equal(initial_state(2), [0.3, 0.0, 1.0, 0.0, 1.55, 0.0, 0.0])
    x = initial_state(1)
    x[0] = 5.0
    assert X0_1[0] == 0.2, "initial_state must hand out a copy"
    with pytest.raises(ValueError, match="initial states are 1 and 2"):
        initial_state(4)


def test_foot_height_of_the_papers_initial_states_is_in_the_air():
    # environment.md: both initial states start in the air, foot at 0.119 m and 0.161 m.
    assert foot_height(X0_1, SIM) == pytest.approx(0.119, abs=1e-3)
    assert foot_height(X0_2, SIM) == pytest.approx(0.161, abs=1e-3)
    straight = np.array([0.3, 0, 0.0, 0, 0.0, 0, 0])
    assert foot_height(straight, SIM) == pytest.approx(0.1)
    assert knee_height(straight, SIM) == pytest.approx(0.2)
    batch = np.stack([X0_1, X0_2])
    np.testing.assert_allclose(foot_height(batch, SIM), [foot_height(X0_1, SIM), foot_height(X0_2, SIM)])


def test_the_rest_start_stands_the_foot_just_above_the_floor_at_rest():
    # x0^3 (ours): the foot sphere 1 mm above the floor on both parameter sets, nothing moving, so a
    # reset there is legal and the leg settles onto the floor without an impact.
    from hopper_common.robot import robot_parameters
    from hopper_common.state import CONTACT, REST_INDEX, VELOCITY_INDICES
    from hopper_common.urdf import CollisionGeometry

    rest = initial_state(REST_INDEX)
    for robot in ("sim", "real"):
        assert foot_height(rest, robot_parameters(robot)) - CollisionGeometry().foot_radius == pytest.approx(1e-3, abs=1e-7)
    assert not rest[list(VELOCITY_INDICES)].any() and rest[CONTACT] == 0.0


def test_state_violations_name_the_field():
    assert state_violations(X0_1) == []
    bad = X0_1.copy()
    bad[3] = np.nan
    assert state_violations(bad) == ["phi_h_dot is nan"]
    bad = X0_1.copy()
    bad[1] = 50.0
    assert "h_dot = 50" in state_violations(bad)[0]
    assert "shape" in state_violations(np.zeros(6))[0]
