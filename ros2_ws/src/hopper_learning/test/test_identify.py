"""Identifying the emulated robot's hidden damping and torque scale from test-stand bags.

In-process on the driver + CAN emulator rig (the frames the robot's bus carries), and once over ROS
as a user runs it: ``driver_node emulate:=true emulator_test_stand:=0.5``, ``excite``, ``identify``.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from hopper_common.bag.rollout import write_rollout_bag
from hopper_common.robot import robot_parameters
from hopper_common.testing import Launcher, ros2_run
from hopper_emulator.emulator import EmulatorConfig
from hopper_emulator.lockstep import LockstepRig
from hopper_learning.cli.identify import main as identify_main
from hopper_learning.identify import Excitation, NotIdentifiable, identify_stand, stand_intervals
from hopper_sim import stand
from hopper_sim.simulator import HopperSimulator, SimConfig

STAND = 0.5


def record_on_stand(damping: tuple[float, float], scale: float, excitation: Excitation | None,
                    duration_s: float, posture: tuple[float, float] = (1.3, 2.3)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States, commands and stamps of an excitation (None: zero torque) of the emulated robot on the stand."""
    with LockstepRig(None, EmulatorConfig(joint_damping=damping, torque_scale=scale),
                     initial_state=[STAND, 0.0, posture[0], 0.0, posture[1], 0.0]) as rig:
        rig.emulator.test_stand(STAND)
        assert rig.start()
        t0, start = rig.now, []

        def controller(reading):
            q, qd = reading.x[[2, 4]], reading.x[[3, 5]]
            start.append(q) if not start else None
            return np.zeros(2) if excitation is None else excitation.torque(rig.now - t0, q, qd, start[0])

        trace = rig.run(duration_s, controller)
    states = np.array([r.x for r in trace.readings])
    return states, np.array(trace.commands)[:-1], (np.array(trace.time) * 1e9).round().astype(np.int64)


def model():
    sim = HopperSimulator(SimConfig(robot="real"))
    sim.reset([STAND, 0.0, 1.0, 0.0, 1.5, 0.0])
    stand.hold_rail(sim, STAND)
    return sim, (lambda q, qd, qdd: stand.inverse_dynamics(sim, q, qd, qdd))


def test_the_damping_and_torque_scale_of_the_emulated_robot_are_recovered_over_can() -> None:
    truth, scale = (0.02, 0.012), 1.08
    states, commands, stamps = record_on_stand(truth, scale, Excitation(), 4.0)
    data, _ = stand_intervals(states, commands, stamps, "rig")
    sim, inverse = model()
    result = identify_stand(data, inverse, rng=np.random.default_rng(0))
    sim.close()
    for estimate, value in zip(result.damping, truth):
        assert estimate.identified and estimate.value == pytest.approx(value, rel=0.1)
        assert 0 < estimate.std < 0.05 * value
    assert result.torque_scale.identified and result.torque_scale.value == pytest.approx(scale, rel=0.03)
    assert result.duration_s <= 4.0
    assert any(line.startswith("hip damping [N m s/rad] = ") and "+-" in line for line in result.lines())


def test_a_leg_left_hanging_identifies_nothing_and_says_there_was_no_excitation() -> None:
    states, commands, stamps = record_on_stand((0.01, 0.01), 1.0, None, 2.0, posture=(0.0, 0.0))
    data, _ = stand_intervals(states, commands, stamps, "still")
    sim, inverse = model()
    result = identify_stand(data, inverse, rng=np.random.default_rng(0))
    sim.close()
    assert not any(e.identified for e in result.damping)
    assert all("no excitation" in e.line() for e in result.damping)
    assert not result.torque_scale.identified and "no torque was commanded" in result.torque_scale.line()


def test_a_short_or_hopping_bag_is_refused_with_the_reason(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    states, commands, stamps = record_on_stand((0.01, 0.01), 1.0, Excitation(), 0.6)
    short = write_rollout_bag(tmp_path / "short", states, commands, stamps)
    hopping = states.copy()
    hopping[:, 0] = STAND + 0.05 * np.sin(np.arange(len(states)) * 0.1)  # the base moved: not on a stand
    moving = write_rollout_bag(tmp_path / "moving", hopping, commands, stamps)
    assert identify_main(["--bags", str(short), str(moving), "--out", str(tmp_path / "robot.yaml")]) == 1
    err = capsys.readouterr().err
    assert "usable test-stand intervals" in err and "record a longer excitation" in err
    assert f"{moving} (episode 0): the base moved" in err and "not a test-stand recording" in err
    assert not (tmp_path / "robot.yaml").exists()
    with pytest.raises(NotIdentifiable, match="too short"):
        stand_intervals(states[:2], commands[:1], stamps[:2], "two")


# ---------------------------------------------------------------------------------------- over ROS
@pytest.mark.ros
@pytest.mark.multiprocess
def test_over_ros_driver_excite_identify_and_the_file_is_a_robot_set(tmp_path: Path, processes: Launcher,
                                                                     other_domain: int) -> None:
    """On a domain of its own (the harness's second claimed id): the driver, excite and identify."""
    truth = (0.01, 0.02)
    driver = processes(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true", "-p", "stamp_source:=steps",
                                "-p", f"emulator_test_stand:={STAND}",
                                "-p", f"emulator_joint_damping:=[{truth[0]}, {truth[1]}]"), "driver_node")
    try:
        excite = subprocess.run(["ros2", "run", "hopper_learning", "excite", "--bag", str(tmp_path / "bag")],
                                capture_output=True, text=True, timeout=300)
        assert excite.returncode == 0, excite.stderr
        assert "400 commands over 4.00 s of robot time" in excite.stdout
    finally:
        driver.stop(timeout=30)
    out = tmp_path / "robot.yaml"
    identify = subprocess.run(["ros2", "run", "hopper_learning", "identify", "--bags", str(tmp_path / "bag"), "--out", str(out)],
                              capture_output=True, text=True, timeout=300)
    assert identify.returncode == 0, identify.stderr
    assert "hip damping [N m s/rad] = " in identify.stdout and "torque scale = " in identify.stdout
    robot = robot_parameters(str(out))
    assert robot.name == "real" and robot.damping_source.startswith("unknown: identified")
    for value, true in zip(robot.joint_damping, truth):
        assert value == pytest.approx(true, rel=0.2)
