"""The URDF the simulator loads and the one sim_node/driver_node publish for viewers."""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ElementTree

import pytest

from hopper_common.robot import REAL, SIM
from hopper_common.state import JOINT_NAMES
from hopper_common.urdf import hopper_urdf

# sha256 of hopper_urdf(...) as hopper_sim generated it before the text moved to hopper_common:
# the simulator must keep loading exactly these bytes, or its states stop being bit-identical.
SIMULATOR_URDF_SHA256 = {
    "sim": "ad12df4f772e53fcdf855e7aa4ab80ff958899049e1d642fb50400ae3dec2b5c",
    "real": "e458cf314ab1df4d2db155422716d444fdd4d0c49e24324496a0128a335d4bd9",
}


@pytest.mark.parametrize("robot", [SIM, REAL], ids=lambda r: r.name)
def test_simulator_urdf_is_byte_identical_to_what_the_simulator_always_loaded(robot):
    assert hashlib.sha256(hopper_urdf(robot).encode()).hexdigest() == SIMULATOR_URDF_SHA256[robot.name]


@pytest.mark.parametrize("robot", [SIM, REAL], ids=lambda r: r.name)
def test_published_urdf_adds_only_visuals(robot):
    plain = ElementTree.fromstring(hopper_urdf(robot))
    shown = ElementTree.fromstring(hopper_urdf(robot, visuals=True))
    assert shown.get("name") == f"hopper_{robot.name}"
    # joint names are those of /joint_states, so robot_state_publisher can pair them
    assert tuple(j.get("name") for j in shown.iter("joint")) == JOINT_NAMES
    for link in ("base", "thigh", "shank"):
        assert shown.find(f"link[@name='{link}']/visual") is not None, link
    for element in shown.iter():
        element[:] = [child for child in element if child.tag not in ("visual", "material")]

    def structure(root):
        return [(e.tag, e.attrib) for e in root.iter()]

    assert structure(shown) == structure(plain)


def test_link_lengths_follow_the_parameter_set():
    longer = SIM.with_overrides({"thigh_length": 0.15})
    knee = ElementTree.fromstring(hopper_urdf(longer, visuals=True)).find("joint[@name='knee']/origin")
    assert knee.get("xyz") == "0 0 -0.14999999999999999"


@pytest.mark.parametrize("robot", [SIM, REAL], ids=lambda r: r.name)
def test_published_urdf_carries_the_enforced_limits_and_loads_in_yourdfpy(robot, tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    from hopper_common.state import STATE_LOWER_BOUND, STATE_UPPER_BOUND

    path = tmp_path / "hopper.urdf"
    path.write_text(hopper_urdf(robot, visuals=True, limits=True))
    model = yourdfpy.URDF.load(str(path), load_meshes=False)
    joints = model.robot.joints
    by_name = {j.name: j for j in joints}
    rail, hip, knee = (by_name[n] for n in JOINT_NAMES)
    assert (rail.limit.lower, rail.limit.upper) == (STATE_LOWER_BOUND[0], STATE_UPPER_BOUND[0])
    assert rail.limit.effort == 0.0  # passive
    for joint in (hip, knee):
        assert joint.limit.effort == robot.max_torque  # 1.3 on sim, 0.675 on real
        assert joint.limit.lower < joint.limit.upper
        assert joint.limit.velocity == 400.0
    assert hip.limit.effort == {"sim": 1.3, "real": 0.675}[robot.name]
    # The angles where the robot's driver stops a run (its defaults are these constants), not the envelope.
    from hopper_common.robot import HIP_LIMITS, KNEE_LIMITS

    assert (hip.limit.lower, hip.limit.upper) == HIP_LIMITS == (-0.8, 2.6)
    assert (knee.limit.lower, knee.limit.upper) == KNEE_LIMITS == (-0.4, 3.1)


@pytest.mark.parametrize("robot", [SIM, REAL], ids=lambda r: r.name)
def test_limits_change_only_the_limit_elements(robot):
    plain = ElementTree.fromstring(hopper_urdf(robot, visuals=True))
    limited = ElementTree.fromstring(hopper_urdf(robot, visuals=True, limits=True))
    assert [e.get("lower") for e in plain.iter("limit")] == ["1"] * 3
    for element in (plain, limited):
        for joint in element.iter("joint"):
            joint[:] = [child for child in joint if child.tag != "limit"]
    assert ElementTree.tostring(plain) == ElementTree.tostring(limited)


@pytest.mark.parametrize("q", [(0.2, 1.3, 2.3), (0.35, -0.4, 0.1), (0.0, 0.0, 0.0)])
def test_joint_frames_are_the_urdf_kinematics_as_yourdfpy_computes_them(q, tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    import numpy as np

    from hopper_common.urdf import joint_frames

    path = tmp_path / "hopper.urdf"
    path.write_text(hopper_urdf(SIM, visuals=True, limits=True))
    model = yourdfpy.URDF.load(str(path), load_meshes=False)
    model.update_cfg(dict(zip(JOINT_NAMES, q)))
    for frame in joint_frames(SIM, *q):
        expected = model.get_transform(frame.child, frame.parent)
        x, y, z, w = frame.rotation
        rotation = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                             [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                             [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(rotation, expected[:3, :3], atol=1e-12)
        np.testing.assert_allclose(frame.translation, expected[:3, 3], atol=1e-12)
