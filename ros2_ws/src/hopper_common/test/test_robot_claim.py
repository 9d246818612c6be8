"""The claim rules: at most one live claimant per robot and role, the older one stays."""

import pytest

from hopper_common import topics
from hopper_common.robot_claim import CONTROLLER, ROBOT, Claim, check_robot_id, refusal, robot_service


def claim(start_ns: int, uuid: str = "b", robot_id: str = "hopper", role: str = CONTROLLER) -> Claim:
    return Claim(robot_id, role, "/policy_node", 1234, "host", start_ns, uuid)


def test_a_newer_claimant_gives_way_to_an_older_one_and_says_who_holds_the_robot():
    older, newer = claim(1_000, "x"), claim(2_000, "a")
    why = refusal(newer, older)
    assert why is not None and "robot 'hopper' already has a live controller" in why and "pid 1234 on host" in why
    assert refusal(older, newer) is None  # the older one keeps running


def test_a_tie_of_start_times_is_broken_by_uuid_the_same_way_on_both_sides():
    a, b = claim(1_000, "a"), claim(1_000, "b")
    assert refusal(b, a) is not None and refusal(a, b) is None


def test_other_robots_other_roles_and_the_own_claim_never_refuse():
    own = claim(2_000, "own")
    assert refusal(own, claim(1_000, "x", robot_id="other")) is None
    assert refusal(own, claim(1_000, "x", role=ROBOT)) is None
    assert refusal(own, own) is None


def test_robot_services_move_into_the_robot_namespace_and_the_default_keeps_the_usual_names():
    assert robot_service(topics.ARM_SERVICE, "hopper") == topics.ARM_SERVICE
    assert robot_service(topics.ESTOP_SERVICE, "rig2") == "/rig2/estop/trigger"
    assert robot_service(topics.DRIVER_HOLD_SERVICE, "rig2") == "/rig2/driver/hold_posture"
    with pytest.raises(ValueError):
        robot_service(topics.JOINT_STATES, "rig2")


@pytest.mark.parametrize("bad", ["", "2x", "a/b", "my robot", "x-y"])
def test_a_robot_id_that_cannot_name_a_namespace_is_refused_with_the_rule(bad):
    with pytest.raises(ValueError, match="robot_id.*must start with a letter"):
        check_robot_id(bad)
